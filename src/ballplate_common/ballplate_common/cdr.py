"""CDR of the per-step messages, written and read by layout (pure Python).

The lockstep loop moves five small messages per sample (``/clock``,
``ball/position``, ``reference``, ``reference/accel``, ``servo/command``).  Building
an rclpy message object for each, and having rclpy convert it to and from CDR, is
most of the per-message cost; these functions write the serialized bytes directly
(``Publisher.publish(bytes)``) and read the fields out of a raw subscription's bytes.

The layout is plain XCDR1 as ROS 2 uses it: a 4-byte encapsulation header (0x00
0x01 = little-endian, 0x00 0x00 = big-endian, then two option bytes), then the
fields in order, each aligned to its own size counted from the end of that header;
a string is a uint32 length including its NUL, then the bytes and the NUL; a
sequence is a uint32 count, then its elements.

Reading goes by offsets computed from the lengths in the data, never by comparing
with template bytes: padding and option bytes are undefined (Fast DDS leaves
whatever its buffer held there).  Anything that does not fit raises
:class:`CdrError` with the reason.
"""

from __future__ import annotations

import functools
import struct
from typing import NamedTuple

import numpy as np

_ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_BODY = 4  # alignment counts from here
_NS_PER_S = 1_000_000_000
_CLOCK = struct.Struct("<4siI")


class CdrError(ValueError):
    """The bytes are not the message asked for."""


class Stamped3(NamedTuple):
    """A PointStamped or Vector3Stamped: the header and the three components."""

    stamp_ns: int
    frame_id: str
    x: float
    y: float
    z: float


class JointStateFields(NamedTuple):
    stamp_ns: int
    frame_id: str
    names: tuple[str, ...]
    positions: tuple[float, ...]


def _pad(offset: int, size: int) -> int:
    """Padding bytes before a field of ``size`` bytes at ``offset``."""
    return -(offset - _BODY) % size


def _split_stamp(stamp_ns: int) -> tuple[int, int]:
    # builtin_interfaces/Time: int32 sec, uint32 nanosec in [0, 1e9), also for t < 0.
    return divmod(int(stamp_ns), _NS_PER_S)


class _Layout:
    """One ``struct.Struct`` for a message whose strings and sequence lengths are
    fixed: only the stamp and one run of doubles change from message to message.

    The per-step messages keep their frame and joint names, so the layout is worked
    out once (cached by its fixed parts) and a message is one ``pack`` call: half the
    time or less of writing it field by field (a JointState 2.8 µs against 6.5 µs,
    ``timeit`` on the benchmark machine of docs/benchmarks.md).
    """

    def __init__(self) -> None:
        self._format = ["<4siI"]  # encapsulation, builtin_interfaces/Time
        self._offset = _BODY + 8
        self.before: list = []  # the fixed values before the doubles
        self.after: list = []  # and after them
        self._values = self.before

    def _put(self, code: str, size: int, align: int, *values) -> None:
        pad = _pad(self._offset, align)
        self._format.append(f"{pad}x{code}")
        self._offset += pad + size
        self._values.extend(values)

    def uint32(self, value: int) -> _Layout:
        self._put("I", 4, 4, value)
        return self

    def string(self, text: str) -> _Layout:
        data = text.encode()
        self.uint32(len(data) + 1)
        # (``s`` pads with the NUL; strings align to nothing of their own.)
        self._put(f"{len(data) + 1}s", len(data) + 1, 1, data)
        return self

    def doubles(self, count: int) -> _Layout:
        self._put(f"{count}d", 8 * count, 8 if count else 1)
        self._values = self.after
        return self

    def done(self) -> tuple[struct.Struct, tuple, tuple]:
        return struct.Struct("".join(self._format)), tuple(self.before), tuple(self.after)


@functools.lru_cache(maxsize=64)
def _stamped3_layout(frame_id: str) -> tuple[struct.Struct, tuple, tuple]:
    return _Layout().string(frame_id).doubles(3).done()


@functools.lru_cache(maxsize=64)
def _joint_state_layout(frame_id: str, names: tuple[str, ...],
                        count: int) -> tuple[struct.Struct, tuple, tuple]:
    layout = _Layout().string(frame_id).uint32(len(names))
    for name in names:
        layout.string(name)
    # positions, then velocity and effort: empty sequences.
    return layout.uint32(count).doubles(count).uint32(0).uint32(0).done()


# ------------------------------------------------------------------- writing


def clock(stamp_ns: int) -> bytes:
    """rosgraph_msgs/msg/Clock."""
    return _CLOCK.pack(_ENCAPSULATION_LE, *_split_stamp(stamp_ns))


def stamped3(stamp_ns: int, frame_id: str, x: float, y: float, z: float = 0.0) -> bytes:
    """geometry_msgs/msg/PointStamped or Vector3Stamped (the same layout)."""
    layout, before, _ = _stamped3_layout(frame_id)
    sec, nanosec = _split_stamp(stamp_ns)
    return layout.pack(_ENCAPSULATION_LE, sec, nanosec, *before, x, y, z)


