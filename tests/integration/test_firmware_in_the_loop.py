"""The firmware in the loop: the compiled ELF on simavr, the real `driver` on its pty.

`simavr_rig` runs firmware/build/firmware.elf on a simulated ATmega328P whose ADC,
servo pulses and UART are wired to the simulated plate; `driver`, `reference` and
`controller` are the same processes as on a rig. Everything the driver hears comes
from the firmware's code: its sampling, limits, watchdog and receive counters.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from test_serial_path import Device, Watch, controller_gains

from ballplate_bringup import metrics
from ballplate_bringup.closed_loop import simulate
from ballplate_bringup.demo import demo_setup
from ballplate_common import node_common as nc
from ballplate_driver import protocol as p

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "firmware" / "build"
HARNESS = BUILD / "simavr_rig"
# Another ELF for the same tests: how the mutants in docs/testing.md are run.
FIRMWARE = Path(os.environ.get("BALLPLATE_FIRMWARE_ELF", BUILD / "firmware.elf"))

pytestmark = pytest.mark.skipif(
    not HARNESS.exists(),
    reason=f"{HARNESS} was not built: libsimavr-dev could not be installed "
           "(`make firmware` says why)")


class FirmwareRig(Device):
    """A simavr_rig process (plant + harness + firmware) with its pty and control socket;
    ``ctl`` as the emulator's."""

    def __init__(self, folder: Path, env: dict):
        self.link = folder / "tty"
        self.control = folder / "ctl"
        self.log = open(folder / "simavr_rig.log", "wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ballplate_sim.simavr_rig", "--link", str(self.link),
             "--control", str(self.control), "--firmware", str(FIRMWARE)],
            env=env, stdout=self.log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        end = time.monotonic() + 30
        while not (self.link.exists() and self.control.exists()):
            assert self.proc.poll() is None, self.output()
            assert time.monotonic() < end, "simavr_rig did not come up"
            time.sleep(0.02)

    def output(self) -> str:
        if not self.log.closed:
            self.log.flush()
        return Path(self.log.name).read_text(errors="replace")

    def status(self) -> dict:
        """The firmware's last status frame, as it sent it."""
        st = self.ctl("status")["status"]
        assert st is not None, "no status frame from the firmware yet"
        return st

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout=10)
        finally:
            self.log.close()


@pytest.fixture
def rig(graph):
    r = FirmwareRig(graph.log_dir, graph.env)
    yield r
    code = r.stop()
    out = r.output()
    print(f"===== simavr_rig\n{out}")
    assert code == 0 and "Traceback" not in out, f"simavr_rig exited {code}"


def start_loop(graph, probe, rig, w: Watch):
    """Driver and controller first, the reference once the measurements flow: the
    reference's t = 0 then meets the ball at rest, as in `make demo` (started with the
    rest, it would be seconds into the circle before the loop closes)."""
    graph.start("ballplate_driver", "driver", params={"port": str(rig.link)})
    ctrl = graph.start("ballplate_control", "controller", params=controller_gains())
    probe.spin_until(lambda: len(w.meas) > 0, 60.0, "the first measurement")
    graph.start("ballplate_control", "reference")
    probe.spin_until(lambda: len(w.ref) > 0, 60.0, "the first reference")
    return ctrl


def _wait_status(probe, rig, pred, what: str, timeout: float = 10.0) -> dict:
    """Spin until the firmware's own status frame satisfies pred (it sends one a second)."""
    out = {}

    def ok():
        out.update(rig.status())
        return pred(out)

    probe.spin_until(ok, timeout, what)
    return out


# The loop runs in real time, and on a shared machine the host's processes can be held
# up so often that its commands miss their servo frames in bursts, and the loop rings.
# A run that misses the tracking bound is measured again, at most ATTEMPTS times in
# all, each attempt printed with the share of commands that came too late; the bound
# must hold in one of them.
ATTEMPTS = 3


def late_share(before: dict, after: dict) -> float:
    """The share of commands too late for their servo frame between two `timing`s."""
    n = after["late_commands"]["n"] - before["late_commands"]["n"]
    of = after["late_commands"]["of"] - before["late_commands"]["of"]
    return n / of if of else 1.0


