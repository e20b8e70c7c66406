"""Writes one chunked MCAP file, as rosbag2's MCAP storage lays it out; pure Python.

The ``mcap`` package's writer builds every record field by field in Python, some
twenty calls per message.  Next to the lockstep loop that is the recorder's main
cost, and on a machine whose cores slow each other down, the loop's too.  Here a
message costs five list appends: messages wait in columns (channel, sequence, log
time, publish time, bytes), and each chunk's Message records are built in one go
when the chunk closes (a numpy structured array of the 31-byte record heads, and
index arrays that copy heads and bytes into place).  A batch of messages whose
bytes lie back to back (``add_batch``: what ``bag_tap`` delivers) is taken
without a Python step per message at all.

The layout is the MCAP specification's (https://mcap.dev/spec): magic, Header,
Schema and Channel records before the first message that needs them, Chunks each
followed by its MessageIndex records, Metadata, DataEnd; then the summary (Schema,
Channel, Statistics, ChunkIndex, MetadataIndex groups, a SummaryOffset per group)
and the Footer with the summary's CRC.  Chunks carry the CRC of their records.
The tests read these files with the ``mcap`` package's reader, ``mcap_ros2`` and
``rosbags``, each checking the CRCs.
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO

import numpy as np

MAGIC = b"\x89MCAP0\r\n"
COMPRESSIONS = ("none", "zstd", "lz4")
# Chunks close at this size (or when flushed): what a crash can lose is bounded by
# it and by how often the writer's user flushes.
CHUNK_BYTES = 1 << 20
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA = 7, 8, 0x0B, 0x0C
OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0D, 0x0E, 0x0F

# A Message record's head: opcode, record length, channel, sequence, log time,
# publish time (31 bytes, little-endian, unaligned); the message's bytes follow.
_MESSAGE_HEAD = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"),
                          ("sequence", "<u4"), ("log_time", "<u8"),
                          ("publish_time", "<u8")])
_MESSAGE_FIELDS = 2 + 4 + 8 + 8  # the record's length without the message's bytes
_RECORD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQI")
_INDEX_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])


def _string(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _string_map(d: dict[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in sorted(d.items()))
    return struct.pack("<I", len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return _RECORD.pack(op, len(body)) + body


def _compress(kind: str, data: bytes) -> bytes:
    if kind == "zstd":
        import zstandard

        return zstandard.compress(data)
    if kind == "lz4":
        import lz4.frame

        return lz4.frame.compress(data)
    return data


class _Columns:
    """Messages of the open chunk, in the order they came: segments of arrays + bytes,
    the single messages since the last segment in lists."""

    def __init__(self) -> None:
        self.channels: list[int] = []
        self.sequences: list[int] = []
        self.log_times: list[int] = []
        self.publish_times: list[int] = []
        self.datas: list[bytes] = []
        self.segments: list[tuple] = []  # (channels, sequences, log, publish, lengths, blob)
        self.size = 0  # bytes of message data

    def __len__(self) -> int:
        return len(self.datas) + sum(len(b[0]) for b in self.segments)

    def add_segment(self, segment: tuple) -> None:
        self._seal()
        self.segments.append(segment)

    def _seal(self) -> None:
        """The single messages so far become a segment, so what comes next follows them."""
        if self.datas:
            self.segments.append((
                np.asarray(self.channels, np.uint16), np.asarray(self.sequences, np.uint32),
                np.asarray(self.log_times, np.uint64), np.asarray(self.publish_times, np.uint64),
                np.fromiter(map(len, self.datas), np.int64, len(self.datas)),
                b"".join(self.datas)))
            for column in (self.channels, self.sequences, self.log_times,
                           self.publish_times, self.datas):
                column.clear()

    def arrays(self) -> tuple:
        """(channels, sequences, log times, publish times, lengths), and the bytes."""
        self._seal()
        columns = tuple(np.concatenate([p[i] for p in self.segments]) for i in range(5))
        return (*columns, b"".join(p[5] for p in self.segments))


class McapFile:
    """One MCAP file being written to ``stream``; ``finish()`` writes the summary.

    Schemas and channels are numbered from 1 in the order registered.  Messages
    wait for their chunk to close: at ``chunk_bytes`` of message data, at
    ``flush_chunk()``, and at ``finish()``.  ``compression`` is "none", "zstd" or
    "lz4".
    """

    def __init__(self, stream: BinaryIO, compression: str = "none",
                 chunk_bytes: int = CHUNK_BYTES, profile: str = "ros2", library: str = ""):
        if compression not in COMPRESSIONS:
            raise ValueError(f"unknown chunk compression {compression!r}")
        self._stream = stream
        self._compression = "" if compression == "none" else compression
        self.chunk_bytes = chunk_bytes
        self._schemas: list[bytes] = []   # their records, for the summary
        self._schema_ids: dict[tuple[str, str, bytes], int] = {}  # schema → its id
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}  # channel → messages
        self._start: int | None = None
        self._end: int | None = None
        self._open = _Columns()
        self._offset = 0
        self._data_crc = 0  # CRC-32 of everything before DataEnd, which records it
        self._write(MAGIC)
        self._write(_record(OP_HEADER, _string(profile) + _string(library)))

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._offset += len(data)
        self._data_crc = zlib.crc32(data, self._data_crc)

    # ------------------------------------------------------------- registering

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """The id of the schema; one record per distinct schema, as rosbag2 writes one
        per type however many topics carry it."""
        key = (name, encoding, bytes(data))
        if key in self._schema_ids:
            return self._schema_ids[key]
        sid = len(self._schemas) + 1
        body = (struct.pack("<H", sid) + _string(name) + _string(encoding)
                + struct.pack("<I", len(data)) + data)
        self._schemas.append(_record(OP_SCHEMA, body))
        self._schema_ids[key] = sid
        self._write(self._schemas[-1])
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str]) -> int:
        cid = len(self._channels) + 1
        body = (struct.pack("<HH", cid, schema_id) + _string(topic)
                + _string(message_encoding) + _string_map(metadata))
        self._channels.append(_record(OP_CHANNEL, body))
        self._counts[cid] = 0
        self._write(self._channels[-1])
        return cid

    def add_metadata(self, name: str, metadata: dict[str, str]) -> None:
        self.flush_chunk()  # a Metadata record may not sit inside a chunk
        record = _record(OP_METADATA, _string(name) + _string_map(metadata))
        self._metadata_indexes.append(_record(
            OP_METADATA_INDEX, struct.pack("<QQ", self._offset, len(record)) + _string(name)))
        self._write(record)

    # ------------------------------------------------------------- messages

    def add_message(self, channel: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        o = self._open
        o.channels.append(channel)
        o.sequences.append(sequence)
        o.log_times.append(log_time)
        o.publish_times.append(publish_time)
        o.datas.append(data)
        o.size += len(data)
        if o.size >= self.chunk_bytes:
            self.flush_chunk()

    def add_batch(self, channels: np.ndarray, sequences: np.ndarray, log_times: np.ndarray,
                  publish_times: np.ndarray, lengths: np.ndarray, blob: bytes) -> None:
        """Messages whose bytes lie back to back in ``blob`` (``lengths`` each)."""
        if len(lengths) == 0:
            return
        self._open.add_segment((channels, sequences, log_times, publish_times,
                                np.asarray(lengths, np.int64), blob))
        self._open.size += len(blob)
        if self._open.size >= self.chunk_bytes:
            self.flush_chunk()

    def flush_chunk(self) -> None:
        """Close the open chunk and write it with its message indexes."""
        o = self._open
        if not len(o):
            return
        self._open = _Columns()
        channels, sequences, log_times, publish_times, lengths, blob = o.arrays()
        n = len(lengths)
        heads = np.empty(n, _MESSAGE_HEAD)
        heads["op"] = OP_MESSAGE
        heads["length"] = lengths + _MESSAGE_FIELDS
        heads["channel"] = channels
        heads["sequence"] = sequences
        heads["log_time"] = log_times
        heads["publish_time"] = publish_times
        # Where each record starts in the chunk, and each message in ``blob``; both
        # are copied into place by index arrays, no Python step per message.
        size = _MESSAGE_HEAD.itemsize
        starts = np.zeros(n, np.int64)
        np.cumsum((lengths + size)[:-1], out=starts[1:])
        records_array = np.empty(int(starts[-1] + size + lengths[-1]), np.uint8)
        records_array[(starts[:, None] + np.arange(size)).ravel()] = heads.view(np.uint8)
        in_blob = np.cumsum(lengths) - lengths
        records_array[np.repeat(starts + size - in_blob, lengths)
                      + np.arange(len(blob))] = np.frombuffer(blob, np.uint8)
        records = records_array.tobytes()
        start, end = int(log_times.min()), int(log_times.max())
        data = _compress(self._compression, records)
        chunk = _record(OP_CHUNK, _CHUNK_HEAD.pack(start, end, len(records),
                                                   zlib.crc32(records))
                        + _string(self._compression) + struct.pack("<Q", len(data)) + data)
        chunk_offset = self._offset
        self._write(chunk)
        index_offsets, indexes = {}, []
        index_start = self._offset
        for cid in np.unique(channels).tolist():
            mine = channels == cid
            entries = np.empty(int(mine.sum()), _INDEX_ENTRY)
            entries["log_time"] = log_times[mine]
            entries["offset"] = starts[mine]
            # Readers expect each index in log-time order (a stable sort keeps
            # messages of one instant in the order written).
            entries = entries[np.argsort(entries["log_time"], kind="stable")]
            body = entries.tobytes()
            index_offsets[cid] = index_start + sum(map(len, indexes))
            indexes.append(_record(OP_MESSAGE_INDEX, struct.pack("<HI", cid, len(body)) + body))
            self._counts[cid] += len(entries)
        self._write(b"".join(indexes))
        offsets = b"".join(struct.pack("<HQ", c, off) for c, off in index_offsets.items())
        self._chunk_indexes.append(_record(
            OP_CHUNK_INDEX,
            struct.pack("<QQQQ", start, end, chunk_offset, len(chunk))
            + struct.pack("<I", len(offsets)) + offsets
            + struct.pack("<Q", self._offset - index_start) + _string(self._compression)
            + struct.pack("<QQ", len(data), len(records))))
        self._start = start if self._start is None else min(self._start, start)
        self._end = end if self._end is None else max(self._end, end)

    # ------------------------------------------------------------- the end

    def finish(self) -> None:
        """Close the open chunk, write the summary and the footer (not the stream)."""
        self.flush_chunk()
        # The data section's CRC lets a reader tell a changed byte outside the chunks
        # (header, schema and channel records), which no chunk CRC covers.
        self._write(_record(OP_DATA_END, struct.pack("<I", self._data_crc)))
        summary_start = self._offset
        groups = [(OP_SCHEMA, self._schemas), (OP_CHANNEL, self._channels),
                  (OP_STATISTICS, [self._statistics()]),
                  (OP_CHUNK_INDEX, self._chunk_indexes),
                  (OP_METADATA_INDEX, self._metadata_indexes)]
        summary, offsets = [], []
        at = summary_start
        for op, records in groups:
            if not records:
                continue
            group = b"".join(records)
            offsets.append(_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, at, len(group))))
            summary.append(group)
            at += len(group)
        summary_offset_start = at
        summary_bytes = b"".join(summary) + b"".join(offsets)
        footer_head = struct.pack("<BQQQ", OP_FOOTER, 8 + 8 + 4, summary_start,
                                  summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary_bytes))
        self._write(summary_bytes + footer_head + struct.pack("<I", crc) + MAGIC)

    def _statistics(self) -> bytes:
        counts = b"".join(struct.pack("<HQ", c, n) for c, n in self._counts.items())
        return _record(OP_STATISTICS, struct.pack(
            "<QHIIIIQQ", sum(self._counts.values()), len(self._schemas), len(self._channels),
            0, len(self._metadata_indexes), len(self._chunk_indexes), self._start or 0,
            self._end or 0) + struct.pack("<I", len(counts)) + counts)
