"""The serial codec: the shared test vectors, and properties over arbitrary input."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate_driver import protocol as p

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


def test_sequence_tracker_counts_gaps_across_the_wrap_and_restarts():
    t = p.SequenceTracker()
    for seq in (65533, 65534, 65535, 0, 3):
        t.update(seq)
    assert t.gaps == 2 and t.repeats == 0
    t.update(3)
    assert t.repeats == 1
    t.restart()
    assert t.update(100) == 0 and t.gaps == 2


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