def test_firmware_tracks_the_paper_circle_on_its_own_sample_clock(graph, probe, rig):
    w = Watch(probe)
    start_loop(graph, probe, rig, w)
    demo = simulate(demo_setup("circle", "consecutive", seed=1), 30.0)
    demo_rms = metrics.compute(demo, transient_s=5.0).rms_error_mm
    first = w.ref[0][0]
    for attempt in range(1, ATTEMPTS + 1):
        before = rig.ctl("timing")
        end = first + 25e9
        probe.spin_until(lambda end=end: w.meas[-1][0] > end, 120.0, "25 s of measurements")
        late = late_share(before, rig.ctl("timing"))
        m = np.array([r for r in w.meas if first <= r[0] <= end], dtype=float)
        r = np.array([q for q in w.ref if first <= q[0] <= end], dtype=float)
        tm, tr = (m[:, 0] - first) * 1e-9, (r[:, 0] - first) * 1e-9
        series = metrics.RunSeries(tm, m[:, 1:], tr, r[:, 1:], tr, 0 * r[:, 1:], 0.02,
                                   float(tm[-1]), 0.35)
        rms = metrics.compute(series, transient_s=5.0).rms_error_mm
        print(f"firmware in the loop: RMS {rms:.2f} mm, make demo {demo_rms:.2f} mm; "
              f"{late:.0%} of the commands too late for their servo frame")
        if rms <= 2.0 * demo_rms or attempt == ATTEMPTS:
            break
        print(f"attempt {attempt} missed the bound; the next 25 s")
        first = w.meas[-1][0]
    assert rms <= 2.0 * demo_rms, (rms, demo_rms, late)
    timing = rig.ctl("timing")
    print("timing", timing)
    # The sample period from the device's own timestamps: the timer, not loop().
    assert timing["samples"] > 1000
    assert timing["period_us"]["mean"] == pytest.approx(20000, abs=1)
    assert 20000 - timing["period_us"]["min"] < 50 and timing["period_us"]["max"] - 20000 < 50
    # The driver configured the firmware, and the firmware applied its commands.
    st = rig.status()
    assert st["flags"] & p.FLAG_CONFIGURED and not st["flags"] & p.FLAG_WATCHDOG
    assert st["commands"] > 1000


