"""ballplate_common.cdr against rclpy's own serialization (rmw_fastrtps, Fast CDR).

Both directions, for every message shape the per-step topics carry; reading must
ignore every byte that rclpy ignores (padding, option bytes, trailing bytes) and
reject a short buffer with CdrError, never another exception.
"""

import math
import struct

import pytest
from geometry_msgs.msg import PointStamped, Vector3Stamped
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy import serialization
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ballplate_common import cdr

stamps = st.integers(min_value=-(2**31) * 10**9, max_value=(2**31 - 1) * 10**9 + 999_999_999)
floats = st.floats(allow_nan=False)
names = st.text(alphabet=st.characters(blacklist_characters="\x00",
                                       blacklist_categories=("Cs",)), max_size=12)


def _set_stamp(stamp, t_ns):
    stamp.sec, stamp.nanosec = divmod(t_ns, 1_000_000_000)


def _point(t_ns, frame, x, y, z, cls=PointStamped):
    msg = cls()
    _set_stamp(msg.header.stamp, t_ns)
    msg.header.frame_id = frame
    vec = msg.point if cls is PointStamped else msg.vector
    vec.x, vec.y, vec.z = x, y, z
    return msg


def _joint_state(t_ns, frame, joint_names, positions):
    msg = JointState(name=list(joint_names), position=list(positions))
    _set_stamp(msg.header.stamp, t_ns)
    msg.header.frame_id = frame
    return msg


def _ignored_bytes(data: bytes, cls) -> list[int]:
    """Offsets rclpy's deserializer does not read: changing them changes nothing."""
    original = serialization.deserialize_message(data, cls)
    ignored = []
    for i in range(len(data)):
        mutated = bytearray(data)
        mutated[i] ^= 0xA5
        try:
            if serialization.deserialize_message(bytes(mutated), cls) == original:
                ignored.append(i)
        except Exception:
            pass
    return ignored


def _with_garbage(data: bytes, offsets: list[int]) -> bytes:
    out = bytearray(data)
    for i in offsets:
        out[i] ^= 0xA5
    return bytes(out)


@settings(max_examples=60, deadline=None)
@given(t_ns=stamps, frame=names, x=floats, y=floats, z=floats,
       cls=st.sampled_from([PointStamped, Vector3Stamped]))
def test_stamped3_matches_rclpy_both_ways(t_ns, frame, x, y, z, cls):
    ours = cdr.stamped3(t_ns, frame, x, y, z)
    assert serialization.deserialize_message(ours, cls) == _point(t_ns, frame, x, y, z, cls)
    theirs = serialization.serialize_message(_point(t_ns, frame, x, y, z, cls))
    expected = cdr.Stamped3(t_ns, frame, x, y, z)
    assert cdr.read_stamped3(theirs) == expected
    assert cdr.read_stamped3(_with_garbage(theirs, _ignored_bytes(theirs, cls))) == expected
    assert cdr.read_stamp(theirs) == t_ns


@settings(max_examples=60, deadline=None)
@given(t_ns=stamps, frame=names, joint_names=st.lists(names, max_size=4),
       positions=st.lists(floats, max_size=4))
def test_joint_state_matches_rclpy_both_ways(t_ns, frame, joint_names, positions):
    ours = cdr.joint_state(t_ns, joint_names, positions, frame)
    assert serialization.deserialize_message(ours, JointState) == _joint_state(
        t_ns, frame, joint_names, positions)
    theirs = serialization.serialize_message(_joint_state(t_ns, frame, joint_names, positions))
    expected = cdr.JointStateFields(t_ns, frame, tuple(joint_names), tuple(positions))
    assert cdr.read_joint_state(theirs) == expected
    garbled = _with_garbage(theirs, _ignored_bytes(theirs, JointState))
    assert cdr.read_joint_state(garbled) == expected


@settings(max_examples=30, deadline=None)
@given(t_ns=stamps)
def test_clock_matches_rclpy_both_ways(t_ns):
    msg = Clock()
    _set_stamp(msg.clock, t_ns)
    assert serialization.deserialize_message(cdr.clock(t_ns), Clock) == msg
    assert cdr.read_clock(serialization.serialize_message(msg)) == t_ns


def test_non_finite_values_travel_unchanged():
    fields = cdr.read_stamped3(cdr.stamped3(0, "plate", math.inf, -math.inf, math.nan))
    assert fields.x == math.inf and fields.y == -math.inf and math.isnan(fields.z)


def test_big_endian_buffers_are_read():
    body = struct.pack(">iI", 7, 5) + struct.pack(">I", 6) + b"plate\x00" + b"\xee" * 6
    data = b"\x00\x00\x00\x00" + body + struct.pack(">3d", 1.5, -2.0, 0.25)
    assert cdr.read_stamped3(data) == cdr.Stamped3(7_000_000_005, "plate", 1.5, -2.0, 0.25)
    assert cdr.read_clock(b"\x00\x00\x00\x00" + struct.pack(">iI", -1, 3)) == -999_999_997


@pytest.mark.parametrize("data, reader", [
    (cdr.stamped3(123, "plate", 0.1, 0.2), cdr.read_stamped3),
    (cdr.joint_state(123, ("servo_x", "servo_y"), (0.1, -0.1)), cdr.read_joint_state),
    (cdr.joint_state(123, ("a",), ()), cdr.read_joint_state),
    (cdr.clock(123), cdr.read_clock),
])
def test_every_short_buffer_is_a_cdr_error(data, reader):
    needed = len(data)
    if reader is cdr.read_joint_state:
        needed -= 8  # velocity and effort are not read
    for length in range(needed):
        with pytest.raises(cdr.CdrError):
            reader(data[:length])
    reader(data[:needed])


@pytest.mark.parametrize("data", [
    b"\x01\x01\x00\x00" + bytes(48),           # not an encapsulation kind
    b"\x00\x02\x00\x00" + bytes(48),           # PL_CDR: not what these topics carry
    cdr.stamped3(0, "plate", 0, 0)[:12] + struct.pack("<I", 0) + bytes(40),  # length 0
    cdr.stamped3(0, "plate", 0, 0)[:12] + struct.pack("<I", 2**31) + bytes(40),
    cdr.stamped3(0, "plate", 0, 0)[:21] + b"X" + bytes(32),  # string without its NUL
    cdr.stamped3(0, "\xff", 0, 0)[:16] + b"\xff\xfe\x00" + bytes(40),  # not UTF-8
])
def test_malformed_buffers_are_cdr_errors(data):
    with pytest.raises(cdr.CdrError):
        cdr.read_stamped3(data)


def test_a_huge_sequence_count_is_refused_before_allocating():
    data = bytearray(cdr.joint_state(0, ("servo_x",), (0.5,)))
    struct.pack_into("<I", data, 20, 2**30)  # the names count, after the frame "" and padding
    with pytest.raises(cdr.CdrError, match="does not fit"):
        cdr.read_joint_state(bytes(data))
