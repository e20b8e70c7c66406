"""A corpus of damaged bags: truncations, flipped bytes in every record kind, and bad
metadata.yaml of every shape, each made from one good recorded run.

The property test (test_damaged_bags.py) draws from it with hypothesis. Run as a
script it writes the whole corpus out, for looking at or for other tools:

    python tests/unit/damaged_bags.py OUT_DIR
"""

from __future__ import annotations

import shutil
import struct
import sys
from pathlib import Path

from ballplate_bag import bag_io, bag_schema
from ballplate_common import cdr

H_NS = 20_000_000
TOPICS = {"/ball/position": "geometry_msgs/msg/PointStamped",
          "/reference": "geometry_msgs/msg/PointStamped",
          "/servo/command": "sensor_msgs/msg/JointState"}

# metadata.yaml contents that are not rosbag2 metadata, one of each shape.
BAD_METADATA = (
    b"",                                                   # empty
    b"\x89PNG\r\n\x1a\n\x00\xff\xfe",                      # binary
    b"rosbag2_bagfile_information: [unclosed\n",           # not YAML
    b"- a\n- list\n",                                      # a list
    b"a scalar\n",                                         # a scalar
    b"rosbag2_bagfile_information: 5\n",                   # not a mapping inside
    b"rosbag2_bagfile_information: {version: 99}\n",       # a version rosbag2 never wrote
    b"rosbag2_bagfile_information: {version: 9}\n",        # no files listed
    b"rosbag2_bagfile_information: {version: 9, relative_file_paths: [nope.mcap]}\n",
    b"rosbag2_bagfile_information: {version: 9, storage_identifier: sqlite3,"
    b" relative_file_paths: [good_0.mcap]}\n",
)


def good_bag(path: Path, steps: int = 60, compression: str = "zstd") -> Path:
    """A short recorded run (three topics, a message each per step), in small chunks
    so that damage can land in any of them."""
    w = bag_io.BagWriter(path, compression, chunk_bytes=1_500,
                         custom_data={"ballplate.h": "0.02", "ballplate.u_limit_rad": "0.35"})
    index = {name: w.add_topic(bag_io.TopicInfo(
        name, typ, [bag_schema.Qos()], "", bag_schema.message_definition(typ)))
        for name, typ in TOPICS.items()}
    for k in range(steps):
        t = k * H_NS
        w.write(index["/ball/position"], cdr.stamped3(t, "plate", 0.001 * k, 0.0), t, t)
        w.write(index["/reference"], cdr.stamped3(t, "plate", 0.001 * k, 0.0), t, t)
        w.write(index["/servo/command"], cdr.joint_state(t, ("servo_x", "servo_y"),
                                                         (0.01, -0.01)), t, t)
    w.close()
    return path


def record_offsets(mcap: bytes) -> list[tuple[int, int]]:
    """(opcode, offset) of every top-level record after the magic: where each record
    kind starts, so that a flipped byte can be put in every kind."""
    out, off = [], len(bag_io.MAGIC)
    while off + 9 <= len(mcap):
        op, n = struct.unpack_from("<BQ", mcap, off)
        out.append((op, off))
        if off + 9 + n > len(mcap):
            break
        off += 9 + n
    return out


def truncated(src: Path, dst: Path, keep_bytes: int) -> Path:
    """The bag with its file cut after ``keep_bytes`` and no metadata (a killed recorder)."""
    shutil.copytree(src, dst)
    (mcap,) = dst.glob("*.mcap")
    mcap.write_bytes(mcap.read_bytes()[:keep_bytes])
    (dst / "metadata.yaml").unlink()
    return dst


def flipped(src: Path, dst: Path, offset: int, mask: int = 0xFF) -> Path:
    """The bag with one byte of its file XORed with ``mask``."""
    shutil.copytree(src, dst)
    (mcap,) = dst.glob("*.mcap")
    data = bytearray(mcap.read_bytes())
    data[offset % len(data)] ^= mask or 0xFF
    mcap.write_bytes(bytes(data))
    return dst


def bad_metadata(src: Path, dst: Path, content: bytes) -> Path:
    shutil.copytree(src, dst)
    (dst / "metadata.yaml").write_bytes(content)
    return dst


def write_corpus(out: Path) -> list[Path]:
    """Every kind of damage: truncations at 40 offsets, a flipped byte at the start,
    middle and end of every record, and every bad metadata shape."""
    good = good_bag(out / "good")
    (mcap,) = good.glob("*.mcap")
    data = mcap.read_bytes()
    made = [truncated(good, out / f"cut_{n:06d}", n)
            for n in range(0, len(data), max(1, len(data) // 40))]
    for op, off in record_offsets(data):
        (n,) = struct.unpack_from("<Q", data, off + 1)
        for where in (off, off + 9, off + 9 + n // 2, off + 8 + n):
            made.append(flipped(good, out / f"flip_op{op:02x}_{where:06d}", where))
    made += [bad_metadata(good, out / f"meta_{i:02d}", c) for i, c in enumerate(BAD_METADATA)]
    return made


if __name__ == "__main__":
    if len(sys.argv) != 2 or Path(sys.argv[1]).exists():
        sys.exit("usage: python tests/unit/damaged_bags.py OUT_DIR (a folder not there yet)")
    print(f"{len(write_corpus(Path(sys.argv[1])))} damaged bags in {sys.argv[1]}")
