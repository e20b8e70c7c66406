"""``compose``: several of this project's nodes in one process, under one executor.

What a component container does in rclcpp: each node keeps its own name, namespace
and parameters (its own ``--ros-args … --`` block, exactly what ``ros2 run`` would
get), and the nodes themselves are the same classes ``ros2 run`` starts::

    ros2 run ballplate_bringup compose \\
        ballplate_control/reference --ros-args -p use_sim_time:=true -- \\
        ballplate_control/controller --ros-args --params-file config/ballplate.yaml \\
            -p use_sim_time:=true -- \\
        ballplate_sim/plant --ros-args -p mode:=lockstep --

or a whole graph description (``config/sim_graph.yaml``, as ``make demo`` reads)::

    ros2 run ballplate_bringup compose --graph config/sim_graph.yaml

A ``--ros-args … --`` block of the process itself (``ros2 launch`` adds one) applies
to every node; each node's own block wins over it.  Nodes are created in the order
given (a graph's clock owner, the plant, last).  In
one process the messages between them skip the transport; they still go through
DDS, so every other process (a recorder, ``ros2 topic echo``) sees the same topics.

``--hold-last`` (before the blocks) creates the last node only when the service
``/compose/start_last`` (std_srvs/Trigger) is called: ``make demo`` holds the
lockstep plant back until its recorder has matched the other nodes' publishers, so
the bag starts at t_0::

    ros2 service call /compose/start_last std_srvs/srv/Trigger

``--tap PIPE TOPICS`` (before the blocks; TOPICS fully qualified, comma-separated)
hands every message the nodes publish on those topics to ``record --tap PIPE`` as
well, without DDS (``bag_tap``): a recorder in another process would otherwise cost
the publishing thread, the lockstep loop, a transport send per message.  Start the
recorder first; ``make demo`` taps the topics published every step and the markers::

    ros2 run ballplate_bag record --all --tap /tmp/tap -o runs/today &
    ros2 run ballplate_bringup compose --tap /tmp/tap /clock,/ball/position \\
        --graph config/sim_graph.yaml
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Callable
from pathlib import Path

from ballplate_bringup.graph import GraphSpec, load_graph, ros_args

# package/executable → the node class that executable runs.
NODE_CLASSES = {
    "ballplate_sim/plant": "ballplate_sim.plant_node:PlantNode",
    "ballplate_control/reference": "ballplate_control.reference_node:ReferenceNode",
    "ballplate_control/controller": "ballplate_control.controller_node:ControllerNode",
    "ballplate_driver/driver": "ballplate_driver.driver_node:DriverNode",
}
# How old (wall) a tapped publisher's "has a DDS reader matched?" may be.
MATCH_RECHECK_NS = 50_000_000


class UsageError(ValueError):
    pass


def _ros_args_block(argv: list[str], i: int) -> tuple[list[str], int]:
    """The ``--ros-args … [--]`` block at ``argv[i]`` and the index after it."""
    end = argv.index("--", i) if "--" in argv[i:] else len(argv)
    return argv[i:end], end + 1


def split_process_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(ROS arguments of the whole process, the node blocks).

    A ``--ros-args … --`` block that does not follow a node (``ros2 launch`` or a
    wrapper adds one for the process) applies to every node in it, as a component
    container's global arguments do; each node's own block wins over it.  A block
    right after a node is that node's, so a process block after the last node needs
    that node's block closed with ``--`` first (``block_argv`` always closes them).
    """
    process: list[str] = []
    rest: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] == "--ros-args":
            block, i = _ros_args_block(argv, i)
            process += block[1:]
        elif argv[i] in NODE_CLASSES:
            rest.append(argv[i])
            i += 1
            if i < len(argv) and argv[i] == "--ros-args":
                block, i = _ros_args_block(argv, i)
                rest += [*block, "--"]
        else:
            rest.append(argv[i])
            i += 1
    return (["--ros-args", *process] if process else []), rest


def parse_node_blocks(argv: list[str]) -> list[tuple[str, list[str]]]:
    """``pkg/exe [--ros-args … --]`` blocks → [(pkg/exe, its ROS arguments)]."""
    blocks: list[tuple[str, list[str]]] = []
    i = 0
    while i < len(argv):
        key = argv[i]
        if key not in NODE_CLASSES:
            raise UsageError(f"unknown node {key!r}: one of {', '.join(NODE_CLASSES)}")
        i += 1
        args: list[str] = []
        if i < len(argv) and argv[i] == "--ros-args":
            args, i = _ros_args_block(argv, i)
        elif i < len(argv) and argv[i] == "--":
            i += 1  # an empty block, as block_argv writes one
        blocks.append((key, args))
    if not blocks:
        raise UsageError("no node given")
    return blocks


def graph_blocks(graph: GraphSpec, overrides: dict[str, dict] | None = None
                 ) -> list[tuple[str, list[str]]]:
    """A graph description's nodes as blocks, its clock owner (plant) last;
    ``overrides`` maps an executable to parameters set on top of the graph's."""
    nodes = sorted(graph.nodes, key=lambda n: n.executable == "plant")
    return [(f"{n.package}/{n.executable}",
             ros_args(graph.params_file, n.namespace,
                      {**n.parameters, **(overrides or {}).get(n.executable, {})},
                      graph.extra_params_files))
            for n in nodes]


