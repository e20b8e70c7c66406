"""The serial link and the calibration tool against a device played on a real pty.

The test is the device: it writes frames on the master side of a pseudo-terminal and
reads what the link sends there, as the emulator does at the process level
(tests/integration/test_serial_path.py).  Anything a thread or the kernel does is
waited for with a deadline, never a fixed sleep.
"""

from __future__ import annotations

import builtins
import fcntl
import os
import select
import struct
import termios
import threading
import time
import tty
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from ballplate_common import protocol as p
from ballplate_common.calibration import AffineCalibration, read_parameters_file
from ballplate_driver import calibrate
from ballplate_driver import link as link_module
from ballplate_driver.link import LinkError, SerialLink, open_port

BAUD = 115200
DEADLINE_S = 10.0  # generous: on a loaded machine only a broken link takes this long


def wait_for(predicate, what: str, timeout_s: float = DEADLINE_S) -> None:
    end = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.002)  # polling interval, not a wait for something to happen


def hello(firmware: tuple[int, int] = (3, 7)) -> p.Status:
    return p.Status(firmware[0], firmware[1], p.FLAG_BOOT, 0, 0, 20_000, 0, 0, 0, 0, 0, 0, 0, 0)


def sample(t_s: float = 0.0, x: int = 512, y: int = 512, pressure: int = 400) -> p.Sample:
    """A screen sample; ``pressure`` in counts as calibrate computes it from z1, z2."""
    z1, z2 = 0, 1023 - pressure
    assert p.pressure_counts(z1, z2) == pressure
    return p.Sample(round(t_s * 1e6), x, y, z1, z2, 1500, 1500, 0)


class Device:
    """The device end of a pty.  The test keeps a slave descriptor open (without a lock)
    so the master never reads EIO while the link has its port closed."""

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        self.path = os.ttyname(self._slave)
        tty.setraw(self._slave)  # bytes pass untouched: no echo, no CR/LF translation
        os.set_blocking(self.master, False)
        self.heard = bytearray()  # every byte the link sent
        self.deframer = p.Deframer()
        self.received: list[p.Frame] = []

    def write(self, data: bytes) -> None:
        end = time.monotonic() + DEADLINE_S
        while data:
            left_s = max(0.0, end - time.monotonic())
            _, writable, _ = select.select([], [self.master], [], left_s)
            assert writable, "the pty buffer stayed full"
            data = data[os.write(self.master, data):]

    def send(self, message: p.Message, seq: int, version: int = p.PROTOCOL_VERSION) -> None:
        self.write(p.encode(message, seq, version))

    def send_or_drop(self, message: p.Message, seq: int) -> None:
        """As the firmware's UART: a frame that does not fit while nobody reads is lost."""
        try:
            os.write(self.master, p.encode(message, seq))
        except BlockingIOError:
            pass

    def hear(self, n_bytes: int = 0, n_frames: int = 0) -> None:
        """Read what the link sends until ``n_bytes`` bytes and ``n_frames`` frames came."""
        end = time.monotonic() + DEADLINE_S
        while len(self.heard) < n_bytes or len(self.received) < n_frames:
            left_s = end - time.monotonic()
            assert left_s > 0, f"the link sent {bytes(self.heard)!r}"
            if select.select([self.master], [], [], left_s)[0]:
                data = os.read(self.master, 4096)
                self.heard += data
                self.received += self.deframer.feed(data)

    def queued_for_the_host(self) -> int:
        """Bytes that reached the port's input queue and nobody has read yet."""
        raw = fcntl.ioctl(self._slave, termios.FIONREAD, struct.pack("i", 0))
        return struct.unpack("i", raw)[0]

    def unplug(self) -> None:
        if self.master >= 0:
            os.close(self.master)
            os.close(self._slave)
            self.master = self._slave = -1


@pytest.fixture
def make_device():
    made: list[Device] = []

    def make() -> Device:
        made.append(Device())
        return made[-1]

    yield make
    for device in made:
        device.unplug()


@pytest.fixture
def make_link(make_device):
    """Links are closed before their devices are unplugged (fixture teardown order)."""
    made: list[SerialLink] = []

    def make(port, **kw) -> SerialLink:
        made.append(SerialLink(str(port), BAUD, **kw))
        return made[-1]

    yield make
    for link in made:
        link.close()


# ------------------------------------------------------------------- open_port


