"""The node layer as a user meets it: bad values, live changes, restarts, stalls.

Each test starts installed executables over DDS, as `ros2 run` would, and talks to
them through the same services and topics the ros2 CLI uses.
"""

from __future__ import annotations

import itertools
import math
import os
import signal
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ballplate_common import node_common as nc

LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
# The ages of what each node goes STALE on, on its steady clock (which goes on while
# sim time stands still): the oldest of them is what its level is judged on.
AGE_KEYS = {"controller": ("ball_position_steady_age_s", "reference_steady_age_s"),
            "reference": ("clock_age_s",)}


def steady_age_s(node: str, values: dict[str, str]) -> float:
    return max(float(values[key]) for key in AGE_KEYS[node])


def _wait_exit(probe, proc, timeout: float = 30.0) -> int:
    probe.spin_until(lambda: not proc.running(), timeout, f"{proc.name} to exit")
    return proc.proc.returncode


def _set(probe, node: str, atomically: bool = False, **values):
    srv = SetParametersAtomically if atomically else SetParameters
    name = "set_parameters_atomically" if atomically else "set_parameters"
    client = probe.node.create_client(srv, f"{node}/{name}")
    req = srv.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                  for k, v in values.items()])
    reply = probe.call(client, req)
    return [reply.result] if atomically else list(reply.results)


class Diagnostics:
    """The latest status level and message per node, from /diagnostics."""

    def __init__(self, probe):
        self.latest: dict[str, tuple[str, str, dict]] = {}
        self.history: dict[str, list[str]] = {}
        self.values: dict[str, list[dict[str, str]]] = {}  # each report's key values
        probe.node.create_subscription(DiagnosticArray, "/diagnostics", self._on,
                                       nc.DIAGNOSTICS_QOS)

    def _on(self, msg):
        for s in msg.status:
            node = s.name.split(":")[0].lstrip("/")
            level = LEVELS[s.level[0] if isinstance(s.level, bytes) else s.level]
            values = {kv.key: kv.value for kv in s.values}
            self.latest[node] = (level, s.message, values)
            self.history.setdefault(node, []).append(level)
            self.values.setdefault(node, []).append(values)

    def level(self, node: str) -> str | None:
        return self.latest.get(node, (None,))[0]


# ------------------------------------------------------------------ bad values

def test_compose_refuses_a_bad_value_of_one_node_naming_that_node(graph):
    import subprocess

    from harness import CONFIG, INSTALL

    compose = INSTALL / "ballplate_bringup" / "lib" / "ballplate_bringup" / "compose"
    argv = [str(compose),
            "ballplate_control/reference", "--ros-args", "--params-file", str(CONFIG), "--",
            "ballplate_control/controller", "--ros-args", "--params-file", str(CONFIG),
            "-p", "h:=0.0", "--"]
    proc = subprocess.run(argv, env=graph.env, capture_output=True, text=True, timeout=60)
    lines = [line for line in proc.stderr.splitlines() if "invalid parameters" in line]
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    assert len(lines) == 1 and lines[0].startswith("ballplate_control/controller:"), lines
    assert "Parameter h out of range" in lines[0], lines[0]
    bogus = subprocess.run([str(compose), "ballplate_sim/nothing"], env=graph.env,
                           capture_output=True, text=True, timeout=60)
    assert bogus.returncode == 2 and "unknown node 'ballplate_sim/nothing'" in bogus.stderr


