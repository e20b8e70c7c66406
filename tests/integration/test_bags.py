"""record → bag → independent readers; repair of a killed recorder; inspect over DDS runs."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.qos import QoSProfile

from ballplate_common import cdr
from ballplate_common import node_common as nc

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bag_messages import QOS, messages

HERE = Path(__file__).resolve().parent

N = 25  # messages per topic


def _relative(topic: str) -> str:
    """Bag topics are absolute; the contract's control topics are relative."""
    return topic if topic in ("/diagnostics", "/clock") else topic.lstrip("/")


def _absolute(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def _recorder_counts(probe, seen: dict) -> None:
    def on_diag(m):
        for s in m.status:
            if s.name.endswith(": recorder"):
                seen.update({kv.key: kv.value for kv in s.values})

    probe.node.create_subscription(DiagnosticArray, nc.DIAGNOSTICS, on_diag, 10)


def start_recorder(graph, bag: Path, *args: str):
    return graph.start("ballplate_bag", "record", params_file=None,
                       extra=["--", "-o", str(bag), *args])


def test_play_skips_a_type_not_installed_with_one_warning_and_plays_the_rest(graph, probe,
                                                                          tmp_path):
    """A bag from another lab: a test_msgs topic, and a point topic whose type is
    written the way older rosbag2 wrote it (pkg/Type)."""
    from ballplate_bag import bag_io

    w = bag_io.BagWriter(tmp_path / "foreign")
    foreign = w.add_topic(bag_io.TopicInfo("/basic", "test_msgs/msg/Basic", [], "", ""))
    point = w.add_topic(bag_io.TopicInfo("/p", "geometry_msgs/PointStamped", [], "", ""))
    for k in range(5):
        w.write(foreign, b"\x00\x01\x00\x00" + bytes(4), 1_000_000 * k, 0)
        w.write(point, cdr.stamped3(k, "plate", 0.1 * k, 0.0), 1_000_000 * k + 1, 0)
    w.close()
    got = []
    probe.node.create_subscription(PointStamped, "/p", lambda m: got.append(m.point.x),
                                   QoSProfile(depth=100))
    play = graph.start("ballplate_bag", "play", params_file=None, extra=[
        "--", str(tmp_path / "foreign"), "--wait-for-subscribers"])
    probe.spin_until(lambda: play.proc.poll() is not None, 60.0, "play to finish")
    out = play.output()
    assert play.proc.returncode == 0 and "Traceback" not in out, out
    assert out.count("play: skipping /basic (5 messages): type test_msgs/msg/Basic is not "
                     "installed (on Jazzy: apt install ros-jazzy-test-msgs)") == 1, out
    assert "published 5 messages" in out
    probe.spin_until(lambda: len(got) == 5, 10.0, "the five points")
    assert got == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])


def test_a_burst_plays_to_a_keep_all_subscriber_whole_and_in_order(graph, probe, tmp_path):
    """10,000 messages logged within 1 ms: play paces them by the subscriber's
    acknowledgements instead of overwriting what it has not taken yet."""
    from rclpy.qos import HistoryPolicy, ReliabilityPolicy

    from ballplate_bag import bag_io
    from ballplate_bag.bag_schema import Qos, message_definition

    n = 10_000
    w = bag_io.BagWriter(tmp_path / "burst")
    i = w.add_topic(bag_io.TopicInfo("/burst", "geometry_msgs/msg/PointStamped", [Qos()], "",
                                     message_definition("geometry_msgs/msg/PointStamped")))
    for k in range(n):
        w.write(i, cdr.stamped3(k, "plate", 0.0, 0.0), 1_000_000_000 + 100 * k, 0)
    w.close()
    got: list[int] = []
    probe.node.create_subscription(
        PointStamped, "/burst", lambda m: got.append(nc.stamp_to_ns(m.header.stamp)),
        QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE))
    play = graph.start("ballplate_bag", "play", params_file=None, extra=[
        "--", str(tmp_path / "burst"), "--wait-for-subscribers"])
    probe.spin_until(lambda: play.proc.poll() is not None, 120.0, "play to finish")
    assert play.proc.returncode == 0, play.output()
    probe.spin_until(lambda: len(got) >= n, 30.0, f"{n} messages")
    assert got == list(range(n))  # every one, in order