def test_a_missing_port_is_a_link_error_naming_it(tmp_path):
    missing = tmp_path / "ttyACM7"
    with pytest.raises(LinkError) as caught:
        open_port(str(missing), BAUD)
    assert str(caught.value).startswith(f"cannot open serial port {missing}: ")
    assert "No such file" in str(caught.value)


def test_a_port_held_by_another_open_is_busy_until_it_is_released(make_device):
    device = make_device()
    first, _ = open_port(device.path, BAUD)
    with pytest.raises(LinkError) as caught:
        open_port(device.path, BAUD)
    assert str(caught.value) == (f"serial port {device.path} is busy: another process holds "
                                 "it (a second driver?)")
    first.close()
    second, _ = open_port(device.path, BAUD)
    second.close()


def test_a_pty_opens_without_the_low_latency_flag_and_passes_bytes(make_device, make_link):
    device = make_device()
    ser, low_latency = open_port(device.path, BAUD)
    try:
        assert low_latency is False and ser.is_open
        device.write(b"\x00\x11\r\n")
        wait_for(lambda: device.queued_for_the_host() == 4, "the bytes in the port")
        assert ser.read(4) == b"\x00\x11\r\n"  # raw: no translation, no echo
    finally:
        ser.close()
    link = make_link(device.path)
    link.open()
    assert link.up and link.low_latency is False
    device.hear(n_bytes=1)
    assert device.heard == b"\x00"  # a delimiter ends whatever half frame the device holds


# -------------------------------------------------------------- wait_for_hello


def test_wait_for_hello_returns_the_devices_status_as_soon_as_it_comes(make_device, make_link):
    device = make_device()
    link = make_link(device.path)
    link.open()
    device.send(sample(), 0)  # not a hello: skipped
    device.send(hello((3, 7)), 1)
    started = time.monotonic()
    assert link.wait_for_hello(DEADLINE_S) == hello((3, 7))
    assert time.monotonic() - started < DEADLINE_S  # a deadline, not a sleep


def test_a_silent_device_fails_wait_for_hello_at_its_deadline(make_device, make_link):
    device = make_device()
    link = make_link(device.path)
    link.open()
    started = time.monotonic()
    with pytest.raises(LinkError) as caught:
        link.wait_for_hello(0.3)
    assert time.monotonic() - started >= 0.3
    assert str(caught.value).startswith(f"no hello from the device on {device.path} within "
                                        "0.3 s (is the bridge firmware flashed")


def test_a_device_speaking_another_protocol_version_is_told_to_update(make_device, make_link):
    device = make_device()
    link = make_link(device.path)
    link.open()
    device.send(hello(), 0, version=2)
    with pytest.raises(LinkError) as caught:
        link.wait_for_hello(0.3)
    assert str(caught.value) == (f"device on {device.path} speaks protocol version 2; this "
                                 "driver speaks version 1: update the firmware")


def test_a_synchronous_read_on_an_unplugged_device_names_the_port(make_device, make_link):
    device = make_device()
    link = make_link(device.path)
    link.open()
    device.unplug()
    with pytest.raises(LinkError) as caught:
        link.read_frames()
    assert str(caught.value).startswith(f"serial port {device.path} failed: ")


# ------------------------------------------------------------ the reader thread


def test_started_link_delivers_frames_in_order_and_drops_garbage(make_device, make_link):
    device = make_device()
    link = make_link(device.path)
    link.open()
    queued_at_call: list[int] = []
    link.start(lambda: queued_at_call.append(len(link.frames)))
    before_ns = time.time_ns()
    device.write(p.encode(sample(x=1), 5) + b"\xde\xad\xbe\xef\x00" + p.encode(hello(), 6)
                 + p.encode(sample(x=3), 7))
    wait_for(lambda: queued_at_call and queued_at_call[-1] == 3, "on_frames with 3 frames")
    after_ns = time.time_ns()
    received_ns = [t for t, _ in link.frames]
    assert [f for _, f in link.frames] == [p.Frame(5, sample(x=1)), p.Frame(6, hello()),
                                           p.Frame(7, sample(x=3))]
    assert before_ns <= received_ns[0] and received_ns == sorted(received_ns)
    assert received_ns[-1] <= after_ns
    assert link.deframer.stats.framing == 1 and link.deframer.stats.dropped == 1
    assert all(n > 0 for n in queued_at_call)  # woken only with something to drain
    # The owner drains the queue; what it took is not delivered again.
    while link.frames:
        link.frames.popleft()
    device.send(sample(x=9), 8)
    wait_for(lambda: link.frames, "the next frame")
    assert [f for _, f in link.frames] == [p.Frame(8, sample(x=9))]