def test_bad_start_up_values_exit_2_with_one_line_naming_the_parameter(graph, probe, tmp_path):
    bad_yaml = tmp_path / "kappa.yaml"
    bad_yaml.write_text("/**/controller:\n  ros__parameters:\n    consecutive:\n"
                        "      x:\n        kappa: 30\n")
    cases = [
        ("ballplate_control", "controller", {"consecutive.x.kappa": 30}, None,
         "consecutive.x.kappa"),
        ("ballplate_control", "controller", {}, bad_yaml, "consecutive.x.kappa"),
        ("ballplate_control", "controller", {"h": 0.0}, None, "h"),
        ("ballplate_control", "reference", {"h": 0.0}, None, "h"),
        ("ballplate_control", "reference", {"radius": 5.0}, None, "radius"),
        ("ballplate_control", "reference", {"trajectory": "bogus"}, None, "trajectory"),
        ("ballplate_sim", "plant", {"h": 0.0}, None, "h"),
        ("ballplate_sim", "plant", {"h": 0.001}, None, "h"),
        ("ballplate_sim", "plant", {"mode": "bogus"}, None, "mode"),
        ("ballplate_sim", "plant", {"seed": -1}, None, "seed"),
        ("ballplate_sim", "plant", {"initial_position": [0.5, 0.0]}, None, "initial_position"),
        ("ballplate_control", "controller", {"algorithm": "bogus"}, None, "algorithm"),
        # The descriptor's range (the model's own, ballplate_common.params.ranged).
        ("ballplate_sim", "plant", {"ball_mass_kg": -1.0}, None, "ball_mass_kg out of range"),
        # The models' own checks beyond the ranges name the ROS parameter, not the
        # dataclass field.
        ("ballplate_sim", "plant", {"servo_arm_m": 0.5}, None,
         "parameter servo_arm_m must be shorter than link_lever_m"),
        ("ballplate_sim", "plant", {"screen.contact_threshold_counts": 2000}, None,
         "parameter screen.contact_threshold_counts must be"),
    ]
    procs = []
    for pkg, exe, params, params_file, name in cases:
        kwargs = {"params": params}
        if params_file is not None:
            kwargs["params_file"] = params_file
        procs.append((graph.start(pkg, exe, **kwargs), name))
    for proc, name in procs:
        assert _wait_exit(probe, proc) == 2, proc.output()
        lines = [line for line in proc.output().splitlines() if line.strip()]
        assert len(lines) == 1, lines
        assert "invalid parameters" in lines[0] and name in lines[0], lines[0]
        assert "Traceback" not in proc.output()


def test_plant_live_parameters_are_validated_and_reset_uses_them(graph, probe):
    """Through the parameter services: read-only values and a start off the plate are
    refused with a reason, and ~/reset uses an accepted start.  Which values are
    valid, and what a reset does to the rig, is tests/unit/test_lockstep.py."""
    graph.start("ballplate_sim", "plant", params={"mode": "realtime"})
    for bad in ({"initial_position": [0.3, 0.0]}, {"lockstep_subscribers": 3},
                {"lockstep_start_timeout_s": 1.0}, {"ball_mass_kg": 0.2}):
        (result,) = _set(probe, "plant", **bad)
        assert not result.successful, bad
        assert result.reason, bad
    reset = probe.node.create_client(Trigger, "plant/reset")
    reply = probe.call(reset, Trigger.Request())
    assert reply.success and "(0.000, 0.000)" in reply.message  # the rejected values did nothing
    (ok,) = _set(probe, "plant", initial_position=[0.05, -0.03])
    assert ok.successful, ok.reason
    reply = probe.call(reset, Trigger.Request())
    assert reply.success and "(0.050, -0.030)" in reply.message


# ------------------------------------------------------------- reference node

def test_reference_plate_extent_is_read_only_and_switches_are_logged(graph, probe):
    ref = graph.start("ballplate_control", "reference")
    (result,) = _set(probe, "reference", plate_half_extent=[10.0, 10.0])
    assert not result.successful
    (result,) = _set(probe, "reference", radius=0.9)
    assert not result.successful and "leaves the plate" in result.reason
    (result,) = _set(probe, "reference", trajectory="square")
    assert result.successful, result.reason
    probe.spin_until(lambda: "trajectory circle → square" in ref.output(), 20.0,
                     "the switch to be logged")


def test_reference_starts_again_when_clock_goes_back(graph, probe):
    graph.start("ballplate_control", "reference", params={"use_sim_time": True})
    n = probe.node
    refs: list[tuple[int, float, float]] = []
    n.create_subscription(PointStamped, "reference", lambda m: refs.append(
        (nc.stamp_to_ns(m.header.stamp), m.point.x, m.point.y)), nc.CONTROL_QOS)
    pub = n.create_publisher(Clock, "/clock", nc.CONTROL_QOS)
    probe.spin_until(lambda: pub.get_subscription_count() > 0, 30.0, "the reference")

    def tick(t_ns: int) -> tuple[float, float]:
        """Publish /clock = t_ns until y_m(t_ns) comes back (a tick sent before the
        node's subscription matched is lost; a repeated tick gets the same sample)."""
        msg = Clock()
        nc.ns_to_stamp(t_ns, msg.clock)
        for _ in range(20):
            pub.publish(msg)
            try:
                probe.spin_until(lambda: refs and refs[-1][0] == t_ns, 0.5)
                return refs[-1][1:]
            except AssertionError:
                continue
        raise AssertionError(f"no y_m for /clock = {t_ns} ns")

    first = [tick(k * 20_000_000) for k in range(60)]
    # The simulation restarted: the reference starts again from t = 0 (without the
    # restart it would wait for /clock to pass 1.2 s and answer nothing).
    assert tick(0) == first[0]
    assert tick(20_000_000) == first[1]


