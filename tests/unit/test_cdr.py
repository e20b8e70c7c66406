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


def _needed_length(data: bytes, cls) -> int:
    """The shortest prefix of ``data`` that rclpy reads as the whole message (rclpy's
    own buffer may run on past the message)."""
    original = serialization.deserialize_message(data, cls)
    for n in range(len(data) + 1):
        try:
            if serialization.deserialize_message(data[:n], cls) == original:
                return n
        except Exception:
            pass
    return len(data)


def _same_bytes_where_read(ours: bytes, theirs: bytes, cls) -> None:
    """Ours is rclpy's serialization: no longer than the message needs, and the same
    in every byte rclpy reads (padding may differ: it is undefined)."""
    assert len(ours) == _needed_length(theirs, cls)
    ignored = set(_ignored_bytes(theirs, cls))
    # rclpy's buffer may run past the message (see _needed_length): compare ours' bytes.
    assert [i for i, (a, b) in enumerate(zip(ours, theirs[:len(ours)], strict=True))
            if a != b and i not in ignored] == []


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
    _same_bytes_where_read(ours, theirs, cls)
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
    _same_bytes_where_read(ours, theirs, JointState)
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
    # No positions, their count ending 4 bytes past an 8-byte boundary: an empty
    # sequence has no elements to align, so the buffer may end right after it.
    (cdr.joint_state(123, (), (), "abcd"), cdr.read_joint_state),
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


def test_a_buffer_that_ends_inside_a_field_says_where():
    data = cdr.stamped3(0, "plate", 1.0, 2.0)
    with pytest.raises(cdr.CdrError, match=r"^30 bytes end inside a field at byte 28$"):
        cdr.read_stamped3(data[:30])
    with pytest.raises(cdr.CdrError, match=r"^4 bytes end inside a field at byte 4$"):
        cdr.read_stamped3(data[:4])
    # Cut right after the frame: the string is whole, the doubles are missing.
    with pytest.raises(cdr.CdrError, match=r"^22 bytes end inside a field at byte 28$"):
        cdr.read_stamped3(data[:22])


@pytest.mark.parametrize("frame, names, positions", [
    ("abcd", (), ()),          # an empty sequence after a 4-but-not-8 boundary: no padding
    ("a", ("x",), ()),         # … and after an odd one
    ("abcd", ("x", "yz"), (0.5,)),
])
def test_joint_state_bytes_are_rclpys_at_every_alignment(frame, names, positions):
    theirs = serialization.serialize_message(_joint_state(7, frame, names, positions))
    _same_bytes_where_read(cdr.joint_state(7, names, positions, frame), theirs, JointState)


def test_a_point_without_z_lies_in_the_plate():
    assert cdr.read_stamped3(cdr.stamped3(1, "plate", 0.1, 0.2)).z == 0.0


@pytest.mark.parametrize("data, reason", [
    (b"\x01\x01\x00\x00" + bytes(48),          # not an encapsulation kind
     r"^not a CDR buffer \(encapsulation b'\\x01\\x01\\x00\\x00'\)$"),
    (b"\x00\x02\x00\x00" + bytes(48),          # PL_CDR: not what these topics carry
     r"^not a CDR buffer \(encapsulation b'\\x00\\x02\\x00\\x00'\)$"),
    (cdr.stamped3(0, "plate", 0, 0)[:12] + struct.pack("<I", 0) + bytes(40),  # length 0
     r"^bad string of length 0 at byte 12$"),
    (cdr.stamped3(0, "plate", 0, 0)[:12] + struct.pack("<I", 2**31) + bytes(40),
     r"^bad string of length 2147483648 at byte 12$"),
    (cdr.stamped3(0, "plate", 0, 0)[:21] + b"X" + bytes(32),  # string without its NUL
     r"^bad string of length 6 at byte 12$"),
    (cdr.stamped3(0, "\xff", 0, 0)[:16] + b"\xff\xfe\x00" + bytes(40),  # not UTF-8
     r"^string at byte 16 is not UTF-8$"),
])
def test_malformed_buffers_are_cdr_errors_that_say_why(data, reason):
    # inspect and play print this reason with the topic and time of the message.
    with pytest.raises(cdr.CdrError, match=reason):
        cdr.read_stamped3(data)


@pytest.mark.parametrize("head", [b"\x01\x01\x00\x00", b"\x00\x02\x00\x00", b"\x00\x01"])
def test_a_clock_is_refused_with_its_length_and_encapsulation(head):
    data = head + bytes(12 - len(head)) if len(head) == 4 else head
    with pytest.raises(cdr.CdrError, match=rf"^not a Clock or a stamped message "
                                           rf"\({len(data)} bytes, encapsulation "):
        cdr.read_clock(data)
    with pytest.raises(cdr.CdrError) as error:
        cdr.read_clock(data + bytes(4))
    assert repr(bytes(data[:4])) in str(error.value) or len(data) < 12


def test_option_bytes_are_not_read():
    """The two bytes after the representation are options: any value is a buffer."""
    data = bytearray(cdr.stamped3(5, "plate", 1.0, 2.0))
    data[2:4] = b"\x03\x07"
    assert cdr.read_clock(bytes(data)) == 5
    assert cdr.read_stamped3(bytes(data)) == cdr.Stamped3(5, "plate", 1.0, 2.0, 0.0)


def test_a_sequence_longer_than_what_is_left_is_refused_by_its_count():
    data = bytearray(cdr.joint_state(0, ("a", "b"), ()))
    # Six names of at least 5 bytes each: more than the 28 bytes after the count.
    struct.pack_into("<I", data, 20, 6)
    with pytest.raises(cdr.CdrError, match=rf"^sequence of 6 does not fit in {len(data)} bytes$"):
        cdr.read_joint_state(bytes(data))


def test_many_empty_names_fit_at_five_bytes_each():
    names = ("",) * 20
    fields = cdr.read_joint_state(cdr.joint_state(0, names, ()))
    assert fields.names == names and fields.positions == ()


def test_a_huge_sequence_count_is_refused_before_allocating():
    data = bytearray(cdr.joint_state(0, ("servo_x",), (0.5,)))
    struct.pack_into("<I", data, 20, 2**30)  # the names count, after the frame "" and padding
    with pytest.raises(cdr.CdrError, match="does not fit"):
        cdr.read_joint_state(bytes(data))