def test_start_begins_fresh_without_stale_bytes_or_a_half_frame(make_device, make_link):
    device = make_device()
    link = make_link(device.path)
    link.open()
    half = p.encode(sample(x=2), 2)[:10]
    device.write(p.encode(hello(), 1) + half)
    wait_for(lambda: device.queued_for_the_host() == len(p.encode(hello(), 1) + half),
             "the hello and the half frame in the port")
    assert link.wait_for_hello(DEADLINE_S) == hello()  # the half frame is read with it
    stale = p.encode(sample(x=3), 3)  # queued while the owner was still getting ready
    device.write(stale)
    wait_for(lambda: device.queued_for_the_host() == len(stale), "the stale sample in the port")
    link.start(lambda: None)
    device.send(sample(x=4), 4)
    wait_for(lambda: link.frames, "the first fresh frame")
    assert [f for _, f in link.frames] == [p.Frame(4, sample(x=4))]
    assert link.deframer.stats.dropped == 0


def test_a_silence_longer_than_stall_s_is_counted_when_data_returns(make_device, make_link):
    device = make_device()
    link = make_link(device.path, stall_s=0.05)
    link.open()
    link.start(lambda: None)
    opened_ns = time.time_ns()
    wait_for(lambda: time.time_ns() - opened_ns > 100e6, "silence since the start")
    device.send(sample(), 1)
    wait_for(lambda: len(link.frames) == 1, "the first frame")
    assert link.stalls == 0  # before the first data there was no link to stall
    wait_for(lambda: time.time_ns() - link.last_rx_ns > 100e6, "twice stall_s of silence")
    device.send(sample(), 2)
    wait_for(lambda: len(link.frames) == 2, "the frame after the silence")
    assert link.stalls == 1


def test_send_puts_a_decodable_frame_with_its_seq_on_the_wire(make_device, make_link):
    device = make_device()
    link = make_link(device.path)
    assert link.send(p.ServoCommand(1500, 1500), 1) is False  # not open yet
    link.open()
    link.start(lambda: None)
    assert link.send(p.ServoCommand(1400, 1620), 42) is True
    assert link.send(p.ServoCommand(1410, 1610), 43) is True
    device.hear(n_frames=2)
    assert device.received == [p.Frame(42, p.ServoCommand(1400, 1620)),
                               p.Frame(43, p.ServoCommand(1410, 1610))]
    assert device.deframer.stats.dropped == 0


# ------------------------------------------------------- unplug and reconnect


def test_an_unplugged_device_downs_the_link_and_a_new_one_brings_it_back(
        tmp_path, monkeypatch, make_device, make_link):
    port = tmp_path / "ttyBRIDGE"  # a stable name for whichever pty is plugged in
    first = make_device()
    port.symlink_to(first.path)
    failed_opens: list[float] = []
    real_open_port = link_module.open_port

    def recording_open_port(*args, **kw):
        try:
            return real_open_port(*args, **kw)
        except LinkError:
            failed_opens.append(time.monotonic())
            raise

    monkeypatch.setattr(link_module, "open_port", recording_open_port)
    threads_before = set(threading.enumerate())
    link = make_link(port, backoff_max_s=0.2)
    link.open()
    link.start(lambda: None)
    first.send(sample(x=1), 1)
    wait_for(lambda: link.frames, "a frame from the first device")
    last_rx_ns = link.last_rx_ns
    first.write(p.encode(sample(x=5), 2)[:10])  # unplugged halfway through a frame
    wait_for(lambda: link.last_rx_ns != last_rx_ns, "the reader to take the half frame")

    unplug(port, first, tmp_path / "nothing-plugged-in")
    wait_for(lambda: not link.up, "the link to go down")
    assert link.last_error
    assert link.send(p.ServoCommand(1500, 1500), 2) is False
    wait_for(lambda: len(failed_opens) >= 4, "four attempts to reopen")
    assert f"cannot open serial port {port}: " in link.last_error
    gaps_s = np.diff(failed_opens[:4])
    # Backoff doubling from 0.05 s up to 0.2 s (lower bounds: load only lengthens them).
    assert gaps_s[0] >= 0.09 and gaps_s[1] >= 0.18 and gaps_s[2] >= 0.18, gaps_s

    second = make_device()
    replug(port, second)
    wait_for(lambda: link.up, "the link to come back up")
    assert link.reconnects == 1
    second.hear(n_bytes=1)  # the delimiter the link sends on every open
    assert link.send(p.ServoCommand(1400, 1600), 3) is True
    second.hear(n_frames=1)
    assert second.received == [p.Frame(3, p.ServoCommand(1400, 1600))]
    second.send(sample(x=2), 9)
    wait_for(lambda: len(link.frames) == 2, "a frame from the second device")
    assert link.frames[-1][1] == p.Frame(9, sample(x=2))
    assert link.deframer.stats.dropped == 0  # the half frame was forgotten, not merged

    link.close()
    assert not link.up  # the diagnostics say down once the driver has let go
    wait_for(lambda: not (set(threading.enumerate()) - threads_before), "the reader to stop")
    released, _ = real_open_port(str(port), BAUD)  # close() released the port
    released.close()