# ---------------------------------------------------------------- whole graph

def _lockstep_graph(graph, **controller):
    graph.start("ballplate_sim", "plant")
    graph.start("ballplate_control", "reference", params={"use_sim_time": True})
    return graph.start("ballplate_control", "controller",
                       params={"use_sim_time": True, **controller})


class ClockWatch:
    def __init__(self, probe):
        self.ticks: list[int] = []
        self.commands: list[int] = []
        probe.node.create_subscription(Clock, "/clock", lambda m: self.ticks.append(
            nc.stamp_to_ns(m.clock)), nc.CONTROL_QOS)
        probe.node.create_subscription(JointState, "servo/command", lambda m: self.commands
                                       .append(nc.stamp_to_ns(m.header.stamp)), nc.CONTROL_QOS)


# A plant stopped by `kill` (SIGTERM) or Ctrl-C says goodbye to its DDS peers, and
# the loop must resume within 2 s.  SIGKILL leaves its reader in the controller's
# writer until its lease ends, and the new plant on the same ports gets no command
# for 1-3 s (docs/interfaces.md, "Restarts"): that case is allowed 10 s.
@pytest.mark.parametrize("sig, resume_bound_s", [(signal.SIGTERM, 2.0), (signal.SIGKILL, 10.0)],
                         ids=["sigterm", "sigkill"])
def test_a_restarted_plant_resumes_the_loop_without_restarting_the_others(
        graph, probe, sig, resume_bound_s):
    ctrl = _lockstep_graph(graph)
    plant = graph.processes[0]
    w = ClockWatch(probe)
    # 20 s into the old run: the new run takes ~2 s to get that far, time enough for
    # this probe's reader to match the new plant's /clock writer and see it start.
    old_s = 20_000_000_000
    probe.spin_until(lambda: w.ticks and w.ticks[-1] > old_s, 120.0, "20 s of sim time")
    plant.kill(sig)
    graph.processes.remove(plant)
    commands_before = len(w.commands)
    ticks_before = len(w.ticks)
    graph.start("ballplate_sim", "plant")
    probe.spin_until(lambda: any(t < old_s for t in w.ticks[ticks_before:]), 30.0,
                     "the new plant's /clock")
    # From its first tick, the new plant's loop runs on: commands answer its
    # measurements and its sim time passes 1 s.
    probe.spin_until(lambda: any(1_000_000_000 < t < old_s for t in w.ticks[ticks_before:]),
                     resume_bound_s, "the loop to resume")
    # Commands answer the new run's measurements (its stamps start again at 0).
    assert any(c < 1_000_000_000 for c in w.commands[commands_before:])
    assert "restarted" in ctrl.output()


