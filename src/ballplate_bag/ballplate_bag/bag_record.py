"""``record``: topics to a rosbag2 MCAP bag, as ``ros2 bag record -s mcap`` would.

    ros2 run ballplate_bag record --all -o runs/today
    ros2 run ballplate_bag record ball/position servo/command --compression zstd

Messages are taken as raw CDR (no decode, no re-encode) with their receive time.
Each topic is subscribed with QoS its publishers' offers accept (rosbag2's rule:
RELIABLE only if every publisher is, TRANSIENT_LOCAL only if every publisher is),
and again if later publishers need something else.  The bag is flushed at least
every ``--flush-interval`` seconds, so a crash loses at most about that much;
SIGINT or SIGTERM finalise it.  Gaps in a single publisher's sequence numbers are
counted as drops, on ``/diagnostics`` and in the final summary.

``--tap PIPE`` also takes the messages a ``compose --tap PIPE TOPICS`` process
publishes on TOPICS straight from that process, over a named pipe (``bag_tap``),
and subscribes to none of those topics over DDS: their only source is that
process.  The recorder creates the pipe if it is missing and subscribes to nothing
until the composed process has said which topics it taps.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np

from ballplate_bag.bag_io import (
    COMPRESSIONS,
    STAMPED_TYPES,
    BagWriter,
    TopicInfo,
    publish_times_ns,
)
from ballplate_bag.bag_schema import (
    DefinitionNotFoundError,
    Qos,
    message_class,
    message_definition,
    qos_of,
    type_hash,
)
from ballplate_bag.bag_tap import TapError, TapReader
from ballplate_common import cdr
from ballplate_common.topics import CONTRACT_TYPES

DISCOVERY_PERIOD_S = 0.25
# Every this many discovery passes, each topic's publishers are looked at in full
# even if their count has not changed (one may have gone and another come).
FULL_DISCOVERY_EVERY = 8
DIAGNOSTICS_PERIOD_S = 1.0
# The loop drains every queue, then sleeps this long unless it found a burst: taking
# messages in batches costs the machine (and the loop's nodes on it) far less than
# waking for each one, and the queues (--queue-depth) hold seconds of traffic.
POLL_S = 0.01
BURST = 200


@dataclass
class _Topic:
    name: str
    type: str
    index: int
    stamped: bool
    sub: object = None
    msg_class: object = None
    key: tuple = ()          # (reliable, transient_local) the subscription has
    last_seq: int | None = None
    dropped: int = 0
    single_publisher: bool = False
    offers_looked_up: bool = False  # at its first message (see _record)
    tap_publishers: int = 0  # publishers declared over the tap (then never subscribed)
    publishers_seen: int = -1  # at the last full look (discover)


class Recorder:
    def __init__(self, node, writer: BagWriter, names: list[str], record_all: bool,
                 depth: int, tapped: list[str] = ()):
        self.node = node
        self.tapped = frozenset(tapped)  # topics that come over the tap only
        self._tap_index: dict[int, _Topic] = {}
        self.writer = writer
        self.record_all = record_all
        self.depth = depth
        self.wanted = {node.resolve_topic_name(n) for n in names}
        self.topics: dict[str, _Topic] = {}
        self.received = 0
        self.warned: set[str] = set()
        from diagnostic_msgs.msg import DiagnosticArray

        from ballplate_common import node_common as nc

        self._diag = node.create_publisher(DiagnosticArray, nc.DIAGNOSTICS, nc.DIAGNOSTICS_QOS)
        contract = {node.resolve_topic_name(k): v for k, v in CONTRACT_TYPES.items()}
        for name in sorted(self.wanted - self.tapped):
            if name in contract:
                self._add(name, contract[name], [])
        self.discover()

    # ------------------------------------------------------------- discovery

    def discover(self, full: bool = True) -> None:
        """Subscribe to new topics and follow the QoS of their publishers.  Not
        ``full``, a known topic is looked at again only when its publisher count has
        changed (looking at every publisher's QoS costs the machine far more)."""
        names = dict(self.node.get_topic_names_and_types())
        for name, types in names.items():
            if not (self.record_all or name in self.wanted) or not types \
                    or name in self.tapped:
                continue
            known = self.topics.get(name)
            if known is not None and not full and known.sub is not None \
                    and self.node.count_publishers(name) == known.publishers_seen:
                continue
            offers = self.node.get_publishers_info_by_topic(name)
            if known is not None:
                known.publishers_seen = len(offers)
            if name not in self.topics:
                if not offers and not self.record_all and name not in self.wanted:
                    continue
                self._add(name, types[0], offers)
            else:
                self._adapt(self.topics[name], offers)

    def _new_topic(self, name: str, type_name: str, offered: list[Qos],
                   offered_hash: str = "") -> _Topic | None:
        try:
            definition = message_definition(type_name)
        except (DefinitionNotFoundError, ValueError) as exc:
            if name not in self.warned:
                self.warned.add(name)
                print(f"record: not recording {name}: {exc}", file=sys.stderr, flush=True)
            return None
        index = self.writer.add_topic(TopicInfo(
            name, type_name, offered, type_hash(type_name) or offered_hash, definition))
        t = _Topic(name, type_name, index, type_name in STAMPED_TYPES)
        self.topics[name] = t
        return t

    def _add(self, name: str, type_name: str, offers) -> None:
        t = self._new_topic(name, type_name, [qos_of(o.qos_profile) for o in offers],
                            str(offers[0].topic_type_hash) if offers else "")
        if t is not None:
            self._adapt(t, offers)
            print(f"record: subscribed to {name} [{type_name}]", flush=True)

    # ------------------------------------------------------------- the tap

    def take_tap(self, frames: list[tuple]) -> int:
        """Frames from ``TapReader.read``; returns how many messages were written."""
        n = 0
        for frame in frames:
            if frame[0] == "batch":
                n += self._take_batch(*frame[1:])
            elif frame[0] == "dropped":
                t = self._tap_index.get(frame[1])
                if t is not None:
                    t.dropped += frame[2]
            elif frame[0] == "topic":
                self._declared(frame[1])
        return n

    def _take_batch(self, tap_indices, log_times, lengths, data: bytes) -> int:
        # The whole batch at once (numpy), not message by message: the recorder
        # shares the machine with the loop it records.
        tap_indices = np.frombuffer(tap_indices, np.uint16)
        log_times = np.frombuffer(log_times, np.int64)
        lengths = np.frombuffer(lengths, np.uint32).astype(np.int64)
        known = max(self._tap_index, default=-1) + 1
        topic_of = np.full(max(known, int(tap_indices.max(initial=0)) + 1), -1, np.int64)
        stamped = np.zeros(len(topic_of), bool)
        for i, t in self._tap_index.items():
            topic_of[i], stamped[i] = t.index, t.stamped
        topics = topic_of[tap_indices]
        wanted = topics >= 0
        if not wanted.all():  # publishers declared but not recorded: leave them out
            ends = np.cumsum(lengths)
            data = b"".join(data[end - size:end] for end, size, keep in zip(
                ends.tolist(), lengths.tolist(), wanted.tolist(), strict=True) if keep)
            tap_indices, topics = tap_indices[wanted], topics[wanted]
            log_times, lengths = log_times[wanted], lengths[wanted]
        if not len(topics):
            return 0
        publish_times = publish_times_ns(data, lengths, log_times, stamped[tap_indices])
        self.writer.write_batch(topics, log_times, publish_times, lengths, data)
        self.received += len(topics)
        return len(topics)

    def _declared(self, d) -> None:
        if d.name not in self.tapped:
            print(f"record: the tap declared {d.name}, which its HELLO did not list; "
                  "not recording it", file=sys.stderr, flush=True)
            return
        if not (self.record_all or d.name in self.wanted):
            return  # tapped, but not asked for
        t = self.topics.get(d.name)
        if t is None:
            t = self._new_topic(d.name, d.type, list(d.offered_qos))
            if t is None:
                return
            print(f"record: taking {d.name} [{d.type}] from the tap", flush=True)
        else:  # a second publisher of it in the tapped process
            self.writer.set_offered_qos(
                t.index, self.writer.topics[t.index].offered_qos + list(d.offered_qos))
        t.tap_publishers += 1
        self._tap_index[d.index] = t

    def _adapt(self, t: _Topic, offers) -> None:
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        reliable = all(o.qos_profile.reliability == ReliabilityPolicy.RELIABLE for o in offers)
        latched = bool(offers) and all(
            o.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
        t.single_publisher = len(offers) == 1
        key = (reliable, latched)
        if key == t.key:
            return
        if offers:
            self.writer.set_offered_qos(t.index, [qos_of(o.qos_profile) for o in offers])
        if t.sub is not None:
            self._drain(t)  # what the old subscription holds, before it goes
            self.node.destroy_subscription(t.sub)
        if t.msg_class is None:
            t.msg_class = message_class(t.type)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self.depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        # The loop takes messages itself; should the executor take one while it
        # serves the node's services, the callback records it.
        t.sub = self.node.create_subscription(
            t.msg_class, t.name, lambda data, info, t=t: self._record(t, data, info), qos,
            raw=True)
        t.key = key

    # ------------------------------------------------------------- recording

    def _record(self, t: _Topic, data: bytes, info: dict) -> None:
        seq = info.get("publication_sequence_number")
        if seq is not None and t.last_seq is not None and t.single_publisher:
            if seq <= t.last_seq:
                return  # a latched sample offered again to a new subscription
            t.dropped += seq - t.last_seq - 1
        if seq is not None:
            t.last_seq = seq if t.last_seq is None else max(seq, t.last_seq)
        stamp = cdr.read_stamp_or_none(data) if t.stamped else None
        if not t.offers_looked_up and not self.writer.topics[t.index].offered_qos:
            t.offers_looked_up = True
            # Subscribed before any publisher was known, and the first message came
            # before the next discovery pass: the channel is written with this write,
            # so take the offered QoS from the graph now (the writer is known to it,
            # or its message could not have arrived).
            offers = self.node.get_publishers_info_by_topic(t.name)
            self.writer.set_offered_qos(t.index, [qos_of(o.qos_profile) for o in offers])
        self.writer.write(t.index, data, info["received_timestamp"], stamp)
        self.received += 1

    def _drain(self, t: _Topic) -> int:
        """Take everything queued on one topic, bypassing the executor's per-message cost."""
        n = 0
        with t.sub.handle:
            while (taken := t.sub.handle.take_message(t.msg_class, True)) is not None:
                self._record(t, *taken)
                n += 1
        return n

    def drain_all(self) -> int:
        return sum(self._drain(t) for t in self.topics.values() if t.sub is not None)

    @property
    def dropped(self) -> int:
        return sum(t.dropped for t in self.topics.values())

    def publish_diagnostics(self) -> None:
        from ballplate_common import node_common as nc

        values = {"messages": self.received, "dropped": self.dropped,
                  "topics": len(self.topics), "bag": str(self.writer.directory)}
        for t in self.topics.values():
            values[f"count {t.name}"] = self.writer.topics[t.index].count
            values[f"publishers {t.name}"] = (  # matched, or declared over the tap
                t.sub.get_publisher_count() if t.sub is not None else t.tap_publishers)
            if t.dropped:
                values[f"dropped {t.name}"] = t.dropped
        level = nc.WARN if self.dropped else nc.OK
        status = nc.diagnostic_status(self.node, "recorder", level,
                                      "dropping messages" if self.dropped else "recording",
                                      values)
        nc.publish_diagnostics(self.node, self._diag, [status])


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="record", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("topics", nargs="*", help="topics to record (relative names allowed)")
    p.add_argument("-a", "--all", action="store_true",
                   help="every topic, including those that appear later (with topics "
                        "given too, those are subscribed at once)")
    p.add_argument("-o", "--output", type=Path,
                   help="bag directory to create (default rosbag2_<date>-<time>)")
    p.add_argument("--compression", choices=COMPRESSIONS, default="none",
                   help="MCAP chunk compression (default none)")
    p.add_argument("-b", "--max-bag-size", type=int, default=0, metavar="BYTES",
                   help="start a new _N.mcap file after this many bytes (0: never)")
    p.add_argument("-d", "--max-bag-duration", type=float, default=0.0, metavar="S",
                   help="start a new _N.mcap file after this many seconds (0: never)")
    p.add_argument("--flush-interval", type=float, default=1.0, metavar="S",
                   help="write to disk at least this often (default 1 s)")
    p.add_argument("--queue-depth", type=int, default=5000,
                   help="subscription queue depth per topic (default 5000)")
    p.add_argument("--tap", type=Path, metavar="PIPE",
                   help="also take what `compose --tap PIPE TOPICS` publishes on TOPICS, "
                        "from that process over this named pipe (created if missing)")
    p.add_argument("--custom-data", nargs="*", default=[], metavar="KEY=VALUE",
                   help="strings stored in metadata.yaml's custom_data")
    args = p.parse_args(argv)
    if not args.topics and not args.all:
        p.error("give topics to record or --all")
    if args.flush_interval <= 0 or args.queue_depth < 1 or args.max_bag_size < 0 \
            or args.max_bag_duration < 0:
        p.error("--flush-interval and --queue-depth must be > 0, split limits ≥ 0")
    custom = {}
    for item in args.custom_data:
        key, sep, value = item.partition("=")
        if not sep or not key:
            p.error(f"--custom-data takes KEY=VALUE, not {item!r}")
        custom[key] = value
    args.custom = custom
    if args.output is None:
        args.output = Path(datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
    return args


class OutputError(Exception):
    """The bag or the tap cannot be opened: the one line to print."""


def _open_outputs(args: argparse.Namespace) -> tuple[BagWriter, TapReader | None]:
    """The bag and the tap to read, or OutputError naming the problem. The tap opens
    first: a tap that cannot be read leaves no empty bag behind."""
    try:
        tap = None if args.tap is None else TapReader(args.tap)
    except TapError as exc:
        raise OutputError(f"--tap: {exc}") from None
    try:
        return BagWriter(args.output, args.compression, args.max_bag_size,
                         round(args.max_bag_duration * 1e9), args.custom), tap
    except (OSError, ValueError) as exc:
        if tap is not None:
            tap.close()
        raise OutputError(str(exc)) from None


def _wait_for_tap(tap: TapReader, path: Path, stop) -> list[tuple]:
    """Which topics come over the tap decides what is subscribed over DDS: wait for
    the tapped process to say (keeping what it already sent)."""
    frames: list[tuple] = []
    print(f"record: waiting for `compose --tap {path}`", flush=True)
    while not stop.requested and not tap.connected:
        frames += tap.read()
        time.sleep(POLL_S)
    if tap.connected:
        print(f"record: the tap carries {', '.join(tap.topics)}", flush=True)
    return frames


def _record(rec: Recorder, writer: BagWriter, tap: TapReader | None, executor, stop,
            flush_interval_s: float) -> None:
    """Drain the subscriptions (and the tap) until asked to stop; between bursts look
    for new topics, flush the bag and publish diagnostics, each on its own period."""
    import rclpy

    now = time.monotonic()
    next_discovery, next_flush = now + DISCOVERY_PERIOD_S, now + flush_interval_s
    next_diag = now + DIAGNOSTICS_PERIOD_S
    discoveries = 0
    tap_open = tap is not None
    while not stop.requested and rclpy.ok():
        taken = rec.drain_all()
        if tap_open:
            taken += rec.take_tap(tap.read())
            if tap.closed:
                tap_open = False
                print("record: the tapped process closed the tap", flush=True)
        if taken < BURST:
            time.sleep(POLL_S)
        now = time.monotonic()
        if now >= next_discovery:
            executor.spin_once(timeout_sec=0)  # the node's parameter services
            discoveries += 1
            rec.discover(full=discoveries % FULL_DISCOVERY_EVERY == 0)
            next_discovery = now + DISCOVERY_PERIOD_S
        if now >= next_flush:
            writer.flush()
            next_flush = now + flush_interval_s
        if now >= next_diag:
            rec.publish_diagnostics()
            next_diag = now + DIAGNOSTICS_PERIOD_S


def _take_the_rest(rec: Recorder | None, tap: TapReader | None, tap_ok: bool) -> None:
    """What the subscriptions hold, and what the tapped process sent before it
    stopped (still in the pipe; bounded: it may still be running and sending)."""
    if rec is None:
        return
    rec.drain_all()
    if tap is not None and tap_ok:
        end = time.monotonic() + 5.0
        while frames := tap.read():
            rec.take_tap(frames)  # what was read is written, even at the bound
            if time.monotonic() > end:
                break


def main(argv: list[str] | None = None) -> int:
    import signal

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.utilities import remove_ros_args

    from ballplate_common.node_common import start_tool_node

    argv = sys.argv if argv is None else argv
    args = parse_args(remove_ros_args(argv)[1:])
    try:
        writer, tap = _open_outputs(args)
    except OutputError as exc:
        print(f"record: {exc}", file=sys.stderr)
        return 2
    node, stop = start_tool_node(argv, "recorder")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    rec, code = None, 0
    try:
        frames = _wait_for_tap(tap, args.tap, stop) if tap is not None else []
        if not stop.requested:
            rec = Recorder(node, writer, args.topics, args.all, args.queue_depth,
                           tap.topics if tap is not None else ())
            rec.take_tap(frames)
            print(f"record: writing {args.output}", flush=True)
            _record(rec, writer, tap, executor, stop, args.flush_interval)
    except TapError as exc:  # a malformed tap stream: the bag so far is kept
        print(f"record: --tap: {exc}; stopping", file=sys.stderr, flush=True)
        code = 1
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        _take_the_rest(rec, tap, code == 0)
        if tap is not None:
            tap.close()
        meta = writer.close()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown(uninstall_handlers=False)
    by_topic = ", ".join(f"{t.dropped} on {t.name}" for t in (rec.topics.values() if rec else ())
                         if t.dropped)
    print(f"record: {meta['message_count']} messages on {len(meta['topics_with_message_count'])}"
          f" topics, {rec.dropped if rec else 0} dropped{f' ({by_topic})' if by_topic else ''}, "
          f"{meta['duration']['nanoseconds'] * 1e-9:.1f} s, "
          f"in {args.output}; {time.process_time():.2f} s of CPU", flush=True)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