def unplug(port: Path, device: Device, nowhere: Path) -> None:
    # The link is pointed away before the pty goes, so it never reopens a freed pty
    # number that another test's pty may take next.
    replug(port, None, nowhere)
    device.unplug()


def replug(port: Path, device: Device | None, nowhere: Path | None = None) -> None:
    tmp = port.with_name(port.name + ".new")
    tmp.symlink_to(device.path if device else nowhere)
    os.replace(tmp, port)  # atomic: the link never sees the name missing


# ------------------------------------------------------------ calibrate.collect


class SampleClock:
    """calibrate's clock, driven by the device: the time of the latest sample read."""

    def __init__(self, link: SerialLink) -> None:
        self.now_s = 0.0
        read_frames = link.read_frames

        def read_and_tick() -> list[p.Frame]:
            frames = read_frames()
            for f in frames:
                if isinstance(f.message, p.Sample):
                    self.now_s = max(self.now_s, f.message.t_us / 1e6)
            return frames

        link.read_frames = read_and_tick

    def monotonic(self) -> float:
        return self.now_s


@pytest.fixture
def background():
    pool = ThreadPoolExecutor(max_workers=1)
    yield pool
    pool.shutdown(wait=False)


@pytest.fixture
def on_sample_time(monkeypatch, make_device, make_link):
    """A device and an open link, with calibrate's clock the latest sample's t_us:
    collect's settle and timeout then follow the samples, not the machine's speed."""
    device = make_device()
    link = make_link(device.path)
    link.open()
    monkeypatch.setattr(calibrate, "time", SampleClock(link))
    return device, link


def test_collect_averages_contact_samples_after_the_settle_time(on_sample_time, background):
    device, link = on_sample_time
    result = background.submit(calibrate.collect, link, 3, settle_s=0.5, timeout_s=10.0)
    device.write(p.encode(sample(0.1, 900, 900), 1) + p.encode(sample(0.2, 900, 900), 2))
    # Read while still settling (the ball is still rolling): they must not count.
    wait_for(lambda: link.deframer.stats.frames == 2, "the settling samples to be read")
    threshold = calibrate.CONTACT_THRESHOLD_COUNTS
    device.write(b"".join(p.encode(m, seq) for seq, m in enumerate([
        sample(0.6, 4000, 4000, pressure=threshold - 1),  # too light: no contact
        hello(),
        sample(0.61, 10, 20, pressure=threshold),
        sample(0.62, 20, 40, pressure=400),
        sample(0.63, 30, 60, pressure=1023),
        sample(20.0, 4000, 4000, pressure=0),  # past the timeout: ends a collect that missed
    ], start=3)))
    assert result.result(timeout=DEADLINE_S) == pytest.approx([20.0, 40.0])


def test_collect_averages_exactly_the_samples_asked_for_when_one_read_brings_more(
        on_sample_time, background):
    device, link = on_sample_time
    frames = b"".join(p.encode(sample(0.6 + 0.01 * k, 10 * (k + 1), 20 * (k + 1)), k)
                      for k in range(5))
    device.write(frames)
    wait_for(lambda: device.queued_for_the_host() == len(frames), "all five in the port")
    result = background.submit(calibrate.collect, link, 3, settle_s=0.5, timeout_s=10.0)
    assert result.result(timeout=DEADLINE_S) == pytest.approx([20.0, 40.0])  # the first 3