@pytest.mark.realtime
def test_a_stopped_clock_goes_warn_then_stale_and_recovers(graph, probe):
    _lockstep_graph(graph)
    diag = Diagnostics(probe)
    w = ClockWatch(probe)
    probe.spin_until(lambda: w.ticks and w.ticks[-1] > 2_000_000_000, 60.0, "2 s of sim time")
    probe.spin_until(lambda: diag.level("controller") == "OK"
                     and diag.level("reference") == "OK", 10.0, "OK diagnostics")
    plant = graph.processes[0]
    os.kill(plant.proc.pid, signal.SIGSTOP)  # sim time stops; the others keep reporting
    try:
        stopped_at = {node: len(diag.history[node]) for node in ("controller", "reference")}
        probe.spin_until(lambda: diag.level("controller") == "STALE"
                         and diag.level("reference") == "STALE", 2.0 + 3.0, "STALE")
        for node, start in stopped_at.items():
            # WARN came first: the report just before the first STALE one.  Looked for
            # in the whole history, since under load the loop itself can pause for
            # half a second just before the stop, and then its WARN came before it.
            history = diag.history[node]
            first_stale = history.index("STALE", start)
            before = history[first_stale - 1] if first_stale > 0 else None
            # STALE says its input is a second old on the steady clock, and the report
            # gives that age (sim time, and ages on it, stand still).
            stale_age_s = steady_age_s(node, diag.values[node][first_stale])
            assert stale_age_s >= nc.STALL_STALE_S, (node, stale_age_s)
            if before != "WARN":
                # Reports come every DIAGNOSTICS_PERIOD_S (0.25 s) and WARN holds for
                # an input STALL_WARN_S to STALL_STALE_S old (0.5 s to 1 s), so OK can
                # only be followed by STALE if the node made no report for longer than
                # that window (a paused process).  The node's own reports say whether
                # it did: the input's age grows by the time between two reports on the
                # node's steady clock (and by more, if an input came between them).
                # The probe's arrival times cannot tell, since a paused probe receives
                # both reports at once.
                warn_window_s = nc.STALL_STALE_S - nc.STALL_WARN_S
                ages = diag.values[node]
                gap_s = (steady_age_s(node, ages[first_stale])
                         - steady_age_s(node, ages[first_stale - 1]))
                assert before == "OK" and gap_s > warn_window_s, (node, history, gap_s)
    finally:
        os.kill(plant.proc.pid, signal.SIGCONT)
    # The plant's first report after SIGCONT still says STALE (its timer fired late,
    # not its clock): wait for the one after, as for the others.
    probe.spin_until(lambda: diag.level("controller") == "OK"
                     and diag.level("reference") == "OK"
                     and diag.level("plant") in ("OK", "WARN"), 10.0, "recovery to OK")


def test_sample_period_mismatch_is_reported(graph, probe):
    _lockstep_graph(graph, h=0.04)
    diag = Diagnostics(probe)
    probe.spin_until(lambda: "mismatch" in diag.latest.get("controller", ("", ""))[1], 30.0,
                     "a period mismatch warning")
    level, message, _ = diag.latest["controller"]
    assert level == "WARN" and "20 ms" in message and "40 ms" in message, message


# ------------------------------------------------------------ controller inputs

RE_OFFERS = 20  # of the first sample, a second apart, while the controller connects


class Feed:
    def __init__(self, probe):
        n = probe.node
        self.probe = probe
        self.ref = n.create_publisher(PointStamped, "reference", nc.CONTROL_QOS)
        self.acc = n.create_publisher(Vector3Stamped, "reference/accel", nc.CONTROL_QOS)
        self.meas = n.create_publisher(PointStamped, "ball/position", nc.CONTROL_QOS)
        self.commands: list[tuple[int, tuple[float, float]]] = []
        commands = n.create_subscription(
            JointState, "servo/command", lambda m: self.commands.append(
                (nc.stamp_to_ns(m.header.stamp), tuple(m.position))), nc.CONTROL_QOS)
        # Matched on this side of every link: the graph merely listing the controller's
        # publisher is not enough for its first answer to arrive.
        probe.spin_until(lambda: self.meas.get_subscription_count() > 0
                         and self.ref.get_subscription_count() > 0
                         and commands.get_publisher_count() > 0, 30.0, "the controller")
        self.t0 = n.get_clock().now().nanoseconds // 20_000_000 * 20_000_000

    def publish(self, k: int, y, y_m=(0.0, 0.0), accel=(0.0, 0.0)) -> int:
        t_ns = self.t0 + k * 20_000_000
        r, a, m = PointStamped(), Vector3Stamped(), PointStamped()
        for msg in (r, a, m):
            nc.ns_to_stamp(t_ns, msg.header.stamp)
            msg.header.frame_id = nc.FRAME_ID
        r.point.x, r.point.y = y_m
        a.vector.x, a.vector.y = accel
        m.point.x, m.point.y = y
        self.ref.publish(r)
        self.acc.publish(a)
        self.meas.publish(m)
        return t_ns

    def answer(self, k: int, y, **kw) -> tuple[float, float]:
        t_ns = self.publish(k, y, **kw)

        def answered() -> bool:
            return any(s == t_ns for s, _ in self.commands)

        # Our reader matching the controller's writer does not mean its writer has
        # matched our reader: an answer published before that is lost (volatile). So,
        # as the lockstep plant does, the first sample is offered again each second
        # until it is answered; the controller repeats its answer without stepping its
        # law twice (the test below checks that), and ignores a repeated reference.
        for _ in range(RE_OFFERS if not self.commands else 0):
            end = time.monotonic() + 1.0
            self.probe.spin_until(lambda end=end: answered() or time.monotonic() > end, 5.0)
            if answered():
                break
            self.publish(k, y, **kw)
        self.probe.spin_until(answered, 10.0, f"the command for step {k}")
        return next(u for s, u in reversed(self.commands) if s == t_ns)


