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
* ``/clock``: RELIABLE, KEEP_LAST 1 for the publisher; rclpy's own time source
  subscribes BEST_EFFORT depth 1, which matches it.
"""

from __future__ import annotations

import math
import os
import signal
import sys
from collections.abc import Callable, Iterable
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ballplate_common.params import (  # noqa: F401 (re-exported for the nodes)
    ParamSpec,
    dataclass_specs,
    dataclass_values,
)

FRAME_ID = "plate"

# Topic names, all relative so `-r __ns:=/plate2` moves a whole rig (DESIGN §3).
BALL_POSITION = "ball/position"
REFERENCE = "reference"
REFERENCE_ACCEL = "reference/accel"
SERVO_COMMAND = "servo/command"
SERVO_STATE = "servo/state"
CONTROLLER_ERROR = "controller/error"
PLATE_MARKERS = "plate/markers"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"
SERVO_JOINTS = ("servo_x", "servo_y")

CONTROL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE
)
# Recorders keep a deep queue of their own: they may fall behind the loop for a
# while (they run at lower priority) but must lose nothing.
RECORDER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE
)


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
    """Declare every spec on ``node``; return the values in force (overrides applied)."""
    values = {}
    for spec in specs:
        param = node.declare_parameter(spec.name, spec.default, descriptor(spec))
        values[spec.name] = param.value
    return values


def validated_update(
    node: Node,
    current: Callable[[], dict[str, Any]],
    build: Callable[[dict[str, Any]], Any],
    accept: Callable[[Any], None],
) -> None:
    """Validate every live change as a whole set (DESIGN §8).

    ``build(values)`` turns the complete proposed set into a config object, raising
    ValueError with a human reason if the set is invalid; the change is then
    rejected and the node keeps running with what it had.  On success ``accept``
    receives the new config, which the node applies at its next sample.
    """

    def on_set(params) -> SetParametersResult:
        proposed = dict(current())
        for p in params:
            proposed[p.name] = p.value
        try:
            config = build(proposed)
        except (ValueError, TypeError) as exc:
            node.get_logger().warning(f"rejected parameter change: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        accept(config)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)


def current_values(node: Node, names: Iterable[str]) -> dict[str, Any]:
    return {n: node.get_parameter(n).value for n in names}


class ConfigError(Exception):
    """Invalid start-up parameters: the node reports the reason and exits 2."""


# ------------------------------------------------------------------ diagnostics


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


# DiagnosticStatus levels as ints (the message stores them as one byte).
OK, WARN, ERROR, STALE = 0, 1, 2, 3


# ------------------------------------------------------------------------ main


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


def run(node_class: type[Node], args: list[str] | None = None) -> int:
    """Spin one node; Ctrl-C (SIGINT) or SIGTERM exits 0 without a traceback.

    Invalid start-up parameters exit 2 with the reason.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest()
    node = None
    code = 0
    try:
        node = node_class()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not stop.requested:
            # A bounded wait, so a signal is acted on within 0.2 s even when idle.
            executor.spin_once(timeout_sec=0.2)
    except ExternalShutdownException:
        pass
    except ConfigError as exc:
        name = os.path.basename(sys.argv[0]) or node_class.__name__
        print(f"{name}: invalid parameters: {exc}", file=sys.stderr)
        code = 2
    finally:
        # From here on a second signal (a launcher repeating SIGINT, then SIGTERM)
        # must not cut the teardown short; and rclpy's shutdown would put the
        # default handlers back, under which it would kill the process.
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown(uninstall_handlers=False)
    return code