def test_collect_gives_none_when_contact_is_too_rare_before_the_timeout(on_sample_time, background):
    device, link = on_sample_time
    result = background.submit(calibrate.collect, link, 3, settle_s=0.5, timeout_s=2.0)
    device.write(b"".join(p.encode(m, seq) for seq, m in enumerate([
        sample(0.6, 100, 100), sample(0.7, 100, 100),
        sample(1.5, 100, 100, pressure=0), sample(2.5, 100, 100, pressure=0)])))
    assert result.result(timeout=DEADLINE_S) is None


def test_collect_on_a_silent_device_gives_none_at_the_timeout(make_device, make_link):
    device = make_device()
    link = make_link(device.path)
    link.open()
    started = time.monotonic()
    assert calibrate.collect(link, 3, settle_s=0.0, timeout_s=0.3) is None
    assert time.monotonic() - started >= 0.3


# --------------------------------------------------------------- calibrate.main


@pytest.mark.parametrize("argv, message", [
    (["--points", "3"], "--points must be in 4..9"),
    (["--points", "10"], "--points must be in 4..9"),
    (["--auto"], "--auto needs --control (the emulator's control socket)"),
])
def test_calibrate_refuses_bad_arguments(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as caught:
        calibrate.main([*argv, "--port", str(tmp_path / "tty"),
                        "--out", str(tmp_path / "cal.yaml")])
    assert caught.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1] == f"calibrate: error: {message}"
    assert not (tmp_path / "cal.yaml").exists()


