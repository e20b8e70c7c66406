"""Bag format pieces without ROS: schema text, QoS YAML, writer ↔ reader, damage."""

from __future__ import annotations

import itertools
import os
import re
import struct
import zlib
from pathlib import Path

import pytest
import yaml

from ballplate_bag import bag_io, bag_schema
from ballplate_common import cdr

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures" / "rosbag2"
SEP = "=" * 80 + "\n"


def _share(pkg: str) -> Path:
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if (Path(prefix) / "share" / pkg / "msg").is_dir():
            return Path(prefix) / "share" / pkg
    pytest.fail(f"{pkg} is not installed on AMENT_PREFIX_PATH (run in `source env.sh`)")


def _msg(name: str) -> str:
    pkg, typ = name.split("/")
    return (_share(pkg) / "msg" / f"{typ}.msg").read_text()


def test_point_stamped_schema_is_rosbag2s_local_definition_text():
    # rosbag2's LocalMessageDefinitionSource: the root text, then each dependency
    # once, depth first in sorted name order, each after "\n", 80 '=' and "MSG: ".
    expected = (
        _msg("geometry_msgs/PointStamped")
        + "\n" + SEP + "MSG: geometry_msgs/Point\n" + _msg("geometry_msgs/Point")
        + "\n" + SEP + "MSG: std_msgs/Header\n" + _msg("std_msgs/Header")
        + "\n" + SEP + "MSG: builtin_interfaces/Time\n" + _msg("builtin_interfaces/Time")
    )
    assert bag_schema.message_definition("geometry_msgs/msg/PointStamped") == expected


def test_joint_state_schema_is_rosbag2s_local_definition_text():
    expected = (
        _msg("sensor_msgs/JointState")
        + "\n" + SEP + "MSG: std_msgs/Header\n" + _msg("std_msgs/Header")
        + "\n" + SEP + "MSG: builtin_interfaces/Time\n" + _msg("builtin_interfaces/Time")
    )
    assert bag_schema.message_definition("sensor_msgs/msg/JointState") == expected


def test_dependencies_are_field_types_in_sorted_order_with_the_package_context():
    text = ("# std_msgs/Ignored comment\nzeta_msgs/Z z\nstd_msgs/Header header\n"
            "float64 x\nPoint[3] corners\nalpha_msgs/A[] a\nuint8 OK=0\n"
            "beta_msgs/B<=5 bounded\n  mid_msgs/M m  # indented\nBar b\n")
    assert bag_schema.dependencies(text, "pkg") == [
        "alpha_msgs/A", "mid_msgs/M", "pkg/Bar", "pkg/Point", "std_msgs/Header", "zeta_msgs/Z"]


def test_each_dependency_appears_once():
    text = bag_schema.message_definition("visualization_msgs/msg/MarkerArray")
    headers = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert len(headers) == len(set(headers))
    assert "MSG: std_msgs/Header" in headers and "MSG: builtin_interfaces/Time" in headers


def test_qos_yaml_reads_back_as_names_and_from_integers():
    q = bag_schema.Qos(reliability="best_effort", durability="transient_local", depth=3)
    (back,) = bag_schema.parse_qos_yaml(bag_schema.qos_yaml([q]))
    assert back == q
    # Metadata before version 9 stores the rmw enum values.
    old = yaml.safe_dump([{"history": 1, "depth": 3, "reliability": 2, "durability": 1,
                           "deadline": {"sec": 0, "nsec": 0}, "liveliness": 1}])
    (q_old,) = bag_schema.parse_qos_yaml(old)
    assert (q_old.reliability, q_old.durability, q_old.deadline_ns) == (
        "best_effort", "transient_local", 0)


def _point_cdr(k: int, frame: bytes = b"plate\x00") -> bytes:
    body = struct.pack("<iII", k, 5 * k, len(frame)) + frame
    body += bytes(-len(body) % 8)  # align the doubles (relative to the payload start)
    return b"\x00\x01\x00\x00" + body + struct.pack("<ddd", 0.1 * k, -0.2 * k, 0.0)


def _joint_cdr(k: int, names=(b"servo_x", b"servo_y")) -> bytes:
    body = struct.pack("<iII", k, 0, 1) + b"\x00" + bytes(3)
    body += struct.pack("<I", len(names))
    for n in names:
        body += bytes(-len(body) % 4) + struct.pack("<I", len(n) + 1) + n + b"\x00"
    body += bytes(-len(body) % 4) + struct.pack("<I", 2)
    # The doubles align to 8 (relative to the payload start): 4 bytes of padding
    # with one name, none with two.
    body += bytes(-len(body) % 8) + struct.pack("<dd", 0.01 * k, -0.01 * k)
    return b"\x00\x01\x00\x00" + body + struct.pack("<II", 0, 0)


def test_cdr_fields_are_read_by_offset():
    assert cdr.read_stamp(_point_cdr(3)) == 3_000_000_015
    assert cdr.read_stamped3(_point_cdr(3))[2:4] == (0.1 * 3, -0.2 * 3)
    assert cdr.read_joint_state(_joint_cdr(4)).positions == (0.04, -0.04)
    assert cdr.read_joint_state(_joint_cdr(5, names=(b"servo_x",))).positions == (0.05, -0.05)
    assert cdr.read_joint_state(_joint_cdr(6, names=(b"a", b"bcd", b"ef"))).positions \
        == (0.06, -0.06)


def _write_bag(path: Path, n: int, **kw) -> bag_io.BagWriter:
    w = bag_io.BagWriter(path, **kw)
    i = w.add_topic(bag_io.TopicInfo("/ball/position", "geometry_msgs/msg/PointStamped",
                                     [bag_schema.Qos()], "RIHS01_x",
                                     bag_schema.message_definition(
                                         "geometry_msgs/msg/PointStamped")))
    for k in range(n):
        w.write(i, _point_cdr(k), 1_000 + 10_000_000 * k, k * 1_000_000_000 + 5 * k)
    return w


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_written_bag_reads_back_with_rosbags(tmp_path, compression):
    from rosbags.rosbag2 import Reader

    bag = tmp_path / "b"
    _write_bag(bag, 200, compression=compression).close()
    with Reader(bag) as r:
        got = [(ts, bytes(d)) for _c, ts, d in r.messages()]
        assert r.message_count == 200 and r.duration == 199 * 10_000_000 + 1
    assert got == [(1_000 + 10_000_000 * k, _point_cdr(k)) for k in range(200)]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["message_count"] == 200
    assert meta["duration"]["nanoseconds"] == 199 * 10_000_000


def test_split_by_size_and_duration_gives_numbered_files(tmp_path):
    from rosbags.rosbag2 import Reader

    _write_bag(tmp_path / "s", 300, max_bytes=4000, chunk_bytes=1000).close()
    files = sorted(p.name for p in (tmp_path / "s").glob("*.mcap"))
    assert len(files) > 2 and "s_0.mcap" in files and "s_1.mcap" in files
    _write_bag(tmp_path / "d", 300, max_duration_ns=1_000_000_000).close()
    assert len(list((tmp_path / "d").glob("*.mcap"))) == 3  # 3 s of messages, 1 s files
    for b in ("s", "d"):
        with Reader(tmp_path / b) as r:
            assert r.message_count == 300
            assert [cdr.read_stamp(bytes(d)) for _c, _t, d in r.messages()] == [
                k * 1_000_000_000 + 5 * k for k in range(300)]


