"""The whole simulated rig over DDS: closed loop, determinism, resilience, reset."""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from harness import ROOT, SHARED_DEMO_ARGS, run_demo
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ballplate_bringup.demo import demo_setup
from ballplate_common import node_common as nc
from ballplate_studies.closed_loop import simulate


def test_paper_circle_closed_loop_meets_the_tracking_goal(graph, tmp_path, cpu_hog):
    """Under load too: lockstep never depends on wall time, so it stays bit-exact.
    One process per node, as `ros2 run` starts them (the demo composes by default)."""
    report, folder = run_demo(tmp_path, graph.domain_id, "--processes")
    assert report["scenario"] == "circle" and report["controller"] == "consecutive"
    assert report["duration_s"] >= 30.0 - 1e-9 and report["transient_s"] == 5.0
    # The nominal-rig goals of the shipped default, on the true ball (what the plant
    # publishes on ball/true_position); the screen's own 0.5 mm noise is on top of the
    # measured figures.
    assert report["true_rms_error_mm"] <= 0.5, report
    assert report["true_max_error_mm"] <= 1.5, report
    assert report["command_jitter_mrad"] <= 30.0, report
    assert report["rms_error_mm"] <= 1.5, report
    assert report["lost_contact_s"] == 0.0
    assert all(code == 0 for code in report["exit_codes"].values()), report["exit_codes"]
    assert (folder / "plot.png").stat().st_size > 10_000
    # The multi-process graph is exactly the lockstep protocol: the ROS-free loop
    # with the same parameters reproduces every measurement and command bit for bit.
    recorded = np.load(folder / "series.npz")
    offline = simulate(demo_setup("circle", "consecutive", seed=1), 30.0)
    assert np.array_equal(recorded["t_meas"], offline.t_meas)
    assert np.array_equal(recorded["y"], offline.y)
    assert np.array_equal(recorded["u"], offline.u)
    assert report["bit_identical_to_ros_free_loop"] is True  # and the demo says so
    assert report["processes"] == "one per node"
    # The bag ends with the run: the 1,501 steps of 30 s on each per-step topic, each
    # step once. Only t_0 may come more than once: it is offered again while the
    # graph connects (a loaded machine can take longer than 0.25 s to answer it, and
    # both the offer and its answer are then repeated). A later step is offered again
    # only to a reader that matched during it (a restarted node), and none did here.
    from collections import Counter

    from ballplate_bag.bag_io import open_bag
    from ballplate_common import cdr

    bag = open_bag(folder / "bag")
    for topic in ("/ball/position", "/reference", "/servo/command", "/clock"):
        stamps = Counter(cdr.read_stamp(m.data) if topic != "/clock"
                         else cdr.read_clock(m.data) for m in bag.messages({topic}))
        assert len(stamps) == 1501, (topic, len(stamps))
        assert [s for s, n in stamps.items() if n > 1 and s != 0] == [], topic


def test_the_composed_graph_is_bit_identical_to_the_ros_free_loop_under_load(
        shared_demo_run):
    """`make demo` (composed): reference, controller and plant in one `compose` process,
    with both cores busy. The plant's seed reaches the graph: seed 7's ROS-free loop,
    and not seed 1's, is the run. (The one-process-per-node graph is the seed-1 run of
    the tracking test above, so two graphs of the same seed are the same run too.)"""
    report, folder = shared_demo_run
    assert SHARED_DEMO_ARGS[-2:] == ("--seed", "7")
    assert report["processes"] == "composed"
    assert set(report["exit_codes"]) == {"compose", "record"}, report["exit_codes"]
    assert all(code == 0 for code in report["exit_codes"].values()), report["exit_codes"]
    recorded = np.load(folder / "series.npz")
    offline = simulate(demo_setup("circle", "consecutive", seed=7), 10.0)
    assert recorded["t_meas"].size == 501  # t_0 … t_500: the bag starts at t_0
    for key, value in (("t_meas", offline.t_meas), ("y", offline.y), ("u", offline.u)):
        assert np.array_equal(recorded[key], value), key
    other_seed = simulate(demo_setup("circle", "consecutive", seed=1), 10.0)
    assert not np.array_equal(recorded["y"], other_seed.y)
    assert report["bit_identical_to_ros_free_loop"] is True


def test_the_bit_identity_check_tells_a_different_run_apart(tmp_path):
    from types import SimpleNamespace

    from ballplate_bringup.demo import DEFAULT_GRAPH, same_as_ros_free_loop

    run = simulate(demo_setup("circle", "consecutive", seed=1), 4.0)
    args = SimpleNamespace(scenario="circle", controller="consecutive", seed=1,
                           graph=DEFAULT_GRAPH, rig_params=None)
    assert same_as_ros_free_loop(run, args, 4.0)
    assert not same_as_ros_free_loop(run, SimpleNamespace(**{**vars(args), "seed": 7}), 4.0)


