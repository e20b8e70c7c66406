"""Bag format pieces without ROS: schema text, QoS YAML, writer ↔ reader, damage."""

from __future__ import annotations

import itertools
import os
import struct
import zlib
from pathlib import Path

import pytest
import yaml

from ballplate_bringup import bag_io, bag_schema
from ballplate_bringup.bag_inspect import joint_positions, point_xy, stamp_ns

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
    assert stamp_ns(_point_cdr(3)) == 3_000_000_015
    assert point_xy(_point_cdr(3)) == (0.1 * 3, -0.2 * 3)
    assert joint_positions(_joint_cdr(4)) == [0.04, -0.04]
    assert joint_positions(_joint_cdr(5, names=(b"servo_x",))) == [0.05, -0.05]
    assert joint_positions(_joint_cdr(6, names=(b"a", b"bcd", b"ef"))) == [0.06, -0.06]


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
            assert [int(stamp_ns(bytes(d))) for _c, _t, d in r.messages()] == [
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
    """``header_stamps_ns`` (a batch, numpy) agrees with ``header_stamp_ns`` where it
    finds a stamp, and leaves to it what it cannot read (big-endian, too short)."""
    import numpy as np

    big_endian = b"\x00\x00\x00\x00" + struct.pack(">iI", 7, 9) + b"\x00" * 8
    datas = [_point_cdr(3), _joint_cdr(4), b"", b"\x00\x01\x00\x00abc", big_endian,
             b"\x00\x01\x00\x00" + struct.pack("<iI", -2, 999_999_999)]
    stamps, found = bag_io.header_stamps_ns(b"".join(datas), [len(d) for d in datas])
    assert found.tolist() == [True, True, False, False, False, True]
    for data, stamp, ok in zip(datas, stamps.tolist(), found.tolist(), strict=True):
        if ok:
            assert stamp == bag_io.header_stamp_ns(data)
    assert bag_io.header_stamp_ns(big_endian) == 7_000_000_009  # the one-by-one reader's
    assert stamps[-1] == -2 * 1_000_000_000 + 999_999_999
    assert np.asarray(stamps).dtype == np.int64
    # Publish times: the stamp of a stamped type (read one by one where the batch
    # reader cannot), the log time otherwise.
    logs = [100, 200, 300, 400, 500, 600]
    stamped = [True, False, True, True, True, True]
    assert bag_io.publish_times_ns(b"".join(datas), [len(d) for d in datas], logs,
                                   stamped).tolist() == [
        bag_io.header_stamp_ns(datas[0]), 200, 300, 400, 7_000_000_009,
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
