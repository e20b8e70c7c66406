"""The firmware in the loop: the compiled ELF on simavr, the real `driver` on its pty.

`simavr_rig` runs firmware/build/firmware.elf on a simulated ATmega328P whose ADC,
servo pulses and UART are wired to the simulated plate; `driver`, `reference` and
`controller` are the same processes as on a rig. Everything the driver hears comes
from the firmware's code: its sampling, limits, watchdog and receive counters.
"""

from __future__ import annotations

import collections
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import serial
from sensor_msgs.msg import JointState
from test_serial_path import Device, Watch, controller_gains

from ballplate_bringup.demo import demo_setup
from ballplate_common import node_common as nc
from ballplate_common import protocol as p
from ballplate_studies import metrics
from ballplate_studies.closed_loop import simulate

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "firmware" / "build"
HARNESS = BUILD / "simavr_rig"
# Another ELF for the same tests: how the mutants in docs/testing.md are run.
FIRMWARE = Path(os.environ.get("BALLPLATE_FIRMWARE_ELF", BUILD / "firmware.elf"))
BAUD = 115200


# Each keeps the wall clock's pace, and simavr needs a core to itself to do it:
# make test runs these one at a time, after the other real-time tests (docs/testing.md).
pytestmark = [pytest.mark.realtime, pytest.mark.alone]