class Watch:
    """Follows /clock, servo/command and the plant's diagnostics."""

    def __init__(self, probe):
        self.clock_ns = 0
        self.commands = 0
        self.misses = 0
        self.diagnostics = 0
        n = probe.node
        n.create_subscription(Clock, "/clock", self._on_clock, nc.CONTROL_QOS)
        n.create_subscription(JointState, "servo/command", self._on_cmd, nc.CONTROL_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, nc.DIAGNOSTICS_QOS)

    def _on_clock(self, m):
        self.clock_ns = nc.stamp_to_ns(m.clock)

    def _on_cmd(self, _m):
        self.commands += 1

    def _on_diag(self, m):
        for s in m.status:
            for kv in s.values:
                if kv.key == "missed_commands":  # the plant's report
                    self.misses = int(kv.value)
                    self.diagnostics += 1


def _start_graph(graph, controller: bool = True):
    # A short command timeout: these tests kill the controller and count the misses.
    graph.start("ballplate_sim", "plant", params={"lockstep_command_timeout_s": 0.25})
    graph.start("ballplate_control", "reference", params={"use_sim_time": True})
    if controller:
        return graph.start("ballplate_control", "controller", params={"use_sim_time": True})
    return None


def test_killed_controller_makes_the_plant_hold_and_a_restart_resumes(graph, probe):
    """A controller process killed and started again: the plant steps on without it,
    counting the misses in its diagnostics, and answers the new one.  How it holds,
    counts and resumes step by step is tests/unit/test_lockstep.py."""
    ctrl = _start_graph(graph)
    w = Watch(probe)
    probe.spin_until(lambda: w.clock_ns > 3_000_000_000, 60.0, "3 s of sim time")
    ctrl.kill()  # no clean exit: as if it crashed
    graph.processes.remove(ctrl)
    t_kill = w.clock_ns
    misses_before = w.misses
    # The plant does not hang: it holds the last command and steps on.
    probe.spin_until(lambda: w.misses > misses_before and w.clock_ns > t_kill, 30.0,
                     "a miss to be counted and sim time to go on")
    commands = w.commands
    graph.start("ballplate_control", "controller", params={"use_sim_time": True})
    probe.spin_until(lambda: w.commands > commands + 200, 60.0, "commands to resume")


def test_reset_service_puts_the_ball_back(graph, probe):
    meas: list[tuple[int, float, float]] = []
    probe.node.create_subscription(PointStamped, "ball/position", lambda m: meas.append(
        (nc.stamp_to_ns(m.header.stamp), m.point.x, m.point.y)), nc.CONTROL_QOS)
    w = Watch(probe)
    _start_graph(graph)
    # On the circle: about 60 mm from the centre, where ~/reset puts the ball.
    probe.spin_until(lambda: w.clock_ns > 3_000_000_000 and meas
                     and math.hypot(meas[-1][1], meas[-1][2]) > 0.04, 60.0, "the circle")
    client = probe.node.create_client(Trigger, "plant/reset")
    reply = probe.call(client, Trigger.Request())
    assert reply.success and "(0.000, 0.000)" in reply.message
    # "… at t = 21.620 s": the step the reset happened in; the measurement two steps
    # on was certainly taken after it.
    t_reset = round(float(reply.message.rsplit("t = ", 1)[1].split()[0]) * 1e9) + 40_000_000
    probe.spin_until(lambda: meas[-1][0] >= t_reset, 30.0, "a measurement after the reset")
    after = next(m for m in meas if m[0] >= t_reset)
    assert math.hypot(after[1], after[2]) < 0.01, after  # the ball really is back
    probe.spin_until(lambda: w.clock_ns > t_reset + 500_000_000, 30.0, "the loop to go on")
    assert math.hypot(meas[-1][1], meas[-1][2]) > 0.03  # and back towards the circle


@pytest.mark.realtime
def test_realtime_mode_ticks_on_the_wall_clock(graph, probe):
    graph.start("ballplate_sim", "plant", params={"mode": "realtime"})
    stamps: list[int] = []
    probe.node.create_subscription(
        JointState, "servo/state", lambda m: stamps.append(nc.stamp_to_ns(m.header.stamp)),
        nc.CONTROL_QOS,
    )
    probe.spin_until(lambda: len(stamps) >= 50, 20.0, "50 servo/state samples")
    # Stamped on the wall clock, one per tick (the period itself is not asserted:
    # these machines are shared and timers jitter).
    assert all(b > a for a, b in itertools.pairwise(stamps))
    assert abs(stamps[-1] - time.time_ns()) < 5_000_000_000


