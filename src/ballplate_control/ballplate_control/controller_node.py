"""``controller`` node: the consecutive compensator (or a baseline) between topics.

On each ``ball/position`` it pairs the measurement with the reference of the same
stamp: in lockstep it waits for that one (exact-time sync; only past the generous
``sync_timeout_s`` the latest one, logged as an ERROR and counted; docs/interfaces.md,
"Lockstep timing"), on the wall clock it takes the reference interpolated or
extrapolated to the measurement's stamp (``reference_sync``), computes u
and publishes ``servo/command`` stamped with the measurement's stamp, plus
``controller/error`` while something subscribes to it, and with the compensator's
adaptation on (Remark 2) its adapted gain on ``controller/kappa``. On the wall clock its
``/diagnostics`` give each sample's delays to the points it passes here
(``ballplate_common.hops``).  With no measurement for
longer than ``lost_timeout_s`` it levels the plate (the algorithm's lost-ball
handling). An identification experiment's ``servo/excitation`` is added to each
answer while it is fresh (``ballplate_control.excitation``).

Inputs are checked at the boundary: a non-finite or off-plate measurement
(beyond ``measurement_bound_m``) and a non-finite reference are dropped, counted
and logged.  A stamp that goes backwards is a restart of the plant or the
reference: the stored references after it are forgotten and, for a measurement,
every law starts afresh, so a restarted plant is answered from its t_0 on.  Those
decisions, and the pairing itself, are ``ballplate_control.pairing``'s: the node
decodes, asks it, steps the law and encodes.

Parameters: ``algorithm`` picks the law (switchable live, bumplessly); the settings
shared by every law (``ballplate_control.law.LawParams``) sit at the top level (``h``,
``direction``, ``u_limit_rad`` …) and each law's own gains under
``<algorithm>.<axis>.<name>``, x and y separately.
Every change is validated as a whole set and applied at the next sample.
"""

from __future__ import annotations

import math
import statistics
import time

from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ballplate_common import cdr
from ballplate_common import node_common as nc
from ballplate_common.hops import AnswerMarks
from ballplate_control.algorithms import (
    ALGORITHMS,
    NAMES,
    SPECS,
    ControllerConfig,
    build_config,
)
from ballplate_control.compensator import default_params
from ballplate_control.excitation import MAX_EXCITATION_RAD, Excitation
from ballplate_control.pairing import (
    NON_FINITE_MEASUREMENT,
    Action,
    Decision,
    MeasurementPairing,
    Sample,
    pairing_mode,
)