def test_truncated_file_names_file_and_offset_and_keeps_what_precedes(tmp_path):
    w = _write_bag(tmp_path / "t", 100, chunk_bytes=500)
    w.flush()
    mcap = tmp_path / "t" / "t_0.mcap"
    size = mcap.stat().st_size
    w.close()
    data = mcap.read_bytes()
    mcap.write_bytes(data[:size * 6 // 10])  # cut inside a chunk: as a kill mid-write
    with pytest.raises(bag_io.BagError) as err:
        bag_io.read_mcap(mcap)
    assert str(mcap) in str(err.value) and "at byte" in str(err.value)
    c = bag_io.read_mcap(mcap, strict=False)
    assert 0 < len(c.messages) < 100 and c.error
    kept, notes = bag_io.repair(tmp_path / "t")
    assert kept == len(c.messages) and any("kept" in n for n in notes)
    assert bag_io.open_bag(tmp_path / "t").message_count == kept


@pytest.mark.parametrize("name", ["talker", "cdr_test", "wbag"])
def test_rosbag2_fixtures_read_with_their_metadata_counts(name):
    bag = bag_io.open_bag(FIXTURES / name)
    meta = bag.metadata
    assert bag.message_count == meta["message_count"]
    for entry in meta["topics_with_message_count"]:
        assert bag.topics[entry["topic_metadata"]["name"]].count == entry["message_count"]


def test_bare_mcap_file_reads_without_metadata(tmp_path):
    bag = bag_io.open_bag(FIXTURES / "talker" / "talker.mcap")
    assert bag.metadata is None
    assert {t.name: t.count for t in bag.topics.values() if t.count} == {"/topic": 10,
                                                                         "/rosout": 10}
    assert bag.topics["/topic"].offered_qos[0].durability == "volatile"  # from an integer


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_single_and_batched_writes_read_back_with_the_mcap_reader_crcs_checked(
        tmp_path, compression):
    """``write`` and ``write_batch`` in one file, read by the ``mcap`` package: in
    file order and through its indexes, its summary, every CRC checked."""
    import numpy as np
    from mcap.reader import make_reader

    w = bag_io.BagWriter(tmp_path / "b", compression=compression, chunk_bytes=700)
    point = w.add_topic(bag_io.TopicInfo("/p", "geometry_msgs/msg/PointStamped", [],
                                         "RIHS01_p", "text p"))
    other = w.add_topic(bag_io.TopicInfo("/q", "rosgraph_msgs/msg/Clock", [], "", "text q"))
    want = []  # (topic, log, publish, data, sequence)
    for k in range(30):
        w.write(point, _point_cdr(k), 1_000 + k, 7 * k)
        want.append(("/p", 1_000 + k, 7 * k, _point_cdr(k), k))
    rng = np.random.default_rng(1)
    datas = [bytes(rng.integers(0, 256, rng.integers(0, 90), dtype=np.uint8))
             for _ in range(120)]
    topics = rng.integers(0, 2, 120)
    logs = 2_000 + np.arange(120) * 3
    seq = {point: 30, other: 0}
    for k, (t, d) in enumerate(zip(topics.tolist(), datas, strict=True)):
        want.append((["/p", "/q"][t], int(logs[k]), int(logs[k]) + 1, d, seq[t]))
        seq[t] += 1
    w.write_batch(topics, logs, logs + 1, [len(d) for d in datas], b"".join(datas))
    w.write(other, b"last", 9_000, 9_000)
    want.append(("/q", 9_000, 9_000, b"last", seq[other]))
    meta = w.close()
    assert meta["message_count"] == len(want) == 151
    path = tmp_path / "b" / "b_0.mcap"
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 151
        assert summary.statistics.chunk_count == len(summary.chunk_indexes) > 3
        assert {c.topic: c.metadata["topic_type_hash"] for c in summary.channels.values()} \
            == {"/p": "RIHS01_p", "/q": ""}
        assert {s.name: s.data for s in summary.schemas.values()} == {
            "geometry_msgs/msg/PointStamped": b"text p", "rosgraph_msgs/msg/Clock": b"text q"}
        assert reader.get_header().profile == "ros2"
        assert [m.name for m in reader.iter_metadata()] == ["rosbag2"]
        indexed = [(c.topic, m.log_time, m.publish_time, m.data, m.sequence)
                   for _s, c, m in reader.iter_messages(log_time_order=True)]
    assert indexed == sorted(want, key=lambda m: m[1])
    with open(path, "rb") as f:
        from mcap.stream_reader import StreamReader

        records = list(StreamReader(f, skip_magic=False, emit_chunks=False,
                                    validate_crcs=True).records)
    in_file_order = [r for r in records if type(r).__name__ == "Message"]
    assert [(m.log_time, m.data) for m in in_file_order] == [(m[1], m[3]) for m in want]
    # Each message index entry points at its Message record inside its chunk.
    with open(path, "rb") as f:
        records = list(StreamReader(f, skip_magic=False, emit_chunks=True).records)
    checked, chunk = 0, None
    for r in records:
        kind = type(r).__name__
        if kind == "Chunk":
            chunk = bag_io._decompress(r.compression, r.data, r.uncompressed_size)
        elif kind == "MessageIndex":
            for log_time, offset in r.records:
                op, _n, channel, _seq, logged = struct.unpack_from("<BQHIQ", chunk, offset)
                assert (op, channel, logged) == (5, r.channel_id, log_time)
                checked += 1
    assert checked == 151
    # The footer's CRC covers the summary and the footer up to the CRC (the spec).
    data = path.read_bytes()
    summary_start, _offsets, crc = struct.unpack_from("<QQI", data, len(data) - 8 - 20)
    assert zlib.crc32(data[summary_start:len(data) - 8 - 4]) == crc


def test_header_stamps_and_publish_times_of_a_batch_equal_those_read_one_by_one():
    """``cdr.read_stamps`` (a batch, numpy) agrees with ``read_stamp_or_none`` where it
    finds a stamp, and leaves to it what it cannot read (big-endian, too short)."""
    import numpy as np

    big_endian = b"\x00\x00\x00\x00" + struct.pack(">iI", 7, 9) + b"\x00" * 8
    datas = [_point_cdr(3), _joint_cdr(4), b"", b"\x00\x01\x00\x00abc", big_endian,
             b"\x00\x01\x00\x00" + struct.pack("<iI", -2, 999_999_999)]
    stamps, found = cdr.read_stamps(b"".join(datas), [len(d) for d in datas])
    assert found.tolist() == [True, True, False, False, False, True]
    for data, stamp, ok in zip(datas, stamps.tolist(), found.tolist(), strict=True):
        if ok:
            assert stamp == cdr.read_stamp_or_none(data)
    assert cdr.read_stamp_or_none(big_endian) == 7_000_000_009  # the one-by-one reader's
    assert stamps[-1] == -2 * 1_000_000_000 + 999_999_999
    assert np.asarray(stamps).dtype == np.int64
    # Publish times: the stamp of a stamped type (read one by one where the batch
    # reader cannot), the log time otherwise.
    logs = [100, 200, 300, 400, 500, 600]
    stamped = [True, False, True, True, True, True]
    assert bag_io.publish_times_ns(b"".join(datas), [len(d) for d in datas], logs,
                                   stamped).tolist() == [
        cdr.read_stamp_or_none(datas[0]), 200, 300, 400, 7_000_000_009,
        -2 * 1_000_000_000 + 999_999_999]


def test_single_and_batched_messages_keep_their_order_within_a_chunk(tmp_path):
    from mcap.stream_reader import StreamReader

    w = bag_io.BagWriter(tmp_path / "o")  # one chunk for everything
    t = w.add_topic(bag_io.TopicInfo("/p", "geometry_msgs/msg/PointStamped", [], "", "x"))
    w.write(t, b"a", 1)
    w.write_batch([t, t], [2, 3], [2, 3], [1, 1], b"bc")
    w.write(t, b"d", 4)
    w.write_batch([t], [5], [5], [1], b"e")
    w.close()
    with open(tmp_path / "o" / "o_0.mcap", "rb") as f:
        records = list(StreamReader(f, validate_crcs=True).records)
    got = [(r.log_time, r.data, r.sequence) for r in records if type(r).__name__ == "Message"]
    assert got == [(1, b"a", 0), (2, b"b", 1), (3, b"c", 2), (4, b"d", 3), (5, b"e", 4)]


def _split_fixture() -> tuple[list[int], list[int], list[bytes], list[int]]:
    """75 messages on two topics, 50 ms apart up to 2 s (a message falls exactly on
    the first two 1 s boundaries), 70 ms apart after (boundaries fall between
    messages); and batch sizes that line up with no split but the last."""
    log_ms = [50 * k if k < 40 else 2000 + 70 * (k - 40) for k in range(75)]
    logs = [1_000 + 1_000_000 * ms for ms in log_ms]
    topics = [k % 3 % 2 for k in range(75)]
    datas = [_point_cdr(k) if t == 0 else b"q%d" % k for k, t in enumerate(topics)]
    return logs, topics, datas, [4, 9, 2, 23, 11, 1, 25]


def _two_topic_writer(path: Path) -> bag_io.BagWriter:
    w = bag_io.BagWriter(path, max_duration_ns=1_000_000_000, chunk_bytes=300)
    w.add_topic(bag_io.TopicInfo("/p", "geometry_msgs/msg/PointStamped", [], "", "p"))
    w.add_topic(bag_io.TopicInfo("/q", "rosgraph_msgs/msg/Clock", [], "", "q"))
    return w


def _files_as_seen(bag: Path) -> list[tuple]:
    """Per file, as the ``mcap`` package reads it: name, summary (count, start, end)
    and messages (topic, log, publish, data, sequence)."""
    from mcap.reader import make_reader

    seen = []
    for path in sorted(bag.glob("*.mcap"), key=bag_io._split_index):
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            stats = reader.get_summary().statistics
            messages = [(c.topic, m.log_time, m.publish_time, m.data, m.sequence)
                        for _s, c, m in reader.iter_messages(log_time_order=False)]
        seen.append((path.name, (stats.message_count, stats.message_start_time,
                                 stats.message_end_time), messages))
    return seen


def test_batched_writes_split_by_duration_from_each_files_start_as_single_writes_do(
        tmp_path):
    """A batch that begins in a file an earlier batch started must end that file 1 s
    after the file's first message, not 1 s after the batch's first message."""
    import numpy as np

    logs, topics, datas, batch_sizes = _split_fixture()
    single = _two_topic_writer(tmp_path / "single")
    for t, log, d in zip(topics, logs, datas, strict=True):
        single.write(t, d, log, log + 3)
    single_meta = single.close()
    batched = _two_topic_writer(tmp_path / "batched")
    begin = 0
    for n in batch_sizes:
        part = slice(begin, begin + n)
        batched.write_batch(np.array(topics[part]), np.array(logs[part]),
                            np.array(logs[part]) + 3, [len(d) for d in datas[part]],
                            b"".join(datas[part]))
        begin += n
    assert begin == len(logs)
    batched_meta = batched.close()

    # Each file starts at the first message ≥ 1 s after the previous file's start:
    # k = 20 and 40 exactly on a boundary, 55 and 70 the first after one.
    firsts = [0, 20, 40, 55, 70, 75]
    sequence = [topics[:k].count(t) for k, t in enumerate(topics)]  # per topic, 0, 1, …
    want = [(f"single_{i}.mcap", (b - a, logs[a], logs[b - 1]),
             [(("/p", "/q")[topics[k]], logs[k], logs[k] + 3, datas[k], sequence[k])
              for k in range(a, b)])
            for i, (a, b) in enumerate(itertools.pairwise(firsts))]
    assert _files_as_seen(tmp_path / "single") == want, "the one-by-one reference moved"
    got = _files_as_seen(tmp_path / "batched")
    assert [g[:2] for g in got] == [(n.replace("single", "batched"), s) for n, s, _m in want], \
        "batched files' names, counts or start/end times differ from one-by-one writes"
    assert [g[2] for g in got] == [m for _n, _s, m in want], \
        "batched files hold other messages than one-by-one writes"
    assert batched_meta["files"] == [dict(f, path=f["path"].replace("single", "batched"))
                                     for f in single_meta["files"]]
    bag = bag_io.open_bag(tmp_path / "batched")  # the project's reader, via metadata.yaml
    assert [p.name for p in bag.files] == [g[0] for g in got]
    assert [(m.log_time_ns, m.data) for m in bag.messages()] == list(zip(logs, datas, strict=True))


def test_offered_qos_can_change_until_the_topics_channel_is_written(tmp_path):
    """A publisher that appears before the first message changes the QoS the bag
    records; after it, the channel is fixed and metadata.yaml must still agree."""
    from mcap.reader import make_reader

    w = bag_io.BagWriter(tmp_path / "q")
    t = w.add_topic(bag_io.TopicInfo("/p", "geometry_msgs/msg/PointStamped",
                                     [bag_schema.Qos()], "", "p"))
    late = bag_schema.Qos(reliability="best_effort", depth=1)
    assert w.set_offered_qos(t, [late]) is True
    w.write(t, _point_cdr(1), 10)
    assert w.set_offered_qos(t, [bag_schema.Qos(durability="transient_local")]) is False
    meta = w.close()
    (entry,) = meta["topics_with_message_count"]
    assert bag_schema.parse_qos_yaml(entry["topic_metadata"]["offered_qos_profiles"]) == [late]
    with open(tmp_path / "q" / "q_0.mcap", "rb") as f:
        (channel,) = make_reader(f).get_summary().channels.values()
    assert bag_schema.parse_qos_yaml(channel.metadata["offered_qos_profiles"]) == [late]


def test_publish_times_of_epoch_stamps_and_raw_tap_columns_are_exact():
    """Stamps of today (≈1.7e18 ns, beyond a double's 2**53) come back to the
    nanosecond; lengths as the tap sends them (uint32), log times as MCAP stores them
    (uint64) and 0/1 flags for ``stamped`` give what Python ints and bools give; an
    unstamped type keeps its log time even where a stamp could be read."""
    import numpy as np

    epoch = b"\x00\x01\x00\x00" + struct.pack("<iI", 1_734_955_200, 123_456_789) + bytes(6)
    before_epoch = b"\x00\x01\x00\x00" + struct.pack("<iI", -2, 999_999_999)
    big_endian = b"\x00\x00\x00\x00" + struct.pack(">iI", 7, 9) + b"\x00" * 8
    datas = [epoch, big_endian, before_epoch, big_endian, b"\x00\x01"]
    blob = b"".join(datas)
    lengths = [len(d) for d in datas]
    stamps, found = cdr.read_stamps(blob, np.array(lengths, np.uint32))
    assert found.tolist() == [True, False, True, False, False]
    assert stamps[0] == 1_734_955_200_123_456_789
    logs = [1_000, 2_000, 3_000, 4_000, 5_000]
    want = [1_734_955_200_123_456_789, 7_000_000_009, -1_000_000_001, 4_000, 5_000]
    for lens, log_times, stamped in (
            (lengths, logs, [True, True, True, False, True]),
            (np.array(lengths, np.uint32), np.array(logs, np.uint64),
             np.array([1, 1, 1, 0, 1], np.uint8))):
        assert bag_io.publish_times_ns(blob, lens, log_times, stamped).tolist() == want


def _mcap_as_seen(path: Path) -> tuple:
    """A file as the ``mcap`` package reads it, CRCs checked: its header's library,
    channels (topic → encoding, schema name or None, metadata) and messages (topic,
    log, publish, data, sequence) in log-time order."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        channels = {c.topic: (c.message_encoding,
                              summary.schemas[c.schema_id].name if c.schema_id else None,
                              dict(c.metadata))
                    for c in summary.channels.values()}
        messages = [(c.topic, m.log_time, m.publish_time, m.data, m.sequence)
                    for _s, c, m in reader.iter_messages(log_time_order=True)]
        return reader.get_header().library, channels, messages


def _by_name(entries: list[dict]) -> list[dict]:
    return sorted(entries, key=lambda e: e["topic_metadata"]["name"])


def _split_bag_killed_after_a_flush(bag: Path) -> tuple[dict, dict, list]:
    """13 files of 10 messages on two topics (10 ms apart, 100 ms a file), the last
    cut where the recorder flushed after its 5th: (the writer's metadata, each
    file's bytes before the cut, the messages flushed as (topic index, log, publish,
    data))."""
    w = bag_io.BagWriter(bag, max_duration_ns=100_000_000, chunk_bytes=10_000,
                         custom_data={"rig": "bench"})
    kinds = [(w.add_topic(bag_io.TopicInfo(
        name, typ, [qos], f"RIHS01_{name[1]}", bag_schema.message_definition(typ))), cdr)
        for name, typ, qos, cdr in (
            ("/ball/position", "geometry_msgs/msg/PointStamped", bag_schema.Qos(), _point_cdr),
            ("/servo/joint_states", "sensor_msgs/msg/JointState",
             bag_schema.Qos(reliability="best_effort", depth=5), _joint_cdr))]
    written = []  # (topic index, log, publish, data) of the messages flushed
    for k in range(130):  # 10 ms apart: 10 messages a file, 13 files
        index, cdr = kinds[k % 3 % 2]
        w.write(index, cdr(k), 1_000 + 10_000_000 * k, 7 * k)
        written.append((index, 1_000 + 10_000_000 * k, 7 * k, cdr(k)))
        if k == 124:
            w.flush()
            flushed = (bag / "r_12.mcap").stat().st_size
    meta = w.close()
    before = {p.name: p.read_bytes() for p in bag.glob("*.mcap")}
    (bag / "r_12.mcap").write_bytes(before["r_12.mcap"][:flushed])
    return meta, before, written[:125]


def test_repair_after_a_kill_right_after_a_flush_keeps_every_flushed_message(tmp_path):
    """The split files are ordered by number (``r_2`` before ``r_10``); the last
    ends where the recorder flushed before it was killed: no footer, no damage.  The
    complete files stay as they are; the last is rewritten whole; metadata.yaml is
    the writer's own, with the counts and times of what was kept."""
    from rosbags.rosbag2 import Reader

    bag = tmp_path / "r"
    meta, before, kept_messages = _split_bag_killed_after_a_flush(bag)
    kept, notes = bag_io.repair(bag)

    assert kept == 125
    assert notes == [f"r_{i}.mcap: complete, kept as it is (10 messages)" for i in range(12)] \
        + ["r_12.mcap: no footer (recorder stopped early); kept 5 messages before it, "
           "chunks none as before"]
    for i in range(12):
        assert (bag / f"r_{i}.mcap").read_bytes() == before[f"r_{i}.mcap"]
    assert sorted(p.name for p in bag.glob("*.damaged")) == ["r_12.mcap.damaged"]
    library, channels, messages = _mcap_as_seen(bag / "r_12.mcap")
    assert library == "ballplate_bag.bag_io (repaired)"
    topics = [t["topic_metadata"]["name"] for t in meta["topics_with_message_count"]]
    assert {t: c[1] for t, c in channels.items()} == {
        t["topic_metadata"]["name"]: t["topic_metadata"]["type"]
        for t in meta["topics_with_message_count"]}
    # The repaired file numbers each channel's messages from 0, in the order kept.
    last = kept_messages[120:]
    assert messages == [(topics[i], log, pub, data, [m[0] for m in last[:n]].count(i))
                        for n, (i, log, pub, data) in enumerate(last)]

    repaired = yaml.safe_load((bag / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    counts = [sum(1 for m in kept_messages if m[0] == i) for i in range(2)]
    assert _by_name(repaired["topics_with_message_count"]) == _by_name(
        [dict(t, message_count=counts[i]) for i, t in enumerate(meta["topics_with_message_count"])])
    assert repaired["relative_file_paths"] == [f"r_{i}.mcap" for i in range(13)]
    assert repaired["files"] == [*meta["files"][:12], {
        "path": "r_12.mcap", "starting_time": {"nanoseconds_since_epoch": 1_000 + 1_200_000_000},
        "duration": {"nanoseconds": 40_000_000}, "message_count": 5}]
    assert (repaired["message_count"], repaired["starting_time"], repaired["duration"]) == (
        125, meta["starting_time"], {"nanoseconds": 1_240_000_000})
    assert repaired["custom_data"] == {"rig": "bench"}
    with Reader(bag) as r:
        assert [(ts, bytes(d)) for _c, ts, d in r.messages()] == [
            (log, data) for _i, log, _p, data in kept_messages]


def test_repair_keeps_schemaless_foreign_and_never_written_channels(tmp_path):
    """An MCAP bag from elsewhere, cut inside its second chunk: a ROS topic, a
    schemaless JSON channel without ROS metadata, and one of each that never had a
    message.  All four keep their encoding, schema and metadata in the repaired file
    and in metadata.yaml; the messages of the first chunk are kept."""
    from ballplate_bag.mcap_file import McapFile

    bag = tmp_path / "h"
    bag.mkdir()
    path = bag / "h_0.mcap"
    qos = bag_schema.qos_yaml([bag_schema.Qos(durability="transient_local", depth=1)])
    ros_meta = {"offered_qos_profiles": qos, "topic_type_hash": "RIHS01_p"}
    ends = []  # of the two chunks (and their indexes) in the file
    with open(path, "wb") as stream:
        f = McapFile(stream, "zstd")
        schema = f.register_schema("geometry_msgs/msg/PointStamped", "ros2msg", b"point text")
        point = f.register_channel("/p", "cdr", schema, ros_meta)
        raw = f.register_channel("/raw", "json", 0, {})
        f.register_channel("/idle", "cdr", schema, ros_meta)
        f.register_channel("/idle_raw", "json", 0, {})
        for k in range(10):
            f.add_message(point, 100 + k, _point_cdr(k), 50 + k, 40 + k)
            f.add_message(raw, 100 + k, b'{"k": %d}' % k, 100 + k, 90 + k)
            if k in (5, 9):
                f.flush_chunk()
                stream.flush()
                ends.append(stream.tell())
        f.finish()
    path.write_bytes(path.read_bytes()[:(ends[0] + ends[1]) // 2])

    kept, notes = bag_io.repair(bag)

    assert kept == 12
    (note,) = notes
    assert note.startswith(f"h_0.mcap: {path}: truncated record") and "at byte" in note
    assert note.endswith("; kept 12 messages before it, chunks zstd as before")
    _library, channels, messages = _mcap_as_seen(path)
    assert channels == {"/p": ("cdr", "geometry_msgs/msg/PointStamped", ros_meta),
                        "/raw": ("json", None, {}),
                        "/idle": ("cdr", "geometry_msgs/msg/PointStamped", ros_meta),
                        "/idle_raw": ("json", None, {})}
    assert messages == [m for k in range(6) for m in (
        ("/p", 100 + k, 50 + k, _point_cdr(k), k), ("/raw", 100 + k, 100 + k, b'{"k": %d}' % k, k))]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]

    def entry(name, typ, encoding, qos_text, type_hash, count):
        return {"topic_metadata": {"name": name, "type": typ, "serialization_format": encoding,
                                   "offered_qos_profiles": qos_text,
                                   "type_description_hash": type_hash},
                "message_count": count}

    assert _by_name(meta["topics_with_message_count"]) == [
        entry("/idle", "geometry_msgs/msg/PointStamped", "cdr", qos, "RIHS01_p", 0),
        entry("/idle_raw", "", "json", "", "", 0),
        entry("/p", "geometry_msgs/msg/PointStamped", "cdr", qos, "RIHS01_p", 6),
        entry("/raw", "", "json", "", "", 6)]
    assert (meta["message_count"], meta["custom_data"], meta["files"]) == (12, {}, [
        {"path": "h_0.mcap", "starting_time": {"nanoseconds_since_epoch": 100},
         "duration": {"nanoseconds": 5}, "message_count": 12}])
    opened = bag_io.open_bag(bag)  # through metadata.yaml: the encodings it lists
    assert {t.name: (t.type, t.serialization_format, t.definition, t.count)
            for t in opened.topics.values()} == {
        "/p": ("geometry_msgs/msg/PointStamped", "cdr", "point text", 6),
        "/raw": ("", "json", "", 6), "/idle": ("geometry_msgs/msg/PointStamped", "cdr",
                                               "point text", 0),
        "/idle_raw": ("", "json", "", 0)}


def test_repair_names_what_is_not_a_bag(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "notes.txt").write_text("not a bag")
    for path, reason in ((tmp_path / "empty", "no .mcap file to repair"),
                         (tmp_path / "notes.txt", "--repair takes a bag directory or an .mcap"),
                         (tmp_path / "missing", "no such bag")):
        with pytest.raises(bag_io.BagError, match=rf"^{re.escape(str(path))}: {reason}"):
            bag_io.repair(path)


def _killed_file(bag: Path, compression: str) -> Path:
    """One file as a recorder killed right after a flush leaves it."""
    w = _write_bag(bag, 0, compression=compression, chunk_bytes=300)
    for k in range(40):
        w.write(0, _point_cdr(k), 1_000 + k, k)
    w.flush()
    (mcap,) = bag.glob("*.mcap")
    cut = mcap.read_bytes()
    w.close()
    mcap.write_bytes(cut)
    (bag / "metadata.yaml").unlink()
    return mcap


@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_repair_keeps_the_chunk_compression_the_file_had(tmp_path, compression):
    from mcap.reader import make_reader

    mcap = _killed_file(tmp_path / "b", compression)
    kept, notes = bag_io.repair(tmp_path / "b")
    assert kept == 40 and notes[0].endswith(f"chunks {compression} as before")
    with open(mcap, "rb") as stream:  # an independent reader: the chunks' own field
        chunk_kinds = {c.compression for c in make_reader(stream).get_summary().chunk_indexes}
    assert chunk_kinds == {"" if compression == "none" else compression}
    assert bag_io.open_bag(tmp_path / "b").message_count == 40


def test_repair_mends_a_bare_mcap_file_in_place_and_keeps_the_original(tmp_path):
    from mcap.reader import make_reader

    mcap = _killed_file(tmp_path / "b", "zstd")
    bare = mcap.rename(tmp_path / "lone.mcap")
    original = bare.read_bytes()
    kept, _ = bag_io.repair(bare)
    assert kept == 40
    assert (tmp_path / "lone.mcap.damaged").read_bytes() == original
    assert not (tmp_path / "metadata.yaml").exists()  # a bare file stays bare
    with open(bare, "rb") as stream:
        assert sum(1 for _ in make_reader(stream).iter_messages()) == 40


def test_repair_of_nothing_but_the_magic_is_a_valid_empty_file(tmp_path):
    from mcap.reader import make_reader

    bare = tmp_path / "x.mcap"
    bare.write_bytes(bag_io.MAGIC)
    assert bag_io.repair(bare)[0] == 0
    with open(bare, "rb") as stream:
        assert list(make_reader(stream).iter_messages()) == []


EPOCH_NS = 1_734_955_200_000_000_001  # a receive time of today, odd: beyond a double's 2**53


def test_batches_at_epoch_times_split_by_duration_keep_every_nanosecond(tmp_path):
    """Batches and single writes mixed at today's times: each file ends 250 ms after
    its first message, also where the first due message ends a batch of two; the
    ``mcap`` reader gets every log and publish time to the nanosecond."""
    import numpy as np

    w = bag_io.BagWriter(tmp_path / "e", max_duration_ns=250_000_000)
    t = w.add_topic(bag_io.TopicInfo("/p", "geometry_msgs/msg/PointStamped", [], "", "p"))
    ms = 1_000_000
    logs = [EPOCH_NS, EPOCH_NS + 100 * ms, EPOCH_NS + 250 * ms, EPOCH_NS + 300 * ms + 2,
            EPOCH_NS + 400 * ms + 4, EPOCH_NS + 600 * ms + 8]
    datas = [b"m%d" % k for k in range(6)]
    w.write(t, datas[0], logs[0], logs[0] + 1)
    for part in ([1, 2], [3], [4, 5]):
        if len(part) == 1:
            w.write(t, datas[part[0]], logs[part[0]], logs[part[0]] + 1)
            continue
        batch_logs = np.array([logs[k] for k in part], np.int64)
        w.write_batch(np.zeros(len(part), np.int64), batch_logs, batch_logs + 1,
                      [len(datas[k]) for k in part], b"".join(datas[k] for k in part))
    w.close()
    want = [(f"e_{i}.mcap", (len(ks), logs[ks[0]], logs[ks[-1]]),
             [("/p", logs[k], logs[k] + 1, datas[k], k) for k in ks])
            for i, ks in enumerate(([0, 1], [2, 3, 4], [5]))]
    assert _files_as_seen(tmp_path / "e") == want


def test_a_batch_splits_by_size_only_at_its_start(tmp_path):
    """(rosbag2 checks the size before each write; a batch is one write.)"""
    import numpy as np

    w = bag_io.BagWriter(tmp_path / "s", max_bytes=300, max_duration_ns=10_000_000_000,
                         chunk_bytes=1)
    w.add_topic(bag_io.TopicInfo("/p", "geometry_msgs/msg/PointStamped", [], "", "p"))
    logs = EPOCH_NS + np.arange(12, dtype=np.int64) * 1_000_000
    for batch in (logs[:10], logs[10:]):
        w.write_batch(np.zeros(len(batch), np.int64), batch, batch, [40] * len(batch),
                      bytes(40 * len(batch)))
    meta = w.close()
    assert [f["message_count"] for f in meta["files"]] == [10, 2]


def test_a_file_that_reaches_max_bytes_exactly_ends_there(tmp_path):
    def first_message(path, **kw):
        w = bag_io.BagWriter(path, chunk_bytes=1, **kw)
        t = w.add_topic(bag_io.TopicInfo("/p", "geometry_msgs/msg/PointStamped", [], "", "p"))
        w.write(t, _point_cdr(0), 10)
        w.flush()
        return w, t

    probe, _t = first_message(tmp_path / "probe")
    size = (tmp_path / "probe" / "probe_0.mcap").stat().st_size
    probe.close()
    w, t = first_message(tmp_path / "b", max_bytes=size)
    w.write(t, _point_cdr(1), 20)
    assert [f["message_count"] for f in w.close()["files"]] == [1, 1]


def test_an_empty_bag_and_log_times_out_of_order_give_true_times(tmp_path):
    """No message at all: zero times, one empty file, still a complete MCAP with its
    rosbag2 metadata record.  Sim time starting at 0 and a late message: start 0,
    end the latest log time, in metadata.yaml, the MCAP statistics and open_bag."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    w = bag_io.BagWriter(tmp_path / "e")
    w.add_topic(bag_io.TopicInfo("/p", "geometry_msgs/msg/PointStamped", [], "", "p"))
    meta = w.close()
    assert (meta["duration"], meta["starting_time"], meta["message_count"], meta["files"]) == (
        {"nanoseconds": 0}, {"nanoseconds_since_epoch": 0}, 0,
        [{"path": "e_0.mcap", "starting_time": {"nanoseconds_since_epoch": 0},
          "duration": {"nanoseconds": 0}, "message_count": 0}])
    bag = bag_io.open_bag(tmp_path / "e")
    assert (bag.start_ns, bag.end_ns, bag.duration_ns, bag.message_count) == (0, 0, 0, 0)
    with open(tmp_path / "e" / "e_0.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        stats = reader.get_summary().statistics
        assert (stats.message_start_time, stats.message_end_time) == (0, 0)
        assert [m.name for m in reader.iter_metadata()] == ["rosbag2"]
    with Reader(tmp_path / "e") as r:
        assert r.message_count == 0

    w = bag_io.BagWriter(tmp_path / "o", chunk_bytes=1)
    t = w.add_topic(bag_io.TopicInfo("/p", "geometry_msgs/msg/PointStamped", [], "", "p"))
    for log in (100, 300, 0, 200):
        w.write(t, _point_cdr(log), log)
    meta = w.close()
    assert meta["files"][0]["starting_time"] == {"nanoseconds_since_epoch": 0}
    assert meta["files"][0]["duration"] == meta["duration"] == {"nanoseconds": 300}
    with open(tmp_path / "o" / "o_0.mcap", "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert (stats.message_start_time, stats.message_end_time) == (0, 300)
    bag = bag_io.open_bag(tmp_path / "o")
    assert (bag.start_ns, bag.end_ns) == (0, 300)


def _two_topics_written_out_of_their_order(path: Path, **kw) -> list[bag_io.TopicInfo]:
    """Topics added joint states first, written ball position first; returns what
    ``open_bag`` should report for them (metadata.yaml's order)."""
    w = bag_io.BagWriter(path, **kw)
    added = [bag_io.TopicInfo("/servo/joint_states", "sensor_msgs/msg/JointState",
                              [bag_schema.Qos(reliability="best_effort", depth=5)], "RIHS01_j",
                              bag_schema.message_definition("sensor_msgs/msg/JointState")),
             bag_io.TopicInfo("/ball/position", "geometry_msgs/msg/PointStamped",
                              [bag_schema.Qos(durability="transient_local")], "RIHS01_p",
                              bag_schema.message_definition("geometry_msgs/msg/PointStamped"))]
    joints, point = (w.add_topic(bag_io.TopicInfo(**vars(t))) for t in added)
    for k in range(20):
        w.write(point, _point_cdr(k), 1_000 + 100_000_000 * k, 7 * k)
        if k % 2:
            w.write(joints, _joint_cdr(k), 1_000 + 100_000_000 * k + 5, 9 * k)
    w.close()
    return [bag_io.TopicInfo(**dict(vars(t), count=n)) for t, n in zip(added, (10, 20),
                                                                          strict=True)]


def test_open_bag_reports_topics_times_and_messages_as_written(tmp_path):
    want = _two_topics_written_out_of_their_order(tmp_path / "b")
    bag = bag_io.open_bag(tmp_path / "b")
    assert bag.path == tmp_path / "b"
    assert list(bag.topics.values()) == want  # metadata.yaml's order, every field
    assert (bag.start_ns, bag.end_ns, bag.duration_ns, bag.message_count) == (
        1_000, 1_000 + 1_900_000_005, 1_900_000_005, 30)
    assert bag.messages({"/ball/position"}) == [
        bag_io.Message("/ball/position", 1_000 + 100_000_000 * k, 7 * k, _point_cdr(k))
        for k in range(20)]
    assert [(m.topic, m.publish_time_ns) for m in bag.messages()][:3] == [
        ("/ball/position", 0), ("/ball/position", 7), ("/servo/joint_states", 9)]
    content = bag_io.read_mcap(tmp_path / "b" / "b_0.mcap")
    assert content.path == tmp_path / "b" / "b_0.mcap" and content.complete
    data = (tmp_path / "b" / "b_0.mcap").read_bytes()  # read up to the summary's start
    assert content.good_bytes == struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    assert content.schemas == {1: (want[1].type, "ros2msg", want[1].definition),
                               2: (want[0].type, "ros2msg", want[0].definition)}


def test_open_bag_fills_what_older_metadata_leaves_out(tmp_path):
    """metadata.yaml without storage_identifier, QoS, type hash or serialization
    format (older rosbag2): mcap, none, "" and cdr; the definition from the file."""
    want = _two_topics_written_out_of_their_order(tmp_path / "b")
    meta_path = tmp_path / "b" / "metadata.yaml"
    doc = yaml.safe_load(meta_path.read_text())
    info = doc["rosbag2_bagfile_information"]
    del info["storage_identifier"]
    for entry in info["topics_with_message_count"]:
        for key in ("offered_qos_profiles", "type_description_hash", "serialization_format"):
            del entry["topic_metadata"][key]
    meta_path.write_text(yaml.safe_dump(doc))
    bag = bag_io.open_bag(tmp_path / "b")
    assert list(bag.topics.values()) == [
        bag_io.TopicInfo(**dict(vars(t), offered_qos=[], type_hash="")) for t in want]
    assert bag.message_count == 30
    # QoS as a YAML list, as rosbags writes metadata version 9: the bag still opens.
    for entry in info["topics_with_message_count"]:
        entry["topic_metadata"]["offered_qos_profiles"] = [{"history": "keep_last", "depth": 1}]
    meta_path.write_text(yaml.safe_dump(doc))
    assert bag_io.open_bag(tmp_path / "b").message_count == 30
    # Metadata that lists no files ignores the messages beside it: refused, naming them.
    del info["relative_file_paths"]
    meta_path.write_text(yaml.safe_dump(doc))
    with pytest.raises(bag_io.BagError, match=r"lists no files \(relative_file_paths\); "
                                              r"b_0.mcap beside it: `inspect --repair`"):
        bag_io.open_bag(tmp_path / "b")


def test_a_split_bag_without_metadata_opens_in_file_number_order(tmp_path):
    want = _two_topics_written_out_of_their_order(tmp_path / "b", max_duration_ns=100_000_000)
    (tmp_path / "b" / "metadata.yaml").unlink()
    bag = bag_io.open_bag(tmp_path / "b")
    assert [p.name for p in bag.files] == [f"b_{i}.mcap" for i in range(20)]
    # Without metadata.yaml the topics come from the channels, in the order written.
    assert list(bag.topics.values()) == want[::-1]
    assert [m.data for m in bag.messages({"/ball/position"})] == [
        _point_cdr(k) for k in range(20)]


def test_a_bare_schemaless_json_file_opens_with_its_channels_as_they_are(tmp_path):
    """An MCAP file from another tool: no schema, no ROS channel metadata.  Files
    named with and without a split number sort unnumbered first."""
    from mcap.reader import make_reader

    from ballplate_bag.mcap_file import McapFile

    path = tmp_path / "raw.mcap"
    with open(path, "wb") as stream:
        f = McapFile(stream, "none", profile="", library="elsewhere")
        raw = f.register_channel("/raw", "json", 0, {})
        for k in range(3):
            f.add_message(raw, 10 * k, b'{"k": %d}' % k, 10 * k, k)
        f.finish()
    bag = bag_io.open_bag(path)
    assert list(bag.topics.values()) == [bag_io.TopicInfo("/raw", "", [], "", "", "json", 3)]
    with open(path, "rb") as stream:
        summary = make_reader(stream, validate_crcs=True).get_summary()
        assert summary.statistics.message_count == 3 and len(summary.channels) == 1
    folder = tmp_path / "folder"
    folder.mkdir()
    for name in ("raw_2.mcap", "raw.mcap", "raw_0.mcap"):
        (folder / name).write_bytes(path.read_bytes())
    bag = bag_io.open_bag(folder)
    assert [p.name for p in bag.files] == ["raw.mcap", "raw_0.mcap", "raw_2.mcap"]
    assert bag.message_count == 9


def _chunked_file(path: Path, compression: str = "none") -> list[tuple[int, int]]:
    """Six chunks of five messages; returns (offset, length) of each Chunk record."""
    from mcap.reader import make_reader

    w = _write_bag(path, 30, compression=compression, chunk_bytes=5 * len(_point_cdr(0)))
    w.close()
    with open(path / f"{path.name}_0.mcap", "rb") as f:
        indexes = make_reader(f).get_summary().chunk_indexes
    return [(c.chunk_start_offset, c.chunk_length) for c in indexes]


def _damaged(path: Path, change) -> tuple[Path, str]:
    """The bag's file changed by ``change(bytes) -> bytes``; and what strict reading says."""
    mcap = path / f"{path.name}_0.mcap"
    mcap.write_bytes(change(mcap.read_bytes()))
    with pytest.raises(bag_io.BagError) as err:
        bag_io.read_mcap(mcap)
    return mcap, str(err.value)


def test_damage_is_named_with_its_file_kind_and_offset(tmp_path):
    chunks = _chunked_file(tmp_path / "a")
    (c0, _), (c1, n1) = chunks[:2]
    original = (tmp_path / "a" / "a_0.mcap").read_bytes()
    cut_record = f"truncated record (opcode 0x06, {n1 - 9} bytes) at byte {c1}"
    for cut, reason in ((c1 + 4, f"truncated record header at byte {c1}"),
                        (c1 + 9, cut_record), (c1 + n1 - 5, cut_record)):
        mcap, error = _damaged(tmp_path / "a", lambda d, cut=cut: original[:cut])
        assert error == f"{mcap}: {reason}"
        kept = bag_io.read_mcap(mcap, strict=False)
        assert (kept.error, len(kept.messages), kept.good_bytes) == (error, 5, c1)
    # A chunk whose compressed size runs past its record, and one whose CRC is wrong.
    size_at = c1 + 9 + 28 + 4  # after start, end, size, CRC and the empty compression
    mcap, error = _damaged(tmp_path / "a", lambda d: original[:size_at] + struct.pack(
        "<Q", struct.unpack_from("<Q", original, size_at)[0] + 1) + original[size_at + 8:])
    assert error == f"{mcap}: chunk longer than its record at byte {c1}"
    mcap, error = _damaged(tmp_path / "a", lambda d: original[:c1 + 60] + bytes(
        [original[c1 + 60] ^ 0xFF]) + original[c1 + 61:])
    assert error == f"{mcap}: chunk CRC mismatch at byte {c1}"
    zstd_chunks = _chunked_file(tmp_path / "z", "zstd")
    mcap, error = _damaged(tmp_path / "z", lambda d: d.replace(
        b"\x04\x00\x00\x00zstd", b"\x04\x00\x00\x00lzma"))
    assert error == (f"{mcap}: chunk does not decompress (unknown chunk compression 'lzma') "
                     f"at byte {zstd_chunks[0][0]}")
    # Cut right after the channels (killed before its first chunk): no damage.
    mcap = tmp_path / "a" / "a_0.mcap"
    mcap.write_bytes(original[:c0])
    content = bag_io.read_mcap(mcap)
    assert (content.complete, content.error, len(content.channels), content.messages) == (
        False, None, 1, [])
    # Cut there, with the channel's last string (its type hash) one byte longer than
    # what is left of the file.
    hash_at = original.index(struct.pack("<I", 8) + b"RIHS01_x")
    assert hash_at + 4 + 8 == c0
    mcap, error = _damaged(tmp_path / "a", lambda d: original[:hash_at] + struct.pack(
        "<I", 9) + original[hash_at + 4:c0])
    channel_at = original.rindex(bytes([bag_io.OP_CHANNEL]), 0, hash_at)
    while struct.unpack_from("<BQ", original, channel_at)[1] + channel_at + 9 != c0:
        channel_at = original.rindex(bytes([bag_io.OP_CHANNEL]), 0, channel_at)
    assert error == f"{mcap}: malformed record after byte {channel_at}"


def test_what_is_not_an_mcap_bag_is_refused_by_name(tmp_path):
    _write_bag(tmp_path / "b", 3).close()
    meta_path = tmp_path / "b" / "metadata.yaml"
    text = meta_path.read_text()
    cases = [(tmp_path / "none", str(tmp_path / "none"))]
    (tmp_path / "empty").mkdir()
    cases.append((tmp_path / "empty", str(tmp_path / "empty")))
    (tmp_path / "text.mcap").write_text("hello")
    cases.append((tmp_path / "text.mcap", f"{tmp_path / 'text.mcap'}: not an MCAP file"))
    with pytest.raises(bag_io.BagError, match=str(tmp_path / "gone.mcap")):
        bag_io.read_mcap(tmp_path / "gone.mcap")
    for path, said in cases:
        with pytest.raises(bag_io.BagError) as err:
            bag_io.open_bag(path)
        assert said in str(err.value)
    for new_text, said in (
            ("- a list\n", "not rosbag2 metadata"),
            (text.replace("storage_identifier: mcap", "storage_identifier: sqlite3"),
             "storage 'sqlite3'"),
            (text.replace("b_0.mcap", "b_9.mcap"),
             f"lists files that are missing: {tmp_path / 'b' / 'b_9.mcap'}")):
        meta_path.write_text(new_text)
        with pytest.raises(bag_io.BagError) as err:
            bag_io.open_bag(tmp_path / "b")
        assert str(err.value).startswith(f"{meta_path}: ") and said in str(err.value)


def test_damaged_bags_raise_unless_asked_to_keep_what_precedes(tmp_path):
    chunks = _chunked_file(tmp_path / "a")
    mcap = tmp_path / "a" / "a_0.mcap"
    mcap.write_bytes(mcap.read_bytes()[:chunks[2][0] + 20])
    with pytest.raises(bag_io.BagError, match="at byte"):
        bag_io.open_bag(tmp_path / "a")
    assert bag_io.open_bag(tmp_path / "a", strict=False).message_count == 10


def test_writer_refuses_an_unknown_compression_and_an_existing_bag(tmp_path):
    import io

    from ballplate_bag.mcap_file import McapFile

    nested = tmp_path / "runs" / "today" / "b"
    bag_io.BagWriter(nested).close()  # the folders above are made too
    with pytest.raises(FileExistsError, match=str(nested)):
        bag_io.BagWriter(nested)
    with pytest.raises(ValueError, match="none, zstd, lz4"):
        bag_io.BagWriter(tmp_path / "c", compression="brotli")
    with pytest.raises(ValueError, match="'brotli'"):
        McapFile(io.BytesIO(), "brotli")


def test_each_split_file_has_the_channels_of_its_messages_and_the_last_all(tmp_path):
    """A topic first published after a split appears from that file on; one that
    never had a message is in the last file (as rosbag2 lists it); its QoS can
    still change until then."""
    w = bag_io.BagWriter(tmp_path / "c", max_duration_ns=100)
    a, b, _idle = (w.add_topic(bag_io.TopicInfo(name, "geometry_msgs/msg/PointStamped", [],
                                               "", "p")) for name in ("/a", "/b", "/idle"))
    w.write(a, b"1", 0)
    w.write(a, b"2", 100)
    assert w.set_offered_qos(b, [bag_schema.Qos(depth=3)]) is True
    w.write(b, b"3", 110)
    w.close()
    seen = [_mcap_as_seen(tmp_path / "c" / f"c_{i}.mcap") for i in range(2)]
    assert [s[0] for s in seen] == ["ballplate_bag.bag_io"] * 2
    assert [sorted(s[1]) for s in seen] == [["/a"], ["/a", "/b", "/idle"]]
    assert bag_schema.parse_qos_yaml(seen[1][1]["/b"][2]["offered_qos_profiles"]) == [
        bag_schema.Qos(depth=3)]


def _chunk_spans(path: Path) -> tuple[list[tuple[int, int]], list[str]]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    spans = [(c.message_start_time, c.message_end_time) for c in summary.chunk_indexes]
    return spans, [c.compression for c in summary.chunk_indexes]


def test_mcap_chunks_close_once_their_messages_reach_chunk_bytes(tmp_path):
    """Messages of 9, 1, 10 and 3 bytes, chunks of 10: [9, 1], [10], [3]; the same
    given one by one or as batches (lengths as the tap sends them, uint32)."""
    import numpy as np

    from ballplate_bag.mcap_file import McapFile

    sizes = [9, 1, 10, 3]
    for how, compression in (("single", "zstd"), ("batch", "lz4")):
        path = tmp_path / f"{how}.mcap"
        with open(path, "wb") as stream:
            f = McapFile(stream, compression, chunk_bytes=10)
            schemas = [f.register_schema(f"pkg/msg/T{i}", "ros2msg", b"") for i in range(2)]
            channels = [f.register_channel(f"/t{i}", "cdr", s, {}) for i, s in enumerate(schemas)]
            assert (schemas, channels) == ([1, 2], [1, 2])  # numbered from 1
            for k, n in enumerate(sizes):
                if how == "single":
                    f.add_message(1, k, bytes(n), k, k)
                else:
                    f.add_batch(np.array([1], np.uint16), np.array([k], np.uint32),
                                np.array([k], np.uint64), np.array([k], np.uint64),
                                np.array([n], np.uint32), bytes(n))
            f.finish()
        assert _chunk_spans(path) == ([(0, 1), (2, 2), (3, 3)], [compression] * 3)
        with open(path, "rb") as stream:
            from mcap.reader import make_reader

            stats = make_reader(stream).get_summary().statistics
        assert (stats.attachment_count, stats.message_count, stats.channel_count) == (0, 4, 2)


def test_mcap_summary_offsets_and_chunk_indexes_point_at_their_records(tmp_path):
    """What readers that seek (not the ``mcap`` package's) follow: each
    SummaryOffset to its group, each ChunkIndex to its channels' MessageIndex
    records and past them; and each index lists messages of one instant in the
    order written (a stable sort)."""
    from mcap.stream_reader import StreamReader

    w = bag_io.BagWriter(tmp_path / "i", chunk_bytes=500)
    topics = [w.add_topic(bag_io.TopicInfo(f"/t{i}", f"pkg/msg/T{i}", [], "", "x"))
              for i in range(3)]
    for k in range(600):
        w.write(topics[k % 3], b"%d" % k, k // 9 % 7)
    w.close()
    path = tmp_path / "i" / "i_0.mcap"
    data = path.read_bytes()
    with open(path, "rb") as f:
        records = list(StreamReader(f, skip_magic=False, emit_chunks=True).records)
    kinds = {type(r).__name__ for r in records}
    assert {"SummaryOffset", "ChunkIndex", "MessageIndex"} <= kinds
    offsets = [r for r in records if type(r).__name__ == "SummaryOffset"]
    assert [r.group_opcode for r in offsets] == [3, 4, 0x0B, 8, 0x0D]
    for r in offsets:
        assert data[r.group_start] == r.group_opcode
        assert data[r.group_start + r.group_length] in (*(o.group_opcode for o in offsets), 0x0E)
    chunk_indexes = [r for r in records if type(r).__name__ == "ChunkIndex"]
    assert len(chunk_indexes) > 1
    for c in chunk_indexes:
        assert sorted(c.message_index_offsets) == [1, 2, 3]
        for channel, at in c.message_index_offsets.items():
            assert data[at] == 7 and struct.unpack_from("<H", data, at + 9)[0] == channel
        after = c.chunk_start_offset + c.chunk_length + c.message_index_length
        assert data[after] in (6, 0x0C)  # the next chunk or the metadata
    for r in records:
        if type(r).__name__ == "MessageIndex":
            assert r.records == sorted(r.records)  # by time, then by place in the chunk


def test_an_unchunked_mcap_file_reads_to_its_messages(tmp_path):
    """Other writers may put Message records outside chunks (``mcap`` without chunking)."""
    from mcap.writer import Writer

    path = tmp_path / "flat.mcap"
    with open(path, "wb") as stream:
        w = Writer(stream, use_chunking=False)
        w.start(profile="ros2", library="mcap")
        schema = w.register_schema("geometry_msgs/msg/PointStamped", "ros2msg", b"p")
        channel = w.register_channel("/p", "cdr", schema)
        for k in range(3):
            w.add_message(channel, 10 * k, _point_cdr(k), 10 * k + 1, k)
        w.finish()
    bag = bag_io.open_bag(path)
    assert [(m.topic, m.log_time_ns, m.publish_time_ns, m.data) for m in bag.messages()] == [
        ("/p", 10 * k, 10 * k + 1, _point_cdr(k)) for k in range(3)]


# ------------------------------------------------ metadata.yaml of every bad shape

def _good_info(bag: Path) -> dict:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


@pytest.mark.parametrize("content, reason", [
    (b"\x89PNG\r\n\x1a\n\x00\xff", r"not a text file \(byte 0 is not UTF-8\)"),
    (b"rosbag2_bagfile_information: [unclosed\n", r"not YAML at line 2"),
    (b"- a\n- list\n", r"not rosbag2 metadata \(no rosbag2_bagfile_information mapping\)"),
    (b"just a scalar\n", r"not rosbag2 metadata"),
    (b"", r"not rosbag2 metadata"),
    (b"rosbag2_bagfile_information: 5\n", r"not rosbag2 metadata"),
    (b"rosbag2_bagfile_information: {version: 99}\n",
     r"metadata version 99; rosbag2 writes 4 to 9"),
    (b"rosbag2_bagfile_information: {version: 3}\n", r"metadata version 3; rosbag2 writes"),
    (b"rosbag2_bagfile_information: {version: '9'}\n", r"metadata version '9'; rosbag2"),
    (b"rosbag2_bagfile_information: {storage_identifier: mcap}\n", r"metadata version None"),
    (b"rosbag2_bagfile_information: {version: 9}\n",
     r"lists no files \(relative_file_paths\); b_0.mcap beside it"),
    (b"rosbag2_bagfile_information: {version: 9, relative_file_paths: b_0.mcap}\n",
     r"lists no files"),
])
def test_a_bad_metadata_yaml_is_one_error_naming_the_file_and_the_fault(tmp_path, content,
                                                                        reason):
    _write_bag(tmp_path / "b", 3).close()
    meta = tmp_path / "b" / "metadata.yaml"
    meta.write_bytes(content)
    with pytest.raises(bag_io.BagError, match=rf"^{re.escape(str(meta))}: {reason}"):
        bag_io.open_bag(tmp_path / "b")
    assert meta.read_bytes() == content  # reading changes nothing


def test_every_metadata_version_rosbag2_wrote_is_read(tmp_path):
    _write_bag(tmp_path / "b", 3).close()
    meta = tmp_path / "b" / "metadata.yaml"
    doc = {"rosbag2_bagfile_information": _good_info(tmp_path / "b")}
    for version in range(4, 10):
        doc["rosbag2_bagfile_information"]["version"] = version
        meta.write_text(yaml.safe_dump(doc))
        assert bag_io.open_bag(tmp_path / "b").message_count == 3, version


def test_repair_keeps_a_metadata_yaml_it_cannot_read_beside_the_new_one(tmp_path):
    _write_bag(tmp_path / "b", 3).close()
    meta = tmp_path / "b" / "metadata.yaml"
    meta.write_bytes(b"\x00\xff binary")
    kept, notes = bag_io.repair(tmp_path / "b")
    assert kept == 3
    assert (tmp_path / "b" / "metadata.yaml.damaged").read_bytes() == b"\x00\xff binary"
    assert any(n.startswith("metadata.yaml: not a text file") and
               n.endswith("kept as metadata.yaml.damaged") for n in notes), notes
    assert bag_io.open_bag(tmp_path / "b").message_count == 3


def test_one_schema_per_type_however_many_topics_carry_it(tmp_path):
    from mcap.reader import make_reader

    w = bag_io.BagWriter(tmp_path / "b")
    point = bag_schema.message_definition("geometry_msgs/msg/PointStamped")
    for name in ("/ball/position", "/reference", "/ball/true_position"):
        w.add_topic(bag_io.TopicInfo(name, "geometry_msgs/msg/PointStamped", [], "", point))
    w.add_topic(bag_io.TopicInfo("/servo/command", "sensor_msgs/msg/JointState", [], "",
                                 bag_schema.message_definition("sensor_msgs/msg/JointState")))
    for i in range(3):
        w.write(i, _point_cdr(i), i, i)
    w.close()
    (mcap,) = (tmp_path / "b").glob("*.mcap")
    with open(mcap, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert sorted(s.name for s in summary.schemas.values()) == [
        "geometry_msgs/msg/PointStamped", "sensor_msgs/msg/JointState"]
    points = {c.schema_id for c in summary.channels.values()
              if c.topic != "/servo/command"}
    assert len(summary.channels) == 4 and len(points) == 1