class PlantReports:
    """The latest diagnostics values of each plant, by status name."""

    def __init__(self, probe):
        self.latest: dict[str, dict] = {}
        probe.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag,
                                       nc.DIAGNOSTICS_QOS)

    def _on_diag(self, m):
        for s in m.status:
            self.latest[s.name] = {kv.key: kv.value for kv in s.values}

    def value(self, name: str, key: str, default=None):
        return self.latest.get(name, {}).get(key, default)


@pytest.mark.realtime
def test_the_launch_files_default_runs_a_composed_realtime_rig_in_its_namespace(graph, probe):
    """launch is not installable here: start what sim.launch.py starts by default
    (one compose process) for `mode:=realtime namespace:=/plate2`, as launch would."""
    from ballplate_bringup.graph import load_graph
    from ballplate_bringup.rigs import launch_processes, launched_graph

    sim = launched_graph(load_graph(ROOT / "config" / "sim_graph.yaml"), {"mode": "realtime"},
                         {"mode": ("plant", "mode", "lockstep")}, "/plate2")
    (process,) = launch_processes(sim, composed=True)
    graph.start(process.package, process.executable, arguments=list(process.arguments))
    reports = PlantReports(probe)
    plant, controller = "/plate2/plant: simulated rig", "/plate2/controller: controller"
    probe.spin_until(lambda: int(reports.value(controller, "commands", 0)) > 50
                     and reports.value(plant, "sample_to_command_p50_ms", "n/a") != "n/a",
                     60.0, "the composed rig in /plate2 to answer its samples")
    assert reports.value(plant, "mode") == "realtime"
    assert reports.value(controller, "reference_sync") == "stamp"  # on the wall clock
    # The delay from publishing a sample to its command arriving is positive, and
    # most samples are answered before the next one (h = 20 ms).
    assert 0.0 < float(reports.value(plant, "sample_to_command_p50_ms")) < 20.0
    assert int(reports.value(plant, "deadline_misses")) < int(reports.value(plant, "steps"))


def test_ctrl_c_stops_the_demo_cleanly_and_keeps_what_was_recorded(graph, tmp_path):
    out = tmp_path / "runs"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ballplate_bringup.demo", "--duration", "600", "--out", str(out),
         "--domain-id", str(graph.domain_id)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"),
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()

    def sim_seconds() -> float:
        shown = [float(m.group(1)) for line in list(lines)
                 if (m := re.match(r"\s*sim\s+([0-9.]+) / 600 s", line))]
        return max(shown, default=0.0)

    # Let the loop run 6 s of sim time (its progress lines say how far it is),
    # however long that takes the machine.
    deadline = time.monotonic() + 180
    while sim_seconds() < 6.0 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert sim_seconds() >= 6.0, "".join(lines)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole group
    proc.wait(timeout=30)
    reader.join(timeout=10)
    text = "".join(lines)
    print(text)
    assert proc.returncode == 130
    assert "Traceback" not in text and "interrupted" in text
    (folder,) = list(out.iterdir())
    report = json.loads((folder / "report.json").read_text())
    assert report["interrupted"] and 5.0 < report["duration_s"] < 600
    assert all(code == 0 for code in report["exit_codes"].values()), report["exit_codes"]
    series = np.load(folder / "series.npz")
    assert series["t_meas"].size == round(report["duration_s"] / 0.02) + 1  # nothing lost


def test_lost_ball_levels_the_plate(graph, probe):
    """With the wrong sign the loop throws the ball off; the controller then levels."""
    state: dict = {"contact": None, "servo": None}

    def on_state(m):
        state["servo"] = tuple(m.position)

    def on_diag(m):
        for s in m.status:
            values = {kv.key: kv.value for kv in s.values}
            if "contact" in values:  # the plant's report
                state["contact"] = values["contact"] == "True"

    n = probe.node
    n.create_subscription(JointState, "servo/state", on_state, nc.CONTROL_QOS)
    n.create_subscription(DiagnosticArray, "/diagnostics", on_diag, nc.DIAGNOSTICS_QOS)
    # The probe listens before the plant starts, so it sees the loop from t_0 on.
    graph.start("ballplate_sim", "plant")
    graph.start("ballplate_control", "reference", params={"use_sim_time": True})
    graph.start("ballplate_control", "controller",
                params={"use_sim_time": True, "direction": [1, 1]})
    probe.spin_until(lambda: state["contact"] is False, 60.0, "the ball to fall off")
    probe.spin_until(lambda: state["servo"] is not None
                     and max(abs(state["servo"][0]), abs(state["servo"][1])) < 0.01, 30.0,
                     f"the plate to be levelled: {state}")