class ControllerNode(Node):
    def __init__(self, tap=None, **node_options) -> None:
        # node_options: rclpy Node keywords (cli_args …) and tap, as `compose` passes them.
        super().__init__("controller", **node_options)
        self._config = nc.declared_config(self, SPECS, build_config)
        nc.declare(self, [nc.REALTIME_PRIORITY])
        self._sim_time = sim_time = bool(self.get_parameter("use_sim_time").value)
        self._controllers = {
            algo: ctrl_cls(*self._config.params[algo])
            for algo, (_, ctrl_cls) in ALGORITHMS.items()
        }
        self._active = self._config.algorithm
        self._adapting = self._adapts()
        self._pending: ControllerConfig | None = None
        self._last_answer: bytes | None = None  # the last command's bytes, for a repeat
        self._last_meas_ns: int | None = None
        self._last_u = (0.0, 0.0)
        self._lost_reported = False
        # Diagnostic counters: the window ones reset every report, the others count on.
        self._window_commands = self._window_saturated = 0
        self._window_dt: list[float] = []
        self._commands = self._undecodable = 0
        # Each sample's way through here (hops.py): a sim-time stamp is no host instant.
        self._hops = None if sim_time else AnswerMarks()
        self._meas_fresh, self._ref_fresh = nc.Freshness(), nc.Freshness()
        self._excitation = Excitation()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)

        q = nc.CONTROL_QOS
        self._create_publishers(tap)
        # Raw subscriptions: the per-step messages are read by layout (ballplate_common.cdr).
        self.create_subscription(PointStamped, nc.BALL_POSITION,
                                 self._decoded(nc.BALL_POSITION, self._on_measurement), q, raw=True)
        self.create_subscription(PointStamped, nc.REFERENCE,
                                 self._decoded(nc.REFERENCE, self._on_reference), q, raw=True)
        self.create_subscription(JointState, nc.SERVO_EXCITATION, nc.decoded(
            self, nc.SERVO_EXCITATION, cdr.read_joint_state, self._on_excitation,
            self._count_undecodable), q, raw=True)
        self._accel_sub = None
        self._update_accel_subscription()
        self._pairing = MeasurementPairing(
            self._pairing_mode(), self._config.measurement_bound_m, self._accel_sub is not None
        )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # Armed only while a measurement waits for its reference (no polling), up to
        # once a sample: it keeps off the diagnostics' clock.
        self._sync_timer = nc.create_rearmed_timer(
            self, max(self._config.sync_timeout_s, 1e-4), self._on_sync_timeout)
        self._sync_timer.cancel()
        self._health = nc.Health(self, "controller", self._diag_pub)
        self.create_timer(nc.DIAGNOSTICS_PERIOD_S, self._on_diagnostics, clock=steady)
        # The lost-ball watchdog runs on the node clock (sim time in lockstep) and is
        # pushed back by every measurement, so it only fires when they stop.
        self._watchdog = self.create_timer(self._lost_timeout_s(), self._on_watchdog)
        self._rho_note = ""  # what a ρ change brought along, to log once it is accepted
        nc.validated_update(
            self, lambda: nc.current_values(self, NAMES), build_config, self._accept, SPECS
        )
        self.add_pre_set_parameters_callback(self._complete_rho_change)
        self.get_logger().info(f"{self._active} controller, h = {self._config.h * 1e3:g} ms")

    def _create_publishers(self, tap) -> None:
        pq = nc.CONTROL_PUB_QOS
        self._cmd_pub = nc.create_publisher(self, tap, JointState, nc.SERVO_COMMAND, pq)
        self._err_pub = nc.create_publisher(self, tap, Vector3Stamped, nc.CONTROLLER_ERROR, pq)
        self._kappa_pub = nc.create_publisher(self, tap, Vector3Stamped, nc.CONTROLLER_KAPPA,
                                              pq)
        self._diag_pub = nc.create_publisher(
            self, tap, nc.DiagnosticArray, nc.DIAGNOSTICS, nc.DIAGNOSTICS_QOS)

    # ------------------------------------------------------------- parameters
    def _accept(self, config: ControllerConfig) -> None:
        self._pending = config
        if self._rho_note:  # said only now: a rejected set changes nothing
            self.get_logger().info(self._rho_note)
            self._rho_note = ""

    def _complete_rho_change(self, params: list[Parameter]) -> list[Parameter]:
        """A ρ change alone (``ros2 param set … consecutive.x.rho 3``) brings the tuned
        default c and d of that ρ along, so it is a valid set; a request that names
        c or d itself keeps the values it gives (docs/tuning.md, "Changing ρ")."""
        names = {p.name for p in params}
        extra = []
        for p in params:
            prefix, _, field = p.name.rpartition(".")
            if field != "rho" or not prefix.startswith("consecutive."):
                continue
            try:
                defaults = default_params(int(p.value))
            except (TypeError, ValueError):
                continue  # the validation rejects it with the reason
            for name, length in (("c", p.value - 1), ("d", p.value)):
                full = f"{prefix}.{name}"
                if full not in names and len(self.get_parameter(full).value) != length:
                    extra.append(Parameter(full, value=[float(v) for v in getattr(defaults, name)]))
        # Logged by _accept once the whole set has passed validation.
        self._rho_note = ("ρ change: " + ", ".join(f"{q.name} = {list(q.value)}" for q in extra)
                          + " (tuned defaults for that ρ)") if extra else ""
        return list(params) + extra

    def _apply_pending(self, t: float, y, y_m, ydd_m) -> None:
        new, self._pending = self._pending, None
        for algo, ctrl in self._controllers.items():
            if new.params[algo] != self._config.params[algo]:
                ctrl.set_params(*new.params[algo])
        if new.algorithm != self._active:
            # Bumpless transfer: the new law continues from the last command.
            self._controllers[new.algorithm].bumpless_from(self._last_u, t, y, y_m, ydd_m)
            self.get_logger().info(f"algorithm {self._active} → {new.algorithm}")
            self._active = new.algorithm
        self._config = new
        self._adapting = self._adapts()
        self._update_accel_subscription()
        self._pairing.configure(
            self._pairing_mode(), new.measurement_bound_m, self._accel_sub is not None
        )
        self._sync_timer.timer_period_ns = round(max(new.sync_timeout_s, 1e-4) * 1e9)
        self._watchdog.timer_period_ns = round(self._lost_timeout_s() * 1e9)

    def _needs_accel(self) -> bool:
        # ÿ_m enters only the feed-forward and the LQR's estimator prediction.
        return self._active == "lqr" or self._config.params[self._active][0].feedforward

    def _update_accel_subscription(self) -> None:
        """Listen to reference/accel only while the running law uses it: one callback
        fewer per sample otherwise, which the lockstep speed feels."""
        if self._needs_accel() and self._accel_sub is None:
            self._accel_sub = self.create_subscription(
                Vector3Stamped, nc.REFERENCE_ACCEL,
                self._decoded(nc.REFERENCE_ACCEL, self._on_accel), nc.CONTROL_QOS, raw=True
            )
        elif not self._needs_accel() and self._accel_sub is not None:
            self.destroy_subscription(self._accel_sub)
            self._accel_sub = None

    def _pairing_mode(self) -> str:
        return pairing_mode(self._config.reference_sync, self._sim_time)

    # ------------------------------------------------------------------ inputs
    def _decoded(self, topic: str, callback):
        """A raw PointStamped/Vector3Stamped subscription's callback (node_common.decoded)."""
        return nc.decoded(self, topic, cdr.read_stamped3, callback, self._count_undecodable)

    def _count_undecodable(self) -> None:
        self._undecodable += 1

    def _steady_s(self) -> float:
        return self._steady.now().nanoseconds * 1e-9

    def _on_excitation(self, msg) -> None:
        angles = msg.positions if tuple(msg.names) == nc.SERVO_JOINTS else ()
        if not self._excitation.receive(angles, self._steady_s()):
            self.get_logger().warning(
                f"servo/excitation refused: not two angles named {list(nc.SERVO_JOINTS)} "
                f"within ±{math.degrees(MAX_EXCITATION_RAD):g}°", throttle_duration_sec=5.0)

    def _on_reference(self, msg: cdr.Stamped3) -> None:
        decision = self._pairing.on_reference(msg.stamp_ns, (msg.x, msg.y))
        if decision.action is Action.DROPPED:
            self.get_logger().error(
                f"non-finite reference {(msg.x, msg.y)} at t = {msg.stamp_ns * 1e-9:.3f} s "
                "dropped", throttle_duration_sec=5.0,
            )
            return
        self._ref_fresh.touch()
        self._act(decision)

    def _on_accel(self, msg: cdr.Stamped3) -> None:
        decision = self._pairing.on_accel(msg.stamp_ns, (msg.x, msg.y))
        if decision.action is Action.DROPPED:
            self.get_logger().error(
                f"non-finite reference acceleration {(msg.x, msg.y)} at t = "
                f"{msg.stamp_ns * 1e-9:.3f} s dropped", throttle_duration_sec=5.0,
            )
            return
        self._act(decision)

    def _restart(self, answered_ns: int, t_ns: int) -> None:
        """ball/position went back in time: the plant was restarted.  Start afresh."""
        self.get_logger().warning(
            f"ball/position went back from t = {answered_ns * 1e-9:.3f} s to "
            f"{t_ns * 1e-9:.3f} s: the plant restarted; resetting the controller"
        )
        for ctrl in self._controllers.values():
            ctrl.reset()
        self._sync_timer.cancel()  # the measurement it waited for belongs to the old run
        self._last_answer = None
        self._last_meas_ns = None
        self._last_u = (0.0, 0.0)
        self._window_dt = []

    def _on_measurement(self, msg: cdr.Stamped3) -> None:
        t_ns, y = msg.stamp_ns, (msg.x, msg.y)
        if self._hops is not None:
            self._hops.entered(t_ns, time.time_ns())
        decision = self._pairing.on_measurement(t_ns, y)
        if decision.restarted_from_ns is not None:
            self._restart(decision.restarted_from_ns, t_ns)
        if decision.action is Action.REPEAT:
            # The lockstep plant re-offers a step while the graph connects, maybe
            # because our answer reached it before it was listening: the same answer.
            if self._last_answer is not None:
                self._cmd_pub.publish(self._last_answer)
            return
        if decision.action is Action.DROPPED:
            self._log_dropped_measurement(decision.reason, y)
            return
        self._meas_fresh.touch()
        if self._last_meas_ns is not None:
            self._window_dt.append((t_ns - self._last_meas_ns) * 1e-9)
        self._last_meas_ns = t_ns
        self._watchdog.reset()
        self._act(decision)

    def _log_dropped_measurement(self, reason: str, y) -> None:
        if reason == NON_FINITE_MEASUREMENT:
            self.get_logger().warning("non-finite ball/position dropped", throttle_duration_sec=5)
            return
        bx, by = self._config.measurement_bound_m
        self.get_logger().warning(
            f"ball/position ({y[0]:.4g}, {y[1]:.4g}) m is off the plate "
            f"(measurement_bound_m = [{bx}, {by}]): dropped", throttle_duration_sec=5.0,
        )

    def _lost_timeout_s(self) -> float:
        return self._config.params[self._active][0].lost_timeout_s

    def _u_limit_rad(self) -> float:
        return self._config.params[self._active][0].u_limit_rad

    def _on_sync_timeout(self) -> None:
        self._sync_timer.cancel()
        self._act(self._pairing.on_sync_timeout())

    def _act(self, decision: Decision) -> None:
        """Carry out what the pairing decided about a waiting measurement."""
        if decision.action is Action.WAIT:
            # For y_m(t_k) and ÿ_m(t_k), at most sync_timeout_s.
            if self._sync_timer.is_canceled():
                self._sync_timer.reset()
        elif decision.action is Action.READY:
            sample = decision.sample
            if decision.fell_back:
                # Only after the generous timeout: the pairing now depends on wall
                # time, so the run is no longer deterministic. Say so loudly.
                self.get_logger().error(
                    f"no reference stamped t = {sample.t:.3f} s within "
                    f"{self._config.sync_timeout_s} s: using the latest "
                    f"({self._pairing.fallbacks} fallbacks so far)", throttle_duration_sec=5.0,
                )
            self._sync_timer.cancel()
            self._answer(sample)

    # ----------------------------------------------------------------- output
    def _answer(self, sample: Sample) -> None:
        t, y, y_m, ydd_m = sample.t, sample.y, sample.y_m, sample.ydd_m
        if self._pending is not None:
            self._apply_pending(t, y, y_m, ydd_m)
        ctrl = self._controllers[self._active]
        u = self._excitation.added(ctrl.step(t, y, y_m, ydd_m), self._u_limit_rad(),
                                   self._steady_s())
        self._last_answer = self._publish_command(sample.t_ns, u, ctrl.saturated)
        if self._hops is not None:
            self._hops.answered(sample.t_ns, time.time_ns())
        # controller/error only while someone listens (a recorder, a plot).
        if self._err_pub.get_subscription_count():
            self._err_pub.publish(
                cdr.stamped3(sample.t_ns, nc.FRAME_ID, y[0] - y_m[0], y[1] - y_m[1])
            )
        gains = self._adapted_gains()
        if gains is not None and self._kappa_pub.get_subscription_count():
            self._kappa_pub.publish(cdr.stamped3(sample.t_ns, nc.FRAME_ID, *gains))
        self._lost_reported = False

    def _adapts(self) -> bool:
        """Whether the running law is the compensator adapting either axis (decided
        when a set is accepted, not on every answer)."""
        return self._active == "consecutive" and any(
            p.adaptation != "none" for p in self._config.params["consecutive"])

    def _adapted_gains(self) -> tuple[float, float] | None:
        """(κ̂_x, κ̂_y) in rad/m while the running compensator adapts either axis."""
        if not self._adapting:
            return None
        ctrl = self._controllers["consecutive"]
        return (ctrl.x.kappa_hat, ctrl.y.kappa_hat)

    def _publish_command(self, t_ns: int, u, saturated) -> bytes:
        """servo/command as pre-serialised CDR (returned: a repeat sends it again)."""
        msg = cdr.joint_state(t_ns, nc.SERVO_JOINTS, (float(u[0]), float(u[1])))
        self._cmd_pub.publish(msg)
        self._last_u = (float(u[0]), float(u[1]))
        self._commands += 1
        self._window_commands += 1
        self._window_saturated += bool(saturated[0] or saturated[1])
        return msg

    def _on_watchdog(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        if self._last_meas_ns is None:
            return
        ctrl = self._controllers[self._active]
        if now_ns - self._last_meas_ns < self._lost_timeout_s() * 1e9 * 0.999:
            return
        u = ctrl.step(now_ns * 1e-9, None, (0.0, 0.0), (0.0, 0.0))
        if not self._lost_reported:
            self.get_logger().warning("no ball measurement: levelling the plate")
            self._lost_reported = True
        self._publish_command(now_ns, u, ctrl.saturated)

    def _on_diagnostics(self) -> None:
        h = self._config.h
        dts = self._window_dt
        share = self._window_saturated / self._window_commands if self._window_commands else 0.0
        jitter_max = max((abs(d - h) for d in dts), default=0.0)
        jitter_std = statistics.pstdev(dts) if len(dts) > 1 else 0.0
        now_ns = self.get_clock().now().nanoseconds
        age = None if self._last_meas_ns is None else (now_ns - self._last_meas_ns) * 1e-9
        lost = self._controllers[self._active].lost
        stale = [(name, fresh) for name, fresh in (("ball/position", self._meas_fresh),
                                                  ("reference", self._ref_fresh))
                 if fresh.level() != nc.OK]
        pairing = self._pairing
        gains = self._adapted_gains()
        mismatch = (nc.period_mismatch("ball/position", pairing.measurement_stamps_ns, h)
                    or nc.period_mismatch("reference", pairing.reference_stamps_ns, h))
        level, message = nc.OK, f"{self._active} tracking"
        if self._last_meas_ns is None:
            level, message = nc.WARN, "waiting for ball/position"
        elif stale:
            name, fresh = max(stale, key=lambda item: item[1].level())
            level, message = fresh.level(), f"no {name} for {fresh.age_s():.1f} s"
        elif mismatch:
            level, message = nc.WARN, f"sample period mismatch: {mismatch}"
        elif lost:
            level, message = nc.WARN, "ball lost: plate levelled"
        elif share > 0.5:
            level, message = nc.WARN, f"servo saturated {share:.0%} of samples"
        self._health.report(level, message, {
            "algorithm": self._active,
            "saturation_share": f"{share:.3f}",
            "measurement_age_s": nc.age_text(age),
            # The inputs' ages WARN and STALE are judged on: on the steady clock, which
            # goes on while sim time stands still with /clock (measurement_age_s's).
            "ball_position_steady_age_s": nc.age_text(self._meas_fresh.age_s()),
            "reference_steady_age_s": nc.age_text(self._ref_fresh.age_s()),
            "dt_jitter_max_s": f"{jitter_max:.6f}",
            "dt_jitter_std_s": f"{jitter_std:.6f}",
            "commands": self._commands,
            "sync_fallbacks": pairing.fallbacks,
            "duplicate_measurements": pairing.duplicates,
            "restarts": pairing.restarts,
            "outliers_rejected": sum(c.outliers_rejected for c in self._controllers.values()),
            **{f"dropped_{k}": v for k, v in pairing.dropped.items()},
            "dropped_undecodable": self._undecodable,
            "reference_sync": pairing.mode,
            # Stamp pairing: how each sample's reference was found (reference_at_stamp).
            "reference_interpolated": pairing.reference_track.interpolated,
            "reference_extrapolated": pairing.reference_track.extrapolated,
            "reference_held": pairing.reference_track.held,
            "excitation_rad": ("off" if not self._excitation.fresh(self._steady_s()) else
                               "{:.4f}, {:.4f}".format(*self._excitation.current(
                                   self._steady_s()))),
            "excitation_refused": self._excitation.refused,
            "kappa_adapted": "off" if gains is None else "{:.4g}, {:.4g}".format(*gains),
            **(self._hops.values() if self._hops is not None else {}),
        })
        self._window_commands = self._window_saturated = 0
        self._window_dt = []


def main(args: list[str] | None = None) -> int:
    return nc.run(ControllerNode, args, specs=(*SPECS, nc.REALTIME_PRIORITY))


if __name__ == "__main__":
    raise SystemExit(main())