def block_argv(blocks: list[tuple[str, list[str]]]) -> list[str]:
    """Blocks as compose's command line: ``pkg/exe --ros-args … --`` each."""
    return [arg for key, args in blocks for arg in (key, *args, "--")]


def factories(blocks: list[tuple[str, list[str]]], tap: Tap | None = None
              ) -> list[tuple[str, Callable]]:
    """A factory per node block; each node publishes its tapped topics through ``tap``."""
    out = []
    for key, args in blocks:
        module, cls = NODE_CLASSES[key].split(":")
        node_class = getattr(importlib.import_module(module), cls)
        # The process's own ROS arguments (split_process_args) are rclpy's global
        # ones and reach every node; the node's block comes on top.
        out.append((key, lambda c=node_class, a=args: c(cli_args=a or None, tap=tap)))
    return out


def message_type_name(msg_class) -> str:
    """``geometry_msgs/msg/PointStamped`` of a generated message class."""
    package, namespace = msg_class.__module__.split(".")[:2]
    return f"{package}/{namespace}/{msg_class.__name__}"


class TappedPublisher:
    """A node's publisher of a tapped topic: what the node publishes goes to DDS and,
    serialised once, to the tap's writer. Everything else is the publisher's own."""

    def __init__(self, publisher, send: Callable[[bytes, int], None],
                 clock: Callable[[], int]) -> None:
        from rclpy.qos import DurabilityPolicy
        from rclpy.serialization import serialize_message

        self._publisher, self._send, self._clock = publisher, send, clock
        # Bound once: publish runs for every message of the loop.
        self._msg_type, self._serialize = publisher.msg_type, serialize_message
        # The handle's own calls: rclpy's methods around them (a context manager on
        # the handle, type checks) cost more than the calls, and these run for every
        # message. (Nothing destroys the publisher meanwhile: it is destroyed with
        # its node, after the executor has stopped.)
        self._matched = publisher.handle.get_subscription_count
        self._publish_raw = publisher.handle.publish_raw
        self._latched = publisher.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        # Whether a DDS reader has matched, as last asked. Asking costs the loop a few
        # µs per message in the middleware, so a message asks only when the answer is
        # MATCH_RECHECK_NS old; the node asking through get_subscription_count (as
        # nodes do before they build a message only a listener reads) refreshes it
        # too. A reader that matched since then gets the messages from at most that
        # much later, well within DDS discovery time.
        self._readers, self._asked_ns = 0, 0

    def __getattr__(self, name: str):
        return getattr(self._publisher, name)

    def get_subscription_count(self) -> int:
        self._readers, self._asked_ns = self._matched(), self._clock()
        return self._readers + 1  # the tap

    def publish(self, msg) -> None:
        if isinstance(msg, bytes):
            data = msg
        elif isinstance(msg, self._msg_type):
            data = self._serialize(msg)  # once, for DDS and the tap alike
        else:
            self._publisher.publish(msg)  # rclpy's own error for a message of another type
            return
        now = self._clock()
        if not 0 <= now - self._asked_ns < MATCH_RECHECK_NS:  # (or the clock went back)
            self._readers, self._asked_ns = self._matched(), now
        # DDS first: the loop's own subscribers wait for it. A volatile sample no DDS
        # reader has matched goes nowhere, so it skips Fast DDS's write.
        if self._latched or self._readers:
            self._publish_raw(data)
        self._send(data, now)


class Tap:
    """What compose hands the nodes (``tap=``) to publish the tapped topics through:
    their publishers of those topics come back as :class:`TappedPublisher`, and the
    tap counts as one more subscriber of each, to the node as to its publishers
    (nodes publish some topics only while someone listens, and the lockstep plant
    compares what its publishers have matched with what the graph holds)."""

    def __init__(self, writer, clock: Callable[[], int] = time.time_ns):
        self.writer = writer
        self.topics = frozenset(writer.topics)
        self.clock = clock  # the system clock, ns: log times, and when to ask again

    def carries(self, topic: str) -> bool:
        """``topic``: fully qualified (the node resolves its own names first)."""
        return topic in self.topics

    @staticmethod
    def _offered(node, pub) -> list:
        """The QoS the graph shows for this publisher, as a recorder over DDS would
        store it (the middleware's values, not the profile asked for)."""
        from ballplate_bag.bag_schema import qos_of

        mine = [i for i in node.get_publishers_info_by_topic(pub.topic_name)
                if i.node_name == node.get_name() and i.node_namespace == node.get_namespace()]
        return [qos_of(mine[0].qos_profile if len(mine) == 1 else pub.qos_profile)]

    def wrap(self, node, pub):
        """``pub`` of ``node``, tapped if its topic is."""
        if pub.topic_name not in self.topics:
            return pub
        send = self.writer.sender(self.writer.declare(
            pub.topic_name, message_type_name(pub.msg_type), self._offered(node, pub)))
        return TappedPublisher(pub, send, self.clock)


