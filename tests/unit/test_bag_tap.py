"""The recording tap over a real named pipe: what goes in comes out, the writer never
blocks, and whatever it cannot send is counted, never silently lost."""

from __future__ import annotations

import os
import signal
import struct

import pytest

from ballplate_bag.bag_schema import Qos
from ballplate_bag.bag_tap import TapError, TapReader, TapWriter


@pytest.fixture
def alarm():
    """A writer that blocks would hang the suite: fail after 60 s instead."""
    def fired(*_):
        raise AssertionError("the tap blocked")

    old = signal.signal(signal.SIGALRM, fired)
    signal.alarm(60)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def read_all(reader: TapReader, until) -> list[tuple]:
    frames: list[tuple] = []
    while not until(frames):
        frames += reader.read()
    return frames


def close_while_reading(writer: TapWriter, reader: TapReader) -> tuple[bool, list[tuple]]:
    """``writer.close()`` with the reader draining the pipe meanwhile, as ``record`` does."""
    import threading

    frames: list[tuple] = []
    t = threading.Thread(target=lambda: frames.extend(read_all(reader, lambda _f: reader.closed)))
    t.start()
    complete = writer.close()
    t.join()
    return complete, frames


def messages(frames):
    """(index, log time, bytes) of every message in the batches, in order."""
    out = []
    for f in frames:
        if f[0] == "batch":
            _kind, indices, stamps, lengths, data = f
            assert len(indices) == len(stamps) == len(lengths) and sum(lengths) == len(data)
            pos = 0
            for index, stamp, length in zip(indices, stamps, lengths, strict=True):
                out.append((index, stamp, data[pos:pos + length]))
                pos += length
    return out


def test_what_is_tapped_arrives_in_order_byte_identical(tmp_path, alarm):
    pipe = tmp_path / "tap"
    reader = TapReader(pipe)
    assert reader.created and not reader.connected
    assert reader.read() == []  # no writer yet: not connected, not closed
    assert not reader.closed
    writer = TapWriter(pipe, ["/a", "/b"])
    qos = Qos(depth=7, reliability="best_effort")
    ia = writer.declare("/a", "geometry_msgs/msg/PointStamped", [qos])
    ib = writer.declare("/b", "rosgraph_msgs/msg/Clock", [Qos()])
    # Larger than the pipe, and small ones around it.
    sent = [(ia, b"\x00\x01" * 10), (ib, os.urandom(3 << 20)), (ia, b""), (ib, b"x")]
    frames = []
    for k, (index, data) in enumerate(sent):
        writer.message(index, data, 1_000 + k)
        frames += reader.read()
    complete, rest = close_while_reading(writer, reader)
    assert complete
    frames += rest
    assert frames[0] == ("hello", ["/a", "/b"])
    topics = [f[1] for f in frames if f[0] == "topic"]
    assert [(t.index, t.name, t.type) for t in topics] == [
        (ia, "/a", "geometry_msgs/msg/PointStamped"), (ib, "/b", "rosgraph_msgs/msg/Clock")]
    assert topics[0].offered_qos == [qos]
    assert messages(frames) == [(i, 1_000 + k, d) for k, (i, d) in enumerate(sent)]
    assert writer.dropped == 0
    reader.close()
    assert not pipe.exists()  # the reader made it, the reader removes it


def test_a_writer_without_a_reader_is_a_clear_error(tmp_path):
    with pytest.raises(TapError, match="no such pipe"):
        TapWriter(tmp_path / "missing", ["/a"])
    os.mkfifo(tmp_path / "fifo")
    with pytest.raises(TapError, match="no recorder has this pipe open"):
        TapWriter(tmp_path / "fifo", ["/a"])
    (tmp_path / "file").write_text("")
    with pytest.raises(TapError, match="is not a named pipe"):
        TapReader(tmp_path / "file")


