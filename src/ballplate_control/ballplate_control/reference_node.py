"""``reference`` node: publishes y_m and ÿ_m every h (the paper's eqs. (2), (31)).

With ``use_sim_time`` it follows ``/clock`` and publishes y_m(t_k) as soon as the
clock reaches t_k, stamped exactly t_k, with the trajectory's time origin at t = 0;
on the wall clock it runs a timer at h and the first sample is the origin.  A
``/clock`` that goes backwards is a restarted simulation: the reference starts
again from t = 0.  On the wall clock the samples are stamped on the timer's grid
t_0 + k·h, and a late callback also publishes the instants it skipped (up to
``CATCH_UP_S``; ``sample_grid``), so a busy machine delays references but leaves no
gap in their stamps.  ``plate_half_extent`` is the physical plate and read-only.
``reference/accel`` is published only while something subscribes to it (a
controller whose law uses ÿ_m, a recorder).
"""

from __future__ import annotations

from collections import deque
from dataclasses import fields

from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from ballplate_common import cdr
from ballplate_common import node_common as nc
from ballplate_control.sample_grid import SampleGrid
from ballplate_control.trajectories import (
    REFERENCE_MODELS,
    TRAJECTORIES,
    Kinematics,
    ReferenceConfig,
    ReferenceGenerator,
)

_D = ReferenceConfig()
# A late wall-clock callback publishes the grid instants it skipped, up to this far
# back; a longer stall gives the rest up (counted): a burst of stale references
# would only delay the fresh one.
CATCH_UP_S = 0.5
SPECS = (
    nc.ParamSpec("trajectory", _D.trajectory, "reference path", choices=TRAJECTORIES),
    nc.ParamSpec("h", _D.h, "sample period (s); the rig's, so read-only", 1e-4, 1.0,
                 read_only=True),
    nc.ParamSpec("center", list(_D.center), "centre of circle/figure8/square (m, plate frame)"),
    nc.ParamSpec("setpoint", list(_D.setpoint), "target of the setpoint trajectory (m)"),
    nc.ParamSpec("radius", _D.radius, "circle radius (m); the paper's eq. (31): 0.06", 1e-4, 1.0),
    nc.ParamSpec("omega", _D.omega, "circle / figure8 angular rate (rad/s)", 1e-3, 50.0),
    nc.ParamSpec("figure8_half_width", _D.figure8_half_width, "figure8 half width (m)", 1e-4, 1.0),
    nc.ParamSpec("square_half_side", _D.square_half_side, "square half side (m)", 1e-4, 1.0),
    nc.ParamSpec(
        "square_corner_radius", _D.square_corner_radius, "square corner radius (m)", 1e-4, 1.0
    ),
    nc.ParamSpec("speed", _D.speed, "square / min_jerk peak path speed (m/s)", 1e-4, 5.0),
    nc.ParamSpec(
        "waypoints", list(_D.waypoints), "min_jerk waypoints, flat list x0, y0, x1, y1, … (m)"
    ),
    nc.ParamSpec("model", _D.model, "reference model (2)", choices=REFERENCE_MODELS),
    nc.ParamSpec("model_omega", _D.model_omega, "reference model ω_m (rad/s)", 1e-3, 500.0),
    nc.ParamSpec("model_zeta", _D.model_zeta, "reference model damping ζ_m", 1e-3, 10.0),
    nc.ParamSpec(
        "plate_half_extent", list(_D.plate_half_extent),
        "usable plate half sizes (x, y) (m); paths must stay inside", read_only=True,
    ),
    nc.ParamSpec(
        "transition_speed", _D.transition_speed,
        "fastest blend speed when switching paths (m/s)", 1e-4, 5.0,
    ),
)
NAMES = tuple(s.name for s in SPECS)
_TUPLE_FIELDS = {f.name for f in fields(ReferenceConfig) if f.type.startswith(("Vec2", "tuple"))}


def build_config(values: dict) -> ReferenceConfig:
    """The one validation: proposed parameter values → ReferenceConfig or ValueError."""
    kwargs = {}
    for name in NAMES:
        v = values[name]
        kwargs[name] = tuple(v) if name in _TUPLE_FIELDS else v
    return ReferenceConfig(**kwargs)