def held_last(made: list[tuple[str, Callable]]) -> list[tuple[str, Callable]]:
    """The factories with the last one behind a ``/compose/start_last`` service."""
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    *first, (last_name, last) = made

    class ComposeNode(Node):
        """Holds the last node back; its executor is the one this process spins."""

        def __init__(self):
            super().__init__("compose")
            self.started = None
            self.create_service(Trigger, "~/start_last", self._on_start_last)

        def _on_start_last(self, _request, response):
            if self.started is None:
                self.started = last()
                self.executor.add_node(self.started)
            response.success = True
            response.message = f"{last_name} started"
            return response

        def destroy_node(self):
            if self.started is not None:
                self.started.destroy_node()
            super().destroy_node()

    return [*first, ("compose", ComposeNode)]


def argument_parser() -> argparse.ArgumentParser:
    """Only for ``--help``: the command line is parsed by hand, since a node's
    ``--ros-args`` block would read to argparse as options of compose's own."""
    ap = argparse.ArgumentParser(
        prog="compose", usage="compose [--hold-last] (--graph FILE | "
                              "PKG/EXE [--ros-args … --] …)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Nodes: " + ", ".join(NODE_CLASSES) + ".")
    ap.add_argument("--tap", nargs=2, metavar=("PIPE", "TOPICS"),
                    help="hand what is published on TOPICS (fully qualified, "
                         "comma-separated) to `record --tap PIPE` too")
    ap.add_argument("--hold-last", action="store_true",
                    help="create the last node on /compose/start_last (std_srvs/Trigger)")
    ap.add_argument("--graph", type=Path, help="a graph description (config/sim_graph.yaml)")
    return ap


def leading_options(argv: list[str]
                    ) -> tuple[bool, tuple[str, str] | None, list[str]]:
    """(``--hold-last`` given, ``--tap``'s pipe and topic list, the rest of argv).

    Both stand before the blocks, in any order; whatever follows is the nodes'.
    """
    hold_last, tap_args = False, None
    while argv and argv[0] in ("--hold-last", "--tap"):
        if argv[0] == "--hold-last":
            hold_last, argv = True, argv[1:]
        elif len(argv) < 3:
            raise UsageError("--tap takes a pipe and a comma-separated topic list")
        else:
            tap_args, argv = (argv[1], argv[2]), argv[3:]
    return hold_last, tap_args, argv


def node_blocks(argv: list[str]) -> list[tuple[str, list[str]]]:
    """The blocks of ``--graph FILE`` or of ``PKG/EXE [--ros-args … --] …``."""
    if argv and argv[0] == "--graph":
        if len(argv) != 2:
            raise UsageError("--graph takes one file and nothing else")
        return graph_blocks(load_graph(argv[1]))
    return parse_node_blocks(argv)


def open_tap(pipe: str, topic_list: str) -> Tap:
    """A ``Tap`` writing to ``record --tap PIPE``; UsageError says why not."""
    from ballplate_bag.bag_tap import TapError, TapWriter

    topics = [t for t in topic_list.split(",") if t]
    if not topics or not all(t.startswith("/") for t in topics):
        raise UsageError(f"--tap needs fully qualified topic names (/ball/position), "
                         f"not {topic_list!r}")
    try:
        return Tap(TapWriter(pipe, topics))
    except TapError as exc:
        raise UsageError(f"--tap: {exc}") from exc


def close_tap(tap: Tap) -> None:
    """Let the recorder take what the tap still holds; say what it did not get."""
    w = tap.writer
    if not w.close():
        print(f"compose: --tap: the recorder did not take everything "
              f"({'it closed the pipe' if w.broken else 'it stopped reading'})",
              file=sys.stderr)
    if w.dropped:
        print(f"compose: --tap: {w.dropped} messages dropped (the recorder fell "
              "behind)", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Spin the nodes of the command line in this process until Ctrl-C or SIGTERM;
    exits 2 on a command line it cannot use (run_nodes: on a bad parameter too)."""
    from ballplate_common.node_common import run_nodes

    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ("-h", "--help"):
        argument_parser().print_help()
        return 0
    try:
        hold_last, tap_args, argv = leading_options(argv)
        process_args, argv = split_process_args(argv)
        blocks = node_blocks(argv)
    except (UsageError, ValueError) as exc:
        print(f"compose: {exc}", file=sys.stderr)
        return 2
    tap = None
    if tap_args is not None:
        try:
            tap = open_tap(*tap_args)
        except UsageError as exc:
            print(f"compose: {exc}", file=sys.stderr)
            return 2
    # The driver needs the SingleThreadedExecutor (node_common.make_executor).
    executor = "single" if any(k == "ballplate_driver/driver" for k, _ in blocks) else "events"
    # rclpy.init gets the process's own ROS arguments only (args=None would read them
    # from sys.argv, where the first node's block would pass for them).
    try:
        made = factories(blocks, tap)  # inside: a node module that fails to import closes the tap
        return run_nodes(held_last(made) if hold_last else made,
                         args=["compose", *process_args], executor=executor)
    finally:
        if tap is not None:
            close_tap(tap)


if __name__ == "__main__":
    raise SystemExit(main())
