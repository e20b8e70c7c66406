"""What every ballplate node shares: topic names, QoS, parameters, diagnostics, main().

This is the thin ROS layer only; the math lives in the pure modules.

QoS, chosen on purpose (see docs/interfaces.md):

* Control-loop topics (``ball/position``, ``reference``, ``servo/command`` …) are
  RELIABLE, KEEP_LAST 10, VOLATILE.  Lockstep simulation must lose nothing, and on a
  single machine reliability costs nothing measurable at 50–500 Hz.  A BEST_EFFORT
  subscriber (a plotting tool, ``ros2 topic echo --qos-reliability best_effort``)
  still matches these publishers.  The depth of 10 absorbs a burst if a callback
  stalls for a few samples without buffering seconds of stale data.
* ``/diagnostics``: RELIABLE, KEEP_LAST 10, like ``diagnostic_updater``.
* ``/clock``: RELIABLE; rclpy's own time source subscribes BEST_EFFORT depth 1,
  which matches it.
* Publishers of the per-step topics and ``/clock`` keep KEEP_LAST 1000, so that a
  recorder that falls behind for a while still gets every sample (see
  ``CONTROL_PUB_QOS``).

Below the QoS, every ballplate process loads the Fast DDS timing profile
``share/ballplate_common/config/fastdds.xml`` (``use_project_dds_profile``).
"""

from __future__ import annotations

import itertools
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable
from typing import Any

import rclpy
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from ballplate_common import cdr, realtime
from ballplate_common.hops import LATENCY_WINDOW, percentiles_ms  # noqa: F401 (re-exported)
from ballplate_common.params import (  # noqa: F401 (re-exported for the nodes)
    ParamSpec,
    check_value,
    dataclass_from_values,
    dataclass_specs,
    dataclass_values,
)
from ballplate_common.topics import (  # noqa: F401 (re-exported for the nodes)
    BALL_POSITION,
    BALL_TRUE_POSITION,
    CLOCK,
    CONTROLLER_ERROR,
    CONTROLLER_KAPPA,
    DIAGNOSTICS,
    FRAME_ID,
    PLATE_MARKERS,
    REFERENCE,
    REFERENCE_ACCEL,
    SERVO_COMMAND,
    SERVO_EXCITATION,
    SERVO_JOINTS,
    SERVO_STATE,
)


def _reliable(depth: int) -> QoSProfile:
    """Keep-last ``depth``, reliable, volatile: every profile of the graph but the
    depth (a late joiner gets nothing old; docs/interfaces.md, "QoS")."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


CONTROL_QOS = _reliable(10)
DIAGNOSTICS_QOS = _reliable(10)
# Recorders keep a deep queue of their own: they may fall behind the loop for a
# while (they run at lower priority) but must lose nothing.
RECORDER_QOS = _reliable(5000)
CLOCK_QOS = _reliable(1)
# Publishers of the per-step topics keep a deep history: a reliable writer drops
# what a slow reader (a recorder) has not acknowledged once its history is full, so
# with 10 a recorder lost hundreds of samples on a loaded machine.  Readers of the
# loop keep 10 (CONTROL_QOS), so the loop never works through stale data.
PUBLISHER_DEPTH = 1000
CONTROL_PUB_QOS = _reliable(PUBLISHER_DEPTH)
CLOCK_PUB_QOS = _reliable(PUBLISHER_DEPTH)


# ----------------------------------------------------------------------- time


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time → integer nanoseconds (exact)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(t_ns: int, stamp) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time in place."""
    stamp.sec, stamp.nanosec = divmod(int(t_ns), 1_000_000_000)


# ------------------------------------------------------------------ parameters


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ParameterDescriptor `ros2 param describe` shows for a spec."""
    d = ParameterDescriptor(
        name=spec.name, description=spec.description, read_only=spec.read_only
    )
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    if spec.min_value is not None or spec.max_value is not None:
        lo = -math.inf if spec.min_value is None else spec.min_value
        hi = math.inf if spec.max_value is None else spec.max_value
        if isinstance(spec.default, bool):
            pass
        elif isinstance(spec.default, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        elif isinstance(spec.default, float):
            d.floating_point_range = [
                FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)
            ]
        else:
            d.additional_constraints = f"each element in [{lo}, {hi}]"
    return d


def declare(node: Node, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare every spec on ``node``; return the values in force (overrides applied).

    rclpy itself refuses an override of the wrong type (``kappa:=30`` for a double)
    or outside the descriptor's range; ``run`` turns that into a one-line reason.
    Choices are checked here, so ``mode:=bogus`` never starts a node.
    """
    values = {}
    for spec in specs:
        param = node.declare_parameter(spec.name, spec.default, descriptor(spec))
        values[spec.name] = param.value
        try:
            check_value(spec, param.value)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    return values


