"""``play``: publish a bag's messages again with their original timing.

    ros2 run ballplate_bag play runs/<timestamp>/bag
    ros2 run ballplate_bag play BAG --rate 2 --loop --topics ball/position reference
    ros2 run ballplate_bag play BAG --clock --topics ball/position reference reference/accel

Messages go out as the raw CDR the bag holds, in receive-time order, spaced as they
were recorded (divided by ``--rate``), each topic with the QoS its publishers
offered.  ``--clock`` publishes ``/clock`` so that nodes with ``use_sim_time``
follow the bag: a bag that recorded ``/clock`` (a lockstep run) has those very
messages replayed in their place among the others; any other bag gets its receive
time published at ``--clock-rate`` Hz.

``--await-answer TOPIC`` makes the replay lockstep, for the offline "what would
these gains have done" check: before each stamped message of ``--await-after``
(default ``ball/position``) the player waits until the previous one was answered
on TOPIC (e.g. ``servo/command``) with a message of the same header stamp, at most
``--answer-timeout`` s; so a controller never has a measurement overtaken by the
next one, however slow it runs.  Stamped messages are then played in the order of
their stamps (``in_step_order``), not in the order the recorder happened to get them.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ballplate_bag.bag_io import STAMPED_TYPES, BagError, open_bag
from ballplate_bag.bag_schedule import PassClock, from_start_offset
from ballplate_bag.bag_schema import TypeNotInstalledError, message_class
from ballplate_common import cdr

CLOCK = "/clock"


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="play", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", type=Path, help="bag directory or .mcap file")
    p.add_argument("-r", "--rate", type=float, default=1.0, help="speed factor (default 1)")
    p.add_argument("-l", "--loop", action="store_true", help="start again at the end")
    p.add_argument("--topics", nargs="+", default=None, help="only these topics")
    p.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                   help="skip the first S seconds of the bag")
    p.add_argument("--clock", action="store_true", help="publish /clock from the bag")
    p.add_argument("--wait-for-subscribers", action="store_true",
                   help="start only once every topic played has a matched subscriber")
    p.add_argument("--await-answer", metavar="TOPIC", default=None,
                   help="after each --await-after message, wait for TOPIC to answer its stamp")
    p.add_argument("--await-after", metavar="TOPIC", default="ball/position")
    p.add_argument("--answer-timeout", type=float, default=2.0, metavar="S")
    p.add_argument("--clock-rate", type=float, default=100.0,
                   help="Hz of /clock for a bag without one (default 100)")
    args = p.parse_args(argv)
    if args.rate <= 0 or args.start_offset < 0 or args.clock_rate <= 0:
        p.error("--rate and --clock-rate must be > 0, --start-offset ≥ 0")
    return args


# A reliable topic keeps at most DEPTH messages a subscriber has not acknowledged:
# after every ACK_EVERY of them play waits for the acknowledgements (at most
# ACK_TIMEOUT_S), so a burst (thousands of messages logged within microseconds) is
# paced by its subscribers instead of overwriting what they have not taken yet.
DEPTH = 1000
ACK_EVERY = DEPTH // 2
ACK_TIMEOUT_S = 5.0


def _qos(offered):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    # Offer what the original publishers offered (rosbag2 does the same when they
    # agree); depth is ours: playback may burst.
    reliable = not offered or all(q.reliability != "best_effort" for q in offered)
    latched = bool(offered) and all(q.durability == "transient_local" for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def in_step_order(messages: list, topics: dict) -> list:
    """The stamped messages (header stamp, or /clock's time) in the order of their
    stamps, each in the slot one of them had; the others stay where they are.

    A recorder receives two topics in no fixed order: a reference whose first
    delivery was lost and repaired can land after the next step's measurement. A
    lockstep replay must give the controller every message of step k before the
    measurement of step k+1, or it would wait in vain for the reference of step k.
    """
    def stamp(m) -> int | None:
        kind = topics[m.topic].type
        if kind in STAMPED_TYPES or kind == "rosgraph_msgs/msg/Clock":
            return cdr.read_stamp_or_none(m.data)  # Clock's time sits where a header's stamp does
        return None

    stamps = [stamp(m) for m in messages]
    slots = [i for i, t in enumerate(stamps) if t is not None]
    ordered = sorted(slots, key=lambda i: stamps[i])  # stable: ties keep receive order
    out = list(messages)
    for slot, i in zip(slots, ordered, strict=True):
        out[slot] = messages[i]
    return out


def _absolute(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def messages_to_play(bag, args: argparse.Namespace) -> list:
    """The messages ``args`` select from ``bag``, in play order; a BagError says why
    there is nothing to play."""
    wanted = None
    if args.topics:
        wanted = {_absolute(t) for t in args.topics}
        unknown = sorted(wanted - set(bag.topics))
        if unknown:
            raise BagError(f"{args.bag} has no topic {', '.join(unknown)}")
        if args.clock and CLOCK in bag.topics:
            wanted.add(CLOCK)
    messages = bag.messages(wanted)
    if not args.clock:
        messages = [m for m in messages if m.topic != CLOCK or (wanted and CLOCK in wanted)]
    messages = from_start_offset(messages, bag.start_ns, args.start_offset)
    if args.await_answer:
        messages = in_step_order(messages, bag.topics)
    if not messages:
        raise BagError(f"nothing to play in {args.bag}")
    return messages


def playable(bag, messages: list, warn) -> tuple[list, dict[str, type]]:
    """The messages whose type is installed here, and each such topic's class; every
    topic left out gets one ``warn`` line naming its type and the package to install."""
    classes = {}
    for name in sorted({m.topic for m in messages}):
        try:
            classes[name] = message_class(bag.topics[name].type)
        except (TypeNotInstalledError, ValueError) as exc:
            count = sum(1 for m in messages if m.topic == name)
            warn(f"play: skipping {name} ({count} messages): {exc}")
    return [m for m in messages if m.topic in classes], classes


def pass_clock(messages: list, args: argparse.Namespace) -> PassClock:
    """The timing ``--rate`` and ``--loop`` give the messages ``messages_to_play`` chose."""
    return PassClock([m.log_time_ns for m in messages], args.rate, args.loop)


def _answer_type(bag, args: argparse.Namespace) -> str:
    """The type of the ``--await-answer`` topic: the bag's, else a servo command's."""
    answer = _absolute(args.await_answer)
    return bag.topics[answer].type if answer in bag.topics else "sensor_msgs/msg/JointState"


class _Player:
    """The ROS side of play: a publisher per topic, a synthetic /clock, the lockstep
    answers; when each message is due comes from a ``PassClock``."""

    def __init__(self, node, bag, messages: list, classes: dict[str, type],
                 args: argparse.Namespace, stop) -> None:
        from rosgraph_msgs.msg import Clock

        self.node, self.messages, self.args, self.stop = node, messages, args, stop
        from rclpy.qos import ReliabilityPolicy

        self.pubs, self.unacked = {}, {}
        for name in sorted({m.topic for m in messages}):
            qos = _qos(bag.topics[name].offered_qos)
            self.pubs[name] = node.create_publisher(classes[name], name, qos)
            if qos.reliability == ReliabilityPolicy.RELIABLE:
                self.unacked[name] = 0  # sent since the last acknowledged wait
        synth_clock = args.clock and CLOCK not in bag.topics
        self.clock_type = Clock
        self.clock_pub = node.create_publisher(Clock, CLOCK, 10) if synth_clock else None
        self.clock_period_ns = round(1e9 / args.clock_rate)
        self.next_clock_ns = 0
        self.answered: set[int] = set()
        self.await_after = _absolute(args.await_after) if args.await_answer else None
        self.pending: int | None = None
        self.missed = 0
        self.played = 0
        if args.await_answer:
            answer = _absolute(args.await_answer)
            node.create_subscription(
                message_class(_answer_type(bag, args)), answer,
                lambda data: self.answered.add(cdr.read_stamp_or_none(data)), 1000, raw=True)

    def wait_for_subscribers(self) -> None:
        import rclpy

        # Give subscribers a moment to match (later ones miss the start, as with
        # ros2 bag play), or wait for all of them when asked to.
        end = time.monotonic() + 1.0
        while not self.stop.requested and (
                time.monotonic() < end if not self.args.wait_for_subscribers
                else any(p.get_subscription_count() == 0 for p in self.pubs.values())):
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def play(self, clock: PassClock) -> None:
        while not self.stop.requested and clock.start(time.monotonic_ns()):
            self.next_clock_ns = clock.t0_bag_ns  # a looped /clock goes back too
            for i, m in enumerate(self.messages):
                self._wait_until(clock, clock.due_ns(i))
                if self.stop.requested:
                    break
                self._send(clock, m)
            if self.pending is not None and not self.stop.requested:
                self.missed += not self._wait_answer(self.pending)
                self.pending = None

    def _wait_until(self, clock: PassClock, due_ns: int) -> None:
        while not self.stop.requested:
            now = time.monotonic_ns()
            if self.clock_pub is not None and self.next_clock_ns <= clock.bag_time_ns(now):
                c = self.clock_type()
                c.clock.sec, c.clock.nanosec = divmod(self.next_clock_ns, 1_000_000_000)
                self.clock_pub.publish(c)
                self.next_clock_ns += self.clock_period_ns
            if now >= due_ns:
                return
            time.sleep(min((due_ns - now) * 1e-9, 0.01))

    def _send(self, clock: PassClock, m) -> None:
        if m.topic == self.await_after:
            # The previous sample must be answered before the next goes out;
            # what else the bag holds in between (its reference) is sent
            # meanwhile: the receive order of two topics is not their order.
            if self.pending is not None:
                answered = self._held(clock, lambda: self._wait_answer(self.pending))
                self.missed += not answered
            self.pending = cdr.read_stamp_or_none(m.data)
        if self.unacked.get(m.topic, 0) >= ACK_EVERY:
            self._held(clock, lambda: self._wait_acked(m.topic))
        self.pubs[m.topic].publish(m.data)
        if m.topic in self.unacked:
            self.unacked[m.topic] += 1
        self.played += 1

    @staticmethod
    def _held(clock: PassClock, wait):
        """``wait()``, a wait the bag knows nothing of: the rest of the pass moves later
        by as long, so the bag's spacing resumes from here. Returns what it returns."""
        waited_from = time.monotonic_ns()
        result = wait()
        clock.hold(time.monotonic_ns() - waited_from)
        return result

    def _wait_acked(self, topic: str) -> None:
        from rclpy.duration import Duration

        self.pubs[topic].wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
        self.unacked[topic] = 0

    def _wait_answer(self, stamp: int) -> bool:
        import rclpy

        end = time.monotonic() + self.args.answer_timeout
        while stamp not in self.answered and not self.stop.requested:
            if time.monotonic() > end:
                return False
            rclpy.spin_once(self.node, timeout_sec=0.01)
        return True

    def linger(self) -> None:
        import rclpy

        # Reliable delivery of the last messages needs the writers a little longer.
        for topic in self.unacked:
            if not self.stop.requested:
                self._wait_acked(topic)
        end = time.monotonic() + 0.5
        while time.monotonic() < end and not self.stop.requested:
            rclpy.spin_once(self.node, timeout_sec=0.05)


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.utilities import remove_ros_args

    from ballplate_common.node_common import start_tool_node

    argv = sys.argv if argv is None else argv
    args = parse_args(remove_ros_args(argv)[1:])
    try:
        bag = open_bag(args.bag)
        messages, classes = playable(bag, messages_to_play(bag, args),
                                     lambda line: print(line, file=sys.stderr, flush=True))
        if not messages:
            raise BagError(f"nothing to play in {args.bag}: no selected topic's type is "
                           "installed")
        if args.await_answer:
            message_class(_answer_type(bag, args))
    except (BagError, TypeNotInstalledError, ValueError) as exc:
        print(f"play: {exc}", file=sys.stderr)
        return 2
    node, stop = start_tool_node(argv, "player")
    try:
        player = _Player(node, bag, messages, classes, args, stop)
        print(f"play: {len(messages)} messages on {len(player.pubs)} topics from {args.bag}, "
              f"{(messages[-1].log_time_ns - messages[0].log_time_ns) * 1e-9:.1f} s of bag "
              f"time at ×{args.rate:g}", flush=True)
        player.wait_for_subscribers()
        player.play(pass_clock(messages, args))
        player.linger()
        print(f"play: published {player.played} messages"
              + (f", {player.missed} unanswered on {args.await_answer}"
                 if args.await_answer else ""), flush=True)
    finally:
        import signal

        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown(uninstall_handlers=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