def test_off_plate_and_non_finite_inputs_are_dropped_counted_and_logged(graph, probe):
    """Which inputs are dropped is the pairing's (tests/unit/test_pairing.py); here the
    counts reach /diagnostics under their names and the log says why."""
    ctrl = graph.start("ballplate_control", "controller", params={"reference_sync": "exact"})
    diag = Diagnostics(probe)
    feed = Feed(probe)
    feed.answer(0, (0.01, 0.0))
    feed.publish(1, (1.7e308, 0.0))  # far off the plate
    feed.publish(2, (0.01, 0.0), y_m=(math.nan, 0.0))  # NaN reference
    # Bytes that are no PointStamped (a raw publisher can send anything): dropped,
    # and the node answers on.
    feed.meas.publish(b"\x00\x01\x00\x00" + bytes(6))
    feed.answer(3, (0.01, 0.0))

    def counted():
        values = diag.latest.get("controller", ("", "", {}))[2]
        return (values.get("dropped_off_plate_measurement") == "1"
                and values.get("dropped_non_finite_reference") == "1"
                and values.get("dropped_undecodable") == "1")

    probe.spin_until(counted, 10.0, "the drops in diagnostics")
    assert "off the plate" in ctrl.output() and "non-finite reference" in ctrl.output()
    assert "undecodable ball/position dropped" in ctrl.output()


# For the feeds that check every command against a law written out: they stamp on
# the wall clock at the machine's pace, and a stall longer than lost_timeout_s
# (0.2 s by default) between two steps would level the plate and restart the law.
PAPER_LAW_PARAMS = {"reference_sync": "exact", "lost_timeout_s": 30.0}


def _paper_law_x(errors: list[float]) -> list[float]:
    """The paper's law on x at the module defaults (a controller started without
    config/ballplate.yaml), written out independently of the package:
    ρ = 2, Euler observer (10) ξ(k+1) = ξ + hσc_1(e − ξ), law (12)
    u = −κ(d_0 ξ + d_1 σ c_1 (e − ξ)), θ = −u clipped to ±0.35 rad, ξ(0) = e(0)."""
    sigma, kappa, c1, d0, d1, h = 25.0, 12.0, 1.0, 1.0, 0.35, 0.02
    xi, out = None, []
    for e in errors:
        xi = e if xi is None else xi
        u = -kappa * (d0 * xi + d1 * sigma * c1 * (e - xi))
        out.append(min(max(-u, -0.35), 0.35))
        xi = xi + h * sigma * c1 * (e - xi)
    return out


def test_controller_answers_with_the_paper_law_and_repeats_a_re_offered_answer(graph, probe):
    graph.start("ballplate_control", "controller", params_file=None, params=PAPER_LAW_PARAMS)
    feed = Feed(probe)
    xs = [0.02, 0.019, 0.017, 0.016]
    expected = _paper_law_x(xs)
    got = [feed.answer(0, (xs[0], 0.0)), feed.answer(1, (xs[1], 0.0))]
    feed.commands.clear()
    assert feed.answer(1, (xs[1], 0.0)) == got[1]  # the lockstep plant re-offering a sample
    got += [feed.answer(2, (xs[2], 0.0)), feed.answer(3, (xs[3], 0.0))]
    # The law stepped once per sample (a second step on the re-offered one would
    # move ξ), and it is the paper's law (an observer sign flip would show here).
    for (ux, uy), want in zip(got, expected, strict=True):
        assert abs(ux - want) < 1e-12 and uy == 0.0, (got, expected)


def test_feedforward_uses_reference_accel(graph, probe):
    graph.start("ballplate_control", "controller",
                params={"reference_sync": "exact", "feedforward": True})
    feed = Feed(probe)
    assert feed.answer(0, (0.0, 0.0)) == (0.0, 0.0)  # e = 0 and ξ = 0: u = 0
    with_ff = feed.answer(1, (0.0, 0.0), accel=(0.2, -0.2))
    b_hat = 5.0 / 7.0 * 9.81 * 0.2
    # θ = direction·(u + ÿ_m/b̂) with direction −1 and u = 0 for e = ξ = 0.
    assert abs(with_ff[0] - (-0.2 / b_hat)) < 1e-9, with_ff
    assert abs(with_ff[1] - (0.2 / b_hat)) < 1e-9, with_ff


