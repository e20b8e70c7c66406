"""Serial protocol between the host and the Arduino bridge (docs/protocol.md).

Pure Python, no ROS: the driver node, the device emulator, the calibration tool and
the tests all use this one module, and the firmware implements the same spec.

On the wire every frame is ``COBS(body) 0x00`` with

    body = version u8 | type u8 | seq u16 | payload | crc u16

little-endian, CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no
final XOR) over everything before the CRC.  ``Deframer`` turns an arbitrary byte
stream back into frames; whatever it cannot use (garbage, a partial or overlong
frame, a bad CRC, a foreign protocol version, an unknown type, a wrong length) is
counted in ``Deframer.stats`` and dropped, never raised.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, fields
from typing import ClassVar

PROTOCOL_VERSION = 1
DELIMITER = 0x00
HEADER = struct.Struct("<BBH")  # version, type, seq
CRC = struct.Struct("<H")
SEQ_MODULO = 1 << 16
# The longest body is a status frame (4 + 26 + 2 bytes); COBS adds one byte per 254.
# Anything longer without a delimiter is a lost delimiter or garbage.
MAX_BODY = 64
MAX_ENCODED = MAX_BODY + MAX_BODY // 254 + 1


# ------------------------------------------------------------------ CRC and COBS


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE; check value of b"123456789" is 0x29B1."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[(crc >> 8) ^ b]
    return crc


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: the result contains no 0x00 byte.

    A run of 254 non-zero bytes that ends the data closes with its 0xFF block and
    no empty block after it, as in Cheshire & Baker's reference encoder.
    """
    out = bytearray()
    block = bytearray()
    last = len(data) - 1
    open_block = True
    for i, b in enumerate(data):
        if b == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
            continue
        block.append(b)
        if len(block) == 254:
            out.append(255)
            out += block
            block.clear()
            open_block = i < last
    if open_block:
        out.append(len(block) + 1)
        out += block
    return bytes(out)