def test_a_recorder_that_cannot_open_its_bag_or_tap_exits_2_and_leaves_nothing(graph, tmp_path):
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "keep.txt").write_text("a user's file")
    rec = start_recorder(graph, taken, "--all")
    assert rec.proc.wait(timeout=60) == 2
    assert rec.output().strip() == f"record: {taken} exists already", rec.output()
    assert [f.name for f in taken.iterdir()] == ["keep.txt"]
    fresh = tmp_path / "fresh"
    rec = start_recorder(graph, fresh, "--all", "--tap", str(tmp_path / "no" / "pipe"))
    assert rec.proc.wait(timeout=60) == 2
    assert rec.output().startswith("record: --tap: ") and "Traceback" not in rec.output()
    assert not fresh.exists()  # no empty bag left to block the next try


def test_every_contract_type_round_trips_byte_identical(graph, probe, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader

    first = messages(0)
    # The probe hears every topic raw, as the recorder does; both are readers in
    # other processes than the writer, so both get the bytes it put on the wire.
    received: dict[str, list[bytes]] = {t: [] for t in first}
    subs = []
    for t, m in first.items():
        offered = QOS.get(t, QoSProfile(depth=1))
        qos = QoSProfile(depth=1000, reliability=offered.reliability,
                         durability=offered.durability)
        subs.append(probe.node.create_subscription(type(m), t, received[t].append, qos,
                                                   raw=True))
    seen: dict = {}
    _recorder_counts(probe, seen)
    bag = tmp_path / "bag"
    rec = start_recorder(graph, bag, *first)
    publisher = subprocess.Popen(
        [sys.executable, str(HERE / "contract_publisher.py"), str(N), "2", "5"],
        env=graph.env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)

    def readers_matched():
        return all(s.get_publisher_count() >= 1 for s in subs) and all(
            int(seen.get(f"publishers {_absolute(t)}", 0)) >= 1 for t in first)

    probe.spin_until(readers_matched, 60.0, "the recorder and the probe to match the writer")
    publisher.stdin.write("go\n")
    publisher.stdin.flush()
    expected = {t: N + (1 if t == "plate/markers" else 0) for t in first}

    def all_heard():
        return all(len(received[t]) >= n for t, n in expected.items())

    def recorded_all():
        return all(int(seen.get(f"count {_absolute(t)}", 0)) >= n for t, n in expected.items())

    try:
        probe.spin_until(all_heard, 60.0, "the probe to hear every message")
        probe.spin_until(recorded_all, 30.0, "the recorder's counts to reach what was sent")
    except AssertionError as exc:
        publisher.kill()
        raise AssertionError(f"{exc}; the recorder reported {seen}; publisher: "
                             f"{publisher.communicate()[0]}") from None
    assert publisher.wait(timeout=30) == 0
    assert graph.stop(rec) == 0
    assert "Traceback" not in rec.output()

    # rosbags, from metadata.yaml and the MCAP summary.
    with Reader(bag) as reader:
        from_rosbags = {t: [] for t in first}
        for conn, _ts, data in reader.messages():
            from_rosbags[_relative(conn.topic)].append(bytes(data))
        meta_counts = {c.topic: c.msgcount for c in reader.connections}
        duration = reader.duration
        count = reader.message_count
    for t, raw in received.items():
        got = from_rosbags[t]
        if t == "/diagnostics":  # the recorder's own reports are there too: leave them out
            raw = [b for b in raw if b"test: probe" in b]
            got = [b for b in got if b"test: probe" in b]
        assert len(raw) == expected[t], t
        assert got == raw, t  # byte-identical, complete, in order
    assert received["plate/markers"][0] == from_rosbags["plate/markers"][0]  # latched sample

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == count == sum(len(v) for v in from_rosbags.values())
    for entry in meta["topics_with_message_count"]:
        name = entry["topic_metadata"]["name"]
        # True counts: what the files hold, not only what the metadata claims.
        assert entry["message_count"] == meta_counts[name] == len(from_rosbags[_relative(name)])
        assert entry["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    assert meta["files"][0]["message_count"] == meta["message_count"]

    # AnyReader decodes from the definitions embedded in the bag.
    with AnyReader([bag]) as reader:
        assert reader.duration == duration
        decoded = {}
        for conn, _ts, data in reader.messages():
            decoded.setdefault(conn.topic, []).append(reader.deserialize(data, conn.msgtype))
    assert [m.point.x for m in decoded["/ball/position"]] == [0.001 * k for k in range(1, N + 1)]
    assert [list(m.position) for m in decoded["/servo/command"]][-1] == [0.01 * N, -0.01 * N]
    assert decoded["/plate/markers"][0].markers[0].id == 0

    # mcap_ros2: profile, encodings, channel metadata, log and publish times.
    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        assert r.get_header().profile == "ros2"
        by_topic: dict[str, list[bytes]] = {}
        for schema, channel, message, ros_msg in r.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert {"offered_qos_profiles", "topic_type_hash"} <= set(channel.metadata)
            by_topic.setdefault(channel.topic, []).append(message.data)
            if channel.topic == "/ball/position":
                assert message.publish_time == nc.stamp_to_ns(ros_msg.header.stamp)
                assert message.log_time > message.publish_time  # wall receive time ≫ 1000 s
        qos = {c.topic: yaml.safe_load(c.metadata["offered_qos_profiles"])
               for c in r.get_summary().channels.values()}
    assert by_topic["/reference"] == received["reference"]
    assert {_relative(t) for t in by_topic} == set(first)
    assert qos["/clock"][0]["reliability"] == "best_effort"
    assert qos["/plate/markers"][0]["durability"] == "transient_local"


def test_killed_recorder_is_repaired_keeping_all_but_the_last_second(graph, probe, tmp_path):
    from rosbags.rosbag2 import Reader

    pub = probe.node.create_publisher(PointStamped, "ball/position", nc.CONTROL_QOS)
    bag = tmp_path / "bag"
    seen: dict = {}
    _recorder_counts(probe, seen)
    rec = start_recorder(graph, bag, "ball/position")
    # Matched on the recorder's side too (its report), not only on the writer's.
    probe.spin_until(lambda: int(seen.get("publishers /ball/position", 0)) >= 1, 30.0,
                     "the recorder to match the publisher")
    sent: list[tuple[int, float]] = []  # (k, wall time of publishing)
    k, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < 10.0:  # 50 Hz for 10 s
        m = messages(k)["ball/position"]
        pub.publish(m)
        sent.append((k, time.monotonic()))
        k += 1
        probe.spin_for(0.02)
    rec.kill()  # SIGKILL: no summary, no metadata.yaml
    t_kill = time.monotonic()
    graph.processes.remove(rec)
    assert not (bag / "metadata.yaml").exists()
    r = subprocess.run([sys.executable, "-m", "ballplate_bag.bag_inspect", "--repair",
                        "--json", str(bag)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "kept" in r.stdout
    with Reader(bag) as reader:
        ks = [int.from_bytes(data[4:8], "little") - 1000 for _c, _t, data in reader.messages()]
        assert reader.message_count == len(ks)
    # Everything older than the flush interval (1 s) plus slack for a loaded machine.
    old = [k for k, t in sent if t < t_kill - 1.5]
    assert set(old) <= set(ks), sorted(set(old) - set(ks))[:10]
    assert ks == sorted(ks) and len(ks) > 0.8 * len(sent) - 100


def test_inspect_reads_rosbag2_fixtures_with_their_metadata_counts(tmp_path):
    fixtures = Path(__file__).resolve().parents[1] / "fixtures" / "rosbag2"
    for folder in sorted(p for p in fixtures.iterdir() if p.is_dir()):
        r = subprocess.run([sys.executable, "-m", "ballplate_bag.bag_inspect", "--json",
                            str(folder)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        facts = json.loads(r.stdout)
        meta = yaml.safe_load((folder / "metadata.yaml").read_text())
        meta = meta["rosbag2_bagfile_information"]
        counts = {t["name"]: t["count"] for t in facts["topics"]}
        assert facts["message_count"] == meta["message_count"], folder
        for entry in meta["topics_with_message_count"]:
            assert counts[entry["topic_metadata"]["name"]] == entry["message_count"], folder


def test_demo_report_comes_from_its_bag_and_inspect_gives_it_again(shared_demo_run, tmp_path):
    report, folder = shared_demo_run
    bag = folder / "bag"
    assert report["source"] == f"inspect of {bag}"
    assert 0 < report["plant_process_cpu_per_sim_s"] < 10  # the graph's CPU s per sim s
    assert 0 < report["plant_physics_share"] < 1  # of the loop's wall time
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    assert {"/ball/position", "/reference", "/reference/accel", "/servo/command", "/servo/state",
            "/controller/error", "/diagnostics", "/plate/markers", "/clock"} <= set(counts)
    # The plant stops at the run's end (stop_at_s): every per-step topic holds exactly
    # the run's 501 steps t_0 … t_500, nothing from while the graph was stopping.
    for topic in ("/ball/position", "/ball/true_position", "/reference", "/reference/accel",
                  "/servo/command", "/servo/state", "/controller/error", "/clock"):
        assert counts[topic] == 501, (topic, counts[topic])
    r = subprocess.run([sys.executable, "-m", "ballplate_bag.bag_inspect", "--json",
                        "--transient", "1", "--plot", str(tmp_path / "again.png"), str(bag)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    again = json.loads(r.stdout)["metrics"]
    for key in ("rms_error_mm", "max_error_mm", "rms_error_mm_x", "rms_error_mm_y",
                "saturation_share", "command_jitter_mrad", "lost_contact_s", "samples"):
        assert again[key] == report[key], key  # the same figures to the last digit
    assert (tmp_path / "again.png").stat().st_size > 10_000


def _commands(stamped: list[tuple[int, tuple]]) -> dict[int, tuple]:
    """stamp → servo command; a t_0 offered twice is answered twice, identically."""
    out: dict[int, tuple] = {}
    for stamp, u in stamped:
        assert out.setdefault(stamp, u) == u, (stamp, [x for x in stamped if x[0] == stamp])
    return out


def _replay(graph, probe, bag: Path, controller_params: dict) -> dict[int, tuple]:
    from sensor_msgs.msg import JointState

    got: list[tuple[int, tuple]] = []
    sub = probe.node.create_subscription(
        JointState, "servo/command",
        lambda m: got.append((nc.stamp_to_ns(m.header.stamp), tuple(m.position))),
        QoSProfile(depth=1000))
    ctrl = graph.start("ballplate_control", "controller", params=controller_params)
    probe.spin_until(lambda: sub.get_publisher_count() >= 1, 30.0, "the controller")
    play = graph.start("ballplate_bag", "play", params_file=None, extra=[
        # Lockstep replay: a controller fed at the bag's pace (10× real time) without
        # waiting for its answers would have measurements overtaken by the next.
        "--", str(bag), "--clock", "--wait-for-subscribers", "--await-answer", "servo/command",
        # The demo's law has feed-forward: ÿ_m comes from reference/accel.
        "--topics", "ball/position", "reference", "reference/accel"])
    probe.spin_until(lambda: play.proc.poll() is not None, 120.0, "play to finish")
    assert play.proc.returncode == 0, play.output()
    n = len(got)
    probe.spin_for(0.5)
    assert len(got) == n  # nothing after the bag ended
    assert graph.stop(ctrl) == 0
    probe.node.destroy_subscription(sub)
    return _commands(got)


def test_play_clock_drives_a_controller_to_the_recorded_commands_bit_exact(graph, probe,
                                                                           shared_demo_run):
    from ballplate_bag.bag_io import open_bag
    from ballplate_bringup.demo import DEFAULT_GRAPH
    from ballplate_bringup.graph import load_graph

    _, folder = shared_demo_run
    bag = folder / "bag"
    b = open_bag(bag)
    # The run is its first 10 s; while the demo stops the graph afterwards the nodes
    # exit one by one and the lockstep protocol no longer holds.
    end_ns = round(float(b.metadata["custom_data"]["ballplate.duration_s"]) * 1e9)
    recorded = {k: u for k, u in _commands([
        (cdr.read_stamp(m.data), cdr.read_joint_state(m.data).positions)
        for m in b.messages({"/servo/command"})]).items() if k <= end_ns}
    assert len(recorded) == 501  # t_0 … t_500, every step of the run
    # The replayed controller waits for each step's reference as long as it takes:
    # the player keeps the bag's receive-time spacing, and on a loaded machine a
    # stall of the original recorder can put most of a second between a measurement
    # and its reference; the 50 ms default would fall back to the previous one.
    same = {**load_graph(DEFAULT_GRAPH).node("controller").parameters, "sync_timeout_s": 10.0}
    replayed = _replay(graph, probe, bag, same)
    assert {k: replayed.get(k) for k in recorded} == recorded  # bit for bit
    other = {**same, "consecutive.x.kappa": 30.0, "consecutive.y.kappa": 30.0}
    changed = _replay(graph, probe, bag, other)
    assert recorded.keys() <= changed.keys()
    assert sum(changed[k] != recorded[k] for k in recorded) > 0.9 * len(recorded)


def test_dropped_messages_are_counted_in_diagnostics_and_the_summary(graph, probe, tmp_path):
    import os
    import signal

    from ballplate_bag.bag_io import open_bag

    pub = probe.node.create_publisher(PointStamped, "burst", QoSProfile(depth=1000))
    seen: dict = {}
    _recorder_counts(probe, seen)
    bag = tmp_path / "bag"
    rec = start_recorder(graph, bag, "--all", "--queue-depth", "1")
    probe.spin_until(lambda: int(seen.get("publishers /burst", 0)) >= 1, 30.0,
                     "the recorder to match the publisher")

    def publish(k):
        m = PointStamped()
        m.header.stamp.sec = k
        pub.publish(m)

    def counted():
        return int(seen.get("count /burst", 0)) + int(seen.get("dropped /burst", 0))

    for k in range(10):
        publish(k)
        probe.spin_for(0.02)
    probe.spin_until(lambda: counted() == 10, 30.0, "the first 10 to be counted")
    # A queue of one may drop some of these too on a busy machine; the bag must agree.
    recorded_before_stop = int(seen.get("count /burst", 0))
    # A recorder that cannot keep up: stopped, with a queue of one, while 5000 go out.
    os.kill(rec.proc.pid, signal.SIGSTOP)
    try:
        for k in range(10, 5010):
            publish(k)
    finally:
        os.kill(rec.proc.pid, signal.SIGCONT)
    # Every message is either in the bag or reported as dropped.
    probe.spin_until(lambda: counted() == 5010, 60.0, "recorded + dropped to reach 5010")
    assert graph.stop(rec) == 0
    stamps = [cdr.read_stamp(m.data) // 1_000_000_000 for m in open_bag(bag).messages({"/burst"})]
    dropped = 5010 - len(stamps)
    assert stamps == sorted(set(stamps)) and set(stamps) <= set(range(5010))
    assert len([k for k in stamps if k < 10]) == recorded_before_stop
    assert dropped > 0 and int(seen["dropped"]) == dropped
    # The last line says on which topic (a user's first question).
    assert f", {dropped} dropped ({dropped} on /burst)," in rec.output().strip().splitlines()[-1]


def _compose_reference_tapped(graph, pipe: Path, topics: str):
    """The reference node on its own wall-clock timer, composed, its topics tapped."""
    from ballplate_bringup.graph import ros_args

    return graph.start("ballplate_bringup", "compose", arguments=[
        "--tap", str(pipe), topics, "ballplate_control/reference",
        *ros_args(HERE.parents[1] / "config" / "ballplate.yaml", "",
                  {"use_sim_time": False}), "--"])


def test_a_composed_process_hands_its_tapped_topics_to_the_recorder_not_over_dds(
        graph, probe, tmp_path):
    from rosbags.rosbag2 import Reader

    from ballplate_bag.bag_io import open_bag
    from ballplate_bag.bag_schema import qos_of, type_hash

    pipe, bag = tmp_path / "tap", tmp_path / "bag"
    seen: dict = {}
    _recorder_counts(probe, seen)
    got: list[bytes] = []
    probe.node.create_subscription(PointStamped, "reference", got.append,
                                   QoSProfile(depth=5000), raw=True)
    rec = start_recorder(graph, bag, "--all", "--tap", str(pipe))
    probe.spin_until(lambda: "waiting for `compose --tap" in rec.output(), 30.0,
                     "the recorder to open its tap")
    comp = _compose_reference_tapped(graph, pipe, "/reference,/reference/accel")
    probe.spin_until(lambda: int(seen.get("count /reference", 0)) >= 100 and len(got) >= 50,
                     60.0, "100 references in the bag and 50 at the probe")
    # The recorder has them from the tap: it never subscribed to them over DDS, and
    # the publisher still counts it as a listener (so /reference/accel is published
    # although only the tap wants it).
    assert seen["publishers /reference"] == "1"
    for topic in ("/reference", "/reference/accel"):
        subscribers = {i.node_name for i in probe.node.get_subscriptions_info_by_topic(topic)}
        assert not subscribers & {"recorder"}, (topic, subscribers)
    assert int(seen.get("count /reference/accel", 0)) > 0
    offered = [qos_of(i.qos_profile) for i in probe.node.get_publishers_info_by_topic("/reference")]
    assert graph.stop(comp) == 0
    assert "--tap" not in comp.output()  # no complaint: everything reached the recorder
    probe.spin_until(lambda: "closed the tap" in rec.output(), 30.0, "the tap's end")
    probe.spin_for(0.5)
    assert graph.stop(rec) == 0
    with Reader(bag) as reader:  # an independent reader
        conns = [c for c in reader.connections if c.topic == "/reference"]
        recorded = [data for _c, _t, data in reader.messages(connections=conns)]
    # The bytes every DDS subscriber got, in the same order, with none missing between.
    start = recorded.index(got[0])
    assert recorded[start:start + len(got)] == got
    # A tapped batch is written whole; its publish times are still the header stamps.
    from mcap.reader import make_reader

    with open(bag / "bag_0.mcap", "rb") as f:
        times = [(m.publish_time, cdr.read_stamp(m.data))
                 for _s, _c, m in make_reader(f).iter_messages(topics=["/reference"])]
    assert len(times) == len(recorded) and all(p == s for p, s in times)
    info = open_bag(bag).topics
    assert info["/reference"].offered_qos == offered
    assert info["/reference"].type_hash == type_hash("geometry_msgs/msg/PointStamped")
    assert "/rosout" in info  # what is not tapped still comes over DDS
    assert ", 0 dropped," in rec.output().strip().splitlines()[-1]


def test_a_recorder_that_dies_does_not_stop_the_tapped_process(graph, probe, tmp_path):
    pipe = tmp_path / "tap"
    got: list[bytes] = []
    probe.node.create_subscription(PointStamped, "reference", got.append,
                                   QoSProfile(depth=5000), raw=True)
    rec = start_recorder(graph, tmp_path / "bag", "--all", "--tap", str(pipe))
    probe.spin_until(lambda: "waiting for `compose --tap" in rec.output(), 30.0,
                     "the recorder to open its tap")
    comp = _compose_reference_tapped(graph, pipe, "/reference")
    probe.spin_until(lambda: "taking /reference" in rec.output(), 60.0, "the tap")
    rec.kill()
    graph.processes.remove(rec)
    n = len(got)
    probe.spin_until(lambda: len(got) >= n + 50, 60.0, "50 more references after the kill")
    assert graph.stop(comp) == 0
    assert "the recorder did not take everything (it closed the pipe)" in comp.output()


def test_the_tap_takes_message_objects_serialised_once_and_refuses_another_type(
        probe, tmp_path):
    """In this process: ``Tap`` on a node, read back from the pipe by ``TapReader``."""
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import String

    from ballplate_bag.bag_tap import TapReader, TapWriter
    from ballplate_bringup.compose import Tap

    reader = TapReader(tmp_path / "tap")
    writer = TapWriter(tmp_path / "tap", ["/tapped/point"], flush_bytes=1)
    tap = Tap(writer)
    pub = nc.create_publisher(probe.node, tap, PointStamped, "/tapped/point", 10)
    assert pub.get_subscription_count() == 1  # the tap, no DDS reader yet
    assert nc.count_subscribers(probe.node, tap, "/tapped/point") == 1
    assert nc.count_subscribers(probe.node, tap, "/not/tapped") == 0
    untapped = nc.create_publisher(probe.node, tap, PointStamped, "/not/tapped", 10)
    assert untapped.get_subscription_count() == 0 and not isinstance(untapped, type(pub))
    point = PointStamped()
    point.point.x = 1.5
    pub.publish(point)
    pub.publish(serialize_message(point))
    with pytest.raises(TypeError):
        pub.publish(String(data="not a point"))
    assert writer.close()
    frames, end = [], time.monotonic() + 10.0
    while not reader.closed and time.monotonic() < end:
        frames += reader.read()
    reader.close()
    batches = [f[4] for f in frames if f[0] == "batch"]  # flush_bytes=1: one each
    # The same message twice; compared decoded, since CDR's padding bytes (after
    # frame_id) are whatever the serialiser's buffer held.
    assert [deserialize_message(b, PointStamped) for b in batches] == [point, point]
    assert [len(b) for b in batches] == [len(serialize_message(point))] * 2


def test_a_tapped_publisher_reaches_a_dds_reader_that_matches_later(probe, tmp_path):
    """The tap asks the middleware whether a DDS reader has matched only when its
    answer is ``MATCH_RECHECK_NS`` old, or when the node asks (get_subscription_count):
    a reader that matches later still gets the messages."""
    from ballplate_bag.bag_tap import TapReader, TapWriter
    from ballplate_bringup.compose import MATCH_RECHECK_NS, Tap

    now = [10**18]  # the tap's clock, frozen unless the test moves it
    reader = TapReader(tmp_path / "tap")
    writer = TapWriter(tmp_path / "tap", ["/tapped/asked", "/tapped/aged"])
    tap = Tap(writer, clock=lambda: now[0])
    asked = nc.create_publisher(probe.node, tap, PointStamped, "/tapped/asked", 10)
    aged = nc.create_publisher(probe.node, tap, PointStamped, "/tapped/aged", 10)
    point = PointStamped()
    asked.publish(point)  # no DDS reader yet: the answer "none" is cached
    aged.publish(point)
    got = {"asked": [], "aged": []}
    for name, box in got.items():
        probe.node.create_subscription(PointStamped, f"/tapped/{name}", box.append, 10)
    probe.spin_until(lambda: asked.handle.get_subscription_count() == 1
                     and aged.handle.get_subscription_count() == 1, 20.0, "the readers")

    def asked_then_published():
        assert asked.get_subscription_count() == 2  # the reader and the tap
        asked.publish(point)
        return bool(got["asked"])

    probe.spin_until(asked_then_published, 20.0, "a message after the node asked")
    now[0] += MATCH_RECHECK_NS  # the cached answer for the other one is now old

    def published():
        aged.publish(point)
        return bool(got["aged"])

    probe.spin_until(published, 20.0, "a message once the cached answer was old")
    writer.close(timeout_s=0.0)  # (nothing reads the pipe here)
    reader.close()