@pytest.fixture(autouse=True)
def _the_harness_is_built():
    """A missing harness fails these tests: a skipped test would prove nothing, and
    `make test` installs simavr (firmware/Makefile)."""
    if not HARNESS.exists():
        pytest.fail(f"{HARNESS} was not built: libsimavr-dev could not be installed "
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


def _running_rig(folder: Path, env: dict):
    r = FirmwareRig(folder, env)
    yield r
    code = r.stop()
    out = r.output()
    print(f"===== simavr_rig\n{out}")
    assert code == 0 and "Traceback" not in out, f"simavr_rig exited {code}"


@pytest.fixture
def rig(graph):
    yield from _running_rig(graph.log_dir, graph.env)


@pytest.fixture
def bare_rig(tmp_path):
    """The rig without a ROS graph: the test itself is the host on its pty."""
    yield from _running_rig(tmp_path, dict(os.environ, PYTHONUNBUFFERED="1"))


class HostPort:
    """The rig's pty opened with pyserial as the driver opens it, read with the
    project's codec. Each frame comes with how many frames this side had sent when its
    first byte arrived: a frame already on its way cannot answer a later one."""

    def __init__(self, link: Path):
        # Opening the port resets the AVR (the Uno's DTR); the 0x00 ends whatever the
        # device had half-received, as the driver's open does.
        self.ser = serial.Serial(str(link), BAUD, timeout=0.1, exclusive=True)
        self.deframer = p.Deframer()
        self.frames: collections.deque[tuple[int, p.Frame]] = collections.deque()
        self.writes = 0
        self._mid_frame = False  # the last byte read was not a delimiter
        self._frame_after = 0    # writes before the first byte of the frame being read
        self.ser.write(b"\x00")

    def close(self) -> None:
        self.ser.close()

    def send(self, message: p.Message, seq: int) -> None:
        self._read(block=False)  # whatever has begun to arrive began before this write
        self.ser.write(p.encode(message, seq))
        # And so did whatever arrived while this process wrote, or was held up on a busy
        # machine between that read and the write (samples 20 ms apart were both taken
        # for later ones once): the device cannot have had the command yet for them.
        self._read(block=False)
        self.writes += 1

    def next_frame(self, timeout_s: float = 5.0) -> tuple[int, p.Frame]:
        end = time.monotonic() + timeout_s
        while not self.frames:
            assert time.monotonic() < end, f"no frame from the firmware in {timeout_s} s"
            self._read(block=True)
        return self.frames.popleft()

    def _read(self, block: bool) -> None:
        waiting = self.ser.in_waiting
        if not waiting and not block:
            return
        data = self.ser.read(max(1, waiting))
        # Up to each delimiter, so that every frame is tagged from its own first byte.
        for piece in re.findall(rb"[^\x00]*\x00|[^\x00]+$", data):
            if not self._mid_frame:
                self._frame_after = self.writes
            self._mid_frame = piece[-1] != 0
            self.frames.extend((self._frame_after, f) for f in self.deframer.feed(piece))


def start_loop(graph, probe, rig, w: Watch):
    """Driver and controller first, the reference once the measurements flow: the
    reference's t = 0 then meets the ball at rest, as in `make demo` (started with the
    rest, it would be seconds into the circle before the loop closes)."""
    graph.as_the_rig_runs()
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


def test_firmware_samples_on_its_own_clock_and_applies_the_drivers_config(graph, probe, rig):
    """The loop closed through the firmware: its sample period from its own timestamps,
    the driver's config applied, its commands counted, and a held controller's late
    answers counted by both sides. (How well it tracks the circle is
    `test_make_demo_rig_simavr_writes_a_run_within_2x_of_the_simulated_demo`'s claim.)"""
    w = Watch(probe)
    ctrl = start_loop(graph, probe, rig, w)
    _driver_counts_the_answers_a_hold_makes_late(probe, rig, w, ctrl)
    probe.spin_until(lambda: len(w.meas) > 500, 60.0, "500 measurements")
    timing = rig.ctl("timing")
    print("timing", timing)
    # The sample period from the device's own timestamps: the timer, not loop().
    assert timing["samples"] > 500
    assert timing["period_us"]["mean"] == pytest.approx(20000, abs=1)
    assert 20000 - timing["period_us"]["min"] < 50 and timing["period_us"]["max"] - 20000 < 50
    # The driver configured the firmware, and the firmware applied its commands.
    st = rig.status()
    assert st["flags"] & p.FLAG_CONFIGURED and not st["flags"] & p.FLAG_WATCHDOG
    assert st["commands"] > 400


def _driver_counts_the_answers_a_hold_makes_late(probe, rig, w, ctrl) -> None:
    """The driver's late_commands (from the echo in each sample) and the harness's own
    count of commands that reached the UART too late for the servo frame after the
    latest sample, before and after the controller is held for 0.3 s (SIGSTOP).

    After the hold the controller answers the samples queued for it (up to its
    reader's depth, 10) at once; none of them reached the device before the sample
    after the one it answers, and the driver counts each late. The two counts are not
    compared sample for sample: they measure different things. The harness counts a
    command that arrives 17-20 ms after its sample (past the servo frame, before the
    next sample), which the echo cannot show; the driver counts an answer to an older
    sample that arrives in time for the latest one's frame. On a quiet machine both
    are rare; beside other work they part both ways (docs/interfaces.md)."""
    def both() -> tuple[int, int]:
        stamp = w.diag_stamp
        probe.spin_until(lambda: w.diag_stamp > stamp, 10.0, "fresh driver diagnostics")
        return w.count("late_commands"), rig.ctl("timing")["late_commands"]["n"]

    before = both()
    os.kill(ctrl.proc.pid, signal.SIGSTOP)
    time.sleep(0.3)  # the hold itself is the condition under test, not a wait
    os.kill(ctrl.proc.pid, signal.SIGCONT)
    n = len(w.meas)
    probe.spin_until(lambda: len(w.meas) > n + 50, 30.0, "the loop to run on")
    after = both()
    print("late commands before and after the hold (driver, firmware):", before, after)
    assert after[1] > before[1], (before, after)  # by the firmware's count too
    # 15 samples came during the hold; the controller's reader kept the last 10.
    assert after[0] - before[0] >= 8, (before, after)


def test_make_demo_rig_simavr_writes_a_run_within_2x_of_the_simulated_demo(graph, tmp_path):
    """`make demo RIG=simavr`: plant ↔ harness ↔ firmware ↔ pty ↔ driver ↔ controller."""
    out = tmp_path / "runs"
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
    assert proc.returncode == 0 and "Traceback" not in proc.stdout + proc.stderr
    assert folder.name.split("-")[2] == "simavr"
    report = json.loads((folder / "report.json").read_text())
    assert set(report["exit_codes"]) == {"simavr_rig", "driver", "reference", "controller",
                                         "record"}
    assert all(c == 0 for c in report["exit_codes"].values()), report["exit_codes"]
    assert report["rig"] == "simavr" and report["lost_contact_s"] == 0.0
    # The report's own comparison, against the lockstep demo's loop computed here.
    demo = simulate(demo_setup("circle", "consecutive", seed=1), report["duration_s"])
    demo_rms = metrics.compute(demo, transient_s=5.0).rms_error_mm
    assert report["sim_rms_error_mm"] == pytest.approx(demo_rms, rel=1e-6)
    assert report["device_timing"] in log.splitlines(), report["device_timing"]
    assert report["device_timing"].startswith("simavr_rig: the AVR waited for a stalled host")
    assert report["within_2x_of_sim"] is True, report["device_timing"]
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


# Commands in the echo test: a second of samples, each answered at once.
ECHO_COMMANDS = 50
# A command not echoed within this many samples (a second and more) is never echoed.
ECHO_GIVEN_UP_SAMPLES = 60


def _next_sample(port: HostPort) -> tuple[int, p.Sample]:
    """The next sample frame, with its tag (HostPort.next_frame); status frames skipped
    (one a second, right after a sample: never two frames between samples)."""
    for _ in range(3):
        after, frame = port.next_frame()
        if isinstance(frame.message, p.Sample):
            return after, frame.message
    raise AssertionError("three frames from the firmware without a sample")


def _await_hello(port: HostPort) -> None:
    # Bytes the pty held from before the reset come first; the firmware's 0x00 ends them.
    for _ in range(500):
        _, frame = port.next_frame()
        if isinstance(frame.message, p.Status) and frame.message.boot:
            return
    raise AssertionError("500 frames from the firmware and no hello")


def test_each_sample_echoes_the_last_command_by_the_next_sample(bare_rig):
    """The firmware's half of the driver's round-trip latency (protocol.md, "Host
    behaviour" 4): each sample carries the seq of the last servo command applied, from
    the next sample after the command on. This test is the host, on the pty itself."""
    port = HostPort(bare_rig.link)
    try:
        _await_hello(port)
        dropped = port.deframer.stats.dropped
        # Distinct and in no order, none 0 (the boot value): an echo cannot be right
        # by counting, nor by repeating the sample's own numbering.
        seqs = random.Random(1).sample(range(1, p.SEQ_MODULO), ECHO_COMMANDS)
        _next_sample(port)  # a command answers a sample at once, as the driver's do
        samples_to_echo = []
        previous = None
        for seq in seqs:
            port.send(p.ServoCommand(1500, 1500), seq)
            samples_to_echo.append(_samples_until_echo(port, seq, previous))
            previous = seq
        assert port.deframer.stats.dropped == dropped, port.deframer.stats
    finally:
        port.close()
    # The bound, in samples. The device applies a command at once and "the next sample
    # reports the pulses and the command's seq" (protocol.md, "Device behaviour" 3).
    # Answered at once, a command reaches the firmware with ~14 ms to spare: the sample
    # is on the wire ~4.5 ms after its Y read, the command takes ~1 ms back
    # (firmware.md, "Servo frame phase"), and it is decoded at once except within
    # 1 ms of a read ("Clock and schedule"), so it is echoed by the next sample. Only
    # a command that reached the UART after that next Y read (this process held up on
    # a busy machine) is echoed one sample later; the harness counts every command
    # that reached the UART later than 16.8 ms after the last Y read as late (timing's
    # late_commands), so there are at most as many echoes a sample late or later. The
    # harness takes the host's bytes within 1 ms of AVR time and the 12 bytes take
    # 1 ms, so a command is later still only when the harness itself was held up
    # between the pty and the AVR (a freeze of its process on a busy machine, seen
    # beside the load harness): it counts that command late too.
    late = bare_rig.ctl("timing")["late_commands"]
    print(f"samples from a command to its echo: {collections.Counter(samples_to_echo)}; "
          f"{late['n']} of {late['of']} commands too late for their servo frame")
    assert late["of"] == ECHO_COMMANDS
    later = [n for n in samples_to_echo if n >= 2]
    assert len(later) <= late["n"], (collections.Counter(samples_to_echo), late)


def _sample_after_statuses(port: HostPort) -> p.Sample:
    """The next sample, past any status frames: a config's reply and the periodic
    one; two configs that met between samples (a busy machine) bring two replies."""
    for _ in range(8):
        _, frame = port.next_frame()
        if isinstance(frame.message, p.Sample):
            return frame.message
        assert isinstance(frame.message, p.Status), frame
    raise AssertionError("eight status frames from the firmware without a sample")


# Configs in the phase test: each written at another phase of the sample period.
CONFIG_PHASES = 500


def test_a_config_at_any_phase_leaves_every_sample_on_the_device_clock(bare_rig):
    """A config frame and its status reply are the longest work a received frame
    brings (firmware.md, "Clock and schedule"); decoded near a read, they delay it and
    move its timestamp off the sample grid. Written at phases swept across the period,
    none may: every period from the device's own stamps stays within the circle test's
    ±50 µs. (The sleep places each write at its phase: it is the stimulus, not a wait
    for anything; on a busy machine the phases scatter, which covers them as well.)"""
    port = HostPort(bare_rig.link)
    config = p.Config(20_000, 4, 0, 200, 1000, 1000, 2000, 2000, 1500, 1500, 8000)
    try:
        _await_hello(port)
        for k in range(CONFIG_PHASES):
            _sample_after_statuses(port)
            time.sleep((k * 0.377) % 19.5 * 1e-3)
            port.send(config, k + 1)
        _sample_after_statuses(port)
    finally:
        port.close()
    timing = bare_rig.ctl("timing")
    period = timing["period_us"]
    assert timing["samples"] > CONFIG_PHASES, timing
    assert 20000 - period["min"] < 50 and period["max"] - 20000 < 50, period
    end = time.monotonic() + 5.0  # the last config's reply may trail the sample read
    while bare_rig.status()["config_seq"] != CONFIG_PHASES:
        assert time.monotonic() < end, bare_rig.status()
        time.sleep(0.02)


def _samples_until_echo(port: HostPort, seq: int, previous: int | None) -> int:
    """Samples begun after command seq was written, up to the one that echoes it
    (a sample begun before the write was on its way already: not counted); fails
    after ECHO_GIVEN_UP_SAMPLES without the echo."""
    counted = 0
    for _ in range(ECHO_GIVEN_UP_SAMPLES):
        after, s = _next_sample(port)
        counted += after == port.writes
        if s.command_seq == seq:
            assert counted >= 1, f"seq {seq} echoed by a sample sent before the command"
            return counted
        # Until then the sample reports the command in force before it.
        assert previous is None or s.command_seq == previous, (seq, previous, s)
    raise AssertionError(f"command seq {seq}: {ECHO_GIVEN_UP_SAMPLES} samples without "
                         "the echo")
