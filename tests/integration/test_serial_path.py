"""The hardware path: `driver` against the device `emulator` over a real pty, real DDS.

`driver` + `emulator` stand in for `plant`; reference and controller are unchanged
and run in realtime (the device's clock sets the pace).
"""

from __future__ import annotations

import json
import math
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import JointState

from ballplate_bringup.demo import demo_setup
from ballplate_common import node_common as nc
from ballplate_common.calibration import AffineCalibration, read_parameters_file
from ballplate_common.markers import NO_TF
from ballplate_studies import metrics
from ballplate_studies.closed_loop import simulate

ROOT = Path(__file__).resolve().parents[2]
INSTALL = ROOT / "ros2_ws" / "install"

SIM_GRAPH = ROOT / "config" / "sim_graph.yaml"


# Each keeps the wall clock's pace: make test runs these apart from the lockstep
# tests, two at a time (docs/testing.md).
pytestmark = pytest.mark.realtime


def controller_gains() -> dict:
    """The demo's controller parameters, in realtime (no /clock on the serial path)."""
    graph = yaml.safe_load(SIM_GRAPH.read_text())
    (ctrl,) = [n for n in graph["nodes"] if n["executable"] == "controller"]
    return {**ctrl["parameters"], "use_sim_time": False}


class Device:
    """An emulator process with its pty link and control socket in ``folder``."""

    def __init__(self, graph, folder: Path, **params):
        self.link = folder / "tty"
        self.control = folder / "ctl"
        graph.as_the_rig_runs()  # the emulator and all that talks to it
        self.proc = graph.start("ballplate_sim", "emulator", params_file=None,
                                params={"link": str(self.link), "control": str(self.control),
                                        **params})
        end = time.monotonic() + 20
        while not (self.link.exists() and self.control.exists()):
            assert self.proc.running(), self.proc.output()
            assert time.monotonic() < end, "emulator did not come up"
            time.sleep(0.02)

    def ctl(self, op: str, **kw) -> dict:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.connect(str(self.control))
            s.sendall(json.dumps({"op": op, **kw}).encode() + b"\n")
            reply = json.loads(s.makefile().readline())
        assert reply["ok"], reply
        return reply


class Watch:
    """What the probe hears: measurements, references, servo state, driver diagnostics."""

    def __init__(self, probe):
        self.meas: list[tuple[int, float, float]] = []
        self.ref: list[tuple[int, float, float]] = []
        self.state: list[tuple[int, float, float]] = []
        self.diag: dict[str, str] = {}
        self.controller_diag: dict[str, str] = {}
        self.diag_stamp = 0  # how many driver diagnostics have come
        self.levels: list[int] = []
        self.command_stamps: list[int] = []
        n = probe.node
        n.create_subscription(JointState, nc.SERVO_COMMAND, lambda m: self.command_stamps
                              .append(nc.stamp_to_ns(m.header.stamp)), nc.CONTROL_QOS)
        n.create_subscription(PointStamped, nc.BALL_POSITION, self._point(self.meas),
                              nc.CONTROL_QOS)
        n.create_subscription(PointStamped, nc.REFERENCE, self._point(self.ref), nc.CONTROL_QOS)
        n.create_subscription(JointState, nc.SERVO_STATE, self._on_state, nc.CONTROL_QOS)
        n.create_subscription(DiagnosticArray, nc.DIAGNOSTICS, self._on_diag,
                              nc.DIAGNOSTICS_QOS)

    @staticmethod
    def _point(store):
        return lambda m: store.append((nc.stamp_to_ns(m.header.stamp), m.point.x, m.point.y))

    def _on_state(self, m):
        self.state.append((nc.stamp_to_ns(m.header.stamp), *m.position))

    def _on_diag(self, m):
        for s in m.status:
            if s.name.endswith("serial bridge"):
                self.diag = {kv.key: kv.value for kv in s.values}
                self.diag_stamp += 1
                self.levels.append(s.level[0] if isinstance(s.level, bytes) else s.level)
            elif s.name.endswith(": controller"):
                self.controller_diag = {kv.key: kv.value for kv in s.values}

    def count(self, key: str) -> int:
        return int(self.diag.get(key, 0))

    def answered_since(self, n_meas: int) -> int:
        """How many of the measurements after the first ``n_meas`` a command answered."""
        measured = {t for t, _, _ in self.meas[n_meas:]}
        return sum(t in measured for t in self.command_stamps)