class DecodeError(ValueError):
    """A frame that cannot be used; ``kind`` names the Deframer counter it goes to."""

    def __init__(self, kind: str, message: str, version: int | None = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.version = version


def cobs_decode(data: bytes) -> bytes:
    """Inverse of ``cobs_encode``; DecodeError("framing") on a malformed block."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise DecodeError("framing", "0x00 inside a COBS frame")
        end = i + code
        if end > n:
            raise DecodeError("framing", f"COBS block runs past the frame end ({end} > {n})")
        block = data[i + 1:end]
        if 0 in block:
            raise DecodeError("framing", "0x00 inside a COBS frame")
        out += block
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


# ---------------------------------------------------------------------- messages


@dataclass(frozen=True)
class Message:
    """Base of the frame payloads: a fixed little-endian layout per type."""

    TYPE: ClassVar[int]
    LAYOUT: ClassVar[struct.Struct]

    def pack(self) -> bytes:
        try:
            return self.LAYOUT.pack(*(getattr(self, f.name) for f in fields(self)))
        except struct.error as exc:
            raise ValueError(f"{type(self).__name__}: a field does not fit its wire type "
                             f"({exc}): {self}") from None

    @classmethod
    def unpack(cls, payload: bytes) -> Message:
        return cls(*cls.LAYOUT.unpack(payload))


# Status flag bits.
FLAG_BOOT = 0x01          # first status after a reset: this is the hello
FLAG_WATCHDOG = 0x02      # no valid servo command within the watchdog timeout: plate levelled
FLAG_CONFIGURED = 0x04    # a config frame has been accepted since boot


@dataclass(frozen=True)
class Status(Message):
    """Device → host, on boot (``FLAG_BOOT`` set: the hello) and then every second."""

    TYPE: ClassVar[int] = 0x01
    LAYOUT: ClassVar[struct.Struct] = struct.Struct("<BBBBIIH7H")  # docs/protocol.md
    firmware_major: int      # the firmware's version, major.minor
    firmware_minor: int
    flags: int               # FLAG_BOOT | FLAG_WATCHDOG | FLAG_CONFIGURED
    reserved: int
    uptime_ms: int
    sample_period_us: int
    config_seq: int          # seq of the last accepted config frame (0 before any)
    crc_errors: int          # the device's own receive counters (wrap at 2^16)
    framing_errors: int
    unknown_frames: int      # unknown type, wrong length or foreign version
    rejected_frames: int     # well-formed but out of range (a config the device refuses)
    watchdog_trips: int
    commands: int            # valid servo commands received
    tx_dropped: int          # samples not sent because the UART buffer was full

    @property
    def boot(self) -> bool:
        return bool(self.flags & FLAG_BOOT)

    @property
    def watchdog_tripped(self) -> bool:
        return bool(self.flags & FLAG_WATCHDOG)


@dataclass(frozen=True)
class Sample(Message):
    """Device → host, once per sample period: raw 4-wire screen counts and the servos."""

    TYPE: ClassVar[int] = 0x02
    LAYOUT: ClassVar[struct.Struct] = struct.Struct("<I7H")
    t_us: int                # device clock at the Y read (µs since boot, wraps at 2^32)
    x_counts: int            # read sample_x_to_y before the Y read
    y_counts: int
    z1_counts: int           # pressure: ADC_MAX − (z2 − z1), larger = firmer
    z2_counts: int
    pulse_x_us: int          # pulse widths in force at t_us (after limits, slew, watchdog)
    pulse_y_us: int
    command_seq: int         # seq of the last servo command applied


@dataclass(frozen=True)
class ServoCommand(Message):
    """Host → device: the two servo pulse widths."""

    TYPE: ClassVar[int] = 0x03
    LAYOUT: ClassVar[struct.Struct] = struct.Struct("<HH")
    pulse_x_us: int
    pulse_y_us: int


@dataclass(frozen=True)
class Config(Message):
    """Host → device: sampling, watchdog and the limits the firmware enforces."""

    TYPE: ClassVar[int] = 0x04
    LAYOUT: ClassVar[struct.Struct] = struct.Struct("<IBBH6HI")
    sample_period_us: int
    oversampling: int        # ADC reads per axis, the median kept (1..16)
    reserved: int
    watchdog_timeout_ms: int
    pulse_min_x_us: int
    pulse_min_y_us: int
    pulse_max_x_us: int
    pulse_max_y_us: int
    level_pulse_x_us: int    # what the watchdog drives: the plate level
    level_pulse_y_us: int
    slew_us_per_s: int       # largest pulse change per second

    def problems(self) -> list[str]:
        """Why the firmware would refuse this config (empty if it accepts it)."""
        out = []
        if not 2_000 <= self.sample_period_us <= 1_000_000:
            out.append("sample_period_us outside 2000..1000000")
        if not 1 <= self.oversampling <= 16:
            out.append("oversampling outside 1..16")
        if not 10 <= self.watchdog_timeout_ms <= 10_000:
            out.append("watchdog_timeout_ms outside 10..10000")
        for axis in "xy":
            lo, hi = getattr(self, f"pulse_min_{axis}_us"), getattr(self, f"pulse_max_{axis}_us")
            level = getattr(self, f"level_pulse_{axis}_us")
            if not 500 <= lo <= level <= hi <= 2500:
                out.append(f"{axis}: need 500 <= pulse_min <= level_pulse <= pulse_max <= 2500")
        if self.slew_us_per_s < 1:
            out.append("slew_us_per_s must be >= 1")
        return out


MESSAGES: dict[int, type[Message]] = {m.TYPE: m for m in (Status, Sample, ServoCommand, Config)}


@dataclass(frozen=True)
class Frame:
    seq: int
    message: Message


# ------------------------------------------------------------- encode / decode


def frame_body(message: Message, seq: int, version: int = PROTOCOL_VERSION) -> bytes:
    """The unstuffed body: header, payload and CRC."""
    head = HEADER.pack(version, message.TYPE, seq % SEQ_MODULO) + message.pack()
    return head + CRC.pack(crc16_ccitt_false(head))


def encode(message: Message, seq: int, version: int = PROTOCOL_VERSION) -> bytes:
    """One frame as it goes on the wire, delimiter included."""
    return cobs_encode(frame_body(message, seq, version)) + b"\x00"


def decode(encoded: bytes) -> Frame:
    """One frame from its COBS bytes (without the delimiter); DecodeError if unusable."""
    if len(encoded) > MAX_ENCODED:
        raise DecodeError("overruns", f"{len(encoded)} bytes without a delimiter")
    body = cobs_decode(encoded)
    if len(body) < HEADER.size + CRC.size:
        raise DecodeError("framing", f"frame of {len(body)} bytes is shorter than a header")
    (crc,) = CRC.unpack_from(body, len(body) - CRC.size)
    if crc != crc16_ccitt_false(body[:-CRC.size]):
        raise DecodeError("crc_errors", "CRC mismatch")
    version, kind, seq = HEADER.unpack_from(body)
    if version != PROTOCOL_VERSION:
        raise DecodeError("version_mismatches", f"protocol version {version}, expected "
                          f"{PROTOCOL_VERSION}", version=version)
    cls = MESSAGES.get(kind)
    if cls is None:
        raise DecodeError("unknown_types", f"unknown frame type 0x{kind:02x}")
    payload = body[HEADER.size:-CRC.size]
    if len(payload) != cls.LAYOUT.size:
        raise DecodeError("bad_lengths", f"{cls.__name__} payload of {len(payload)} bytes, "
                          f"expected {cls.LAYOUT.size}")
    return Frame(seq, cls.unpack(payload))


@dataclass
class DeframerStats:
    """What the deframer dropped, by reason, and what it delivered."""

    frames: int = 0
    framing: int = 0            # malformed COBS or too short
    overruns: int = 0           # no delimiter within MAX_ENCODED bytes (lost delimiter)
    crc_errors: int = 0
    version_mismatches: int = 0
    unknown_types: int = 0
    bad_lengths: int = 0
    last_foreign_version: int | None = None

    @property
    def dropped(self) -> int:
        return (self.framing + self.overruns + self.crc_errors + self.version_mismatches
                + self.unknown_types + self.bad_lengths)


class Deframer:
    """Stream of bytes in, decoded frames out; never raises on bad input."""

    def __init__(self) -> None:
        self.stats = DeframerStats()
        self._buf = bytearray()
        self._overrun = False  # inside an overlong run: skip to the next delimiter

    def feed(self, data: bytes) -> list[Frame]:
        frames = []
        start = 0
        while True:
            end = data.find(b"\x00", start)
            if end < 0:
                self._append(data[start:])
                return frames
            self._append(data[start:end])
            chunk, overrun = bytes(self._buf), self._overrun
            self._buf.clear()
            self._overrun = False
            start = end + 1
            if overrun or not chunk:
                continue  # an overrun was already counted; empty chunks are resync padding
            try:
                frames.append(decode(chunk))
            except DecodeError as exc:
                setattr(self.stats, exc.kind, getattr(self.stats, exc.kind) + 1)
                if exc.version is not None:
                    self.stats.last_foreign_version = exc.version
                continue
            self.stats.frames += 1

    def discard_partial(self) -> None:
        """Forget a half-received frame (the link was reopened); counters stay."""
        self._buf.clear()
        self._overrun = False

    def _append(self, data: bytes) -> None:
        if self._overrun or not data:
            return
        self._buf += data
        if len(self._buf) > MAX_ENCODED:
            self.stats.overruns += 1
            self._buf.clear()
            self._overrun = True


class SequenceTracker:
    """Counts frames missing from a stream of 16-bit sequence numbers."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.gaps = 0       # frames missing
        self.repeats = 0    # the same or an older seq again

    def update(self, seq: int) -> int:
        """Frames missed before ``seq`` (0 normally)."""
        missed = 0
        if self.last is not None:
            delta = (seq - self.last) % SEQ_MODULO
            if delta == 0 or delta >= SEQ_MODULO // 2:
                self.repeats += 1
            else:
                missed = delta - 1
                self.gaps += missed
        self.last = seq
        return missed

    def restart(self) -> None:
        """The peer rebooted (its hello): its numbering starts again."""
        self.last = None


def pressure_counts(z1_counts: int, z2_counts: int, adc_max: int = 1023) -> int:
    """Touch pressure from the two 4-wire Z reads; larger = firmer, 0 = no touch."""
    return adc_max - (z2_counts - z1_counts)