def test_rho_change_through_set_parameters_applies_a_valid_set(graph, probe):
    ctrl = graph.start("ballplate_control", "controller")
    (r,) = _set(probe, "controller", **{"consecutive.x.rho": 3})
    assert r.successful, r.reason
    probe.spin_until(lambda: "ρ change: consecutive.x.c" in ctrl.output(), 10.0,
                     "the log of the accepted ρ change")
    # A rejected set that changes ρ changes nothing, so its ρ change is not logged.
    (r,) = _set(probe, "controller", atomically=True,
                **{"consecutive.x.rho": 4, "consecutive.x.d": [1.0, -0.5, 0.1, 0.01]})
    assert not r.successful and "Hurwitz" in r.reason, r.reason
    probe.spin_until(lambda: "rejected parameter change" in ctrl.output(), 10.0,
                     "the rejection's log line")
    assert ctrl.output().count("ρ change") == 1, ctrl.output()
    (r,) = _set(probe, "controller", atomically=True, **{
        "consecutive.y.rho": 3, "consecutive.y.c": [1.0, 2.0],
        "consecutive.y.d": [1.0, 0.4, 0.004]})
    assert r.successful, r.reason
    (r,) = _set(probe, "controller", atomically=True, **{
        "consecutive.y.rho": 2, "consecutive.y.c": [1.0, 2.0],
        "consecutive.y.d": [1.0, 0.4, 0.004]})
    assert not r.successful and "c" in r.reason  # all or nothing


def test_every_topic_follows_the_namespace(graph, probe):
    ns = ["-r", "__ns:=/rig7"]
    graph.start("ballplate_sim", "plant", params={"mode": "realtime"}, extra=ns)
    graph.start("ballplate_control", "reference", extra=ns)
    graph.start("ballplate_control", "controller", extra=ns)
    wanted = {"ball/position", "reference", "reference/accel", "servo/command",
              "servo/state", "controller/error", "plate/markers"}

    def names():
        return {name for name, _ in probe.node.get_topic_names_and_types()}

    probe.spin_until(lambda: {f"/rig7/{t}" for t in wanted} <= names(), 30.0, "the topics")
    assert not {f"/{t}" for t in wanted} & names(), names()


def test_both_executors_deliver_across_processes_and_a_bad_choice_exits_2(graph, probe):
    """The EventsExecutor's spin() delivers nothing in this build; the nodes use its
    spin_once, which must carry messages between processes like the default."""
    graph.env[nc.EXECUTOR_ENV] = "bogus"
    bad = graph.start("ballplate_control", "controller")
    assert _wait_exit(probe, bad) == 2 and nc.EXECUTOR_ENV in bad.output()
    graph.env[nc.EXECUTOR_ENV] = "events"
    graph.start("ballplate_control", "controller", params_file=None, params=PAPER_LAW_PARAMS)
    feed = Feed(probe)
    xs = [0.02, 0.019, 0.017]
    got = [feed.answer(k, (x, 0.0))[0] for k, x in enumerate(xs)]
    assert max(abs(a - b) for a, b in zip(got, _paper_law_x(xs), strict=True)) < 1e-12


SECOND_PLANT_TRIES = 20
SECOND_PLANTS_AT_ONCE = 4


