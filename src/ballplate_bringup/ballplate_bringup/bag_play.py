"""``play``: publish a bag's messages again with their original timing.

    ros2 run ballplate_bringup play runs/<timestamp>/bag
    ros2 run ballplate_bringup play BAG --rate 2 --loop --topics ball/position reference
    ros2 run ballplate_bringup play BAG --clock --topics ball/position reference reference/accel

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

from ballplate_bringup.bag_io import STAMPED_TYPES, BagError, header_stamp_ns, open_bag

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


def _qos(offered):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    # Offer what the original publishers offered (rosbag2 does the same when they
    # agree); depth is ours: playback may burst.
    reliable = not offered or all(q.reliability != "best_effort" for q in offered)
    latched = bool(offered) and all(q.durability == "transient_local" for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=100,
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
            return header_stamp_ns(m.data)  # Clock's time sits where a header's stamp does
        return None

    stamps = [stamp(m) for m in messages]
    slots = [i for i, t in enumerate(stamps) if t is not None]
    ordered = sorted(slots, key=lambda i: stamps[i])  # stable: ties keep receive order
    out = list(messages)
    for slot, i in zip(slots, ordered, strict=True):
        out[slot] = messages[i]
    return out


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args
    from rosgraph_msgs.msg import Clock

    from ballplate_bringup.bag_record import message_class
    from ballplate_common.node_common import StopRequest, use_project_dds_profile

    argv = sys.argv if argv is None else argv
    args = parse_args(remove_ros_args(argv)[1:])
    try:
        bag = open_bag(args.bag)
    except BagError as exc:
        print(f"play: {exc}", file=sys.stderr)
        return 2
    wanted = None
    if args.topics:
        wanted = {t if t.startswith("/") else "/" + t for t in args.topics}
        unknown = sorted(wanted - set(bag.topics))
        if unknown:
            print(f"play: {args.bag} has no topic {', '.join(unknown)}", file=sys.stderr)
            return 2
        if args.clock and CLOCK in bag.topics:
            wanted.add(CLOCK)
    messages = bag.messages(wanted)
    if not args.clock:
        messages = [m for m in messages if m.topic != CLOCK or (wanted and CLOCK in wanted)]
    t_first = bag.start_ns + round(args.start_offset * 1e9)
    messages = [m for m in messages if m.log_time_ns >= t_first]
    if args.await_answer:
        messages = in_step_order(messages, bag.topics)
    if not messages:
        print(f"play: nothing to play in {args.bag}", file=sys.stderr)
        return 2
    use_project_dds_profile()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest()
    node = Node("player")
    try:
        pubs = {}
        for name in sorted({m.topic for m in messages}):
            t = bag.topics[name]
            pubs[name] = node.create_publisher(message_class(t.type), name, _qos(t.offered_qos))
        synth_clock = args.clock and CLOCK not in bag.topics
        clock_pub = node.create_publisher(Clock, CLOCK, 10) if synth_clock else None
        clock_period_ns = round(1e9 / args.clock_rate)
        answered: set[int] = set()
        await_after, pending = None, None
        missed = 0

        def wait_answer(stamp: int) -> bool:
            end = time.monotonic() + args.answer_timeout
            while stamp not in answered and not stop.requested:
                if time.monotonic() > end:
                    return False
                rclpy.spin_once(node, timeout_sec=0.01)
            return True

        if args.await_answer:
            await_after = args.await_after if args.await_after.startswith("/") \
                else "/" + args.await_after
            answer = args.await_answer if args.await_answer.startswith("/") \
                else "/" + args.await_answer
            answer_type = bag.topics[answer].type if answer in bag.topics \
                else "sensor_msgs/msg/JointState"
            node.create_subscription(
                message_class(answer_type), answer,
                lambda data: answered.add(header_stamp_ns(data)), 1000, raw=True)
        print(f"play: {len(messages)} messages on {len(pubs)} topics from {args.bag}, "
              f"{(messages[-1].log_time_ns - messages[0].log_time_ns) * 1e-9:.1f} s of bag "
              f"time at ×{args.rate:g}", flush=True)
        # Give subscribers a moment to match (later ones miss the start, as with
        # ros2 bag play), or wait for all of them when asked to.
        end = time.monotonic() + 1.0
        while not stop.requested and (
                time.monotonic() < end if not args.wait_for_subscribers
                else any(p.get_subscription_count() == 0 for p in pubs.values())):
            rclpy.spin_once(node, timeout_sec=0.05)
        played = 0
        while not stop.requested:
            t0_bag, t0_wall = messages[0].log_time_ns, time.monotonic_ns()
            next_clock = t0_bag
            for m in messages:
                due = t0_wall + round((m.log_time_ns - t0_bag) / args.rate)
                while not stop.requested:
                    now = time.monotonic_ns()
                    if clock_pub is not None and next_clock <= t0_bag + (now - t0_wall) * \
                            args.rate:
                        c = Clock()
                        c.clock.sec, c.clock.nanosec = divmod(next_clock, 1_000_000_000)
                        clock_pub.publish(c)
                        next_clock += clock_period_ns
                    if now >= due:
                        break
                    time.sleep(min((due - now) * 1e-9, 0.01))
                if stop.requested:
                    break
                if m.topic == await_after:
                    # The previous sample must be answered before the next goes out;
                    # what else the bag holds in between (its reference) is sent
                    # meanwhile: the receive order of two topics is not their order.
                    if pending is not None:
                        waited_from = time.monotonic_ns()
                        missed += not wait_answer(pending)
                        # The bag's spacing resumes from here, not from before the wait.
                        t0_wall += time.monotonic_ns() - waited_from
                    pending = header_stamp_ns(m.data)
                pubs[m.topic].publish(m.data)
                played += 1
            if pending is not None and not stop.requested:
                missed += not wait_answer(pending)
                pending = None
            if not args.loop:
                break
        # Reliable delivery of the last messages needs the writers a little longer.
        end = time.monotonic() + 0.5
        while time.monotonic() < end and not stop.requested:
            rclpy.spin_once(node, timeout_sec=0.05)
        print(f"play: published {played} messages"
              + (f", {missed} unanswered on {args.await_answer}" if args.await_answer else ""),
              flush=True)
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