def joint_state(stamp_ns: int, names, positions, frame_id: str = "") -> bytes:
    """sensor_msgs/msg/JointState with names and positions; no velocity or effort."""
    layout, before, after = _joint_state_layout(frame_id, tuple(names), len(positions))
    sec, nanosec = _split_stamp(stamp_ns)
    return layout.pack(_ENCAPSULATION_LE, sec, nanosec, *before, *positions, *after)


# ------------------------------------------------------------------- reading


class _Reader:
    """Walks a CDR buffer field by field, aligning as the writer did."""

    __slots__ = ("data", "endian", "offset")

    def __init__(self, data: bytes) -> None:
        if len(data) < _BODY or data[0] != 0 or data[1] not in (0, 1):
            raise CdrError(f"not a CDR buffer (encapsulation {bytes(data[:4])!r})")
        self.data = data
        self.offset = _BODY
        self.endian = "<" if data[1] == 1 else ">"

    def take(self, fmt: str, size: int, count: int = 1) -> tuple:
        """``count`` items of struct format ``fmt``, each ``size`` bytes, aligned."""
        start = self.offset + (_pad(self.offset, size) if count else 0)
        end = start + size * count
        if end > len(self.data):
            raise CdrError(f"{len(self.data)} bytes end inside a field at byte {start}")
        self.offset = end
        return struct.unpack_from(f"{self.endian}{count}{fmt}", self.data, start)

    def string(self) -> str:
        (length,) = self.take("I", 4)
        start, end = self.offset, self.offset + length
        if length == 0 or end > len(self.data) or self.data[end - 1] != 0:
            raise CdrError(f"bad string of length {length} at byte {start - 4}")
        self.offset = end
        try:
            return bytes(self.data[start:end - 1]).decode()
        except UnicodeDecodeError as exc:
            raise CdrError(f"string at byte {start} is not UTF-8") from exc

    def header(self) -> tuple[int, str]:
        sec, nanosec = self.take("i", 4, 1) + self.take("I", 4, 1)
        return sec * _NS_PER_S + nanosec, self.string()

    def sequence_count(self, element_size: int) -> int:
        (count,) = self.take("I", 4)
        if count * element_size > len(self.data) - self.offset:
            raise CdrError(f"sequence of {count} does not fit in {len(self.data)} bytes")
        return count


def read_clock(data: bytes) -> int:
    """rosgraph_msgs/msg/Clock → its time (ns)."""
    # The two fields sit right after the encapsulation, aligned; no reader object:
    # the recorder and the player call this for every stamped message.
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        raise CdrError(f"not a Clock or a stamped message ({len(data)} bytes, "
                       f"encapsulation {bytes(data[:4])!r})")
    sec, nanosec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, _BODY)
    return sec * _NS_PER_S + nanosec


def read_stamp(data: bytes) -> int:
    """header.stamp (ns) of a message whose first field is a std_msgs/Header; also
    a Clock's time, which sits at the same place."""
    return read_clock(data)


def read_stamp_or_none(data: bytes) -> int | None:
    """:func:`read_stamp`, or None for bytes that are not a stamped CDR message."""
    try:
        return read_clock(data)
    except CdrError:
        return None


def read_stamps(data: bytes, lengths) -> tuple[np.ndarray, np.ndarray]:
    """:func:`read_stamp` of messages whose bytes lie back to back in ``data``
    (``lengths`` each), all at once: (stamps, found). Little-endian CDR is read here,
    the encoding every ROS 2 middleware writes; for anything else ``found`` is False
    and :func:`read_stamp_or_none` decides, one message at a time."""
    lengths = np.asarray(lengths, np.int64)
    starts = np.cumsum(lengths) - lengths
    raw = np.frombuffer(data, np.uint8)
    found = lengths >= 12
    found[found] = (raw[starts[found]] == 0) & (raw[starts[found] + 1] == 1)
    stamps = np.zeros(len(lengths), np.int64)
    if found.any():
        fields = raw[starts[found, None] + np.arange(4, 12)]  # sec: int32, nanosec: uint32
        sec = fields[:, :4].copy().view("<i4").ravel().astype(np.int64)
        nanosec = fields[:, 4:].copy().view("<u4").ravel().astype(np.int64)
        stamps[found] = sec * _NS_PER_S + nanosec
    return stamps, found


def read_stamped3(data: bytes) -> Stamped3:
    """geometry_msgs/msg/PointStamped or Vector3Stamped → its fields."""
    r = _Reader(data)
    stamp_ns, frame_id = r.header()
    return Stamped3(stamp_ns, frame_id, *r.take("d", 8, 3))


def read_joint_state(data: bytes) -> JointStateFields:
    """sensor_msgs/msg/JointState → header, names and positions (velocity and
    effort are not read)."""
    r = _Reader(data)
    stamp_ns, frame_id = r.header()
    names = tuple(r.string() for _ in range(r.sequence_count(5)))
    positions = r.take("d", 8, r.sequence_count(8))
    return JointStateFields(stamp_ns, frame_id, names, positions)