class ReferenceNode(Node):
    def __init__(self, tap=None, **node_options) -> None:
        # node_options: rclpy Node keywords (cli_args …) and tap, as `compose` passes them.
        super().__init__("reference", **node_options)
        self._config = nc.declared_config(self, SPECS, build_config)
        nc.declare(self, [nc.REALTIME_PRIORITY])
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._generator = ReferenceGenerator(self._config, time_origin=0.0)
        # Trajectory time τ is kept relative to an integer-ns origin: t = 0 in sim
        # time, the first sample on the wall clock.  A float of epoch seconds would
        # cost 0.2 µs of resolution, i.e. 1e-8 m on the circle.
        self._origin_ns: int | None = 0 if self._sim_time else None
        self._pending: ReferenceConfig | None = None
        self._published = 0
        self._last_ns: int | None = None
        self._restarts = 0
        self._clock_fresh = nc.Freshness()
        self._clock_stamps: deque[int] = deque(maxlen=25)

        pq = nc.CONTROL_PUB_QOS
        self._pub = nc.create_publisher(self, tap, PointStamped, nc.REFERENCE, pq)
        self._accel_pub = nc.create_publisher(self, tap, Vector3Stamped, nc.REFERENCE_ACCEL, pq)
        self._diag_pub = nc.create_publisher(
            self, tap, nc.DiagnosticArray, nc.DIAGNOSTICS, nc.DIAGNOSTICS_QOS)
        if self._sim_time:
            # Every /clock tick matters in lockstep, so keep a queue of them.
            self.create_subscription(
                ClockMsg, nc.CLOCK, nc.decoded(self, nc.CLOCK, cdr.read_clock, self._on_clock),
                nc.CONTROL_QOS, raw=True)
        else:
            self._grid = SampleGrid(round(self._config.h * 1e9),
                                    max(1, round(CATCH_UP_S / self._config.h)))
            # h is read-only: the timer and its grid keep their period for the node's life.
            self.create_timer(self._config.h, self._on_timer)
        # Diagnostics on the steady clock: they keep coming while sim time is paused.
        self._health = nc.Health(self, "reference", self._diag_pub)
        self.create_timer(nc.DIAGNOSTICS_PERIOD_S, self._on_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        nc.validated_update(
            self, lambda: nc.current_values(self, NAMES), build_config, self._accept, SPECS
        )
        self.get_logger().info(
            f"{self._config.trajectory} reference every {self._config.h * 1e3:.1f} ms "
            f"({'sim' if self._sim_time else 'wall'} time)"
        )

    def _accept(self, config: ReferenceConfig) -> None:
        self._pending = config

    def _on_timer(self) -> None:
        skipped = self._grid.skipped
        for t_ns in self._grid.due(self.get_clock().now().nanoseconds):
            self._publish(t_ns)
        if self._grid.skipped > skipped:
            self.get_logger().warning(
                f"the reference's timer was held up: {self._grid.skipped - skipped} samples "
                f"older than {CATCH_UP_S} s given up", throttle_duration_sec=5.0)

    def _on_clock(self, t_ns: int) -> None:
        self._clock_fresh.touch()
        if self._clock_stamps and t_ns < self._clock_stamps[-1]:
            self._clock_stamps.clear()
        self._clock_stamps.append(t_ns)
        if self._last_ns is not None and t_ns < self._last_ns:
            # The simulation was restarted: start the trajectory again from t = 0.
            self._restarts += 1
            self.get_logger().warning(
                f"/clock went back from {self._last_ns * 1e-9:.3f} s to {t_ns * 1e-9:.3f} s: "
                "the simulation restarted; the reference starts again from t = 0",
                throttle_duration_sec=5.0,
            )
            self._generator = ReferenceGenerator(self._config, time_origin=0.0)
            self._last_ns = None
            self._origin_ns = 0
        h_ns = round(self._config.h * 1e9)
        # One sample per h even if /clock ticks faster (1 µs slack for rounding).  A
        # repeated tick (the lockstep plant re-offering t_0 while the graph connects)
        # gets the same sample again, so a subscriber that was late still gets it.
        if self._last_ns is None or t_ns == self._last_ns or t_ns - self._last_ns >= h_ns - 1000:
            self._publish(t_ns)

    def _publish(self, t_ns: int) -> None:
        if self._origin_ns is None:
            self._origin_ns = t_ns
        t = (t_ns - self._origin_ns) * 1e-9
        if self._pending is not None:
            new, self._pending = self._pending, None
            old_trajectory = self._config.trajectory
            blend_s = self._generator.configure(new, t)
            self._config = new
            if blend_s > 0.0:
                self.get_logger().info(
                    f"trajectory {old_trajectory} → {new.trajectory} at t = {t:.3f} s, "
                    f"blended over {blend_s:.2f} s"
                )
        k: Kinematics = self._generator.sample(t)
        # Pre-serialised CDR (ballplate_common.cdr): no message objects per sample.
        self._pub.publish(cdr.stamped3(t_ns, nc.FRAME_ID, *k.position))
        # ÿ_m only while someone listens (a controller with feed-forward, a recorder).
        if self._accel_pub.get_subscription_count():
            self._accel_pub.publish(cdr.stamped3(t_ns, nc.FRAME_ID, *k.acceleration))
        self._published += 1
        self._last_ns = t_ns

    def _on_diagnostics(self) -> None:
        level, message = nc.OK, f"{self._config.trajectory}, model {self._config.model}"
        if self._sim_time:
            stall = self._clock_fresh.level()
            mismatch = nc.period_mismatch("/clock", list(self._clock_stamps), self._config.h)
            if self._clock_fresh.age_s() is None:
                level, message = nc.WARN, "waiting for /clock"
            elif stall != nc.OK:
                level = stall
                message = f"/clock stopped {self._clock_fresh.age_s():.1f} s ago"
            elif mismatch:
                level, message = nc.WARN, f"sample period mismatch: {mismatch}"
        self._health.report(level, message, {
            "samples_published": self._published,
            "last_stamp_s": "none" if self._last_ns is None else f"{self._last_ns * 1e-9:.3f}",
            "h_s": self._config.h,
            "time_source": "sim" if self._sim_time else "wall",
            "clock_age_s": nc.age_text(self._clock_fresh.age_s()) if self._sim_time else "n/a",
            "restarts": self._restarts,
            # Wall clock: samples published late by a held-up timer, and given up.
            "samples_late": "n/a" if self._sim_time else self._grid.caught_up,
            "samples_skipped": "n/a" if self._sim_time else self._grid.skipped,
        })


def main(args: list[str] | None = None) -> int:
    return nc.run(ReferenceNode, args, specs=(*SPECS, nc.REALTIME_PRIORITY))


if __name__ == "__main__":
    raise SystemExit(main())
