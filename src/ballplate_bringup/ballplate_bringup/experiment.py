"""``identify`` without ``--from-bag``: the identification experiment on the running rig.

With the rig's graph running (driver, controller, reference; or the simulated plant
in ``mode: realtime``) and the ball on the plate, it

1. checks that the controller holds the ball (``ballplate_studies.experiment``), and
   refuses to go on if it does not;
2. starts the project's recorder on a new bag and moves the reference onto the
   experiment's path (``identify.experiment_reference``), keeping the reference's
   own parameters to put back;
3. publishes the random binary excitation on ``servo/excitation`` every sample for
   ``--duration`` s; the controller adds it to its commands
   (``ballplate_control.excitation``), so the bag's ``servo/command`` is what the fit
   needs;
4. stops the excitation, puts the reference back, closes the bag, and then fits it
   as ``--from-bag`` does.

Progress is printed every 5 s. Ctrl-C (or a ball that strays or leaves the screen)
stops the excitation at once (the controller's own commands follow within a sample,
and an excitation that stops coming is dropped by the controller after 0.1 s), puts
the reference back and keeps the bag.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ballplate_bringup.demo import recorder_argv, stop_recorder
from ballplate_bringup.graph import Processes
from ballplate_studies import identify as fit_mod
from ballplate_studies.experiment import Experiment, Phase

#: The reference's parameters the experiment changes, and puts back afterwards.
REFERENCE_PARAMS = ("trajectory", "speed", "waypoints")
SERVICE_WAIT_S = 10.0
RECORDER_WAIT_S = 20.0
PROGRESS_PERIOD_S = 5.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("the experiment (without --from-bag)")
    g.add_argument("--duration", type=float, default=60.0,
                   help="seconds of excitation (default %(default)s)")
    g.add_argument("--amplitude-rad", type=float, default=fit_mod.EXPERIMENT_AMPLITUDE_RAD,
                   help="the excitation's amplitude on each servo (rad, default %(default)s)")
    g.add_argument("--seed", type=int, default=3, help="the excitation's seed")
    g.add_argument("--bag", type=Path, default=None,
                   help="the bag to record (default identify_<time>/ here)")
    g.add_argument("--hold-band-mm", type=float, default=15.0,
                   help="the ball must be held this close to the reference first (mm)")
    g.add_argument("--abort-band-mm", type=float, default=50.0,
                   help="stop if the ball strays this far from the reference (mm)")
    g.add_argument("--wait-timeout", type=float, default=30.0,
                   help="refuse if the ball is not held within this long (s)")
    g.add_argument("--reference", default="reference", help="the reference node's name")
    g.add_argument("--controller", default="controller", help="the controller node's name")


def set_remote_parameters(node, target: str, values: dict, timeout_s: float) -> None:
    """Set ``values`` on ``target`` as one change (RuntimeError with its reason)."""
    import rclpy
    from rcl_interfaces.srv import SetParametersAtomically
    from rclpy.parameter import Parameter

    client = node.create_client(SetParametersAtomically,
                                f"{target}/set_parameters_atomically")
    if not client.wait_for_service(timeout_sec=timeout_s):
        raise RuntimeError(f"{target} did not offer set_parameters_atomically")
    msgs = [Parameter(n, value=list(v) if isinstance(v, tuple) else v).to_parameter_msg()
            for n, v in values.items()]
    future = client.call_async(SetParametersAtomically.Request(parameters=msgs))
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)
    result = future.result()
    if result is None or not result.result.successful:
        why = "no answer" if result is None else result.result.reason
        raise RuntimeError(f"{target} refused {sorted(values)}: {why}")


class ExperimentNode:
    """The tool's node: hears the ball and the reference, publishes the excitation."""

    def __init__(self, node, experiment: Experiment) -> None:
        from geometry_msgs.msg import PointStamped
        from sensor_msgs.msg import JointState

        from ballplate_common import node_common as nc

        self.node, self.experiment, self._nc = node, experiment, nc
        self._msg = JointState()
        self._msg.name = list(nc.SERVO_JOINTS)
        self.pub = node.create_publisher(JointState, nc.SERVO_EXCITATION, nc.CONTROL_QOS)
        node.create_subscription(PointStamped, nc.BALL_POSITION, self._on_ball, nc.CONTROL_QOS)
        node.create_subscription(PointStamped, nc.REFERENCE, self._on_reference,
                                 nc.CONTROL_QOS)

    def _on_ball(self, m) -> None:
        self.experiment.reading((m.point.x, m.point.y), time.monotonic())

    def _on_reference(self, m) -> None:
        self.experiment.reference((m.point.x, m.point.y))

    def publish(self, angles) -> None:
        self._msg.header.stamp = self.node.get_clock().now().to_msg()
        self._msg.position = [float(angles[0]), float(angles[1])]
        self.pub.publish(self._msg)


