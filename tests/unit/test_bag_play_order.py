"""The lockstep replay order of `play --await-answer` (bag_play.in_step_order)."""

from __future__ import annotations

import struct
from types import SimpleNamespace

from ballplate_bag.bag_play import in_step_order

TOPICS = {
    "/clock": SimpleNamespace(type="rosgraph_msgs/msg/Clock"),
    "/ball/position": SimpleNamespace(type="geometry_msgs/msg/PointStamped"),
    "/reference": SimpleNamespace(type="geometry_msgs/msg/PointStamped"),
    "/plate/markers": SimpleNamespace(type="visualization_msgs/msg/MarkerArray"),
}


def msg(topic: str, k: int, log_ns: int):
    # CDR little-endian: encapsulation header, then the stamp (sec, nanosec) first.
    data = b"\x00\x01\x00\x00" + struct.pack("<iI", 0, k * 20_000_000) + b"\x00" * 8
    return SimpleNamespace(topic=topic, data=data, log_time_ns=log_ns, name=f"{topic}@{k}")


def names(messages):
    return [m.name for m in messages]


def test_a_reference_received_late_goes_back_before_the_next_step():
    bag = [msg("/clock", 0, 1), msg("/ball/position", 0, 2), msg("/plate/markers", 9, 3),
           msg("/clock", 1, 4), msg("/ball/position", 1, 5), msg("/reference", 0, 6),
           msg("/reference", 1, 7)]
    out = in_step_order(bag, TOPICS)
    assert names(out) == ["/clock@0", "/ball/position@0", "/plate/markers@9",
                          "/reference@0", "/clock@1", "/ball/position@1", "/reference@1"]


def test_a_bag_already_in_step_order_is_left_as_it_is():
    bag = [msg(t, k, 10 * k + i) for k in range(3)
           for i, t in enumerate(("/clock", "/reference", "/ball/position"))]
    assert names(in_step_order(bag, TOPICS)) == names(bag)


def test_topics_of_types_not_installed_are_left_out_with_one_warning_each(tmp_path):
    """A bag from elsewhere: its test_msgs topic cannot be published here; the rest,
    whose type older rosbag2 wrote as pkg/Type, plays."""
    from geometry_msgs.msg import PointStamped

    from ballplate_bag import bag_io, bag_play
    from ballplate_common import cdr

    w = bag_io.BagWriter(tmp_path / "b")
    foreign = w.add_topic(bag_io.TopicInfo("/basic", "test_msgs/msg/Basic", [], "", ""))
    point = w.add_topic(bag_io.TopicInfo("/p", "geometry_msgs/PointStamped", [], "", ""))
    for k in range(3):
        w.write(foreign, b"\x00\x01\x00\x00" + bytes(4), 10 * k, 10 * k)
        w.write(point, cdr.stamped3(k, "plate", 0.0, 0.0), 10 * k + 1, 10 * k + 1)
    w.close()
    bag = bag_io.open_bag(tmp_path / "b")
    warnings: list[str] = []
    kept, classes = bag_play.playable(bag, bag.messages(), warnings.append)
    assert [m.topic for m in kept] == ["/p"] * 3 and classes == {"/p": PointStamped}
    assert warnings == ["play: skipping /basic (3 messages): type test_msgs/msg/Basic is not "
                        "installed (on Jazzy: apt install ros-jazzy-test-msgs)"]
