"""rosbag2 bags in MCAP: writing, reading, recovering; pure Python, no ROS.

A bag is a directory with ``metadata.yaml`` (rosbag2 version 9) and
``<name>_0.mcap``, ``<name>_1.mcap`` … (a new file per split).  Each file is
profile ``ros2``; schemas are ``ros2msg`` texts (``bag_schema``); messages are
``cdr`` as received; channels carry ``offered_qos_profiles`` and
``topic_type_hash``.  ``log_time`` is the receive time, ``publish_time`` the
header stamp where the message has one.

Reading does not trust a file's summary: it walks the records from the start, so a
file a killed recorder left (no summary, no footer) reads up to its last complete
chunk, and damage is reported with the file and byte offset where it starts.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ballplate_bag.bag_schema import Qos, parse_qos_yaml, qos_yaml
from ballplate_bag.mcap_file import (
    CHUNK_BYTES,
    COMPRESSIONS,
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_SCHEMA,
    McapFile,
)
from ballplate_common import cdr

METADATA_VERSION = 9
OLDEST_METADATA_VERSION = 4  # the oldest version the rosbag2 test fixtures hold
ROS_DISTRO = "jazzy"



class BagError(Exception):
    """A bag that cannot be read as asked: the message names the file (and offset)."""


# ------------------------------------------------------------------------ CDR


def publish_times_ns(data: bytes, lengths: np.ndarray, log_times: np.ndarray,
                     stamped: np.ndarray) -> np.ndarray:
    """The publish times of messages back to back in ``data``: the header stamp where
    ``stamped`` (a type that starts with a std_msgs/Header) and one can be read, the
    log time otherwise; as ``cdr.read_stamp_or_none`` message by message would give them."""
    publish_times = np.array(log_times, np.int64)
    stamps, found = cdr.read_stamps(data, lengths)
    stamped = np.asarray(stamped, bool)
    publish_times[stamped & found] = stamps[stamped & found]
    unread = np.flatnonzero(stamped & ~found)
    if len(unread):  # not little-endian CDR: one by one
        starts = np.cumsum(lengths) - np.asarray(lengths)
        for k in unread.tolist():
            stamp = cdr.read_stamp_or_none(data[int(starts[k]):int(starts[k] + lengths[k])])
            if stamp is not None:
                publish_times[k] = stamp
    return publish_times


# Types whose first field is a std_msgs/Header (publish_time = header stamp).
STAMPED_TYPES = frozenset({
    "geometry_msgs/msg/PointStamped", "geometry_msgs/msg/Vector3Stamped",
    "sensor_msgs/msg/JointState", "diagnostic_msgs/msg/DiagnosticArray",
})


# --------------------------------------------------------------------- writing


@dataclass
class TopicInfo:
    name: str
    type: str
    offered_qos: list[Qos] = field(default_factory=list)
    type_hash: str = ""
    definition: str = ""
    serialization_format: str = "cdr"
    count: int = 0
    registered: bool = False


@dataclass
class _FileStats:
    path: str
    start_ns: int | None = None
    end_ns: int | None = None
    count: int = 0

    def took(self, count: int, first_ns: int, last_ns: int) -> None:
        """``count`` more messages, logged from ``first_ns`` to ``last_ns``."""
        self.count += count
        self.start_ns = first_ns if self.start_ns is None else min(self.start_ns, first_ns)
        self.end_ns = last_ns if self.end_ns is None else max(self.end_ns, last_ns)


class BagWriter:
    """Writes one bag; ``close()`` finalises the MCAP summary and metadata.yaml."""

    def __init__(self, directory: Path, compression: str = "none", max_bytes: int = 0,
                 max_duration_ns: int = 0, custom_data: dict[str, str] | None = None,
                 chunk_bytes: int = CHUNK_BYTES):
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {', '.join(COMPRESSIONS)}")
        self.directory = Path(directory)
        if self.directory.exists():
            raise FileExistsError(f"{self.directory} exists already")
        self.directory.mkdir(parents=True)
        self.name = self.directory.name
        self.compression = compression
        self.max_bytes = max_bytes
        self.max_duration_ns = max_duration_ns
        self.custom_data = dict(custom_data or {})
        self.chunk_bytes = chunk_bytes
        self.topics: list[TopicInfo] = []
        self.files: list[_FileStats] = []
        self._writer: McapFile | None = None
        self._stream = None
        self._channels: dict[int, int] = {}  # topic index → channel id in the open file
        self._open_file()

    # One MCAP file of the bag.
    def _open_file(self) -> None:
        path = self.directory / f"{self.name}_{len(self.files)}.mcap"
        self._stream = open(path, "wb")  # closed in _close_file
        self._writer = McapFile(self._stream, self.compression, self.chunk_bytes,
                                profile="ros2", library="ballplate_bag.bag_io")
        self.files.append(_FileStats(path.name))
        self._channels = {}

    def _register(self, index: int) -> None:
        # Channels are written when first needed, so the QoS they carry is the one
        # the publishers offered by then; from here on it is fixed, and
        # metadata.yaml says the same (readers match the two).
        t = self.topics[index]
        t.registered = True
        schema = self._writer.register_schema(t.type, "ros2msg", t.definition.encode())
        self._channels[index] = self._writer.register_channel(
            t.name, t.serialization_format, schema,
            {"offered_qos_profiles": qos_yaml(t.offered_qos), "topic_type_hash": t.type_hash},
        )

    def _close_file(self, last: bool = False) -> None:
        if last:  # topics that never had a message are still part of the bag
            for i, t in enumerate(self.topics):
                if not t.registered:
                    self._register(i)
        self._writer.add_metadata("rosbag2", {"serialized_metadata": "",
                                              "ROS_DISTRO": ROS_DISTRO})
        self._writer.finish()
        self._stream.close()

    def add_topic(self, topic: TopicInfo) -> int:
        """Register a topic; returns the index ``write`` takes."""
        self.topics.append(topic)
        return len(self.topics) - 1

    def set_offered_qos(self, index: int, offered: list[Qos]) -> bool:
        """Update a topic's offered QoS until its channel is written; False after."""
        t = self.topics[index]
        if t.registered:
            return False
        t.offered_qos = offered
        return True

    def _split_due(self, log_time_ns: int) -> bool:
        f = self.files[-1]
        return bool(f.count) and (
            bool(self.max_bytes and self._stream.tell() >= self.max_bytes)
            or bool(self.max_duration_ns and log_time_ns - f.start_ns >= self.max_duration_ns))

    def _next_file(self) -> None:
        self._close_file()
        self._open_file()

    def write(self, index: int, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        if self._split_due(log_time_ns):
            self._next_file()
        f = self.files[-1]
        t = self.topics[index]
        if index not in self._channels:
            self._register(index)
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
        self._writer.add_message(self._channels[index], log_time_ns, data, publish_time_ns,
                                 t.count)
        t.count += 1
        f.took(1, log_time_ns, log_time_ns)

    def write_batch(self, indices: np.ndarray, log_times: np.ndarray,
                    publish_times: np.ndarray, lengths: np.ndarray, blob: bytes) -> None:
        """Messages of the topics ``indices`` whose bytes lie back to back in ``blob``
        (``lengths`` each), as ``write`` would write them one by one."""
        indices = np.asarray(indices, np.int64)
        log_times = np.asarray(log_times, np.int64)
        lengths = np.asarray(lengths, np.int64)
        publish_times = np.asarray(publish_times, np.int64)
        ends = np.cumsum(lengths)
        begin = 0
        while begin < len(indices):
            # Split as ``write`` would before each message: by size, this is checked
            # at the start of each run only (a file may end one batch past the
            # limit); by duration, at the first message that is due.
            if self._split_due(int(log_times[begin])):
                self._next_file()
            stop = len(indices)
            if self.max_duration_ns:
                f = self.files[-1]
                first = int(log_times[begin]) if f.start_ns is None else f.start_ns
                due = np.flatnonzero(log_times[begin + 1:] - first >= self.max_duration_ns)
                if len(due):
                    stop = begin + 1 + int(due[0])
            self._write_run(indices[begin:stop], log_times[begin:stop],
                            publish_times[begin:stop], lengths[begin:stop],
                            blob[int(ends[begin] - lengths[begin]):int(ends[stop - 1])])
            begin = stop

    def _write_run(self, indices, log_times, publish_times, lengths, blob) -> None:
        f = self.files[-1]
        channels = np.empty(len(indices), np.uint16)
        sequences = np.empty(len(indices), np.uint32)
        for index in np.unique(indices).tolist():
            if index not in self._channels:
                self._register(index)
            mine = indices == index
            n = int(mine.sum())
            t = self.topics[index]
            channels[mine] = self._channels[index]
            sequences[mine] = np.arange(t.count, t.count + n)
            t.count += n
        self._writer.add_batch(channels, sequences, log_times.astype(np.uint64),
                               publish_times.astype(np.uint64), lengths, blob)
        f.took(len(indices), int(log_times.min()), int(log_times.max()))

    def flush(self) -> None:
        """Close the open chunk and hand it to the OS: a crash now loses nothing before."""
        self._writer.flush_chunk()
        self._stream.flush()

    def close(self) -> dict:
        """Finish the open file and write metadata.yaml; returns the metadata."""
        self._close_file(last=True)
        meta = bag_metadata(self.topics, self.files, self.compression, self.custom_data)
        write_metadata(self.directory, meta)
        return meta


def bag_metadata(topics: list[TopicInfo], files: list[_FileStats], compression: str,
                 custom_data: dict[str, str] | None = None) -> dict:
    """``rosbag2_bagfile_information`` of metadata version 9, with every key it has."""
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    start = min(starts) if starts else 0
    end = max(ends) if ends else 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.count for f in files),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": qos_yaml(t.offered_qos),
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.count,
            }
            for t in topics
        ],
        # MCAP compresses chunks itself: rosbag2 then leaves these two empty.
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": f.start_ns or 0},
                "duration": {"nanoseconds": (f.end_ns or 0) - (f.start_ns or 0)},
                "message_count": f.count,
            }
            for f in files
        ],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ROS_DISTRO,
    }


