"""The serial codec: the shared test vectors, and properties over arbitrary input."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate_common import protocol as p

ROOT = Path(__file__).resolve().parents[2]
VECTORS = json.loads((ROOT / "docs" / "protocol_vectors.json").read_text())


def crc_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE one bit at a time: independent of the codec's table."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


# ------------------------------------------------------------- shared vectors


@pytest.mark.parametrize("v", VECTORS["crc16_ccitt_false"])
def test_crc_vectors(v):
    data = v["ascii"].encode() if "ascii" in v else bytes.fromhex(v["hex"])
    assert p.crc16_ccitt_false(data) == int(v["crc_hex"], 16)


@pytest.mark.parametrize("v", VECTORS["cobs"])
def test_cobs_vectors(v):
    raw, enc = bytes.fromhex(v["raw_hex"]), bytes.fromhex(v["encoded_hex"])
    assert p.cobs_encode(raw) == enc
    assert p.cobs_decode(enc) == raw


@pytest.mark.parametrize("encoded, figure", [
    (b"\x00\x01", "0x00"),            # a zero code byte
    (b"\x03\x01\x00", "0x00"),        # a zero inside a block
    (b"\x05\x01", "5 > 2"),           # a block longer than what is left
])
def test_cobs_decode_refuses_malformed_blocks_as_framing_errors(encoded, figure):
    with pytest.raises(p.DecodeError) as caught:
        p.cobs_decode(encoded)
    assert caught.value.kind == "framing" and figure in str(caught.value), str(caught.value)


@pytest.mark.parametrize("v", VECTORS["frames"], ids=lambda v: v["name"])
def test_frame_vectors(v):
    cls = getattr(p, v["type"])
    message = cls(**v["fields"])
    assert p.frame_body(message, v["seq"]).hex() == v["body_hex"]
    assert p.encode(message, v["seq"]).hex() == v["wire_hex"]
    wire = bytes.fromhex(v["wire_hex"])
    assert p.Deframer().feed(wire) == [p.Frame(v["seq"], message)]


@pytest.mark.parametrize("v", VECTORS["streams"], ids=lambda v: v["name"])
def test_fault_streams_are_counted_and_dropped(v):
    d = p.Deframer()
    frames = d.feed(bytes.fromhex(v["stream_hex"]))
    assert len(frames) == v["frames"]
    counters = {k: val for k, val in dataclasses.asdict(d.stats).items() if val and k != "frames"}
    assert counters == v["counters"]


def _sealed(head: bytes) -> bytes:
    """A COBS chunk (no delimiter) whose CRC is right, whatever the head holds."""
    return p.cobs_encode(head + crc_bitwise(head).to_bytes(2, "little"))


def _flip_last_payload_byte(wire: bytes) -> bytes:
    body = bytearray(p.cobs_decode(wire[:-1]))
    body[-3] ^= 0x01
    return p.cobs_encode(bytes(body))


_SERVO = p.ServoCommand(1500, 1500)
REJECTED = [  # name, chunk without its delimiter, Deframer counter, figure the error names
    ("longer_than_max_encoded", bytes([0x01]) * 66, "overruns", "66 bytes"),
    ("shorter_than_a_header", _sealed(b"\x01"), "framing", "3 bytes"),
    ("bad_crc", _flip_last_payload_byte(p.encode(_SERVO, 1)), "crc_errors", "CRC"),
    ("version_2", p.encode(_SERVO, 1, version=2)[:-1], "version_mismatches", "version 2"),
    ("unknown_type", _sealed(p.HEADER.pack(1, 0x7F, 0) + b"\x01\x02"), "unknown_types", "0x7f"),
    ("no_payload", _sealed(p.HEADER.pack(1, p.ServoCommand.TYPE, 0)), "bad_lengths", "0 bytes"),
]


@pytest.mark.parametrize("chunk, kind, figure", [r[1:] for r in REJECTED],
                         ids=[r[0] for r in REJECTED])
def test_decode_rejects_an_unusable_frame_saying_why(chunk, kind, figure):
    with pytest.raises(p.DecodeError) as caught:
        p.decode(chunk)
    assert caught.value.kind == kind and figure in str(caught.value), str(caught.value)
    d = p.Deframer()
    assert d.feed(chunk + b"\x00") == []
    assert getattr(d.stats, kind) == 1 and d.stats.dropped == 1


def test_max_encoded_bytes_without_a_delimiter_are_a_frame_one_more_an_overrun():
    """docs/protocol.md: only *more than* 65 bytes without a delimiter are a lost delimiter."""
    longest = _sealed(p.HEADER.pack(1, p.Status.TYPE, 0) + bytes([0x01]) * 58)
    assert len(longest) == p.MAX_ENCODED == 65
    d = p.Deframer()
    d.feed(longest + b"\x00")            # read, then refused: no status is 58 bytes long
    assert d.stats.bad_lengths == 1 and d.stats.overruns == 0
    d.feed(bytes([0x01]) * 66 + b"\x00")
    assert d.stats.overruns == 1 and d.stats.dropped == 2
    d.feed(bytes([0x01]) * 100 + b"\x00")
    assert d.stats.overruns == 2 and d.stats.dropped == 3


def test_a_field_that_does_not_fit_its_wire_type_is_a_value_error_naming_the_message():
    with pytest.raises(ValueError) as caught:
        p.encode(p.ServoCommand(70_000, 1500), 1)
    assert str(caught.value).startswith("ServoCommand:")
    assert "pulse_x_us=70000" in str(caught.value)


def test_the_worked_examples_in_the_spec_are_the_vectors():
    """docs/protocol.md quotes frames in hex; each must be a vector, byte for byte."""
    spec = (ROOT / "docs" / "protocol.md").read_text()
    quoted = {m.replace(" ", "") for m in re.findall(r"wire: `([0-9a-f ]+)`", spec)}
    wires = {v["wire_hex"] for v in VECTORS["frames"]}
    assert quoted and quoted <= wires, quoted - wires


def test_pressure_is_zero_without_touch_and_grows_with_force():
    assert p.pressure_counts(0, 1023) == 0
    assert p.pressure_counts(216, 810) == 429
    assert p.pressure_counts(300, 700) > p.pressure_counts(216, 810)


def test_config_problems_name_the_field():
    ok = p.Config(20000, 4, 0, 200, 1000, 1000, 2000, 2000, 1500, 1500, 8000)
    assert ok.problems() == []
    bad = dataclasses.replace(ok, level_pulse_y_us=2100, sample_period_us=100)
    text = "; ".join(bad.problems())
    assert "sample_period_us" in text and "y:" in text and "x:" not in text


ACCEPTED_CONFIG = p.Config(20000, 4, 0, 200, 1000, 1000, 2000, 2000, 1500, 1500, 8000)


@pytest.mark.parametrize("changes", [
    {"sample_period_us": 2_000}, {"sample_period_us": 1_000_000},
    {"oversampling": 1}, {"oversampling": 16},
    {"watchdog_timeout_ms": 10}, {"watchdog_timeout_ms": 10_000},
    {"pulse_min_x_us": 500, "pulse_max_x_us": 2500},
    {"pulse_min_y_us": 1500, "pulse_max_y_us": 1500},  # min = level = max
    {"slew_us_per_s": 1},
], ids=repr)
def test_config_limits_of_the_spec_are_inclusive(changes):
    """docs/protocol.md §0x04: each end of an accepted range is itself accepted."""
    assert dataclasses.replace(ACCEPTED_CONFIG, **changes).problems() == []


@pytest.mark.parametrize("changes, field", [
    ({"sample_period_us": 1_999}, "sample_period_us"),
    ({"sample_period_us": 1_000_001}, "sample_period_us"),
    ({"oversampling": 0}, "oversampling"), ({"oversampling": 17}, "oversampling"),
    ({"watchdog_timeout_ms": 9}, "watchdog_timeout_ms"),
    ({"watchdog_timeout_ms": 10_001}, "watchdog_timeout_ms"),
    ({"pulse_min_x_us": 499}, "x:"), ({"pulse_max_x_us": 2501}, "x:"),
    ({"level_pulse_y_us": 999}, "y:"), ({"level_pulse_y_us": 2001}, "y:"),
    ({"slew_us_per_s": 0}, "slew_us_per_s"),
], ids=repr)
def test_config_one_past_a_limit_is_refused_naming_the_field(changes, field):
    problems = dataclasses.replace(ACCEPTED_CONFIG, **changes).problems()
    assert len(problems) == 1 and field in problems[0], problems


def test_sequence_tracker_counts_gaps_across_the_wrap_and_restarts():
    t = p.SequenceTracker()
    for seq in (65533, 65534, 65535, 0, 3):
        t.update(seq)
    assert t.gaps == 2 and t.repeats == 0
    t.update(3)
    assert t.repeats == 1
    t.restart()
    assert t.update(100) == 0 and t.gaps == 2


def test_sequence_tracker_counts_every_repeat_and_a_jump_back_as_a_repeat():
    t = p.SequenceTracker()
    for seq in (10, 10, 10, 5):
        t.update(seq)
    assert t.repeats == 3 and t.gaps == 0


@pytest.mark.parametrize("step, missed, repeats", [
    (30_000, 29_999, 0),   # far ahead but within half the range: frames lost
    (32_767, 32_766, 0),   # the longest forward gap
    (32_768, 0, 1),        # half the range: ambiguous, read as a stale frame
])
def test_sequence_tracker_reads_half_the_range_as_the_edge_between_gap_and_repeat(
        step, missed, repeats):
    t = p.SequenceTracker()
    t.update(65_000)
    assert t.update((65_000 + step) % 65_536) == missed
    assert t.gaps == missed and t.repeats == repeats


# ------------------------------------------------------------------ properties

u8 = st.integers(0, 0xFF)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFF_FFFF)
_WIDTH = {"B": u8, "H": u16, "I": u32}


def _message_strategy(cls):
    codes = re.findall(r"(\d*)([BHI])", cls.LAYOUT.format.lstrip("<"))
    widths = [c for n, c in codes for _ in range(int(n or 1))]
    return st.tuples(*(_WIDTH[c] for c in widths)).map(lambda args: cls(*args))


messages = st.one_of(*(_message_strategy(c) for c in p.MESSAGES.values()))


@given(messages, u16)
def test_encode_decode_round_trips(message, seq):
    wire = p.encode(message, seq)
    assert wire[-1] == 0 and 0 not in wire[:-1]
    assert p.decode(wire[:-1]) == p.Frame(seq, message)
    d = p.Deframer()
    assert d.feed(wire) == [p.Frame(seq, message)]
    assert d.stats.dropped == 0


def _valid_bodies(stream: bytes) -> set[bytes]:
    """Bodies of every delimited chunk whose CRC checks (independent bitwise CRC)."""
    out = set()
    for chunk in stream.split(b"\x00"):
        try:
            body = p.cobs_decode(chunk)
        except p.DecodeError:
            continue
        if len(body) >= 3 and crc_bitwise(body[:-2]) == int.from_bytes(body[-2:], "little"):
            out.add(body)
    return out


@settings(max_examples=300)
@given(st.lists(st.binary(max_size=80), max_size=12), st.lists(messages, max_size=3))
def test_arbitrary_bytes_never_crash_and_never_yield_a_bad_crc(chunks, planted):
    # Arbitrary bytes, with a few real frames mixed in so that frames do come out.
    parts = list(chunks)
    for i, m in enumerate(planted):
        parts.insert(min(2 * i, len(parts)), p.encode(m, i))
    stream = b"".join(parts)
    d = p.Deframer()
    frames = [f for part in parts for f in d.feed(part)]
    valid = _valid_bodies(stream)
    for f in frames:
        assert p.frame_body(f.message, f.seq) in valid
    assert d.stats.frames == len(frames)
    # Chunking never changes the outcome, nor what is counted.
    whole = p.Deframer()
    assert whole.feed(stream) == frames
    assert whole.stats == d.stats


@settings(max_examples=300)
@given(st.binary(max_size=300), messages, messages, u16)
def test_after_garbage_the_next_good_frame_comes_through(garbage, first, second, seq):
    d = p.Deframer()
    frames = d.feed(garbage + p.encode(first, seq) + p.encode(second, seq + 1))
    # The first frame may be swallowed by garbage that lacks a delimiter; never the second.
    assert frames[-1] == p.Frame((seq + 1) % 65536, second)
    if garbage.endswith(b"\x00") or not garbage:
        assert frames[-2:] == [p.Frame(seq, first), p.Frame((seq + 1) % 65536, second)]


def test_an_overlong_run_fed_in_pieces_is_one_overrun_and_skipped_to_the_delimiter():
    good = p.encode(p.ServoCommand(1500, 1500), 1)
    stream = bytes([0x05]) * 200 + b"\x00" + good
    d = p.Deframer()
    frames = [f for i in range(0, len(stream), 7) for f in d.feed(stream[i:i + 7])]
    assert frames == [p.Frame(1, p.ServoCommand(1500, 1500))]
    assert d.stats.overruns == 1 and d.stats.dropped == 1


def test_after_discard_partial_the_next_frame_comes_through_whole():
    """The link reopened mid-frame: the half frame before is forgotten, not glued on."""
    good = p.encode(p.ServoCommand(1500, 1500), 7)
    d = p.Deframer()
    d.feed(good[:5])                      # half a frame, then the port is reopened
    d.discard_partial()
    assert d.feed(good) == [p.Frame(7, p.ServoCommand(1500, 1500))]
    d.feed(bytes([0x05]) * 100)           # inside an overlong run when the port reopens
    d.discard_partial()
    assert d.feed(good) == [p.Frame(7, p.ServoCommand(1500, 1500))]
    assert d.stats.overruns == 1 and d.stats.dropped == 1   # counters stay
