"""The recording tap: messages a process publishes, handed to ``record`` over a FIFO.

A subscriber in another process costs the publishing thread Fast DDS's per-message
send (a shared-memory push and a futex wake of the reader, eight times a step in the
lockstep demo), and that thread is the lockstep loop.  ``compose --tap`` instead
appends each message it publishes on the tapped topics, the very CDR bytes it hands
to DDS, to a buffer, and writes the buffer to a named pipe in batches without ever
blocking; ``record --tap`` reads the pipe and writes those messages to the bag with
the rest.  The other processes still get every message over DDS.

Frames on the pipe: ``kind: u8, length: u32`` (little-endian), then ``length`` bytes.

- HELLO, first: JSON ``{"version": 2, "topics": [fully qualified names]}``: the
  recorder subscribes to none of these over DDS (their messages come from the tap).
- TOPIC: JSON ``{"index", "name", "type", "offered_qos": [Qos fields]}`` for each
  tapped publisher, before its first message.
- BATCH: the messages published since the previous batch, in columns: ``count: u32``,
  then ``count`` publisher indices (u16), ``count`` log times (i64, ns), ``count``
  lengths (u32), then the serialized messages one after the other.  The columns are in
  the machine's own byte order (both ends of a pipe are on one machine): the
  publishing side appends to arrays and packs nothing per message.  The log time is
  the system clock when the message was published.
- DROPPED: ``index: u16, count: u32``: messages the tap had to drop because the
  reader fell so far behind that the buffer reached ``max_pending_bytes``.

Pure Python, no ROS: ``compose`` and ``record`` are its two ends.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import stat
import struct
import time
from array import array
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ballplate_bag.bag_schema import Qos

VERSION = 2
HELLO, TOPIC, DROPPED, BATCH = 1, 2, 4, 5
_FRAME = struct.Struct("<BI")
_COUNT = struct.Struct("=I")
_DROPPED = struct.Struct("<HI")
# The BATCH columns' array types: publisher index, log time, length.
_INDEX, _STAMP, _LENGTH = "H", "q", "I"
assert array(_STAMP).itemsize == 8 and array(_LENGTH).itemsize == 4
# A batch goes to the pipe at this size or this long after the previous one,
# whichever comes first (checked when a message is published): one write
# system call for hundreds of messages, and the bag at most this far behind.
FLUSH_BYTES = 64 * 1024
FLUSH_S = 0.1
# What the publishing side keeps when the reader falls behind (minutes of the
# demo's traffic); beyond it, messages are dropped and counted, never waited for.
MAX_PENDING_BYTES = 64 * 1024 * 1024
PIPE_BYTES = 1 << 20  # asked of the kernel; it may grant less (pipe-max-size)


class TapError(Exception):
    """The tap cannot be opened or read as asked; the message names the path."""


def _set_pipe_size(fd: int) -> None:
    try:
        fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
    except OSError:
        pass  # the default 64 KiB only means smaller batches per wake of the reader


# ------------------------------------------------------------------ writing end


@dataclass
class _Tapped:
    dropped: int = 0     # since the last DROPPED frame
    total_dropped: int = 0


class TapWriter:
    """The publishing end; ``message`` never blocks and never raises."""

    def __init__(self, path: Path, topics: list[str], flush_bytes: int = FLUSH_BYTES,
                 flush_s: float = FLUSH_S, max_pending_bytes: int = MAX_PENDING_BYTES):
        self.path = Path(path)
        self.topics = list(topics)
        self.flush_bytes = flush_bytes
        self.max_pending_bytes = max_pending_bytes
        try:
            # Non-blocking: ENXIO at once when no recorder has the pipe open.
            self._fd = os.open(self.path, os.O_WRONLY | os.O_NONBLOCK)
        except FileNotFoundError:
            raise TapError(f"{self.path}: no such pipe (start `record --tap {self.path}` "
                           "first)") from None
        except OSError as exc:
            if exc.errno == errno.ENXIO:
                raise TapError(f"{self.path}: no recorder has this pipe open (start "
                               f"`record --tap {self.path}` first)") from None
            raise TapError(f"{self.path}: {exc.strerror}") from None
        if not stat.S_ISFIFO(os.fstat(self._fd).st_mode):
            os.close(self._fd)
            raise TapError(f"{self.path} is not a named pipe")
        _set_pipe_size(self._fd)
        self._pending = bytearray()  # framed, not yet taken by the pipe
        # The batch being gathered, one column each; the same objects for the
        # writer's lifetime (the senders hold their append methods).
        self._datas: list[bytes] = []
        self._indices = array(_INDEX)
        self._stamps = array(_STAMP)
        self._batch_bytes = [0]
        self._tapped: list[_Tapped] = []
        self._senders: list[Callable[[bytes, int], None]] = []
        self._flush_ns = round(flush_s * 1e9)
        self._last_flush_ns = time.time_ns()  # the messages' own clock (log times)
        self.broken = False  # the reader went away: nothing more is sent
        self._frame(HELLO, json.dumps({"version": VERSION, "topics": self.topics}).encode())
        self.flush()

    def _frame(self, kind: int, payload: bytes) -> None:
        self._pending += _FRAME.pack(kind, len(payload))
        self._pending += payload

    def declare(self, name: str, type_name: str, offered_qos: list[Qos]) -> int:
        """A tapped publisher; returns the index ``message`` takes."""
        self._batch()  # what came before goes first, then the declaration
        index = len(self._tapped)
        self._tapped.append(_Tapped())
        self._senders.append(self._sender(index))
        self._frame(TOPIC, json.dumps({
            "index": index, "name": name, "type": type_name,
            "offered_qos": [asdict(q) for q in offered_qos]}).encode())
        self.flush()
        return index

    def message(self, index: int, data: bytes, log_time_ns: int) -> None:
        """Hand one message of the publisher ``index`` to the tap."""
        self._senders[index](data, log_time_ns)

    def sender(self, index: int) -> Callable[[bytes, int], None]:
        """``message`` for one publisher, without looking it up each time."""
        return self._senders[index]

    def _sender(self, index: int) -> Callable[[bytes, int], None]:
        # Runs for every tapped message on the publishing thread, which is the
        # lockstep loop: everything it needs is bound here once, and a message is
        # three appends to the batch's columns (no clock read of its own: its log
        # time says how long it has been since the last batch).  The packing is
        # done once per batch, in ``_batch``.
        put_data, put_index, put_stamp = (self._datas.append, self._indices.append,
                                          self._stamps.append)
        batch_bytes, full, period = self._batch_bytes, self.flush_bytes, self._flush_ns

        def send(data: bytes, log_time_ns: int) -> None:
            put_data(data)  # (once the reader is gone, flush discards the batch)
            put_index(index)
            put_stamp(log_time_ns)
            batch_bytes[0] += len(data)
            since = log_time_ns - self._last_flush_ns
            # (A clock set back by more than a period must not hold the batch back.)
            if batch_bytes[0] >= full or not -period < since < period:
                self.flush()

        return send

    @property
    def dropped(self) -> int:
        return sum(t.total_dropped for t in self._tapped)

    def _batch(self) -> None:
        """Frame the gathered messages as one BATCH, or drop and count them all when
        the pipe has fallen ``max_pending_bytes`` behind (the oldest are kept)."""
        datas = self._datas
        if not datas:
            return
        if len(self._pending) > self.max_pending_bytes:
            for i in self._indices:
                self._tapped[i].dropped += 1
                self._tapped[i].total_dropped += 1
        else:
            columns = (_COUNT.pack(len(datas)) + self._indices.tobytes()
                       + self._stamps.tobytes() + array(_LENGTH, map(len, datas)).tobytes())
            self._pending += _FRAME.pack(BATCH, len(columns) + self._batch_bytes[0])
            self._pending += columns
            self._pending += b"".join(datas)
        self._clear_batch()

    def _clear_batch(self) -> None:
        self._datas.clear()
        del self._indices[:]
        del self._stamps[:]
        self._batch_bytes[0] = 0

    def flush(self) -> None:
        """Write what the pipe takes now; the rest waits for the next flush."""
        self._last_flush_ns = time.time_ns()
        if self.broken:
            self._clear_batch()
            return
        self._batch()
        self._write()
        # Drops are reported once the backlog is below the cap again, after the
        # messages that came before them.
        if self._unreported() and len(self._pending) <= self.max_pending_bytes:
            for i, t in enumerate(self._tapped):
                if t.dropped:
                    self._frame(DROPPED, _DROPPED.pack(i, t.dropped))
                    t.dropped = 0
            self._write()

    def _unreported(self) -> bool:
        return any(t.dropped for t in self._tapped)

    def _write(self) -> None:
        while self._pending:
            try:
                n = os.write(self._fd, self._pending)
            except BlockingIOError:
                return
            except BrokenPipeError:
                self.broken = True
                self._pending.clear()
                return
            del self._pending[:n]

    def close(self, timeout_s: float = 10.0) -> bool:
        """Send everything still pending (waiting up to ``timeout_s`` for the reader),
        then close the pipe.  False if something could not be sent."""
        end = time.monotonic() + timeout_s
        self.flush()
        while (self._pending or self._unreported()) and not self.broken \
                and time.monotonic() < end:
            time.sleep(0.005)
            self.flush()
        complete = not self._pending and not self._unreported() and not self.broken
        os.close(self._fd)
        return complete


# ------------------------------------------------------------------ reading end


@dataclass
class TopicDeclaration:
    index: int
    name: str
    type: str
    offered_qos: list[Qos] = field(default_factory=list)


class TapReader:
    """The recorder's end: creates the pipe if it is missing and polls it."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.created = False
        try:
            if not self.path.exists():
                os.mkfifo(self.path)
                self.created = True
            elif not stat.S_ISFIFO(self.path.stat().st_mode):
                raise TapError(f"{self.path} exists and is not a named pipe")
            # Non-blocking, so opening does not wait for a writer and reading
            # never stalls the recorder's loop.
            self._fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)
        except OSError as exc:
            raise TapError(f"{self.path}: {exc.strerror}") from None
        _set_pipe_size(self._fd)
        self._buffer = bytearray()
        self.topics: list[str] | None = None  # from HELLO
        self.closed = False  # the writer was there and closed its end

    @property
    def connected(self) -> bool:
        return self.topics is not None

    def read(self, max_bytes: int = 4 << 20) -> list[tuple]:
        """Frames available now, parsed: ``("hello", [names])``, ``("topic",
        TopicDeclaration)``, ``("batch", indices, log_times_ns, lengths, data)`` (see
        ``_batch``), ``("dropped", index, count)``.  Raises TapError on a malformed
        stream."""
        got = 0
        while got < max_bytes and not self.closed:
            try:
                chunk = os.read(self._fd, 1 << 20)
            except BlockingIOError:
                break
            if not chunk:
                # No writer: before HELLO, none has connected yet; after, it left.
                if self.connected:
                    self.closed = True
                break
            self._buffer += chunk
            got += len(chunk)
        return self._parse()

    def _parse(self) -> list[tuple]:
        frames = []
        buf = self._buffer
        pos = 0
        while len(buf) - pos >= _FRAME.size:
            kind, length = _FRAME.unpack_from(buf, pos)
            if len(buf) - pos - _FRAME.size < length:
                break
            start = pos + _FRAME.size
            pos = start + length
            if kind == BATCH:
                frames.append(self._batch(buf, start, pos))
            else:
                frames.append(self._frame(kind, bytes(buf[start:pos])))
        del buf[:pos]
        return frames

    def _batch(self, buf: bytearray, start: int, end: int) -> tuple:
        """A BATCH frame as ``("batch", indices, log_times_ns, lengths, data)``: three
        arrays and the messages' bytes back to back, nothing done per message."""
        if end - start < _COUNT.size:
            raise TapError(f"{self.path}: a batch frame of {end - start} bytes")
        (count,) = _COUNT.unpack_from(buf, start)
        columns = [array(code) for code in (_INDEX, _STAMP, _LENGTH)]
        pos = start + _COUNT.size
        if pos + count * sum(c.itemsize for c in columns) > end:
            raise TapError(f"{self.path}: a batch frame of {end - start} bytes is too "
                           f"short for the {count} messages it announces")
        for column in columns:
            size = count * column.itemsize
            column.frombytes(buf[pos:pos + size])
            pos += size
        indices, stamps, lengths = columns
        if pos + sum(lengths) != end:
            raise TapError(f"{self.path}: a batch frame of {end - start} bytes does not "
                           f"hold the {count} messages it announces")
        return ("batch", indices, stamps, lengths, bytes(buf[pos:end]))

    def _frame(self, kind: int, body: bytes) -> tuple:
        if kind == DROPPED and len(body) == _DROPPED.size:
            return ("dropped", *_DROPPED.unpack(body))
        try:
            info = json.loads(body)
            if kind == HELLO and self.topics is None:
                if info.get("version") != VERSION:
                    raise TapError(f"{self.path}: tap version {info.get('version')!r}, "
                                   f"this recorder reads {VERSION}")
                self.topics = [str(t) for t in info["topics"]]
                return ("hello", self.topics)
            if kind == TOPIC and self.topics is not None:
                return ("topic", TopicDeclaration(
                    int(info["index"]), str(info["name"]), str(info["type"]),
                    [Qos(**q) for q in info["offered_qos"]]))
        except (ValueError, KeyError, TypeError) as exc:
            raise TapError(f"{self.path}: malformed frame of kind {kind}: {exc}") from None
        raise TapError(f"{self.path}: unexpected frame of kind {kind} "
                       f"({len(body)} bytes)")

    def close(self) -> None:
        os.close(self._fd)
        if self.created:
            try:
                self.path.unlink()
            except OSError:
                pass