def test_a_reader_that_falls_behind_costs_drops_that_are_counted_not_a_wait(tmp_path, alarm):
    pipe = tmp_path / "tap"
    reader = TapReader(pipe)
    writer = TapWriter(pipe, ["/a"], max_pending_bytes=256 * 1024)
    index = writer.declare("/a", "std_msgs/msg/String", [Qos()])
    payload = b"p" * 1000
    total = 20_000  # 20 MB: far more than the pipe and the pending buffer hold
    for k in range(total):
        writer.message(index, payload, k)  # nobody reads meanwhile; must not block
    assert 0 < writer.dropped < total
    complete, frames = close_while_reading(writer, reader)
    assert complete
    got = messages(frames)
    dropped = sum(f[2] for f in frames if f[0] == "dropped")
    assert dropped == writer.dropped  # the reader is told of every drop
    assert len(got) + dropped == total
    stamps = [t for _i, t, _d in got]
    assert stamps == sorted(stamps) and stamps[0] == 0  # the oldest are kept
    assert all(d == payload for _i, _t, d in got)


def test_the_writer_carries_on_when_the_reader_goes_away(tmp_path, alarm):
    pipe = tmp_path / "tap"
    reader = TapReader(pipe)
    writer = TapWriter(pipe, ["/a"])
    index = writer.declare("/a", "std_msgs/msg/String", [Qos()])
    reader.close()
    for k in range(1000):
        writer.message(index, b"z" * 100, k)
    writer.flush()
    assert writer.broken
    assert not writer.close()  # it says that not everything arrived


def test_a_garbled_stream_names_the_pipe(tmp_path, alarm):
    pipe = tmp_path / "tap"
    reader = TapReader(pipe)
    fd = os.open(pipe, os.O_WRONLY | os.O_NONBLOCK)
    os.write(fd, b"\x09\x02\x00\x00\x00{}")  # an unknown kind before any HELLO
    os.close(fd)
    with pytest.raises(TapError, match=f"{pipe}: unexpected frame of kind 9"):
        read_all(reader, lambda f: False)
    reader.close()


@pytest.mark.parametrize("body, complaint", [
    (b"\x01", "a batch frame of 1 bytes"),
    # Two messages announced, the columns of one.
    (struct.pack("=I", 2) + struct.pack("=H", 0) + struct.pack("=q", 5)
     + struct.pack("=I", 0), "too short for the 2 messages"),
    # One message of 4 bytes announced, 3 there.
    (struct.pack("=IHqI", 1, 0, 5, 4) + b"abc", "does not hold the 1 messages"),
])
def test_a_garbled_batch_names_the_pipe_and_what_is_wrong(tmp_path, alarm, body, complaint):
    from ballplate_bag.bag_tap import BATCH

    pipe = tmp_path / "tap"
    reader = TapReader(pipe)
    fd = os.open(pipe, os.O_WRONLY | os.O_NONBLOCK)
    os.write(fd, struct.pack("<BI", BATCH, len(body)) + body)
    os.close(fd)
    with pytest.raises(TapError, match=f"{pipe}: .*{complaint}"):
        read_all(reader, lambda f: False)
    reader.close()


def test_a_batch_goes_out_when_it_is_full_or_a_period_old_and_not_before(tmp_path, alarm):
    import time

    pipe = tmp_path / "tap"
    reader = TapReader(pipe)
    writer = TapWriter(pipe, ["/a"], flush_bytes=1000, flush_s=0.05)
    index = writer.declare("/a", "std_msgs/msg/String", [Qos()])
    assert [f[0] for f in reader.read()] == ["hello", "topic"]
    t = time.time_ns()
    writer.message(index, b"first", t)  # small, and no time since the last batch
    assert messages(reader.read()) == []
    writer.message(index, b"second", t + 60_000_000)  # 60 ms later by its log time
    assert messages(reader.read()) == [(index, t, b"first"), (index, t + 60_000_000, b"second")]
    writer.message(index, b"x" * 1000, time.time_ns())  # no time since, but full
    assert [d for _i, _t, d in messages(reader.read())] == [b"x" * 1000]
    complete, _ = close_while_reading(writer, reader)
    assert complete
    reader.close()