def write_metadata(directory: Path, info: dict) -> None:
    text = yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False,
                          default_flow_style=False, width=1000)
    tmp = Path(directory) / "metadata.yaml.tmp"
    tmp.write_text(text)
    tmp.replace(Path(directory) / "metadata.yaml")


# --------------------------------------------------------------------- reading


@dataclass
class Message:
    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


@dataclass
class McapContent:
    """What one MCAP file holds, read record by record."""

    path: Path
    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)  # name, enc, text
    channels: dict[int, tuple[str, int, str, dict]] = field(default_factory=dict)
    messages: list[tuple[int, int, int, bytes]] = field(default_factory=list)
    complete: bool = False      # a footer was found
    error: str | None = None    # damage, with the byte offset where it starts
    good_bytes: int = 0         # end of the magic or of the last complete record kept
    compression: str = "none"   # of its chunks: none, zstd or lz4 (the last chunk's)
    damage_unlocated: bool = False  # the data CRC fails: where the damage is, is unknown


def _string(buf, off: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    if off + n > len(buf):
        raise struct.error("string runs past its record")
    return bytes(buf[off:off + n]).decode(), off + n


def _decompress(kind: str, data: bytes, size: int) -> bytes:
    if kind == "":
        return data
    if kind == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if kind == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise ValueError(f"unknown chunk compression {kind!r}")


def _records(buf, start: int, end: int) -> Iterator[tuple[int, int, int, int]]:
    """(opcode, offset, body start, body end) of each record in buf[start:end]."""
    off = start
    while off < end:
        if off + 9 > end:
            raise BagError(f"truncated record header at byte {off}")
        op, n = struct.unpack_from("<BQ", buf, off)
        if off + 9 + n > end:
            raise BagError(f"truncated record (opcode 0x{op:02x}, {n} bytes) at byte {off}")
        yield op, off, off + 9, off + 9 + n
        off += 9 + n


def _read_into(content: McapContent, op: int, buf, a: int, b: int) -> None:
    """One schema, channel or message record into ``content``; BagError for one that
    refers to what the file does not hold (a changed id)."""
    if op == OP_SCHEMA:
        (sid,) = struct.unpack_from("<H", buf, a)
        if sid == 0:
            raise BagError(f"a schema record with id 0 (reserved) at byte {a - 9}")
        name, o = _string(buf, a + 2)
        enc, o = _string(buf, o)
        (n,) = struct.unpack_from("<I", buf, o)
        content.schemas[sid] = (name, enc, bytes(buf[o + 4:o + 4 + n]).decode())
    elif op == OP_CHANNEL:
        cid, sid = struct.unpack_from("<HH", buf, a)
        if sid and sid not in content.schemas:
            raise BagError(f"channel {cid} refers to schema {sid}, which comes nowhere "
                           f"before it, at byte {a - 9}")
        topic, o = _string(buf, a + 4)
        enc, o = _string(buf, o)
        (n,) = struct.unpack_from("<I", buf, o)
        o += 4
        meta, stop = {}, o + n
        while o < stop:
            k, o = _string(buf, o)
            v, o = _string(buf, o)
            meta[k] = v
        content.channels[cid] = (topic, sid, enc, meta)
    elif op == OP_MESSAGE:
        cid, _seq, log_t, pub_t = struct.unpack_from("<HIQQ", buf, a)
        if cid not in content.channels:
            raise BagError(f"a message on channel {cid}, which comes nowhere before it, at "
                           f"byte {a - 9}")
        content.messages.append((cid, log_t, pub_t, bytes(buf[a + 22:b])))


def read_mcap(path: Path, strict: bool = True) -> McapContent:
    """Every schema, channel and message of an MCAP file, in file order.

    ``strict``: damage raises BagError; otherwise it is noted in ``error`` and
    everything before it is kept (the last incomplete chunk is dropped whole).
    A file is ``complete`` when its footer, its summary's CRC and its closing magic
    are whole; a data section that ends properly (DataEnd) before a damaged or
    missing summary is read whole, but the file is not complete (repair mends it).
    """
    path = Path(path)
    content = McapContent(path)
    try:
        buf = memoryview(path.read_bytes())
    except OSError as exc:
        raise BagError(f"{path}: {exc.strerror}") from None
    if bytes(buf[:8]) != MAGIC:
        raise BagError(f"{path}: not an MCAP file (bad magic at byte 0)")
    content.good_bytes = len(MAGIC)  # the magic itself is read
    try:
        for op, off, a, b in _records(buf, 8, len(buf)):
            if op in (OP_FOOTER, OP_DATA_END):
                if op == OP_DATA_END:
                    (data_crc,) = struct.unpack_from("<I", buf, a)
                    if data_crc and zlib.crc32(buf[:off]) != data_crc:
                        content.damage_unlocated = True
                        raise BagError(f"data section CRC mismatch: a byte before byte {off} "
                                       "changed, and no record says which")
                content.good_bytes = b
                summary = b if op == OP_DATA_END else off
                content.complete = (_summary_is_whole(buf, summary)
                                    and _read_summary_channels(content, buf, summary))
                break
            if op == OP_CHUNK:
                _read_chunk(content, buf, off, a, b)
            else:
                _read_into(content, op, buf, a, b)
            content.good_bytes = b
    except (BagError, struct.error, UnicodeDecodeError) as exc:
        reason = str(exc) if isinstance(exc, BagError) else f"malformed record after byte " \
            f"{content.good_bytes}"
        content.error = f"{path}: {reason}"
        if strict:
            raise BagError(content.error) from None
    return content


def _read_chunk(content: McapContent, buf, off: int, a: int, b: int) -> None:
    """The records of one chunk, checked whole (length, codec, CRC) before any is kept."""
    _start, _end, size, crc = struct.unpack_from("<QQQI", buf, a)
    kind, o = _string(buf, a + 28)
    (n,) = struct.unpack_from("<Q", buf, o)
    if o + 8 + n > b:
        raise BagError(f"chunk longer than its record at byte {off}")
    try:
        inner = _decompress(kind, bytes(buf[o + 8:o + 8 + n]), size)
    except Exception as exc:  # any codec failure is damage at this chunk
        raise BagError(f"chunk does not decompress ({exc}) at byte {off}") from None
    if crc and zlib.crc32(inner) != crc:
        raise BagError(f"chunk CRC mismatch at byte {off}")
    # Staged, so that a chunk is kept whole or not at all; its records may refer to
    # the schemas and channels of the records before it.
    staged = McapContent(content.path, dict(content.schemas), dict(content.channels))
    try:
        for iop, _ioff, ia, ib in _records(inner, 0, len(inner)):
            _read_into(staged, iop, inner, ia, ib)
    except BagError as exc:
        raise BagError(f"{exc} of the chunk at byte {off}") from None
    content.schemas.update(staged.schemas)
    content.channels.update(staged.channels)
    content.messages.extend(staged.messages)
    content.compression = kind or "none"  # of a chunk that was read whole


def _read_summary_channels(content: McapContent, buf, start: int) -> bool:
    """The schemas and channels of a whole summary that the data section does not
    hold: a writer may write a channel that never carried a message there only (as
    ``ros2 bag info`` lists it, with 0). False if one does not read."""
    staged = McapContent(content.path, dict(content.schemas), dict(content.channels))
    try:
        for op, _off, a, b in _records(buf, start, len(buf)):
            if op == OP_FOOTER:
                break
            if op == OP_SCHEMA and struct.unpack_from("<H", buf, a)[0] not in staged.schemas:
                _read_into(staged, op, buf, a, b)
            elif op == OP_CHANNEL and struct.unpack_from("<H", buf, a)[0] not in staged.channels:
                _read_into(staged, op, buf, a, b)
    except (BagError, struct.error, UnicodeDecodeError):
        return False
    content.schemas, content.channels = staged.schemas, staged.channels
    return True


def _summary_is_whole(buf, start: int) -> bool:
    """From ``start`` (the end of DataEnd, or a footer right after the data): the
    summary records, a footer whose summary CRC matches, and the closing magic. What
    other readers need to open the file without scanning it."""
    try:
        for op, _off, a, b in _records(buf, start, len(buf)):
            if op != OP_FOOTER:
                continue  # schemas, channels, indexes, statistics: kept in the data
            summary_start, _offsets_start, crc = struct.unpack_from("<QQI", buf, a)
            if crc and summary_start and zlib.crc32(buf[summary_start:a + 16]) != crc:
                return False
            return bytes(buf[b:b + len(MAGIC)]) == MAGIC and b + len(MAGIC) == len(buf)
    except (BagError, struct.error):
        pass
    return False


@dataclass
class Bag:
    """A bag opened for reading: topics with true counts, messages on demand."""

    path: Path
    files: list[Path]
    topics: dict[str, TopicInfo]
    start_ns: int
    end_ns: int
    message_count: int
    metadata: dict | None
    contents: list[McapContent]

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns

    def messages(self, topics: set[str] | None = None) -> list[Message]:
        """Messages of all files (of the given topics), in log-time order."""
        out = []
        for c in self.contents:
            names = {cid: ch[0] for cid, ch in c.channels.items()}
            for cid, log_t, pub_t, data in c.messages:
                name = names.get(cid)
                if name is not None and (topics is None or name in topics):
                    out.append(Message(name, log_t, pub_t, data))
        out.sort(key=lambda m: m.log_time_ns)
        return out


def _bag_files(path: Path) -> tuple[list[Path], dict | None]:
    if path.is_file():
        return [path], None
    if not path.is_dir():
        raise BagError(f"{path}: no such bag (neither a directory nor an .mcap file)")
    meta_path = path / "metadata.yaml"
    if meta_path.exists():
        info = read_metadata(meta_path)
        files = [path / p for p in info["relative_file_paths"]]
        if info.get("storage_identifier", "mcap") != "mcap":
            raise BagError(f"{meta_path}: storage {info['storage_identifier']!r}; "
                           "only mcap bags are read")
        missing = [str(f) for f in files if not f.exists()]
        if missing:
            raise BagError(f"{meta_path}: lists files that are missing: {', '.join(missing)}")
        return files, info
    files = sorted(path.glob("*.mcap"), key=_split_index)
    if not files:
        raise BagError(f"{path}: no metadata.yaml and no .mcap file")
    return files, None


def read_metadata(meta_path: Path) -> dict:
    """``rosbag2_bagfile_information`` of a metadata.yaml, or BagError naming the file
    and what is wrong with it: not text, not YAML, not rosbag2's mapping, a version
    rosbag2 never wrote, or no list of files."""
    try:
        doc = yaml.safe_load(meta_path.read_bytes().decode())
    except UnicodeDecodeError as exc:
        raise BagError(f"{meta_path}: not a text file (byte {exc.start} is not UTF-8)") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise BagError(f"{meta_path}: not YAML{where}") from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise BagError(f"{meta_path}: not rosbag2 metadata (no rosbag2_bagfile_information "
                       "mapping)")
    version = info.get("version")
    if type(version) is not int or not OLDEST_METADATA_VERSION <= version <= METADATA_VERSION:
        raise BagError(f"{meta_path}: metadata version {version!r}; rosbag2 writes "
                       f"{OLDEST_METADATA_VERSION} to {METADATA_VERSION}")
    files = info.get("relative_file_paths")
    if not isinstance(files, list) or not files or not all(isinstance(f, str) for f in files):
        beside = sorted(p.name for p in meta_path.parent.glob("*.mcap"))
        hint = (f"; {', '.join(beside)} beside it: `inspect --repair` writes metadata that "
                "lists them" if beside else "")
        raise BagError(f"{meta_path}: lists no files (relative_file_paths){hint}")
    return info


def _split_index(p: Path) -> tuple[str, int]:
    stem, _, n = p.stem.rpartition("_")
    return (stem, int(n)) if n.isdigit() else (p.stem, -1)


def open_bag(path: Path, strict: bool = True) -> Bag:
    """A bag directory (with or without metadata.yaml) or a bare .mcap file."""
    path = Path(path)
    files, meta = _bag_files(path)
    contents = [read_mcap(f, strict=strict) for f in files]
    topics: dict[str, TopicInfo] = {}
    if meta:
        for entry in meta.get("topics_with_message_count") or []:
            tm = entry["topic_metadata"]
            qos = tm.get("offered_qos_profiles") or ""
            topics[tm["name"]] = TopicInfo(
                tm["name"], tm["type"],
                parse_qos_yaml(qos) if isinstance(qos, str) else [],
                tm.get("type_description_hash", ""), "", tm.get("serialization_format", "cdr"))
    for c in contents:
        for topic, sid, enc, ch_meta in c.channels.values():
            if topic not in topics:
                schema = c.schemas.get(sid, ("", "", ""))
                topics[topic] = TopicInfo(topic, schema[0],
                                          parse_qos_yaml(ch_meta.get("offered_qos_profiles", "")),
                                          ch_meta.get("topic_type_hash", ""), schema[2], enc)
            elif not topics[topic].definition and sid in c.schemas:
                topics[topic].definition = c.schemas[sid][2]
    times = []
    for t in topics.values():
        t.count = 0
    for c in contents:
        for cid, log_t, _pub, _data in c.messages:
            topics[c.channels[cid][0]].count += 1
            times.append(log_t)
    return Bag(path, files, topics, min(times, default=0), max(times, default=0), len(times),
               meta, contents)


# --------------------------------------------------------------------- repair


def repair(path: Path) -> tuple[int, list[str]]:
    """Rewrite a bag a killed recorder left as a valid one; returns (kept, notes).

    Every complete chunk of every file is kept; the first damaged or incomplete
    record ends a file.  Each file is rewritten in place, with the chunk compression
    it had (the original is kept as ``<file>.damaged``), and a bag directory's
    metadata.yaml is regenerated from what was kept. A bare .mcap file is repaired
    the same way and stays bare.
    """
    path = Path(path)
    files = _files_to_repair(path)
    contents = [read_mcap(f, strict=False) for f in files]
    unlocated = [c.error for c in contents if c.damage_unlocated]
    if unlocated:
        # Keeping "what comes before the damage" needs to know where it is; rewriting
        # records that may hold the changed byte would pass it on as valid.
        raise BagError(f"{unlocated[0]}: --repair cannot tell which records to keep; "
                       "the bag is left as it is")
    notes = [_repair_file(f, c) for f, c in zip(files, contents, strict=True)]
    if path.is_dir():
        order, stats = _kept_topics(contents)
        custom = _old_custom_data(path / "metadata.yaml", notes)
        write_metadata(path, bag_metadata(order, stats, contents[-1].compression, custom))
    return sum(len(c.messages) for c in contents), notes


def _files_to_repair(path: Path) -> list[Path]:
    if path.is_file():
        if path.suffix != ".mcap":
            raise BagError(f"{path}: --repair takes a bag directory or an .mcap file")
        return [path]
    if not path.is_dir():
        raise BagError(f"{path}: no such bag (neither a directory nor an .mcap file)")
    files = sorted(path.glob("*.mcap"), key=_split_index)
    if not files:
        raise BagError(f"{path}: no .mcap file to repair")
    return files


def _repair_file(f: Path, c: McapContent) -> str:
    """Rewrite one file if it needs it; the note that says what was done."""
    if c.complete and c.error is None:
        return f"{f.name}: complete, kept as it is ({len(c.messages)} messages)"
    _rewrite(f, c)
    return (f"{f.name}: {c.error or 'no footer (recorder stopped early)'}; kept "
            f"{len(c.messages)} messages before it, chunks {c.compression} as before")


def _kept_topics(contents: list[McapContent]) -> tuple[list[TopicInfo], list[_FileStats]]:
    """The topics in first-message order (then those registered but never written,
    which still belong in the metadata) with their counts, and each file's stats."""
    topics: dict[str, TopicInfo] = {}
    stats = []
    for c in contents:
        fs = _FileStats(c.path.name)
        for cid, log_t, _p, _d in c.messages:
            _topic_of(topics, c, cid).count += 1
            fs.took(1, log_t, log_t)
        stats.append(fs)
    for c in contents:
        for cid in c.channels:
            _topic_of(topics, c, cid)
    return list(topics.values()), stats


def _topic_of(topics: dict[str, TopicInfo], c: McapContent, cid: int) -> TopicInfo:
    topic, sid, enc, meta = c.channels[cid]
    if topic not in topics:
        schema = c.schemas.get(sid, ("", "", ""))
        topics[topic] = TopicInfo(topic, schema[0],
                                  parse_qos_yaml(meta.get("offered_qos_profiles", "")),
                                  meta.get("topic_type_hash", ""), schema[2], enc)
    return topics[topic]


def _old_custom_data(old: Path, notes: list[str]) -> dict:
    """The custom data of the metadata.yaml that repair replaces; one it cannot read
    is kept beside the new one as ``metadata.yaml.damaged``, not overwritten."""
    if not old.exists():
        return {}
    try:
        custom = read_metadata(old).get("custom_data")
    except BagError as exc:
        kept = old.with_name("metadata.yaml.damaged")
        old.replace(kept)
        notes.append(f"metadata.yaml: {str(exc).removeprefix(f'{old}: ')}; kept as {kept.name}")
        return {}
    return custom if isinstance(custom, dict) else {}


def _rewrite(path: Path, c: McapContent) -> None:
    tmp = path.with_suffix(".mcap.tmp")
    with open(tmp, "wb") as stream:
        w = McapFile(stream, c.compression, CHUNK_BYTES, profile="ros2",
                     library="ballplate_bag.bag_io (repaired)")
        schema_ids, channel_ids, counts = {}, {}, {}
        for sid, (name, enc, text) in sorted(c.schemas.items()):
            schema_ids[sid] = w.register_schema(name, enc, text.encode())
        for cid, (topic, sid, enc, meta) in sorted(c.channels.items()):
            channel_ids[cid] = w.register_channel(topic, enc, schema_ids.get(sid, 0), meta)
        for cid, log_t, pub_t, data in c.messages:
            counts[cid] = counts.get(cid, -1) + 1
            w.add_message(channel_ids[cid], log_t, data, pub_t, counts[cid])
        w.add_metadata("rosbag2", {"serialized_metadata": "", "ROS_DISTRO": ROS_DISTRO})
        w.finish()
    path.replace(path.with_suffix(".mcap.damaged"))
    tmp.replace(path)