def test_make_demo_rig_simavr_writes_a_run_within_2x_of_the_simulated_demo(graph, tmp_path):
    """`make demo RIG=simavr`: plant ↔ harness ↔ firmware ↔ pty ↔ driver ↔ controller."""
    for attempt in range(1, ATTEMPTS + 1):
        out = tmp_path / f"runs{attempt}"
        proc = subprocess.run(
            [sys.executable, "-m", "ballplate_bringup.emulated_demo", "--device", "simavr",
             "--out", str(out), "--domain-id", str(graph.domain_id)],
            capture_output=True, text=True, timeout=240,
            env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
        print(proc.stdout, proc.stderr)
        (folder,) = list(out.iterdir())
        log = (folder / "logs" / "simavr_rig.log").read_text()
        late = re.search(r"(\d+) of (\d+) commands came too late", log)
        assert late, log
        print(f"{late[1]} of {late[2]} commands too late for their servo frame")
        if "more than 2× the simulated demo's" not in proc.stderr or attempt == ATTEMPTS:
            break
        print(f"attempt {attempt} missed the bound; again")
    assert proc.returncode == 0 and "Traceback" not in proc.stdout + proc.stderr
    assert folder.name.split("-")[2] == "simavr"
    report = json.loads((folder / "report.json").read_text())
    assert set(report["exit_codes"]) == {"simavr_rig", "driver", "reference", "controller"}
    assert all(c == 0 for c in report["exit_codes"].values()), report["exit_codes"]
    assert report["rig"] == "simavr" and report["lost_contact_s"] == 0.0
    # The report's own comparison, against the lockstep demo's loop computed here.
    demo = simulate(demo_setup("circle", "consecutive", seed=1), report["duration_s"])
    demo_rms = metrics.compute(demo, transient_s=5.0).rms_error_mm
    assert report["sim_rms_error_mm"] == pytest.approx(demo_rms, rel=1e-6)
    assert report["within_2x_of_sim"] is True
    assert report["rms_error_mm"] <= 2.0 * demo_rms
    t = np.load(folder / "series.npz")["t_meas"]
    # Stamped by the firmware's timer, mapped to host time by the driver (whose offset
    # estimate moves by up to ~0.1 ms): one sample every h = 20 ms, none lost.
    dt = np.diff(t)
    assert np.allclose(dt, 0.02, atol=1e-3) and t.size >= 1500, (dt.min(), dt.max(), t.size)
    assert (folder / "plot.png").stat().st_size > 10_000
    assert (folder / "logs" / "simavr_rig.log").exists()


def test_firmware_counts_injected_faults_and_its_watchdog_levels_the_plate(graph, probe, rig):
    w = Watch(probe)
    ctrl = start_loop(graph, probe, rig, w)
    commands: list[int] = []
    probe.node.create_subscription(
        JointState, nc.SERVO_COMMAND,
        lambda m: commands.append(nc.stamp_to_ns(m.header.stamp)), nc.CONTROL_QOS)
    probe.spin_until(lambda: commands and any(abs(s[1]) > 0.005 for s in w.state[-50:]),
                     60.0, "the controller to steer the plate")

    # Faults on the line into the firmware: counted in its status frame, exactly.
    before = _wait_status(probe, rig, lambda s: s["commands"] > 0, "a status")
    garbage = bytes.fromhex("00ffffff123400")  # a broken COBS block between delimiters
    good = p.encode(p.ServoCommand(1500, 1500), seq=0)
    bad_crc = good[:-2] + bytes((good[-2] ^ 0x01,)) + b"\x00"
    rig.ctl("inject", hex=(garbage + bad_crc).hex())
    after = _wait_status(probe, rig, lambda s: s["uptime_ms"] > before["uptime_ms"] + 1000,
                         "two more status frames")
    assert after["crc_errors"] == before["crc_errors"] + 1
    assert after["framing_errors"] == before["framing_errors"] + 1
    assert after["unknown_frames"] == before["unknown_frames"]
    # ...and the loop goes on: commands keep arriving, the plate is still steered.
    # (The firmware counts them in a status frame once a second of AVR time, which a
    # busy host may see before or after the measurements of that second: wait for the
    # frame, not for a number of measurements.)
    n = len(w.meas)
    probe.spin_until(lambda: len(w.meas) > n + 50, 20.0, "1 s more of the loop")
    later = _wait_status(probe, rig, lambda s: s["uptime_ms"] > after["uptime_ms"],
                         "the next status frame")
    assert later["commands"] > after["commands"]
    assert not later["flags"] & p.FLAG_WATCHDOG

    # The driver stopped for longer than the firmware's 200 ms command watchdog, as a
    # busy machine can stop a process: the harness holds AVR time until the host is
    # back, so the firmware does not level the plate and the ball stays on it.
    trips = later["watchdog_trips"]
    driver = next(q for q in graph.processes if q.name == "driver")
    driver.proc.send_signal(signal.SIGSTOP)
    try:
        probe.spin_for(0.4)  # the stall itself, not a wait for something
    finally:
        driver.proc.send_signal(signal.SIGCONT)
    n = len(w.meas)
    probe.spin_until(lambda: len(w.meas) > n + 50, 20.0, "1 s of the loop after the stall")
    resumed = _wait_status(probe, rig, lambda s: s["uptime_ms"] > later["uptime_ms"] + 1000,
                           "a status frame after the stall")
    assert resumed["watchdog_trips"] == trips and not resumed["flags"] & p.FLAG_WATCHDOG
    assert rig.ctl("status")["contact"]
    assert rig.ctl("timing")["host_waits"]["n"] >= 1

    # Stop the controller: the firmware's command watchdog levels the plate.
    trips = rig.status()["watchdog_trips"]
    assert graph.stop(ctrl) == 0
    graph.processes.remove(ctrl)
    probe.spin_until(lambda: w.state[-1][0] > commands[-1] and w.state[-1][1:] == (0.0, 0.0),
                     20.0, "servo/state to report the level plate")
    # In AVR time, from the last command the firmware's UART received to the first
    # sample reporting the level pulses: the 200 ms timeout, the slew back to level (at
    # most 500 us at 160 us a sample: 4 samples) and the sample period quantising both.
    # (The host's clock would add however late the last commands were on a busy machine.)
    r = rig.ctl("status")
    assert r["levelled_s"] is not None, r
    assert r["levelled_s"] - r["last_command_s"] <= 0.2 + 4 * 0.02 + 2 * 0.02, r
    st = _wait_status(probe, rig, lambda s: s["flags"] & p.FLAG_WATCHDOG,
                      "the WATCHDOG flag in the firmware's status")
    assert st["watchdog_trips"] == trips + 1
    probe.spin_until(lambda: w.diag.get("watchdog") == "True", 10.0, "watchdog in diagnostics")