def validated_update(
    node: Node,
    current: Callable[[], dict[str, Any]],
    build: Callable[[dict[str, Any]], Any],
    accept: Callable[[Any], None],
    specs: Iterable[ParamSpec] = (),
) -> None:
    """Validate every live change as a whole set (docs/interfaces.md, "Parameters").

    ``build(values)`` turns the complete proposed set into a config object, raising
    ValueError with a human reason if the set is invalid; the change is then
    rejected and the node keeps running with what it had.  On success ``accept``
    receives the new config, which the node applies at its next sample.  Each
    changed value is first checked against its spec (type, range, choices).
    """
    specs = {s.name: s for s in specs}

    def on_set(params) -> SetParametersResult:
        proposed = dict(current())
        for p in params:
            proposed[p.name] = p.value
        try:
            for p in params:
                if p.name in specs:
                    check_value(specs[p.name], p.value)
            config = build(proposed)
        except (ValueError, TypeError) as exc:
            node.get_logger().warning(f"rejected parameter change: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        accept(config)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)


def declared_config(node: Node, specs: Iterable[ParamSpec], build: Callable[[dict], Any]):
    """Declare ``specs`` on ``node`` and build its validated configuration from the
    values it starts with; ConfigError (exit 2 with one line) if ``build`` refuses them."""
    try:
        return build(declare(node, specs))
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def current_values(node: Node, names: Iterable[str]) -> dict[str, Any]:
    return {n: node.get_parameter(n).value for n in names}


class ConfigError(Exception):
    """Invalid start-up parameters: the node reports the reason and exits 2."""


class StartRefusedError(ConfigError):
    """The node will not start in the graph it found (another clock owner): it
    reports the reason and exits 2."""


# The refusals of this process's nodes (``refuse_start``), in the order they came:
# a list, so that ``run_nodes`` checks it after every callback for the cost of a
# truth test, on the lockstep loop's hot path.
_refusals: list[tuple[Node, StartRefusedError]] = []


def remote_parameters(node: Node, target: str, names: Iterable[str], timeout_s: float,
                      who: str, hint: str) -> dict[str, Any]:
    """The values of ``names`` on node ``target``, from its parameter service, as
    Python values; RuntimeError naming ``who`` (and, if it does not answer, ``hint``)."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    names = list(names)
    service = f"{target}/get_parameters"
    client = node.create_client(GetParameters, service)
    if not client.wait_for_service(timeout_sec=timeout_s):
        raise RuntimeError(f"no {who}: {node.resolve_service_name(service)} did not answer "
                           f"within {timeout_s:g} s ({hint})")
    future = client.call_async(GetParameters.Request(names=names))
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)
    if future.result() is None:
        raise RuntimeError(f"the {who} did not return its parameters within {timeout_s:g} s")
    return {n: parameter_value_to_python(v)
            for n, v in zip(names, future.result().values, strict=True)}


def refuse_start(node: Node, reason: str) -> None:
    """From a callback: the node refuses to go on. ``run_nodes`` stops spinning and
    exits 2 with one line (an exception raised in a callback would be logged by the
    executor as FATAL with a file and a line before it reached ``run_nodes``)."""
    _refusals.append((node, StartRefusedError(reason)))


# ------------------------------------------------------------------ diagnostics

# DiagnosticStatus levels as ints (the message stores them as one byte).
OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
#: Diagnostics period (steady clock).  Four reports a second, so that a stall is
#: reported WARN and then STALE within 2 s of its start (docs/interfaces.md), and
#: the half-second WARN window holds a report even when a timer runs late.
DIAGNOSTICS_PERIOD_S = 0.25
#: Sim time or an input that stops for this long (wall) is WARN, then STALE.
STALL_WARN_S = 0.5
STALL_STALE_S = 1.0


def diagnostic_status(
    node: Node, name: str, level: int, message: str, values: dict[str, Any]
) -> DiagnosticStatus:
    return DiagnosticStatus(
        level=bytes([level]),
        name=f"{node.get_fully_qualified_name()}: {name}",
        message=message,
        hardware_id=node.get_namespace().strip("/") or "ballplate",
        values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
    )


def publish_diagnostics(node: Node, publisher, statuses: list[DiagnosticStatus]) -> None:
    msg = DiagnosticArray(status=statuses)
    msg.header.stamp = node.get_clock().now().to_msg()
    publisher.publish(msg)


def age_text(age_s: float | None) -> str:
    """An input's age for a diagnostic value: seconds to the millisecond, "n/a" before
    the first arrival."""
    return "n/a" if age_s is None else f"{age_s:.3f}"


class Freshness:
    """How long ago (steady clock) an input last arrived or a time last advanced.

    Diagnostics only: nothing in the control path depends on it, so lockstep stays
    free of wall-clock time.
    """

    def __init__(self) -> None:
        self._last: float | None = None

    def touch(self) -> None:
        self._last = time.monotonic()

    def age_s(self) -> float | None:
        return None if self._last is None else time.monotonic() - self._last

    def level(self, stale_after_s: float = STALL_STALE_S,
              warn_after_s: float = STALL_WARN_S) -> int:
        """OK while fresh, WARN after ``warn_after_s``, STALE after ``stale_after_s``;
        OK before the first arrival (the node says what it waits for instead)."""
        age = self.age_s()
        if age is None or age < min(warn_after_s, stale_after_s):
            return OK
        return STALE if age >= stale_after_s else WARN


class Health:
    """One diagnostic status of a node, published with its level changes logged once.

    A condition that persists is reported at every diagnostics period but logged
    only when the level changes; a recovery to OK is logged once, as INFO.
    """

    def __init__(self, node: Node, name: str, publisher) -> None:
        self._node, self._name, self._pub = node, name, publisher
        self._level: int | None = None
        self._condition: str | None = None

    @property
    def level(self) -> int | None:
        return self._level

    def report(self, level: int, message: str, values: dict[str, Any],
               condition: str | None = None) -> None:
        """Publish the status; log it if the level (or, given, the ``condition``: the
        part of the message that names what is wrong, without its changing numbers)
        differs from the last report's."""
        log = self._node.get_logger()
        if (level, condition) != (self._level, self._condition):
            if level == OK and self._level is not None:
                log.info(f"recovered: {message}")
            elif level == ERROR:
                log.error(message)
            elif level in (WARN, STALE):
                log.warning(f"{LEVEL_NAMES[level]}: {message}")
            self._level, self._condition = level, condition
        values = {"level": LEVEL_NAMES[level], **values}
        status = diagnostic_status(self._node, self._name, level, message, values)
        publish_diagnostics(self._node, self._pub, [status])


def create_publisher(node: Node, tap, msg_type, topic: str, qos,
                     on_reader_matched: Callable[[], None] | None = None):
    """``node.create_publisher``, through ``tap`` when a composed process records some
    topics straight from its nodes (``compose --tap``; ``tap.wrap`` gives back the
    publisher, or one that hands its messages to the recorder too).
    ``on_reader_matched`` is called (in the node's executor) whenever a new reader
    matches the writer."""
    events = None
    if on_reader_matched is not None:
        from rclpy.event_handler import PublisherEventCallbacks

        def matched(status) -> None:
            if status.total_count_change > 0:
                on_reader_matched()

        events = PublisherEventCallbacks(matched=matched)
    publisher = node.create_publisher(msg_type, topic, qos, event_callbacks=events)
    return publisher if tap is None else tap.wrap(node, publisher)


def count_subscribers(node: Node, tap, topic: str) -> int:
    """``node.count_subscribers``, with the tap as one more subscriber of its topics."""
    tapped = tap is not None and tap.carries(node.resolve_topic_name(topic))
    return node.count_subscribers(topic) + tapped


class RigTopics:
    """The topics a rig serves, the simulated plant and the hardware driver alike
    (docs/interfaces.md): ``ball/position`` while the ball is on the plate and
    ``servo/state`` (the applied arm angles), both stamped t_k in the plate frame and
    sent as pre-serialised CDR (ballplate_common.cdr), so a controller, a recorder or
    a plot cannot tell the two rigs apart."""

    def __init__(self, node: Node, tap=None,
                 on_reader_matched: Callable[[], None] | None = None) -> None:
        self.measurement = create_publisher(node, tap, PointStamped, BALL_POSITION,
                                            CONTROL_PUB_QOS, on_reader_matched)
        self.servo_state = create_publisher(node, tap, JointState, SERVO_STATE, CONTROL_PUB_QOS)

    def publish_measurement(self, t_ns: int, position_m: tuple[float, float]) -> None:
        self.measurement.publish(cdr.stamped3(t_ns, FRAME_ID, *position_m))

    def publish_servo_state(self, t_ns: int, angles_rad: tuple[float, float]) -> None:
        """servo/state only while someone listens (a recorder, a plot): nothing in the
        loop reads it."""
        if self.servo_state.get_subscription_count():
            self.servo_state.publish(cdr.joint_state(
                t_ns, SERVO_JOINTS, (float(angles_rad[0]), float(angles_rad[1]))))


def period_mismatch(name: str, stamps_ns: list[int], h: float) -> str | None:
    """A reason if the spacing of consecutive stamps disagrees with h, else None.

    Uses the median spacing, so a dropped sample or a restart does not count; a
    5 % tolerance covers wall-clock jitter in realtime.
    """
    gaps = sorted(b - a for a, b in itertools.pairwise(stamps_ns) if b > a)
    if len(gaps) < 5:
        return None
    median_s = gaps[len(gaps) // 2] * 1e-9
    if abs(median_s - h) <= 0.05 * h:
        return None
    return f"{name} arrives every {median_s * 1e3:.3g} ms but h = {h * 1e3:.3g} ms here"


# ------------------------------------------------------------------------ main


def decoded(node: Node, topic: str, read: Callable[[bytes], Any],
            callback: Callable[[Any], None],
            on_undecodable: Callable[[], None] | None = None) -> Callable[[bytes], None]:
    """A raw subscription's callback: ``callback(read(data))``.  Bytes that do not
    decode (``cdr.CdrError``) are dropped, logged (throttled) and counted through
    ``on_undecodable``: a bad message must not end the node."""
    def on_data(data: bytes) -> None:
        try:
            fields = read(data)
        except cdr.CdrError as exc:
            if on_undecodable is not None:
                on_undecodable()
            node.get_logger().error(f"undecodable {topic} dropped: {exc}",
                                    throttle_duration_sec=5.0)
            return
        callback(fields)
    return on_data


class StopRequest:
    """SIGINT / SIGTERM as a flag that the spin loop checks between callbacks.

    Raising from a signal handler is not safe here: the exception can surface
    inside rclpy's C++ code (while it builds a message object) and come out as a
    RuntimeError traceback instead of a KeyboardInterrupt.  rclpy's own handler is
    no better: it shuts the context down under a running callback.
    """

    def __init__(self) -> None:
        self.requested = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._set)

    def _set(self, _signum, _frame) -> None:
        self.requested = True


def init_ros(args: list[str] | None) -> StopRequest:
    """rclpy with the project's DDS profile and without rclpy's signal handlers:
    Ctrl-C and SIGTERM set the StopRequest that the process's own loop checks, so it
    ends cleanly and keeps what it has."""
    use_project_dds_profile()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return StopRequest()


def start_tool_node(argv: list[str], name: str) -> tuple[Node, StopRequest]:
    """A command-line tool's node (record, play, level), after ``init_ros``."""
    stop = init_ros(argv)
    return Node(name), stop


#: Environment switch for the executor: ``single`` (default) or ``events``.
EXECUTOR_ENV = "BALLPLATE_EXECUTOR"
EXECUTORS = ("single", "events")


def make_executor(default: str = "events"):
    """The executor the nodes spin in (docs/interfaces.md, "Executor").

    rclpy's EventsExecutor by default: it takes a callback about twice as fast as
    the SingleThreadedExecutor, which makes the lockstep graph ~1.5× faster, ~2.5×
    when composed in one process.  Only its ``spin_once(timeout_sec=…)`` is used,
    since in this Jazzy build its ``spin()`` busy-spins and delivers nothing.  A
    node that needs a guard condition (the driver's serial reader thread wakes its
    executor through one, which the EventsExecutor refuses) passes
    ``default="single"``.  ``BALLPLATE_EXECUTOR=single|events`` overrides both.
    """
    choice = os.environ.get(EXECUTOR_ENV, default)
    if choice not in EXECUTORS:
        raise ConfigError(f"{EXECUTOR_ENV}={choice!r} must be one of {', '.join(EXECUTORS)}")
    if choice == "single":
        return SingleThreadedExecutor()
    return EventsExecutor()


def create_rearmed_timer(node: Node, period_s: float, callback):
    """A steady-clock timer that is reset or cancelled all the time (a deadline, a
    wait), on a clock of its own.

    rclpy's EventsExecutor looks again at every timer of a clock when one of them is
    reset, and a periodic timer that n such looks find due before its callback has
    run is called n times in a row, then not for n periods. Sharing a clock with the
    diagnostics and markers timers, a timer re-armed at every step made those come
    in back-to-back pairs and could silence them for seconds (docs/interfaces.md,
    "Executor"). The timer holds its clock.
    """
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


DDS_PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"


def use_project_dds_profile() -> None:
    """Load the project's Fast DDS profile in this process, before ``rclpy.init``.

    Its faster discovery announcements and writer heartbeats (the why is in the
    file) cut the time a restarted plant waits for its first command from 2-9 s to
    1-3 s.  A profile the user names in the variable wins; another RMW ignores it.
    """
    if os.environ.get(DDS_PROFILE_VARIABLE):
        return
    try:
        share = get_package_share_directory("ballplate_common")
    except PackageNotFoundError:
        return  # not installed through colcon: run with the DDS defaults
    path = os.path.join(share, "config", "fastdds.xml")
    if os.path.isfile(path):
        os.environ[DDS_PROFILE_VARIABLE] = path


def run(node_class: type[Node], args: list[str] | None = None,
        executor: str = "events", specs: Iterable[ParamSpec] = ()) -> int:
    """Spin one node; Ctrl-C (SIGINT) or SIGTERM exits 0 without a traceback.

    Invalid start-up parameters exit 2 with the reason.  ``executor``: see
    ``make_executor``. ``-h`` / ``--help`` (outside ``--ros-args``) prints the node's
    ``specs`` and exits 0, before anything starts (a port, DDS).
    """
    name = os.path.basename(sys.argv[0]) or node_class.__name__
    from rclpy.utilities import remove_ros_args

    if {"-h", "--help"} & set(remove_ros_args(sys.argv if args is None else args)[1:]):
        print(usage(name, node_class, specs))
        return 0
    return run_nodes([(name, node_class)], args, executor)


def usage(name: str, node_class: type[Node], specs: Iterable[ParamSpec]) -> str:
    """What ``--help`` prints: how to start the node and every parameter, as
    ``ros2 param describe`` shows it (type, default, range or choices, read-only)."""
    # Installed as ros2 run finds it: install/<package>/lib/<package>/<executable>.
    package = os.path.basename(os.path.dirname(os.path.abspath(sys.argv[0]))) or "<package>"
    module_doc = (sys.modules[node_class.__module__].__doc__ or "").strip().splitlines()
    lines = [f"usage: ros2 run {package} {name} [--ros-args -p NAME:=VALUE … "
             "--params-file FILE -r __ns:=/NAMESPACE]", "",
             *([module_doc[0].replace("``", ""), ""] if module_doc else []), "parameters:"]
    for spec in specs:
        limits = (f" in [{spec.min_value:g}, {spec.max_value:g}]"
                  if spec.min_value is not None and spec.max_value is not None else "")
        if spec.choices:
            limits = f" one of {', '.join(spec.choices)}"
        lines.append(f"  {spec.name} = {spec.default!r}{limits}"
                     f"{' (read-only)' if spec.read_only else ''}")
        lines.append(f"      {spec.description}")
    return "\n".join(lines)


#: Declared by the nodes of the wall-clock loop (driver, controller, reference) and by
#: the plant, which in realtime mode plays the rig's device.
REALTIME_PRIORITY = ParamSpec(
    "realtime_priority", 0,
    "SCHED_FIFO priority for every thread of this node's process, taken at start "
    "(0: normal scheduling). The hardware graphs start the loop's nodes at "
    f"{realtime.HOST_PRIORITY}; a user other than root needs an rtprio limit for it "
    "(README). Ignored on sim time (lockstep runs as fast as it can)",
    min_value=0, max_value=realtime.MAX_PRIORITY, read_only=True)


def take_realtime_priority(nodes: Iterable[Node]) -> None:
    """The highest ``realtime_priority`` among this process's ``nodes``, for all its
    threads (``ballplate_common.realtime``); the log says what came of it.

    A refusal is one warning, and the nodes run on at normal priority. On sim time the
    wall clock sets no deadline, and a lockstep loop at real-time priority would keep
    a core from everything else: there it is one warning too. A node that makes sim
    time (the lockstep plant) says so with a true ``makes_sim_time`` attribute.
    """
    asking = [(n.get_parameter(REALTIME_PRIORITY.name).value, n) for n in nodes
              if n.has_parameter(REALTIME_PRIORITY.name)]
    priority, node = max(asking, key=lambda a: a[0], default=(0, None))
    if priority <= 0:
        return
    log = node.get_logger()
    if node.get_parameter("use_sim_time").value:
        log.warning(f"realtime_priority {priority} ignored: this node runs on sim time")
        return
    if getattr(node, "makes_sim_time", False):
        log.warning(f"realtime_priority {priority} ignored: this node makes sim time "
                    "(lockstep)")
        return
    threads, refusal = realtime.use_fifo(priority)
    if refusal:
        log.warning(f"running at normal priority: {refusal}")
        return
    log.info(f"real time: SCHED_FIFO priority {priority} on this process's {threads} threads")


def run_nodes(factories: list[tuple[str, Callable[[], Node]]],
              args: list[str] | None = None, executor: str = "events") -> int:
    """Create the nodes in this order and spin them all under one executor.

    ``factories`` pairs a name for messages with what makes the node. Ctrl-C
    (SIGINT) or SIGTERM exits 0 without a traceback; a bad start-up parameter of any
    node, or a node that refuses to start (``refuse_start``), exits 2 with one line
    naming that node and the reason.
    """
    stop = init_ros(args)
    _refusals.clear()
    named: list[tuple[str, Node]] = []
    spinner = None
    code = 0
    half_built: list[Node] = []
    name = factories[0][0] if factories else ""
    try:
        spinner = make_executor(executor)
        for node_name, factory in factories:
            name = node_name  # the one whose parameters a ConfigError is about
            named.append((node_name, factory()))
            spinner.add_node(named[-1][1])
        take_realtime_priority(node for _name, node in named)
        while rclpy.ok() and not stop.requested:
            # A bounded wait, so a signal is acted on within 0.2 s even when idle.
            spinner.spin_once(timeout_sec=0.2)
            if _refusals:
                refused, error = _refusals[0]
                name = next(n for n, node in named if node is refused)
                raise error
    except ExternalShutdownException:
        pass
    except (ConfigError, ParameterException) as exc:
        # rclpy's own checks (type, range, read-only) raise ParameterException
        # subclasses at declare time; both kinds are a bad value, not a crash.
        reason = " ".join(str(exc).split())
        kind = "refused to start" if isinstance(exc, StartRefusedError) else "invalid parameters"
        print(f"{name}: {kind}: {reason}", file=sys.stderr)
        code = 2
        half_built = _half_built(exc, [node for _name, node in named])
    finally:
        _teardown(spinner, [node for _name, node in named], half_built)
    return code


def _half_built(exc: BaseException, built: list[Node]) -> list[Node]:
    """The nodes whose constructor ``exc`` came out of, from its traceback. Destroyed
    with the others, they go before rclpy shuts down; left to the interpreter's exit,
    their handles would go after the context's, in whatever order the collector
    takes them (rclpy destroys a node's entities before the node for a reason: out of
    order, DDS has hung there)."""
    found: list[Node] = []
    tb = exc.__traceback__
    while tb is not None:
        obj = tb.tb_frame.f_locals.get("self")
        if isinstance(obj, Node) and all(obj is not n for n in (*built, *found)):
            found.append(obj)
        tb = tb.tb_next
    return found


def _teardown(spinner, nodes: list[Node], half_built: list[Node]) -> None:
    """The nodes out of the executor, then destroyed (and those whose constructor
    raised, ``_half_built``), then rclpy shut down.

    From here on a second signal (a launcher repeating SIGINT, then SIGTERM) must
    not cut the teardown short; and rclpy's shutdown would put the default handlers
    back, under which it would kill the process. The executor lets go of each node
    before it is destroyed and is shut down, so that nothing of the EventsExecutor's
    reaches a destroyed node: without that, a plant refused within a second of its
    start (discovery still busy) once died of SIGSEGV instead of exiting 2.
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    for node in reversed(nodes):
        if spinner is not None:
            spinner.remove_node(node)
        node.destroy_node()
    for node in half_built:  # never added to the executor
        # rclpy's own destroy_node: a node's override may use what its constructor
        # never got to make (the live node's server, for one).
        Node.destroy_node(node)
    if spinner is not None:
        spinner.shutdown()
    if rclpy.ok():
        rclpy.shutdown(uninstall_handlers=False)