def test_a_second_lockstep_plant_is_refused_every_time_and_the_first_runs_on(graph, probe):
    """A second plant on the same topics finds the first rig's controller at once;
    it must still see the first plant's /clock before it could offer t_0 (it waits
    plant_node.CLOCK_DISCOVERY_S), and refuse: exit 2, one line. 20 of 20, started
    SECOND_PLANTS_AT_ONCE at a time (more discovery traffic than one alone, and half
    the wall time); then once in another namespace."""
    ctrl = _lockstep_graph(graph)
    w = ClockWatch(probe)
    probe.spin_until(lambda: w.ticks and w.ticks[-1] > 1_000_000_000, 60.0, "1 s of sim time")
    batches = [[[]] * SECOND_PLANTS_AT_ONCE] * (SECOND_PLANT_TRIES // SECOND_PLANTS_AT_ONCE)
    for trial, remaps in enumerate([*batches, [["-r", "__ns:=/rig2"]]]):
        seconds = [graph.start("ballplate_sim", "plant", extra=extra) for extra in remaps]
        for second in seconds:
            assert _wait_exit(probe, second) == 2, (trial, second.output())
            lines = [ln for ln in second.output().splitlines() if ln.strip()]
            refusal = [ln for ln in lines if "already publishes /clock" in ln]
            assert len(refusal) == 1 and "Traceback" not in second.output(), second.output()
            assert "Exception in" not in second.output(), second.output()
            graph.processes.remove(second)
    # /clock never went back: no second plant ever offered a t_0 of its own.
    assert all(b >= a for a, b in itertools.pairwise(w.ticks)), "sim time went back"
    t = w.ticks[-1]
    probe.spin_until(lambda: w.ticks[-1] > t + 1_000_000_000, 30.0, "the first rig to go on")
    assert "the plant restarted" not in ctrl.output()


@pytest.mark.realtime
def test_a_free_running_lockstep_plant_keeps_its_diagnostics_and_markers_periodic(
        graph, probe):
    """The plant re-arms its deadline timer at every step. On the clock of its
    periodic timers, rclpy's EventsExecutor then called those back to back and left
    gaps after (docs/interfaces.md, "Executor"): the wall-clock stamps they publish
    show it. (The controller's are sim time, which stands still before the loop
    runs, so they cannot.)"""
    from visualization_msgs.msg import MarkerArray

    stamps: dict[str, list[int]] = {"diagnostics": [], "markers": []}

    def on_diagnostics(msg):
        if any(s.name.endswith(": simulated rig") for s in msg.status):
            stamps["diagnostics"].append(nc.stamp_to_ns(msg.header.stamp))

    probe.node.create_subscription(DiagnosticArray, nc.DIAGNOSTICS, on_diagnostics, 50)
    probe.node.create_subscription(MarkerArray, "plate/markers", lambda m: stamps[
        "markers"].append(nc.stamp_to_ns(m.markers[0].header.stamp)), 50)
    w = ClockWatch(probe)
    _lockstep_graph(graph)
    # 100 s of sim time (a reset of the deadline timer a step) and 8 s of wall time.
    probe.spin_until(lambda: len(stamps["markers"]) >= 80 and len(stamps["diagnostics"]) >= 32
                     and bool(w.ticks) and w.ticks[-1] > 100_000_000_000, 120.0,
                     "100 s of sim time, 80 markers and 32 plant diagnostics")
    for what, period_s in (("diagnostics", nc.DIAGNOSTICS_PERIOD_S), ("markers", 0.1)):
        gaps_s = [(b - a) * 1e-9 for a, b in itertools.pairwise(sorted(stamps[what]))]
        # A timer called twice for one period publishes twice within microseconds,
        # then leaves a gap. rcl keeps a timer's phase, so a call held up by nearly a
        # period (a busy machine) is followed at once by the next period's too, but
        # after a gap: that pair is the machine's, not the executor's.
        doubled = [g for i, g in enumerate(gaps_s) if g < 0.01 * period_s
                   and not (i > 0 and gaps_s[i - 1] > 1.5 * period_s)]
        assert doubled == [], f"{what}: {len(doubled)} of {len(gaps_s)} back to back"


def test_plant_draws_the_plate_and_the_ball_where_it_is(graph, probe):
    from visualization_msgs.msg import MarkerArray

    from ballplate_common.markers import NO_TF

    plant = graph.start("ballplate_sim", "plant",
                        params={"mode": "realtime", "initial_position": [0.04, -0.02]})
    seen: dict = {}
    probe.node.create_subscription(MarkerArray, "plate/markers",
                                   lambda m: seen.setdefault("m", []).append(m), 1)
    probe.spin_until(lambda: len(seen.get("m", [])) >= 3, 30.0, "plate/markers")
    plate, ball = seen["m"][-1].markers
    assert (plate.ns, ball.ns) == ("plate", "ball") and plate.header.frame_id == "plate"
    # The pip wheels have no tf2_msgs: the plant says so once, and publishes no /tf.
    assert plant.output().count(NO_TF) == 1, plant.output()
    assert "/tf" not in dict(probe.node.get_topic_names_and_types())
    assert abs(plate.scale.x - 2 * 0.152) < 1e-9 and abs(plate.scale.y - 2 * 0.114) < 1e-9
    # Where the ball is (it creeps: the unloaded servo settles a hair off zero).
    assert math.dist((ball.pose.position.x, ball.pose.position.y), (0.04, -0.02)) < 0.01