def put_the_ball_down(probe, dev: Device, w: Watch, position_m=(0.0, 0.0)) -> None:
    """The ball held at ``position_m`` until the controller answers its measurements
    (not the levelling commands of its lost-ball watchdog), then let go at rest: on a
    tilted plate it would roll off the device watchdog's levelled plate, and on a
    loaded machine the controller can come up seconds after the driver."""
    dev.ctl("place", position_m=list(position_m), hold=True)
    n = len(w.meas)
    probe.spin_until(lambda: w.answered_since(n) > 25, 60.0, "answered measurements")
    dev.ctl("place", position_m=list(position_m))


def start_rig(graph, tmp_path, controller: bool = True, **driver_params):
    dev = Device(graph, tmp_path)
    driver = graph.start("ballplate_driver", "driver",
                         params={"port": str(dev.link), **driver_params})
    graph.start("ballplate_control", "reference")
    ctrl = graph.start("ballplate_control", "controller", params=controller_gains()) \
        if controller else None
    return dev, driver, ctrl


def test_make_demo_rig_emulated_tracks_the_circle_like_the_simulated_demo(graph, tmp_path):
    """`make demo RIG=emulated`: 30 s of the loop through the pty in real time."""
    out = tmp_path / "runs"
    # The domain as a shell gives it: ROS_DOMAIN_ID, which the demo must use.
    proc = subprocess.run(
        [sys.executable, "-m", "ballplate_bringup.emulated_demo", "--out", str(out)],
        capture_output=True, text=True, timeout=180,
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                 ROS_DOMAIN_ID=str(graph.domain_id)))
    print(proc.stdout, proc.stderr)
    assert proc.returncode == 0 and "Traceback" not in proc.stdout + proc.stderr
    (folder,) = list(out.iterdir())
    report = json.loads((folder / "report.json").read_text())
    assert report["ros_domain_id"] == graph.domain_id
    # The loop on Fast DDS's UDP transport, away from shared memory (rigs.py).
    assert report["fastdds_builtin_transports"] == "UDPv4"
    assert all(c == 0 for c in report["exit_codes"].values()), report["exit_codes"]
    assert set(report["exit_codes"]) == {"emulator", "driver", "reference", "controller",
                                         "record"}
    t = np.load(folder / "series.npz")["t_meas"]
    # Stamped by the device clock: one sample every h = 20 ms, none lost.
    assert np.allclose(np.diff(t), 0.02, atol=1e-4) and t.size >= 1500
    # `make demo`: the same gains on the lockstep simulated rig, ROS-free, bit-exact.
    demo = simulate(demo_setup("circle", "consecutive", seed=1), 30.0)
    demo_rms = metrics.compute(demo, transient_s=5.0).rms_error_mm
    # The emulator's own stalls, said on its way out and kept in the report: a figure
    # lost with the host on time is told apart from one the host lost.
    said = re.fullmatch(r"emulator: fell behind the wall clock \d+ times, [\d.]+ s in all "
                        r"\(longest \d+ ms\), in (\d+) samples", report["device_timing"] or "")
    assert said and int(said[1]) >= t.size, report["device_timing"]
    assert report["rms_error_mm"] <= 1.5 * demo_rms, (report["rms_error_mm"], demo_rms,
                                                      report["device_timing"])
    assert report["lost_contact_s"] == 0.0
    assert (folder / "plot.png").stat().st_size > 10_000
    # The run's figures are those of its wall-clock bag: `inspect` of the bag alone
    # gives what the run printed, to the last digit.
    bag = folder / "bag"
    assert report["source"] == f"inspect of {bag}"
    r = subprocess.run([sys.executable, "-m", "ballplate_bag.bag_inspect", "--json",
                        "--no-plot", str(bag)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    again = json.loads(r.stdout)["metrics"]
    assert again["origin"] == "the run's start" and again["origin_ns"] > 1e18  # wall clock
    assert again["unmatched_samples"] == 0 and again["samples"] == t.size
    for key in ("rms_error_mm", "max_error_mm", "rms_error_mm_x", "rms_error_mm_y",
                "saturation_share", "command_jitter_mrad", "lost_contact_s", "samples",
                "samples_used", "settling_time_s"):
        assert again[key] == report[key], key
    assert again["duration_s"] == pytest.approx(report["duration_s"], abs=1e-6)
    assert (f"RMS error {again['rms_error_mm']:.2f} mm, max {again['max_error_mm']:.2f} mm "
            "after 5 s; lost contact 0.00 s") in proc.stdout


def _loop_running(probe, w, seconds: float = 2.0):
    n = len(w.meas)
    probe.spin_until(lambda: len(w.meas) >= n + int(seconds / 0.02 * 0.8), 30.0,
                     f"{seconds} s more of measurements")


def test_each_hop_of_the_loop_is_timed_from_the_sample_instant_in_the_order_it_runs(
        graph, probe, tmp_path):
    """The driver's and the controller's marks (ballplate_common.hops) are delays from
    the same sample instants on the host's clock: along the loop, each p50 is at
    least the one before it, and the last is the driver's sample → command."""
    dev, _, _ = start_rig(graph, tmp_path)
    dev.ctl("place", position_m=[0.02, -0.01], hold=True)
    w = Watch(probe)
    chain = [("driver", "sample_to_read"), ("driver", "sample_to_published"),
             ("controller", "sample_to_controller"), ("controller", "sample_to_answered"),
             ("driver", "sample_to_command_received"), ("driver", "sample_to_command")]

    def p50s():
        diag = {"driver": w.diag, "controller": w.controller_diag}
        return [diag[node].get(f"{mark}_p50_ms", "n/a") for node, mark in chain]

    # Two reports after the first full one: each over more than a hundred samples.
    probe.spin_until(lambda: len(w.meas) > 200 and "n/a" not in p50s(), 60.0,
                     "every hop timed in both nodes' diagnostics")
    delays_ms = [float(v) for v in p50s()]
    # The frame is read after the instant it carries: the first delay is not zero.
    assert delays_ms == sorted(delays_ms) and delays_ms[0] > 0, dict(
        zip(chain, delays_ms, strict=True))


def test_injected_faults_are_counted_and_the_loop_recovers(graph, probe, tmp_path):
    dev, driver, _ = start_rig(graph, tmp_path, link_timeout_s=0.2)
    # A hand holds the ball, so contact (and the loop) never depends on how well it
    # tracks on a loaded machine; tracking itself is the make-demo test's.
    dev.ctl("place", position_m=[0.02, -0.01], hold=True)
    w = Watch(probe)
    probe.spin_until(lambda: len(w.meas) > 100 and w.diag, 60.0, "the loop and diagnostics")
    dropped = ("crc_errors", "framing_errors", "unknown_frames", "version_mismatches")

    def codec_drops():
        return sum(w.count(k) for k in dropped)

    before = codec_drops()
    dev.ctl("garbage", bytes=300)
    probe.spin_until(lambda: codec_drops() > before, 10.0, "garbage to be counted")
    # The garbage's tail after its last zero byte has no delimiter: it merges with the
    # next frame, which is lost with it. Let good frames through before corrupting any,
    # so no corrupted frame is the one swallowed (it would count as a framing error).
    n_meas = len(w.meas)
    probe.spin_until(lambda: len(w.meas) > n_meas + 5, 10.0, "frames after the garbage")
    crc = w.count("crc_errors")
    dev.ctl("corrupt", frames=5)
    probe.spin_until(lambda: w.count("crc_errors") >= crc + 5, 10.0, "5 CRC errors")
    gaps = w.count("sequence_gaps")
    dev.ctl("drop", frames=5)
    probe.spin_until(lambda: w.count("sequence_gaps") >= gaps + 5, 10.0, "5 sequence gaps")
    # A stall longer than the driver's link timeout (0.2 s here).
    dev.ctl("stall", seconds=0.4)
    probe.spin_until(lambda: w.count("link_stalls") >= 1, 10.0, "the stall to be counted")
    assert driver.running()
    # Recovered: samples are answered again and the device applies the commands.
    applied = dev.ctl("status")["commands"]
    _loop_running(probe, w, 2.0)
    assert dev.ctl("status")["commands"] >= applied + 50
    probe.spin_until(lambda: w.levels[-1] == nc.OK, 10.0, "diagnostics OK again")
    assert w.diag["link_up"] == "True" and w.count("reconnects") == 0
    for key in ("round_trip_p50_ms", "sample_to_command_p99_ms"):
        assert 0 < float(w.diag[key]) < 1000, w.diag


def test_pty_disconnect_and_reconnect_is_recovered_without_a_restart(graph, probe, tmp_path):
    dev, driver, _ = start_rig(graph, tmp_path)
    w = Watch(probe)
    probe.spin_until(lambda: len(w.meas) > 100 and w.diag, 60.0, "the loop and diagnostics")
    n_levels = len(w.levels)
    dev.ctl("disconnect", seconds=1.5)
    probe.spin_until(lambda: nc.ERROR in w.levels[n_levels:], 10.0, "ERROR while unplugged")
    probe.spin_until(lambda: w.count("reconnects") >= 1 and w.diag["link_up"] == "True",
                     30.0, "the driver to reconnect")
    assert driver.running()
    n = len(w.state)
    probe.spin_until(lambda: len(w.state) > n + 50, 20.0, "servo/state after the reconnect")
    assert w.state[-1][0] > w.state[n - 1][0]
    # The ball may have rolled off while the plate was unattended: put it back.
    dev.ctl("place", position_m=[0.0, 0.0])
    n = len(w.meas)
    probe.spin_until(lambda: len(w.meas) > n + 50, 20.0, "measurements after the reconnect")


def test_stopped_controller_lets_the_device_watchdog_level_the_plate(graph, probe, tmp_path):
    dev, _, ctrl = start_rig(graph, tmp_path)
    dev.ctl("place", position_m=[0.04, -0.03], hold=True)  # off the path: it steers hard
    w = Watch(probe)
    probe.spin_until(lambda: len(w.meas) > 100, 60.0, "the loop")
    probe.spin_until(lambda: any(abs(s[1]) > 0.005 for s in w.state[-25:]), 20.0,
                     "the controller to steer the plate")
    assert graph.stop(ctrl) == 0
    graph.processes.remove(ctrl)
    n = len(w.state)
    probe.spin_until(lambda: len(w.state) > n and w.state[-1][1:] == (0.0, 0.0), 20.0,
                     "servo/state to report the level plate")
    probe.spin_until(lambda: w.diag.get("watchdog") == "True", 10.0, "watchdog in diagnostics")
    assert dev.ctl("status")["watchdog_trips"] >= 1


def test_bad_commands_are_rejected_counted_and_never_sent(graph, probe, tmp_path):
    dev, _, _ = start_rig(graph, tmp_path, controller=False)
    w = Watch(probe)
    pub = probe.node.create_publisher(JointState, nc.SERVO_COMMAND, nc.CONTROL_QOS)
    probe.spin_until(lambda: w.diag and pub.get_subscription_count() > 0, 60.0, "the driver")
    bad = [JointState(name=list(nc.SERVO_JOINTS), position=[math.nan, 0.0]),
           JointState(name=list(nc.SERVO_JOINTS), position=[math.inf, 0.0]),
           JointState(position=[0.1])]
    for m in bad:
        pub.publish(m)
    probe.spin_until(lambda: w.count("commands_rejected") >= 3, 10.0, "3 rejected commands")
    assert dev.ctl("status")["commands"] == 0 and w.count("commands_sent") == 0
    pub.publish(JointState(name=list(nc.SERVO_JOINTS), position=[0.05, -0.05]))
    probe.spin_until(lambda: w.count("commands_sent") == 1, 10.0, "a good command sent")
    assert dev.ctl("status")["commands"] == 1


def _run_driver(link: Path, *extra: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    exe = INSTALL / "ballplate_driver" / "lib" / "ballplate_driver" / "driver"
    return subprocess.run([str(exe), "--ros-args", "-p", f"port:={link}", *extra],
                          capture_output=True, text=True, timeout=timeout)


def test_a_second_driver_on_the_same_port_exits_nonzero_naming_the_port(graph, probe,
                                                                        tmp_path):
    dev, driver, _ = start_rig(graph, tmp_path, controller=False)
    w = Watch(probe)
    probe.spin_until(lambda: bool(w.diag), 60.0, "the first driver")
    r = _run_driver(dev.link)
    assert r.returncode != 0 and "busy" in r.stderr and str(dev.link) in r.stderr, r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    assert driver.running()


def test_missing_port_wrong_version_and_bad_parameters_are_clear_errors(graph, tmp_path):
    r = _run_driver(tmp_path / "nothing-here")
    assert r.returncode == 1 and str(tmp_path / "nothing-here") in r.stderr, r.stderr
    dev = Device(graph, tmp_path, protocol_version=2)
    r = _run_driver(dev.link, "-p", "hello_timeout_s:=2.0")
    assert r.returncode == 1 and "protocol version 2" in r.stderr, r.stderr
    r = _run_driver(dev.link, "-p", "servo.direction:=[1, 3]")
    assert r.returncode == 2 and "direction" in r.stderr and len(r.stderr.splitlines()) == 1
    for out in (r.stdout, r.stderr):
        assert "Traceback" not in out


def test_calibrate_auto_recovers_a_known_affine_map(graph, tmp_path):
    true = AffineCalibration.from_axes((2600.0, 3500.0), (500.0, 530.0))
    dev = Device(graph, tmp_path, counts_per_m=[2600.0, 3500.0], counts_offset=[500.0, 530.0])
    out = tmp_path / "calibration.yaml"
    exe = INSTALL / "ballplate_driver" / "lib" / "ballplate_driver" / "calibrate"
    r = subprocess.run([str(exe), "--port", str(dev.link), "--auto", "--control",
                        str(dev.control), "--points", "6", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "residual RMS" in r.stdout
    # The hand let go in the centre: held at the last point, the next graph's
    # controller would fight it and saturate.
    status = dev.ctl("status")
    assert status["held_m"] is None and status["contact"]
    assert np.hypot(*status["ball_m"]) < 1e-3, status["ball_m"]
    assert "ball is released at the centre" in r.stdout
    fitted = read_parameters_file(out)
    grid = np.stack(np.meshgrid(np.linspace(-0.14, 0.14, 15), np.linspace(-0.1, 0.1, 11)),
                    -1).reshape(-1, 2)
    xc, yc = true.to_counts(grid[:, 0], grid[:, 1])
    fx, fy = fitted.to_position(xc, yc)
    err = np.hypot(fx - grid[:, 0], fy - grid[:, 1])
    assert np.sqrt(np.mean(err**2)) < 0.5e-3


def test_measurements_stop_while_the_screen_reports_no_contact(graph, probe, tmp_path):
    dev, driver, _ = start_rig(graph, tmp_path, controller=False)
    w = Watch(probe)
    dev.ctl("place", position_m=[0.02, 0.01], hold=True)
    probe.spin_until(lambda: len(w.meas) > 10, 60.0, "measurements while the ball is held")
    assert w.meas[-1][1:] == pytest.approx((0.02, 0.01), abs=3e-3)
    dev.ctl("place", position_m=[0.2, 0.0])  # beyond the plate edge: it falls off
    probe.spin_until(lambda: dev.ctl("status")["contact"] is False, 10.0, "the ball to fall")
    n_state = len(w.state)
    probe.spin_until(lambda: len(w.state) > n_state + 25, 20.0, "servo/state to go on")
    # Whatever was in flight when it fell has arrived by now; from here on, nothing.
    n_meas, n_state = len(w.meas), len(w.state)
    probe.spin_until(lambda: len(w.state) > n_state + 50, 20.0, "servo/state to go on")
    assert len(w.meas) == n_meas
    probe.spin_until(lambda: w.diag.get("contact") == "False", 10.0, "no contact reported")
    # The pip wheels have no tf2_msgs: the driver says so once, as the plant does.
    assert driver.output().count(NO_TF) == 1, driver.output()


def test_level_measures_the_plate_tilt_and_its_trims_level_the_plate(graph, probe, tmp_path):
    """`level` on a rig built 1.5° and −1° off level, then again with its trims."""
    dev = Device(graph, tmp_path, level_error_deg=[1.5, -1.0])
    driver = graph.start("ballplate_driver", "driver", params={"port": str(dev.link)})
    graph.start("ballplate_control", "reference", params={"trajectory": "setpoint"})
    graph.start("ballplate_control", "controller", params=controller_gains())
    w = Watch(probe)
    put_the_ball_down(probe, dev, w)

    def level(out: Path) -> tuple[float, float]:
        lv = graph.start("ballplate_driver", "level",
                         arguments=["--out", str(out), "--timeout", "120"])
        assert lv.proc.wait(timeout=150) == 0, lv.output()
        assert "Traceback" not in lv.output()
        assert "servo.trim_us" in lv.output()
        doc = yaml.safe_load(out.read_text())
        return tuple(doc["/**/driver"]["ros__parameters"]["servo.trim_us"])

    first = level(tmp_path / "level.yaml")
    # 1.5° of plate through a 0.2 linkage is ≈ 7.5° of servo, ≈ 80 µs at 637 µs/rad.
    assert 50 < abs(first[0]) < 120 and 30 < abs(first[1]) < 85, first
    assert graph.stop(driver) == 0
    graph.start("ballplate_driver", "driver", params={"port": str(dev.link)},
                extra=["--params-file", str(tmp_path / "level.yaml")])
    put_the_ball_down(probe, dev, w)
    # Levelled: what the controller still holds the ball with is a small remainder.
    second = level(tmp_path / "level2.yaml")
    for axis in (0, 1):
        assert abs(second[axis] - first[axis]) < 0.15 * abs(first[axis]), (first, second)


def test_level_without_a_driver_says_so_and_writes_nothing(graph, tmp_path):
    out = tmp_path / "level.yaml"
    lv = graph.start("ballplate_driver", "level", arguments=["--out", str(out), "--timeout", "2"])
    assert lv.proc.wait(timeout=60) == 1
    assert "no driver" in lv.output() and "Traceback" not in lv.output(), lv.output()
    assert "did not answer within 2 s" in lv.output()  # --timeout bounds the wait too
    bad = graph.start("ballplate_driver", "level", arguments=["--timeout", "-1"])
    assert bad.proc.wait(timeout=60) == 2
    assert "--timeout must be > 0" in bad.output() and "Traceback" not in bad.output()
    assert not out.exists()
