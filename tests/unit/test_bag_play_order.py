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