@pytest.mark.parametrize("points", ["4", "9"])
def test_calibrate_on_a_missing_port_says_so_and_writes_nothing(points, tmp_path, capsys):
    missing, out = tmp_path / "ttyACM7", tmp_path / "cal.yaml"
    assert calibrate.main(["--port", str(missing), "--points", points, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"calibrate: cannot open serial port {missing}: ")
    assert len(err.splitlines()) == 1 and not out.exists()


def test_calibrate_on_a_busy_port_says_so_and_writes_nothing(make_device, tmp_path, capsys):
    device = make_device()
    held, _ = open_port(device.path, BAUD)
    try:
        out = tmp_path / "cal.yaml"
        assert calibrate.main(["--port", device.path, "--out", str(out)]) == 1
    finally:
        held.close()
    assert capsys.readouterr().err == (f"calibrate: serial port {device.path} is busy: "
                                       "another process holds it (a second driver?)\n")
    assert not out.exists()


class Bridge:
    """A device that answers the link's opening delimiter with its hello, then streams
    samples of the ball at ``counts`` (no contact while None), as the firmware does."""

    def __init__(self, device: Device) -> None:
        self.device = device
        self.counts: tuple[int, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        self.device.hear(n_bytes=1)
        self.device.send(hello((3, 7)), 0)
        seq = 1
        while not self._stop.wait(0.002):  # the device's sample period
            x, y = self.counts or (512, 512)
            self.device.send_or_drop(
                sample(seq * 0.002, x, y, pressure=400 if self.counts else 0), seq)
            seq += 1

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=DEADLINE_S)


@pytest.fixture
def bridge(make_device):
    b = Bridge(make_device())
    yield b
    b.stop()


@pytest.mark.parametrize("interruption", [EOFError, KeyboardInterrupt])
def test_calibrate_interrupted_at_a_prompt_writes_nothing(interruption, bridge, tmp_path,
                                                          monkeypatch, capsys):
    def interrupted(prompt):
        raise interruption

    monkeypatch.setattr(builtins, "input", interrupted)
    out = tmp_path / "cal.yaml"
    assert calibrate.main(["--port", bridge.device.path, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out == f"calibrate: device on {bridge.device.path}, firmware 3.7\n"
    assert captured.err == "\ncalibrate: interrupted; nothing written\n"
    assert not out.exists()


def run_calibrate_by_hand(bridge: Bridge, counts_at, argv: list[str], monkeypatch,
                          measure=None):
    """``main`` with a user who puts the ball on each point the prompt names; ``measure``
    stands in for ``collect`` (by default the real one, once the ball is there)."""
    prompts: list[str] = []

    def put_the_ball(prompt: str) -> str:
        bridge.counts = counts_at(calibrate.POINTS_M[len(prompts)])
        prompts.append(prompt)
        return ""

    real_collect = calibrate.collect
    averaged: list[int] = []  # samples per point asked of collect

    def collect_after_the_move(link, samples, settle_s, timeout_s):
        averaged.append(samples)
        # Samples of the previous point still queued are meant to be read and ignored
        # within the settle time; a loaded machine could read them late, so the move is
        # waited for here and the settle time itself is collect's own test.
        end = time.monotonic() + DEADLINE_S
        while not any(isinstance(f.message, p.Sample)
                      and (f.message.x_counts, f.message.y_counts) == bridge.counts
                      for f in link.read_frames()):
            assert time.monotonic() < end, "the ball never reached the point"
        return real_collect(link, samples, settle_s, timeout_s)

    monkeypatch.setattr(builtins, "input", put_the_ball)
    monkeypatch.setattr(calibrate, "collect", measure or collect_after_the_move)
    return calibrate.main(["--port", bridge.device.path, *argv]), prompts, averaged


# Counts = offset + gain·metres with whole counts at every marked point: an exact fit.
SCREEN = AffineCalibration.from_axes((2600.0, 3600.0), (500.0, 530.0))


def screen_counts(point_m) -> tuple[int, int]:
    x, y = SCREEN.to_counts(*point_m)
    return round(float(x)), round(float(y))


def test_calibrate_by_hand_fits_the_screen_and_writes_the_parameters_file(
        bridge, tmp_path, monkeypatch, capsys):
    out = tmp_path / "config" / "calibration.yaml"
    code, prompts, averaged = run_calibrate_by_hand(
        bridge, screen_counts, ["--points", "4", "--samples", "3", "--out", str(out)],
        monkeypatch)
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert prompts == [
        "Put the ball on point 1/4 at (-100, -75) mm and press Enter ",
        "Put the ball on point 2/4 at (+100, -75) mm and press Enter ",
        "Put the ball on point 3/4 at (+100, +75) mm and press Enter ",
        "Put the ball on point 4/4 at (-100, +75) mm and press Enter ",
    ]
    lines = captured.out.splitlines()
    assert lines[:3] == [f"calibrate: device on {bridge.device.path}, firmware 3.7",
                         "  point 1/4 at (-100, -75) mm: counts (240.0, 260.0)",
                         "  point 2/4 at (+100, -75) mm: counts (760.0, 260.0)"]
    assert lines[5] == f"calibrate: residual RMS 0.000 mm over 4 points; wrote {out}"
    assert len(lines) == 10 and lines[6] == "  (-100, -75) mm: 0.000 mm"
    assert averaged == [3, 3, 3, 3]  # --samples is what each point averages
    assert "# port " + bridge.device.path + ", 3 samples per point" in out.read_text()
    fitted = np.array(read_parameters_file(out).matrix)
    assert fitted == pytest.approx(np.array(SCREEN.matrix), rel=1e-9, abs=1e-12)


def test_calibrate_on_points_that_do_not_span_the_plate_writes_nothing(
        bridge, tmp_path, monkeypatch, capsys):
    out = tmp_path / "cal.yaml"

    def along_a_line(point_m) -> tuple[int, int]:
        return 500 + round(1000 * point_m[0]), 500 + round(1000 * point_m[0])

    code, prompts, _ = run_calibrate_by_hand(
        bridge, along_a_line, ["--points", "5", "--out", str(out)], monkeypatch,
        measure=lambda *_, **__: np.array(bridge.counts, dtype=float))
    assert code == 2 and len(prompts) == 5
    assert capsys.readouterr().err == ("calibrate: the calibration points are collinear: "
                                       "place them around the plate\n")
    assert not out.exists()


def test_calibrate_stops_at_a_point_without_contact_and_writes_nothing(
        bridge, tmp_path, monkeypatch, capsys):
    out = tmp_path / "cal.yaml"
    measured: list[tuple[int, int]] = []

    def contact_lost_at_the_second_point(*_, **__):
        measured.append(bridge.counts)
        return None if len(measured) == 2 else np.array(bridge.counts, dtype=float)

    code, prompts, _ = run_calibrate_by_hand(bridge, screen_counts, ["--out", str(out)],
                                          monkeypatch, measure=contact_lost_at_the_second_point)
    assert code == 1 and len(prompts) == 2
    assert capsys.readouterr().err == ("calibrate: no contact at point 2/9 at (+100, -75) mm; "
                                       "is the ball on the screen?\n")
    assert not out.exists()
