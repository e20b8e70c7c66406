"""Damaged bags of every kind (damaged_bags.py) through inspect, --repair and play's
reading: one clear line and exit 2 or a full answer, never a traceback; nothing
changed without --repair; a repaired bag opens with the mcap reader and rosbags."""

from __future__ import annotations

import hashlib
import shutil
import struct
from pathlib import Path

import damaged_bags
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ballplate_bag import bag_inspect, bag_io


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    return damaged_bags.good_bag(tmp_path_factory.mktemp("good") / "good")


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.iterdir()) if p.is_file()}


def _check(bag: Path, capsys) -> None:
    """inspect reads, changes nothing, answers 0 or a one-line 2; --repair then makes
    a bag both independent readers open."""
    before = _digest(bag)
    code = bag_inspect.main([str(bag), "--json", "--no-plot"])
    out, err = capsys.readouterr()
    assert code in (0, 2), (code, err)
    assert "Traceback" not in out + err
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith("inspect: "), err
    assert _digest(bag) == before  # reading changes nothing
    # play reads the bag the same way before it publishes: open_bag and its messages.
    try:
        played = bag_io.open_bag(bag)
        played.messages()
    except bag_io.BagError:
        pass
    if not any(bag.glob("*.mcap")):
        return
    code = bag_inspect.main([str(bag), "--repair", "--no-plot"])
    out, err = capsys.readouterr()
    assert code in (0, 2) and "Traceback" not in out + err, err
    if code == 0:
        _open_with_independent_readers(bag)


def _open_with_independent_readers(bag: Path) -> None:
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    for mcap in bag.glob("*.mcap"):
        with open(mcap, "rb") as stream:
            reader = make_reader(stream)
            assert reader.get_summary() is not None, mcap
            n = sum(1 for _ in reader.iter_messages())
    with Reader(bag) as r:
        assert r.message_count == sum(1 for _ in r.messages())
    assert n >= 0


FUZZ = settings(max_examples=25, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


@FUZZ
@given(keep=st.integers(min_value=0, max_value=20_000))
def test_a_truncated_bag_gets_a_clear_answer_and_repairs(good, tmp_path_factory, keep, capsys):
    (mcap,) = good.glob("*.mcap")
    size = mcap.stat().st_size
    bag = damaged_bags.truncated(good, tmp_path_factory.mktemp("t") / "b", keep % (size + 1))
    _check(bag, capsys)


@FUZZ
@given(offset=st.integers(min_value=0), mask=st.integers(min_value=1, max_value=255))
def test_a_flipped_byte_anywhere_gets_a_clear_answer(good, tmp_path_factory, offset, mask,
                                                      capsys):
    bag = damaged_bags.flipped(good, tmp_path_factory.mktemp("f") / "b", offset, mask)
    _check(bag, capsys)


def test_a_flipped_byte_in_every_record_kind_gets_a_clear_answer(good, tmp_path, capsys):
    (mcap,) = good.glob("*.mcap")
    data = mcap.read_bytes()
    kinds = set()
    for op, off in damaged_bags.record_offsets(data):
        (n,) = struct.unpack_from("<Q", data, off + 1)
        kinds.add(op)
        for where in (off, off + 9, off + 9 + n // 2, off + 8 + n):
            _check(damaged_bags.flipped(good, tmp_path / f"{op:02x}_{where}", where), capsys)
    # Header, schema, channel, chunk, the summary's indexes, statistics, footer …
    assert {bag_io.OP_CHUNK, bag_io.OP_FOOTER} <= kinds and len(kinds) >= 8, kinds


@pytest.mark.parametrize("content", damaged_bags.BAD_METADATA)
def test_bad_metadata_of_every_shape_gets_a_clear_answer(good, tmp_path, content, capsys):
    _check(damaged_bags.bad_metadata(good, tmp_path / "b", content), capsys)


def test_the_corpus_script_writes_every_kind_of_damage(tmp_path):
    made = damaged_bags.write_corpus(tmp_path / "corpus")
    names = {p.name.split("_")[0] for p in made}
    assert names == {"cut", "flip", "meta"} and len(made) > 60
    shutil.rmtree(tmp_path / "corpus")


def test_a_changed_byte_outside_the_chunks_is_found_and_repair_leaves_the_bag(good, tmp_path,
                                                                               capsys):
    """No chunk CRC covers the schema and channel records; the data section's CRC,
    which the writer keeps in DataEnd, does. Where the byte is, nothing says: repair
    refuses rather than pass the damage on as a valid bag."""
    (mcap,) = good.glob("*.mcap")
    data = mcap.read_bytes()
    channel_at = next(off for op, off in damaged_bags.record_offsets(data)
                      if op == bag_io.OP_CHANNEL)
    bag = damaged_bags.flipped(good, tmp_path / "b", channel_at + 20, 0x01)
    before = _digest(bag)
    assert bag_inspect.main([str(bag), "--no-plot"]) == 2
    assert "data section CRC mismatch" in capsys.readouterr().err
    assert bag_inspect.main([str(bag), "--repair", "--no-plot"]) == 2
    assert "--repair cannot tell which records to keep" in capsys.readouterr().err
    assert _digest(bag) == before
