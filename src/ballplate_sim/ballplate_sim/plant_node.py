"""``plant`` node: the simulated rig behind the same topics as the hardware driver.

Modes (docs/interfaces.md, "Lockstep timing"):

* ``lockstep`` — publishes ``/clock`` = t_k and the measurement of t_k, waits for the
  ``servo/command`` stamped t_k, then announces t_{k+1} on ``/clock`` and integrates to
  it (the reference works out y_m(t_{k+1}) meanwhile).  Nothing here depends on wall
  time: it waits for the command of the exact stamp.  Only a command overdue by the
  generous ``lockstep_command_timeout_s`` (wall, 10 s) lets the step go on with the
  last one, logged as an ERROR and counted; a late command for an old step is
  dropped and counted.  It never deadlocks.  A step during which (or just before
  which) a reader matched its clock's or measurement's writer is offered again every
  0.25 s while unanswered (``/clock`` and the measurement; the same answer comes
  back), so a message lost to a reader that had not matched yet cannot stall the
  loop; any other step is only waited for (every reader has it: no duplicates).  Before the
  first step it waits for a controller to appear (at most
  ``lockstep_start_timeout_s``), and for ``lockstep_subscribers`` subscribers of
  the measurement (a recorder counts), and repeats t_0 until it is answered, so the first
  exchange does not depend on discovery order.  Without contact there is nothing to
  answer, so it does not wait.
* ``realtime`` — a wall timer at h with zero-order hold of the latest command.
  ``/diagnostics`` reports the sample → command delay (p50, p99 over the last
  10 000 samples: publish of the measurement to arrival of the command stamped with
  it) and ``deadline_misses``, the samples whose command had not come by the next
  sample.

``servo/state`` is published only while something subscribes to it.

Live parameters (validated as a set, applied at the next sample): ``initial_position``
(used by ``~/reset``; must lie on the plate), ``markers_rate_hz`` and
``lockstep_command_timeout_s``.  Everything else describes the rig or the start-up
and is read-only.

When to step and what to offer is :class:`ballplate_sim.lockstep.PlantStepper`; the
physics and the screen are :class:`ballplate_sim.rig.SimulatedRig`.  This node decodes
commands, feeds the stepper its events and publishes what it answers.
"""

from __future__ import annotations

import time

from geometry_msgs.msg import PointStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from ballplate_common import cdr
from ballplate_common import node_common as nc
from ballplate_common.markers import RigPicture
from ballplate_sim import lockstep, rig_params
from ballplate_sim.lockstep import LiveSettings, PlantStepper, build_live_settings
from ballplate_sim.plant import PlantParams
from ballplate_sim.rig import SimulatedRig

# The rig's physical description only changes with a restart (a new plant).
SPECS = (
    nc.ParamSpec("mode", "lockstep", "timing mode", read_only=True,
                 choices=("lockstep", "realtime")),
    nc.ParamSpec("h", 0.02, "sample period (s)", 0.002, 1.0, read_only=True),
    nc.ParamSpec("seed", 1, "touch-screen noise seed", 0, 2**31 - 1, read_only=True),
    nc.ParamSpec("initial_position", [0.0, 0.0], "ball position at start and on ~/reset (m)"),
    nc.ParamSpec("lockstep_command_timeout_s", 10.0,
                 "lockstep: wall time to wait for the command of a step (s); past it the "
                 "step goes on with the last command, logged as an ERROR and counted",
                 1e-3, 600.0),
    nc.ParamSpec("lockstep_subscribers", 1,
                 "lockstep: ball/position subscribers (controller, recorders …) to wait for "
                 "before t_0", 0, 100, read_only=True),
    nc.ParamSpec("lockstep_start_timeout_s", 30.0,
                 "lockstep: wall time to wait for a controller before starting (s)", 0.0, 600.0,
                 read_only=True),
    nc.ParamSpec("stop_at_s", 0.0,
                 "lockstep: sim time (s) of the last step; its sample is answered, then the "
                 "plant holds and steps no more; 0 = never", 0.0, 1e9, read_only=True),
    nc.ParamSpec("lockstep_pace", 0.0,
                 "lockstep: at most this many sim seconds per wall second, for a live view; "
                 "0 = as fast as the graph answers (the values are the same either way)",
                 0.0, 100.0, read_only=True),
    nc.ParamSpec("markers_rate_hz", 10.0, "plate/markers rate (wall, Hz); 0 = off", 0.0, 100.0),
    *rig_params.PHYSICAL_SPECS,
)
NAMES = tuple(s.name for s in SPECS)
LIVE_NAMES = tuple(s.name for s in SPECS if not s.read_only)
_REOFFER_NS = 250_000_000  # a step not answered within this (wall) is offered again
# Lockstep: t_0 is never offered sooner than this (wall) after the node was created.
# A new participant announces itself 10 times at 100 ms (config/fastdds.xml), and
# every node already on the domain answers its first announcement, so by then the
# node has seen another clock owner if there is one, and refuses to start. 1 s was
# not always enough on a loaded 2-core machine: a running lockstep graph keeps both
# cores busy, and its plant answered a second one's announcement later than that
# (once in 21 tries, in one CI run). 2 s doubles the margin.
CLOCK_DISCOVERY_S = 2.0
# lockstep_pace: the longest the plant's executor sleeps before a step (wall s), so
# that its services, diagnostics and a Ctrl-C are never held up for longer.
MAX_PACED_WAIT_S = 1.0