def check_options(args: argparse.Namespace) -> None:
    """ValueError naming the option that cannot be run."""
    from ballplate_control.excitation import MAX_EXCITATION_RAD

    if not 0 < args.amplitude_rad <= MAX_EXCITATION_RAD:
        raise ValueError(f"--amplitude-rad must be in (0, {MAX_EXCITATION_RAD:.4g}] rad, "
                         f"got {args.amplitude_rad:g}")
    if args.bag is not None and args.bag.exists():
        raise ValueError(f"--bag {args.bag} exists: the recorder writes a new bag")
    for flag, value in (("--duration", args.duration), ("--hold-band-mm", args.hold_band_mm),
                        ("--abort-band-mm", args.abort_band_mm),
                        ("--wait-timeout", args.wait_timeout)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{flag} must be a number > 0, got {value:g}")


def _experiment(args: argparse.Namespace, h: float) -> Experiment:
    return Experiment(args.duration, h, amplitude_rad=args.amplitude_rad, seed=args.seed,
                      hold_band_m=args.hold_band_mm * 1e-3,
                      abort_band_m=args.abort_band_mm * 1e-3, wait_timeout_s=args.wait_timeout)


def run(argv: list[str], args: argparse.Namespace) -> tuple[int, Path | None]:
    """The experiment on the running graph: (exit code, the bag recorded or None).
    0: the excitation ran its course; 1: refused or aborted; 130: Ctrl-C."""
    import rclpy

    from ballplate_common import node_common as nc

    node, stop = nc.start_tool_node(argv, "identify")
    try:
        try:
            hint = "is the rig's graph running?"
            saved = nc.remote_parameters(node, args.reference, (*REFERENCE_PARAMS, "h"),
                                         SERVICE_WAIT_S, "reference node", hint)
            limit = nc.remote_parameters(node, args.controller, ("u_limit_rad",),
                                         SERVICE_WAIT_S, "controller node",
                                         hint)["u_limit_rad"]
        except RuntimeError as exc:
            print(f"identify: {exc}", file=sys.stderr)
            return 1, None
        experiment = _experiment(args, saved.pop("h"))
        tool = ExperimentNode(node, experiment)
        held = _spin(node, tool, stop, (Phase.WAITING,))
        if held != 0:
            return held, None
        bag = args.bag or Path(time.strftime("identify_%Y%m%d_%H%M%S"))
        return _recorded(node, tool, stop, saved, bag, limit, args), bag
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


def _recorded(node, tool: ExperimentNode, stop, saved: dict, bag: Path, limit: float,
              args: argparse.Namespace) -> int:
    """The recorder on, the reference on the path, the excitation; everything put back."""
    import os

    experiment = tool.experiment
    recorder = Processes()
    before = node.count_subscribers(tool.pub.topic_name)
    recorder.start("recorder", recorder_argv(bag, experiment.h, limit, "identification"),
                   dict(os.environ))
    try:
        if not _wait_for(node, lambda: node.count_subscribers(tool.pub.topic_name) > before,
                         RECORDER_WAIT_S, stop):
            if stop.requested:
                print("identify: stopped before the excitation", file=sys.stderr)
                return 130
            print(f"identify: the recorder did not subscribe within {RECORDER_WAIT_S:g} s",
                  file=sys.stderr)
            return 1
        path = fit_mod.experiment_reference(experiment.h)
        set_remote_parameters(node, args.reference, {
            "trajectory": path.trajectory, "speed": path.speed,
            "waypoints": list(path.waypoints)}, SERVICE_WAIT_S)
        try:
            experiment.start(time.monotonic())
            return _spin(node, tool, stop, (Phase.EXCITING,))
        finally:
            tool.publish((0.0, 0.0))
            set_remote_parameters(node, args.reference, saved, SERVICE_WAIT_S)
            print(f"identify: excitation off, the reference back to {saved['trajectory']}",
                  flush=True)
    except RuntimeError as exc:
        print(f"identify: {exc}", file=sys.stderr)
        return 1
    finally:
        codes = stop_recorder(recorder)
        print(f"identify: bag {bag} closed (recorder exit {codes.get('recorder')})",
              flush=True)


def _wait_for(node, condition, timeout_s: float, stop) -> bool:
    import rclpy

    end = time.monotonic() + timeout_s
    while not condition():
        if stop.requested or time.monotonic() > end:
            return False
        rclpy.spin_once(node, timeout_sec=0.05)
    return True


def _spin(node, tool: ExperimentNode, stop, phases: tuple[Phase, ...]) -> int:
    """Spin while the experiment is in one of ``phases``, publishing its excitation
    every sample while it excites: 0 when it moved on to ready or done, 1 refused or
    aborted, 130 Ctrl-C."""
    import rclpy

    experiment = tool.experiment
    h = experiment.h
    if Phase.WAITING in phases:
        print(f"identify: waiting for the ball to be held within "
              f"{experiment.hold_band_m * 1e3:g} mm of the reference", flush=True)
    else:
        print(f"identify: exciting ±{experiment.signal.max():g} rad for "
              f"{experiment.duration_s:g} s", flush=True)
    next_tick = next_report = time.monotonic()
    while experiment.phase in phases:
        if stop.requested:
            experiment.stop()
            break
        rclpy.spin_once(node, timeout_sec=max(0.0, next_tick - time.monotonic()))
        now = time.monotonic()
        if now >= next_tick:
            angles = experiment.tick(now)
            if experiment.phase is Phase.EXCITING:  # nothing on the topic before
                tool.publish(angles)
            next_tick = max(next_tick + h, now)
        if now >= next_report:
            _progress(experiment, now)
            next_report += PROGRESS_PERIOD_S
    if experiment.phase in (Phase.READY, Phase.DONE):
        return 0
    print(f"identify: {experiment.phase.value}: {experiment.why}", file=sys.stderr)
    return 130 if stop.requested else 1


def _progress(experiment: Experiment, now: float) -> None:
    where = ("no ball reading yet" if experiment.distance_m is None
             else f"ball {experiment.distance_m * 1e3:.1f} mm from the reference")
    print(f"identify: {experiment.phase.value}, {experiment.elapsed_s(now):.0f} of "
          f"{experiment.duration_s:g} s excited, {where}", flush=True)
