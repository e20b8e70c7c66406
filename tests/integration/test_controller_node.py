"""The controller node as a process, fed by a test node over DDS.

A replica of the same pure controller runs in the test on the same inputs, so every
command the process sends can be checked exactly: the stamp, the gains in force
before and after a live change, and the absence of a jump on an algorithm switch.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from geometry_msgs.msg import PointStamped, Vector3Stamped
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ballplate_common import node_common as nc
from ballplate_common.params import values_from_file
from ballplate_control.algorithms import ALGORITHMS, SPECS, build_config

H_NS = 20_000_000
CONFIG = Path(__file__).resolve().parents[2] / "config" / "ballplate.yaml"
# The feed stamps on the wall clock and steps at the machine's pace: a stall longer
# than the shipped lost_timeout_s (0.2 s) between two steps would level the plate
# and restart the law, which the replica does not.
OVERRIDES = {"reference_sync": "exact", "lost_timeout_s": 30.0}


class Feeder:
    """Publishes reference + measurement for a stamp and waits for the command."""

    def __init__(self, probe, params: dict):
        n = probe.node
        self.probe = probe
        self.ref_pub = n.create_publisher(PointStamped, "reference", nc.CONTROL_QOS)
        self.acc_pub = n.create_publisher(Vector3Stamped, "reference/accel", nc.CONTROL_QOS)
        self.meas_pub = n.create_publisher(PointStamped, "ball/position", nc.CONTROL_QOS)
        self.commands: dict[int, tuple[float, float]] = {}
        self.errors: dict[int, tuple[float, float]] = {}
        n.create_subscription(JointState, "servo/command", self._on_cmd, nc.CONTROL_QOS)
        n.create_subscription(Vector3Stamped, "controller/error", self._on_err, nc.CONTROL_QOS)
        self.set_params = n.create_client(SetParameters, "controller/set_parameters")
        probe.spin_until(
            lambda: self.meas_pub.get_subscription_count() >= 1
            and self.ref_pub.get_subscription_count() >= 1
            and n.count_publishers("servo/command") >= 1,
            20.0, "the controller to connect",
        )
        probe.spin_for(0.3)
        # Stamps on the wall clock, so the node's lost-ball watchdog sees fresh data.
        self.t0 = (n.get_clock().now().nanoseconds // H_NS) * H_NS
        self.k = 0
        # The test's replica of the node: same validation, same controller classes.
        self.values = dict(params)
        cfg = build_config(self.values)
        self.replicas = {a: cls(*cfg.params[a]) for a, (_, cls) in ALGORITHMS.items()}
        self.active = cfg.algorithm

    def _on_cmd(self, msg: JointState) -> None:
        assert list(msg.name) == ["servo_x", "servo_y"]
        self.commands[nc.stamp_to_ns(msg.header.stamp)] = tuple(msg.position)

    def _on_err(self, msg: Vector3Stamped) -> None:
        self.errors[nc.stamp_to_ns(msg.header.stamp)] = (msg.vector.x, msg.vector.y)

    def step(self, y, y_m=(0.0, 0.0), accel=(0.0, 0.0)) -> tuple[int, tuple[float, float]]:
        t_ns = self.t0 + self.k * H_NS
        self.k += 1
        ref, acc, meas = PointStamped(), Vector3Stamped(), PointStamped()
        for m in (ref, acc, meas):
            nc.ns_to_stamp(t_ns, m.header.stamp)
            m.header.frame_id = "plate"
        ref.point.x, ref.point.y = y_m
        acc.vector.x, acc.vector.y = accel
        meas.point.x, meas.point.y = y
        # As the lockstep plant does: an unanswered step is offered again every 0.25 s.
        # A subscription the controller has just created (reference/accel after a
        # switch to a law that uses it) may not have matched in time for the first.
        end = time.monotonic() + 5.0
        while True:
            self.ref_pub.publish(ref)
            self.acc_pub.publish(acc)
            self.meas_pub.publish(meas)
            try:
                self.probe.spin_until(lambda: t_ns in self.commands, 0.25)
                return t_ns, self.commands[t_ns]
            except AssertionError:
                if time.monotonic() > end:
                    raise AssertionError(f"no command for {t_ns} within 5 s") from None

    def expected(self, t_ns: int, y, y_m=(0.0, 0.0), accel=(0.0, 0.0)):
        return self.replicas[self.active].step(t_ns * 1e-9, y, y_m, accel)

    def set(self, **changes):
        req = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in changes.items()]
        )
        return self.probe.call(self.set_params, req).results


def _ball(k: int) -> tuple[float, float]:
    return (0.02 * math.sin(0.07 * k), -0.01 + 0.015 * math.cos(0.05 * k))


def _node_params() -> dict:
    """The values the node runs with: declared defaults + config/ballplate.yaml."""
    return values_from_file(SPECS, CONFIG, "controller", OVERRIDES)


def test_commands_follow_the_law_and_controller_error_is_y_minus_y_m(graph, probe):
    """Which reference answers which measurement is the pairing's
    (tests/unit/test_pairing.py); here the node steps the law on it, stamps the
    command and publishes the error."""
    params = _node_params()
    graph.start("ballplate_control", "controller", params=OVERRIDES)
    feed = Feeder(probe, params)
    for k in range(10):
        y, y_m = _ball(k), (0.004, -0.003)
        t_ns, u = feed.step(y, y_m)
        ux, uy = feed.expected(t_ns, y, y_m)
        assert abs(u[0] - ux) < 1e-12 and abs(u[1] - uy) < 1e-12, (k, u, (ux, uy))
    probe.spin_until(lambda: t_ns in feed.errors, 5.0, "controller/error")
    assert feed.errors[t_ns] == (y[0] - y_m[0], y[1] - y_m[1])
    assert sorted(feed.commands) == [feed.t0 + k * H_NS for k in range(10)]


def test_rejected_change_keeps_old_gains_and_accepted_change_is_immediate(graph, probe):
    params = _node_params()
    graph.start("ballplate_control", "controller", params=OVERRIDES)
    feed = Feeder(probe, params)
    for k in range(10):
        t_ns, u = feed.step(_ball(k))
        assert u == feed.expected(t_ns, _ball(k))

    # A D(λ) of the configured ρ with a right-half-plane zero.
    not_hurwitz = [1.0, -0.5, *[1e-3] * (params["consecutive.x.rho"] - 2)]
    bad = feed.set(**{"consecutive.x.d": not_hurwitz})[0]
    assert not bad.successful and "D(λ)" in bad.reason, bad.reason
    bad = feed.set(**{"consecutive.y.sigma": -3.0})[0]
    assert not bad.successful and "sigma" in bad.reason, bad.reason
    # The sample period is the rig's: `ros2 param set /controller h 0.04` is refused.
    bad = feed.set(h=0.04)[0]
    assert not bad.successful and "read-only" in bad.reason, bad.reason
    for k in range(10, 20):  # still the old gains, exactly
        t_ns, u = feed.step(_ball(k))
        assert u == feed.expected(t_ns, _ball(k))

    kappa = params["consecutive.x.kappa"] * 1.5
    ok = feed.set(**{"consecutive.x.kappa": kappa})[0]
    assert ok.successful, ok.reason
    feed.values["consecutive.x.kappa"] = kappa
    new = build_config(feed.values).params["consecutive"]
    feed.replicas["consecutive"].set_params(*new)
    t_ns, u = feed.step(_ball(20))  # the very next command uses the new κ
    assert u == feed.expected(t_ns, _ball(20))
    old = build_config(params).params["consecutive"]
    assert abs(u[0]) > 0 and new[0].kappa != old[0].kappa


def test_live_algorithm_switch_causes_no_jump(graph, probe):
    params = _node_params()
    graph.start("ballplate_control", "controller", params=OVERRIDES)
    feed = Feeder(probe, params)
    k, last = 0, None
    steps: list[float] = []
    for algorithm in ("pid", "lqr", "consecutive"):
        for _ in range(30):
            t_ns, u = feed.step(_ball(k))
            assert u == feed.expected(t_ns, _ball(k))
            if last is not None:
                steps.append(max(abs(u[0] - last[0]), abs(u[1] - last[1])))
            last, k = u, k + 1
        normal = max(steps[-20:])
        result = feed.set(algorithm=algorithm)[0]
        assert result.successful, result.reason
        # The replica switches the way the node must: bumplessly from the last command.
        feed.replicas[algorithm].bumpless_from(
            last, (t_ns + H_NS) * 1e-9, _ball(k), (0.0, 0.0), (0.0, 0.0)
        )
        feed.active = algorithm
        t_ns, u = feed.step(_ball(k))
        assert u == feed.expected(t_ns, _ball(k))
        jump = max(abs(u[0] - last[0]), abs(u[1] - last[1]))
        assert jump <= 2.0 * normal + 1e-6, (algorithm, jump, normal)
        last, k = u, k + 1
    bad = feed.set(algorithm="bang_bang")[0]
    assert not bad.successful and "bang_bang" in bad.reason


def test_gains_set_for_an_inactive_law_apply_when_it_takes_over(graph, probe):
    params = _node_params()
    graph.start("ballplate_control", "controller", params=OVERRIDES)
    feed = Feeder(probe, params)
    for k in range(10):
        t_ns, u = feed.step(_ball(k))
        assert u == feed.expected(t_ns, _ball(k))
    changes = {"pid.x.kp": params["pid.x.kp"] * 2.0, "pid.y.kd": params["pid.y.kd"] * 0.5}
    for name, value in changes.items():
        assert feed.set(**{name: value})[0].successful
    feed.values.update(changes)
    feed.replicas["pid"].set_params(*build_config(feed.values).params["pid"])
    for k in range(10, 15):  # consecutive still runs, unchanged
        t_ns, last = feed.step(_ball(k))
        assert last == feed.expected(t_ns, _ball(k))
    assert feed.set(algorithm="pid")[0].successful
    feed.replicas["pid"].bumpless_from(last, (t_ns + H_NS) * 1e-9, _ball(15), (0.0, 0.0),
                                       (0.0, 0.0))
    feed.active = "pid"
    for k in range(15, 35):  # now the PID with the gains set while it was idle
        t_ns, u = feed.step(_ball(k))
        assert u == feed.expected(t_ns, _ball(k)), k


def test_adaptation_switched_on_and_off_live_publishes_kappa_and_stays_bumpless(graph, probe):
    """`ros2 param set … adaptation kappa` takes effect at the next sample with κ̂ = κ;
    the node's commands are the replica's bit for bit while κ̂ moves; controller/kappa
    and /diagnostics carry κ̂; switching off continues from the last command."""
    from diagnostic_msgs.msg import DiagnosticArray

    params = _node_params()
    graph.start("ballplate_control", "controller", params=OVERRIDES)
    feed = Feeder(probe, params)
    gains: dict[int, tuple[float, float]] = {}
    reports: list[dict] = []
    probe.node.create_subscription(
        Vector3Stamped, "controller/kappa",
        lambda m: gains.__setitem__(nc.stamp_to_ns(m.header.stamp), (m.vector.x, m.vector.y)),
        nc.CONTROL_QOS)
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: reports.extend(
        {kv.key: kv.value for kv in s.values} for s in m.status if s.name.endswith(": controller")),
        nc.DIAGNOSTICS_QOS)
    for k in range(10):
        t_ns, u = feed.step(_ball(k))
        assert u == feed.expected(t_ns, _ball(k))
    assert not gains  # nothing adapts yet
    on = {f"consecutive.{a}.{n}": v for a in "xy" for n, v in (
        ("adaptation", "kappa"), ("adapt_rate", 3.0e5), ("adapt_dead_zone_m", 0.0005))}
    assert all(r.successful for r in feed.set(**on))
    feed.values.update(on)
    feed.replicas["consecutive"].set_params(*build_config(feed.values).params["consecutive"])
    ctrl = feed.replicas["consecutive"]
    for k in range(10, 60):
        t_ns, u = feed.step(_ball(k))
        assert u == feed.expected(t_ns, _ball(k)), k
    probe.spin_until(lambda: t_ns in gains, 5.0, "controller/kappa")
    assert gains[t_ns] == (ctrl.x.kappa_hat, ctrl.y.kappa_hat)
    assert gains[t_ns][0] > params["consecutive.x.kappa"]
    probe.spin_until(lambda: any(r.get("kappa_adapted", "off") != "off" for r in reports),
                     5.0, "kappa_adapted on /diagnostics")
    off = {f"consecutive.{a}.adaptation": "none" for a in "xy"}
    assert all(r.successful for r in feed.set(**off))
    last = u
    t_ns, u = feed.step(_ball(59))  # the same reading again: the output continues
    assert abs(u[0] - last[0]) < 1e-9 and abs(u[1] - last[1]) < 1e-9, (u, last)