def _build_rig(values: dict) -> tuple[PlantParams, SimulatedRig, LiveSettings]:
    """The rig and the live settings the start-up values describe, or ConfigError."""
    try:
        plant_params, rig = rig_params.rig_from_values(values, seed=values["seed"])
        live = build_live_settings(values, plant_params.plate_half_size_m)
        if values["h"] < rig.read_offset_s:
            raise ValueError("h must be ≥ screen.x_to_y_read_offset_s")
        if 0.0 < values["lockstep_pace"] < values["h"] / MAX_PACED_WAIT_S:
            raise ValueError(
                f"lockstep_pace = {values['lockstep_pace']:g} would hold each step of h = "
                f"{values['h']:g} s for more than {MAX_PACED_WAIT_S:g} s (wall): use at "
                f"least {values['h'] / MAX_PACED_WAIT_S:g}, or 0")
    except ValueError as exc:
        raise nc.ConfigError(str(exc)) from exc
    return plant_params, rig, live


class PlantNode(Node):
    """The topics, timers, logs and diagnostics around a :class:`PlantStepper`.

    ``stepper`` is public: a benchmark composing this node reads its step and sim time.
    """

    def __init__(self, tap=None, **node_options) -> None:
        # node_options: rclpy Node keywords (cli_args …) and tap, as `compose` passes them.
        super().__init__("plant", **node_options)
        self._tap = tap
        values = nc.declare(self, SPECS)
        nc.declare(self, [nc.REALTIME_PRIORITY])  # the device's, in realtime mode
        plant_params, rig, self._live = _build_rig(values)
        self._lockstep = values["mode"] == "lockstep"
        self.makes_sim_time = self._lockstep  # no real-time priority then (node_common)
        self._h_ns = round(values["h"] * 1e9)
        self._wait_subscribers = values["lockstep_subscribers"]
        self._half = plant_params.plate_half_size_m
        self._ball_radius = plant_params.ball_radius_m
        self.stepper = PlantStepper(
            rig, self._h_ns, self._live, lockstep=self._lockstep,
            start_timeout_s=values["lockstep_start_timeout_s"],
            discovery_s=CLOCK_DISCOVERY_S,
            stop_at_ns=round(values["stop_at_s"] * 1e9),
            stamp_clock_ns=lambda: self.get_clock().now().nanoseconds,
            delay_window=nc.LATENCY_WINDOW,
        )
        self._pacer = lockstep.Pacer(values["lockstep_pace"] if self._lockstep else 0.0)
        self._reported_misses = 0  # missed commands and deadlines at the last report
        self._cpu_start = 0.0
        # Lockstep: when sim time last advanced; realtime: when a command last came.
        self._progress = nc.Freshness()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._create_endpoints()
        self._create_timers(values["h"])
        nc.validated_update(
            self, lambda: nc.current_values(self, LIVE_NAMES),
            lambda v: build_live_settings(v, self._half), self.stepper.propose, SPECS,
        )
        self.get_logger().info(
            f"{plant_params.fidelity} plant, {values['mode']} at h = {values['h'] * 1e3:g} ms"
        )

    def _create_endpoints(self) -> None:
        tap = self._tap
        # ball/position and servo/state, as the driver's. A reader that matches the
        # clock's or the measurement's writer may have missed the step on offer.
        matched = self.stepper.reader_matched if self._lockstep else None
        self._rig_topics = nc.RigTopics(self, tap, matched)
        self._true_pub = nc.create_publisher(self, tap, PointStamped, nc.BALL_TRUE_POSITION,
                                             nc.CONTROL_PUB_QOS)
        self._picture = RigPicture(
            self, nc.create_publisher(self, tap, MarkerArray, nc.PLATE_MARKERS, 1),
            self._half, self._ball_radius)
        self._diag_pub = nc.create_publisher(self, tap, nc.DiagnosticArray, nc.DIAGNOSTICS,
                                             nc.DIAGNOSTICS_QOS)
        self._clock_pub = (
            nc.create_publisher(self, tap, ClockMsg, nc.CLOCK, nc.CLOCK_PUB_QOS, matched)
            if self._lockstep else None
        )
        self._cmd_sub = self.create_subscription(
            JointState, nc.SERVO_COMMAND,
            nc.decoded(self, nc.SERVO_COMMAND, cdr.read_joint_state, self._on_command),
            nc.CONTROL_QOS, raw=True,
        )
        self.create_service(Trigger, "~/reset", self._on_reset)

    def _create_timers(self, h_s: float) -> None:
        steady = self._steady
        if self._lockstep:
            # No polling: the step runs in _on_command; this one-shot-style timer is
            # re-armed at every step and fires only when a command is overdue, or
            # straight away when there is nothing to wait for (no contact). Re-armed
            # that often, it keeps off the diagnostics' and markers' clock.
            self._deadline_timer = nc.create_rearmed_timer(
                self, _REOFFER_NS * 1e-9, self._on_lockstep_tick)
            self._deadline_period_ns = _REOFFER_NS
            self._deadline_timer.cancel()  # armed by the first step
            self._start_timer = self.create_timer(0.05, self._on_start_tick, clock=steady)
        else:
            self.create_timer(h_s, self._on_realtime_tick, clock=steady)
        self._marker_timer = None
        self._set_markers_rate(self._live.markers_rate_hz)
        self._health = nc.Health(self, "simulated rig", self._diag_pub)
        self.create_timer(nc.DIAGNOSTICS_PERIOD_S, self._on_diagnostics, clock=steady)

    # ------------------------------------------------------------- parameters
    def _follow_settings(self) -> None:
        """The stepper applies accepted live changes at the next sample; the markers
        timer follows them there."""
        new = self.stepper.settings
        if new is self._live:
            return
        if new.markers_rate_hz != self._live.markers_rate_hz:
            self._set_markers_rate(new.markers_rate_hz)
        self._live = new

    def _set_markers_rate(self, rate_hz: float) -> None:
        if self._marker_timer is not None:
            self.destroy_timer(self._marker_timer)
            self._marker_timer = None
        if rate_hz > 0:
            self._marker_timer = self.create_timer(
                1.0 / rate_hz, self._publish_markers, clock=self._steady
            )

    # ----------------------------------------------------------------- timing
    # The per-step topics go out as pre-serialised CDR (ballplate_common.cdr): no
    # message objects per sample.
    def _publish_measurement(self, t_ns: int) -> None:
        self._rig_topics.publish_measurement(t_ns, self.stepper.sample.position_m)

    def _publish_sample(self, t_ns: int) -> None:
        s = self.stepper.sample
        if s.contact:
            self._publish_measurement(t_ns)
        self._rig_topics.publish_servo_state(t_ns, s.servo_angle_rad)  # (in nc.SERVO_JOINTS order)
        # The truth too, on or off the plate, for scoring a run (docs/interfaces.md).
        if self._true_pub.get_subscription_count():
            x, y = s.true_position_m
            self._true_pub.publish(cdr.stamped3(t_ns, nc.FRAME_ID, float(x), float(y)))

    def _publish_clock(self, t_ns: int) -> None:
        self._clock_pub.publish(cdr.clock(t_ns))

    def _offer(self, announce: bool = True) -> None:
        """Lockstep: announce t_k, publish its sample, arm its deadline."""
        self._follow_settings()
        t_ns = self.stepper.t_ns
        if announce:
            self._publish_clock(t_ns)
        self._publish_sample(t_ns)
        # Re-arm the deadline timer: about at once (1 ms) when there is nothing to
        # answer, else the re-offer period.
        period_ns = _REOFFER_NS if self.stepper.awaiting else 1_000_000
        if period_ns != self._deadline_period_ns:
            self._deadline_timer.timer_period_ns = self._deadline_period_ns = period_ns
        self._deadline_timer.reset()

    def _reoffer(self) -> None:
        """Publish /clock = t_k and the measurement of t_k again.

        A message published before a reader matched this writer is lost to that
        reader (at start-up, after a restart of this or another node).  A repeated
        offer gets the same answer from the reference and the controller, so it
        changes nothing in the run; servo/state is not repeated.
        """
        t_ns = self.stepper.t_ns
        self._publish_clock(t_ns)
        self._publish_measurement(t_ns)

    def _next_step(self) -> None:
        """Lockstep: t_k → t_{k+1} under the held command, then offer step k+1; at
        ``stop_at_s`` nothing more (the graph goes idle, a recorder drains)."""
        if self.stepper.at_end:
            self._deadline_timer.cancel()
            self.get_logger().info(
                f"stop_at_s reached: t = {self.stepper.t_ns * 1e-9:g} s answered, holding",
                once=True)
            return
        wait_s = self._pacer.wait_s((self.stepper.t_ns + self._h_ns) * 1e-9)
        if wait_s > 0.0:
            # Every node of the graph is waiting for this offer: the sleep holds the
            # graph's pace, not its values (lockstep_pace, at most MAX_PACED_WAIT_S).
            time.sleep(wait_s)
        # /clock goes first: the reference computes y_m(t_{k+1}) while the plant
        # integrates, instead of after it, which takes its hop off the critical path.
        self._publish_clock(self.stepper.t_ns + self._h_ns)
        self.stepper.step()
        self._progress.touch()
        self._offer(announce=False)

    def _graph_connected(self) -> bool:
        # Matched endpoints, not merely discovered ones, and every reader the graph
        # knows of: a measurement or tick published before a reader matched this
        # writer is lost to it, and t_0 would wait for a re-offer.
        return (
            self._cmd_sub.get_publisher_count() > 0
            and self._rig_topics.measurement.get_subscription_count()
            >= max(self._wait_subscribers, nc.count_subscribers(self, self._tap, nc.BALL_POSITION))
            and self._clock_pub.get_subscription_count()
            >= nc.count_subscribers(self, self._tap, nc.CLOCK)
        )

    def _on_start_tick(self) -> None:
        """Before t_0: wait for the graph to connect, then take the first step."""
        clock_owners = self.count_publishers(nc.CLOCK) - 1  # less our own
        if clock_owners > 0:
            # One /clock per graph: two lockstep plants would interleave their times
            # and every use_sim_time node would see time jump back and forth.
            self._start_timer.cancel()
            nc.refuse_start(
                self, f"another node already publishes {nc.CLOCK} on this ROS domain (a "
                "lockstep plant or a bag player); run this rig with mode:=realtime, "
                "or in a domain of its own (ROS_DOMAIN_ID)")
            return
        answer = self.stepper.start_tick(self._graph_connected())
        if answer is lockstep.StartAnswer.WAIT:
            return
        self._start_timer.cancel()
        self._cpu_start = time.process_time()
        self._progress.touch()
        if answer is lockstep.StartAnswer.START_UNCONNECTED:
            self.get_logger().warning(
                "the graph did not connect in time (controller or subscribers "
                "missing); starting anyway"
            )
        self._offer()

    def _on_lockstep_tick(self) -> None:
        answer = self.stepper.deadline_tick()
        if answer is lockstep.TickAnswer.REOFFER:
            self._reoffer()  # the timer is periodic: again in 0.25 s if need be
            return
        if answer is lockstep.TickAnswer.WAIT:
            return  # every reader has t_k; the timer looks again in 0.25 s
        if answer is lockstep.TickAnswer.STEP_OVERDUE:
            # Not a fallback the run can hide: the step now depends on wall time, so
            # the run is no longer the deterministic lockstep protocol.
            self.get_logger().error(
                f"no servo/command for t = {self.stepper.t_ns * 1e-9:.3f} s within "
                f"{self.stepper.settings.lockstep_command_timeout_s} s: holding the last "
                f"one ({self.stepper.missed_commands} missed so far)",
                throttle_duration_sec=5.0,
            )
        # Overdue (hold the last command) or nothing to answer (no contact): go on.
        self._next_step()

    def _on_realtime_tick(self) -> None:
        stamp_ns = self.stepper.realtime_tick()
        self._follow_settings()
        self._publish_sample(stamp_ns)

    # -------------------------------------------------------------- commands
    def _on_command(self, msg: cdr.JointStateFields) -> None:
        try:
            command = lockstep.servo_command(msg.names, msg.positions)
        except (lockstep.MissingJointPositionsError, lockstep.NonFiniteCommandError) as exc:
            self.get_logger().warning(f"servo/command dropped: {exc}", throttle_duration_sec=5.0)
            return
        answer = self.stepper.command(msg.stamp_ns, command)
        if answer is lockstep.CommandAnswer.STEP:
            self._next_step()
        elif not self._lockstep:
            self._progress.touch()

    def _on_reset(self, _request, response):
        offer_again = self.stepper.reset()
        self._follow_settings()
        initial = self._live.initial_position
        response.success = True
        response.message = (
            f"ball reset to ({initial[0]:.3f}, {initial[1]:.3f}) m at "
            f"t = {self.stepper.t_ns * 1e-9:.3f} s"
        )
        if offer_again:
            self._offer()
        return response

    # --------------------------------------------------------- visualisation
    def _publish_markers(self) -> None:
        # The simulation knows where the ball really is, contact or not.
        self._picture.publish(tuple(self.stepper.rig.plant.plate_angle[0]),
                              self.stepper.sample.true_position_m)

    def _on_diagnostics(self) -> None:
        st = self.stepper
        sim_s = st.t_ns * 1e-9
        speed = physics_share = 0.0
        if st.started_s is not None:
            wall_s = max(time.monotonic() - st.started_s, 1e-9)
            speed, physics_share = sim_s / wall_s, st.physics_ns * 1e-9 / wall_s
        contact = bool(st.sample.contact)
        stall = self._progress.level()
        age = self._progress.age_s()
        missed = st.missed_commands + st.deadline_misses
        window_misses, self._reported_misses = missed - self._reported_misses, missed
        if not st.started:
            level, message = nc.WARN, "waiting for a controller"
        elif stall != nc.OK and self._lockstep:
            level, message = stall, f"sim time stopped at {sim_s:.3f} s {age:.1f} s ago"
        elif stall != nc.OK:
            level, message = stall, f"no servo/command for {age:.1f} s"
        elif window_misses:
            level = nc.WARN
            message = f"{window_misses} command(s) missed since the last report"
        elif not contact:
            level, message = nc.WARN, "no contact: the ball is off the plate"
        else:
            level, message = nc.OK, "ball on the plate"
        values = {
            "mode": "lockstep" if self._lockstep else "realtime",
            "sim_time_s": f"{sim_s:.3f}",
            "steps": st.k,
            "missed_commands": st.missed_commands,
            "late_commands_dropped": st.late_commands,
            "reoffers": st.reoffers,
            "contact": contact,
            "progress_age_s": nc.age_text(age),
        }
        if self._lockstep:
            values["speedup"] = f"{speed:.2f}"
            if st.started_s is not None and sim_s > 0:
                # CPU seconds of this whole process (every node and thread in it, if
                # composed) per simulated second: what the loop costs, less exposed
                # than the speed-up to what else the machine does.
                values["process_cpu_per_sim_s"] = \
                    f"{(time.process_time() - self._cpu_start) / sim_s:.6f}"
                # The share of the loop's time the physics takes: the same work in
                # every run of a scenario, so what else the loop does (recording,
                # say) shows as a smaller share even when the machine's own speed
                # moves it and the speed-up by ±25 %.
                values["physics_share"] = f"{physics_share:.6f}"
        else:
            values["deadline_misses"] = st.deadline_misses
            values.update(nc.percentiles_ms("sample_to_command", st.answer_delays_ns))
        self._health.report(level, message, values)


def main(args: list[str] | None = None) -> int:
    return nc.run(PlantNode, args, specs=(*SPECS, nc.REALTIME_PRIORITY))


if __name__ == "__main__":
    raise SystemExit(main())
