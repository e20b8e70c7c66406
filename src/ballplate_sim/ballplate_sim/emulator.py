"""``emulator``: a virtual Arduino bridge on a pseudo-terminal, backed by the simulated rig.

It speaks docs/protocol.md exactly as the firmware does (hello on open, samples at
the configured period, X read before Y, angle and slew limits, a command watchdog
that levels the plate, status every second), over a real pty, so the ``driver``
node runs against it unchanged: ``driver`` + ``emulator`` replace ``plant``.  Behind
the protocol is :class:`ballplate_sim.rig.SimulatedRig` (plant + touch screen, raw
counts), integrated in real time between events.

``Firmware`` is the device logic, driven by explicit times (no I/O); ``main`` runs it
on a pty and prints the slave path.  A control socket (``--control PATH``, one JSON
object per line) places the ball and injects faults: garbage bytes, dropped frames,
CRC errors, stalls, and unplugging the pty (``disconnect``), for tests and the
calibration tool.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
import os
import select
import signal
import socket
import sys
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ballplate_common import protocol as p
from ballplate_common import realtime
from ballplate_common.params import node_sections, values_from_file
from ballplate_sim import rig_params
from ballplate_sim.plant import PlantParams
from ballplate_sim.rig import SimulatedRig
from ballplate_sim.touchscreen import TouchScreenParams
from ballplate_sim.uncertainty import Dropouts, RigVariant, sample_xi

FIRMWARE_VERSION = (1, 0)
STATUS_PERIOD_S = 1.0
#: A turn that finds its oldest event this late (s) found the emulator itself behind the
#: wall clock: what was due goes out in a burst, and the rig ran on the pulses in force
#: meanwhile, however fast the host answers. A rig's Arduino is never behind its own
#: clock, so these are the test rig's stalls, not the host's (docs/interfaces.md).
BEHIND_S = 0.005
CONTROL_HELP = """control socket (--control PATH): one JSON object per line, one reply each
  {"op": "place", "position_m": [x, y], "hold": true}  put the ball there (and keep it)
  {"op": "garbage", "bytes": n}      send n random bytes to the host now
  {"op": "drop", "frames": n}        the next n frames vanish (sequence gaps)
  {"op": "corrupt", "frames": n}     the next n frames carry a wrong CRC
  {"op": "stall", "seconds": s}      send nothing for s seconds
  {"op": "disconnect", "seconds": s} unplug: close the pty, plug a new one in after s
  {"op": "status"}                   counters, pulses, ball position, contact, where
                                     a hand holds the ball (held_m, null: nowhere),
                                     and the emulator's own stalls (behind)"""
DEFAULT_CONFIG = p.Config(20_000, 4, 0, 200, 1000, 1000, 2000, 2000, 1500, 1500, 8000)


@dataclass
class Faults:
    drop_frames: int = 0       # the next n outgoing frames vanish (the host sees a seq gap)
    corrupt_frames: int = 0    # the next n outgoing frames carry a wrong CRC
    stall_until_s: float = 0.0  # nothing leaves the device until then


class Firmware:
    """The bridge firmware (docs/protocol.md, "Device behaviour") over a simulated rig."""

    def __init__(self, rig: SimulatedRig, pulse_us_per_rad: float, center_us: float = 1500.0,
                 now_s: float = 0.0, version: int = p.PROTOCOL_VERSION,
                 command_delay_samples: int = 0,
                 dropout: Callable[[], bool] | None = None) -> None:
        # A rig file's or a hidden rig of Ξ's extra transport delay (a command takes
        # effect that many sample periods after it came) and contact dropouts
        # (``dropout()`` True: this sample's screen reads no contact).
        self.command_delay_samples = command_delay_samples
        self.dropout = dropout
        self._pending: list[tuple[float, int, int]] = []  # (when, pulse x, pulse y)
        self.rig = rig
        self.pulse_us_per_rad = pulse_us_per_rad
        self.center_us = center_us
        self.version = version
        self.faults = Faults()
        self._sim_s = now_s  # the instant up to which the rig has been integrated
        self.held: tuple[float, float] | None = None  # a hand holds the ball here
        self.pulses = (round(center_us), round(center_us))
        self.behind_s: list[float] = []  # how late each turn that found it behind was
        self.samples_sent = 0
        self.boot(now_s)

    # ------------------------------------------------------------------ life cycle
    def boot(self, now_s: float) -> bytes:
        """Reset (power-up or DTR): defaults, level servos, seq 0, then the hello."""
        self._advance_to(now_s)
        self._pending.clear()  # commands still in transit die with the old session
        self.boot_s = now_s
        self.config = DEFAULT_CONFIG
        self.config_seq = 0
        self.configured = False
        self.deframer = p.Deframer()
        self.seq = 0
        self.command_seq = 0
        self.commands = self.rejected = self.trips = self.tx_dropped = self.unknown_dir = 0
        self.last_command_s: float | None = None
        self.watchdog = True  # no command yet: the plate is held level
        self.pulses = (self.config.level_pulse_x_us, self.config.level_pulse_y_us)
        self._last_y_s = now_s
        self._next_status_s = now_s + STATUS_PERIOD_S
        self._x_read = None
        self._schedule_next_sample()
        return b"\x00" + self._frame(self._status(boot=True), now_s)

    def _schedule_next_sample(self) -> None:
        # From the last sample, so a new period applies from the next sample on.
        self._y_s = self._last_y_s + self.config.sample_period_us * 1e-6
        self._x_s = self._y_s - self.rig.read_offset_s

    @property
    def angles_rad(self) -> tuple[float, float]:
        """Arm angles the pulses in force ask for (the servo's own µs ↔ rad map)."""
        return tuple((u - self.center_us) / self.pulse_us_per_rad for u in self.pulses)

    def _advance_to(self, now_s: float) -> None:
        if now_s > self._sim_s:
            self.rig.hold(self.angles_rad, now_s - self._sim_s)
            self._sim_s = now_s
            if self.held is not None:
                self.rig.plant.reset(self.held, (0.0, 0.0), self.angles_rad)

    def place_ball(self, position_m: tuple[float, float], now_s: float,
                   hold: bool = False) -> None:
        """A hand puts the ball at rest at ``position_m``, and keeps it there if ``hold``
        (the servos sag a little under the ball's weight, so a free ball rolls)."""
        self._advance_to(now_s)
        self.rig.plant.reset(position_m, (0.0, 0.0), self.angles_rad)
        self.held = tuple(position_m) if hold else None

    # ----------------------------------------------------------------- host input
    def receive(self, data: bytes, now_s: float) -> bytes:
        out = b""
        for frame in self.deframer.feed(data):
            m = frame.message
            if isinstance(m, p.ServoCommand):
                self._advance_to(now_s)
                if self.command_delay_samples:
                    delay_s = self.command_delay_samples * self.config.sample_period_us * 1e-6
                    self._pending.append((now_s + delay_s, m.pulse_x_us, m.pulse_y_us))
                else:
                    self._apply(m.pulse_x_us, m.pulse_y_us)
                self.command_seq = frame.seq
                self.commands += 1
                self.last_command_s = now_s
                self.watchdog = False
            elif isinstance(m, p.Config):
                if m.problems():
                    self.rejected += 1
                else:
                    self.config, self.config_seq, self.configured = m, frame.seq, True
                    if self._x_read is None:
                        self._schedule_next_sample()
                out += self._frame(self._status(), now_s)
            else:
                self.unknown_dir += 1  # a device-to-host frame sent to the device
        return out

    def arrive(self, data: bytes, now_s: float) -> bytes:
        """The host's bytes, read at ``now_s`` however late this process woke: what
        was due by then first, then the bytes; what to send, in order. A device keeps
        its own clock, so a sample whose time came before a command arrived reports
        the pulses before it (taken after it, it would report the command in force
        at an instant it was not, and the rig's position of the later instant)."""
        return self.due(now_s) + self.receive(data, now_s)

    def _limit(self, target: tuple[int, int]) -> tuple[int, int]:
        c = self.config
        step = c.slew_us_per_s * c.sample_period_us * 1e-6
        bounds = ((c.pulse_min_x_us, c.pulse_max_x_us), (c.pulse_min_y_us, c.pulse_max_y_us))
        out = []
        for axis in (0, 1):
            lo, hi = bounds[axis]
            want = min(max(target[axis], lo), hi)
            prev = self.pulses[axis]
            out.append(round(min(max(want, prev - step), prev + step)))
        return out[0], out[1]

    def _apply(self, x_us: int, y_us: int) -> None:
        self.pulses = self._limit((x_us, y_us))

    # ---------------------------------------------------------------------- time
    def next_event_s(self) -> float:
        candidates = [self._x_s if self._x_read is None else self._y_s, self._next_status_s]
        if self._pending:
            candidates.append(self._pending[0][0])
        if not self.watchdog and self.last_command_s is not None:
            candidates.append(self.last_command_s + self.config.watchdog_timeout_ms * 1e-3)
        return min(candidates)

    def due(self, now_s: float, count_behind: bool = True) -> bytes:
        """Everything whose time has come by ``now_s``, in order; the bytes to send.
        ``count_behind``: whether a host listens, so that a late turn is a stall."""
        out = b""
        late_s = now_s - self.next_event_s()
        if count_behind and late_s > BEHIND_S:
            self.behind_s.append(late_s)
        while True:
            t = self.next_event_s()
            if t > now_s:
                return out
            self._advance_to(t)
            timeout_s = self.config.watchdog_timeout_ms * 1e-3
            if self._pending and t == self._pending[0][0]:
                _, x_us, y_us = self._pending.pop(0)
                if not self.watchdog:  # a late command does not undo the watchdog's level
                    self._apply(x_us, y_us)
            elif (not self.watchdog and self.last_command_s is not None
                    and t >= self.last_command_s + timeout_s):
                self.watchdog = True
                self.trips += 1
            elif t == self._next_status_s:
                self._next_status_s += STATUS_PERIOD_S
                out += self._frame(self._status(), t)
            elif self._x_read is None:
                self._x_read = self.rig.read_x()
            else:
                out += self._sample(t)

    def _sample(self, t: float) -> bytes:
        if self.watchdog:  # slew towards level, one period's step at a time
            self._apply(self.config.level_pulse_x_us, self.config.level_pulse_y_us)
        s = self.rig.read_y(self._x_read)
        self._x_read = None
        xc, yc, zc = s.counts
        if self.dropout is not None and self.dropout():
            zc = 0  # the ball bounced off the screen's surface: no pressure
        # Pressure is reported as two reads with z = 1023 − (z2 − z1).
        z1 = zc // 2
        z2 = z1 + 1023 - zc
        t_us = round((t - self.boot_s) * 1e6) % (1 << 32)
        frame = self._frame(p.Sample(t_us, xc, yc, z1, z2, *self.pulses, self.command_seq), t)
        self._last_y_s = t
        self._schedule_next_sample()
        self.samples_sent += 1
        return frame

    def behind(self) -> dict:
        """The emulator's own stalls (``BEHIND_S``): how many, their sum and the longest."""
        return {"n": len(self.behind_s), "total_s": float(sum(self.behind_s)),
                "max_ms": 1e3 * max(self.behind_s, default=0.0), "samples": self.samples_sent}

    def behind_summary(self) -> str:
        b = self.behind()
        return (f"emulator: fell behind the wall clock {b['n']} times, {b['total_s']:.2f} s "
                f"in all (longest {b['max_ms']:.0f} ms), in {b['samples']} samples")

    def _status(self, boot: bool = False) -> p.Status:
        flags = ((p.FLAG_BOOT if boot else 0) | (p.FLAG_WATCHDOG if self.watchdog else 0)
                 | (p.FLAG_CONFIGURED if self.configured else 0))
        st = self.deframer.stats
        wrap = 0xFFFF
        return p.Status(
            *FIRMWARE_VERSION, flags, 0, round((self._sim_s - self.boot_s) * 1e3) % (1 << 32),
            self.config.sample_period_us, self.config_seq, st.crc_errors & wrap,
            (st.framing + st.overruns) & wrap,
            (st.unknown_types + st.bad_lengths + st.version_mismatches + self.unknown_dir) & wrap,
            self.rejected & wrap, self.trips & wrap, self.commands & wrap, self.tx_dropped & wrap,
        )

    def _frame(self, message: p.Message, now_s: float) -> bytes:
        seq = self.seq
        self.seq = (self.seq + 1) % p.SEQ_MODULO
        f = self.faults
        if now_s < f.stall_until_s:
            self.tx_dropped += 1
            return b""
        if f.drop_frames > 0:
            f.drop_frames -= 1
            return b""
        if f.corrupt_frames > 0:
            f.corrupt_frames -= 1
            body = bytearray(p.frame_body(message, seq, self.version))
            body[-1] ^= 0xA5
            return p.cobs_encode(bytes(body)) + b"\x00"
        return p.encode(message, seq, self.version)


# --------------------------------------------------------------------- the pty


class Pty:
    """The device end of a pseudo-terminal; ``link`` (a symlink) names the host end."""

    def __init__(self, link: str | None) -> None:
        self.link = link
        self.master, slave = os.openpty()
        self.path = os.ttyname(slave)
        tty.setraw(slave)  # bytes pass untouched: no echo, no CR/LF translation
        os.close(slave)
        os.set_blocking(self.master, False)
        if link:
            tmp = f"{link}.tmp{os.getpid()}"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(self.path, tmp)
            os.replace(tmp, link)  # atomic: the host never sees a missing link

    def host_has_it_open(self) -> bool:
        # The master reports POLLHUP while no process has the slave open.
        poller = select.poll()
        poller.register(self.master, select.POLLIN)
        return not any(ev & select.POLLHUP for _, ev in poller.poll(0))

    def close(self) -> None:
        os.close(self.master)


def _write(pty: Pty, data: bytes, fw: Firmware) -> None:
    if not data:
        return
    try:
        written = os.write(pty.master, data)
    except (BlockingIOError, OSError):
        written = 0  # the UART buffer is full (or the host went away)
    if written < len(data):  # a frame cut short is lost as surely as one not sent
        fw.tx_dropped += 1


class Control:
    """JSON-lines control socket: place the ball, inject faults, read counters."""

    def __init__(self, path: str) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        self.path = path
        self.server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.server.bind(path)
        self.server.listen(4)
        self.clients: dict[socket.socket, bytes] = {}

    def sockets(self) -> list[socket.socket]:
        return [self.server, *self.clients]

    def handle(self, ready, on_request) -> None:
        for s in ready:
            if s is self.server:
                conn, _ = self.server.accept()
                self.clients[conn] = b""
                continue
            if s not in self.clients:
                continue
            try:
                data = s.recv(4096)
            except OSError:
                data = b""
            if not data:
                del self.clients[s]
                s.close()
                continue
            buf = self.clients[s] + data
            *lines, self.clients[s] = buf.split(b"\n")
            for line in lines:
                try:
                    reply = on_request(json.loads(line))
                except (ValueError, KeyError, TypeError) as exc:
                    reply = {"ok": False, "error": str(exc)}
                s.sendall(json.dumps(reply).encode() + b"\n")

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.server.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)


# ``-p name:=value`` after ``--ros-args`` sets the option of the same name, so launch
# files, the demo runner and the test harness start the emulator like any node.
def _ros_overrides(ros_args: list[str]) -> list[str]:
    out = []
    for flag, arg in itertools.pairwise(ros_args):
        if flag == "-p" and ":=" in arg:
            name, value = arg.split(":=", 1)
            parsed = yaml.safe_load(value)
            values = parsed if isinstance(parsed, list) else [parsed]
            out += [f"--{name.replace('_', '-')}", *(str(v) for v in values)]
    return out


def _parse(argv: list[str] | None) -> argparse.Namespace:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv = argv[:i] + _ros_overrides(argv[i + 1:])
    ap = argparse.ArgumentParser(prog="emulator", description=__doc__.split("\n\n")[0],
                                 epilog=CONTROL_HELP,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--link", help="keep a symlink to the current pty here (stable port name "
                    "across disconnect/reconnect)")
    ap.add_argument("--control", help="path of the JSON-lines control socket")
    ap.add_argument("--seed", type=int, default=1, help="touch-screen noise seed")
    ap.add_argument("--initial-position", type=float, nargs=2, default=(0.0, 0.0),
                    metavar=("X_M", "Y_M"))
    ap.add_argument("--counts-per-m", type=float, nargs=2, metavar=("GX", "GY"),
                    help="screen gain (counts/m); default: the screen model's")
    ap.add_argument("--counts-offset", type=float, nargs=2, metavar=("OX", "OY"),
                    help="screen counts at the plate centre; default: the screen model's")
    ap.add_argument("--noise-std-m", type=float, help="screen position noise (m)")
    ap.add_argument("--level-error-deg", type=float, nargs=2, default=(0.0, 0.0),
                    metavar=("X_DEG", "Y_DEG"),
                    help="plate tilt with both servos at their level pulse (°), as built")
    ap.add_argument("--rig-params", default=None, metavar="FILE",
                    help="behind the protocol, the rig of a parameters file: its /**/plant "
                         "section as the plant node reads it (config/rig.yaml of "
                         "`identify`), and its identification's dead time and dropout rate")
    ap.add_argument("--hidden-rig-seed", type=int, default=None, metavar="N",
                    help="behind the protocol, a plant of Ξ drawn with this seed (its "
                         "plant, screen, level error, friction, extra delay and dropouts), "
                         "not revealed: for identification tests")
    ap.add_argument("--protocol-version", type=int, default=p.PROTOCOL_VERSION,
                    help="protocol version to speak (a wrong one tests the host's check)")
    return ap.parse_args(argv)


def stop_on_signals() -> dict[str, bool]:
    """A flag that SIGINT / SIGTERM set: the loop ends its turn and its ``finally``
    closes the pty, the socket and the link, instead of the process dying with them in
    place (a stale link or socket would be taken for a live device by the next run)."""
    stop = {"flag": False}

    def on_signal(_sig, _frame):
        stop["flag"] = True

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    return stop


def hidden_rig(seed: int) -> RigVariant:
    """The plant of Ξ that ``--hidden-rig-seed`` puts behind the protocol."""
    return sample_xi(seed, 1)[0]


def _screen_options(args: argparse.Namespace) -> dict:
    screen = {}
    if args.counts_per_m:
        screen["counts_per_m"] = tuple(args.counts_per_m)
    if args.counts_offset:
        screen["counts_offset"] = tuple(args.counts_offset)
    if args.noise_std_m is not None:
        screen["noise_std_m"] = args.noise_std_m
    return screen


def _firmware(args: argparse.Namespace) -> Firmware:
    """The firmware over the rig the options describe: the nominal rig with the screen
    and build options, a rig file's, or a hidden rig of Ξ; ValueError for options the
    models refuse."""
    screen = _screen_options(args)
    chosen = [flag for flag, given in (("--rig-params", args.rig_params is not None),
                                       ("--hidden-rig-seed", args.hidden_rig_seed is not None))
              if given]
    if len(chosen) > 1 or (chosen and (screen or any(args.level_error_deg))):
        raise ValueError(f"{' and '.join(chosen)} describe the whole rig: give no other "
                         "rig option (--counts-per-m, --counts-offset, --noise-std-m, "
                         "--level-error-deg) with it")
    delay, dropouts = 0, None
    if args.hidden_rig_seed is not None:
        hidden = hidden_rig(args.hidden_rig_seed)
        plant_params = hidden.plant
        rig = SimulatedRig(hidden.plant, hidden.screen, seed=args.seed,
                           level_error_rad=hidden.level_error_rad,
                           rolling_resistance=hidden.rolling_resistance)
        delay, dropouts = hidden.extra_delay_samples, Dropouts.of([hidden])
    elif args.rig_params is not None:
        plant_params, rig, delay, dropouts = _rig_file(args.rig_params, args.seed)
    else:
        plant_params = PlantParams()
        rig = SimulatedRig(plant_params, TouchScreenParams(**screen), seed=args.seed,
                           level_error_rad=tuple(math.radians(v) for v in args.level_error_deg))
    rig.reset(tuple(args.initial_position))
    dropout = None if dropouts is None else (lambda: bool(dropouts.withheld_rows()[0]))
    return Firmware(rig, plant_params.pulse_us_per_rad, now_s=time.monotonic(),
                    version=args.protocol_version, command_delay_samples=delay,
                    dropout=dropout)


def _rig_file(path: str, seed: int):
    """(plant parameters, rig, dead time in samples, dropouts) of a rig file."""
    try:
        values = values_from_file(rig_params.PHYSICAL_SPECS, path, "plant")
        fit = next(iter(node_sections(yaml.safe_load(Path(path).read_text()),
                                      "identification")), {})
        plant_params, rig = rig_params.rig_from_values(values, seed)
        delay = int(fit.get("dead_time_samples", 0))
        rate = float(fit.get("dropout_rate", 0.0))
        if not (0 <= delay <= 5 and 0.0 <= rate < 1.0):
            raise ValueError(f"dead time {delay} samples or dropout rate {rate:g} out of range")
    except (OSError, yaml.YAMLError, ValueError, TypeError, AttributeError) as exc:
        raise ValueError(f"--rig-params {path}: {exc}") from None
    # The screen's noise seed and the dropouts' must differ: one stream each.
    return plant_params, rig, delay, (Dropouts([rate], [seed + 2]) if rate > 0 else None)


class _EmulatorLoop:
    """The firmware on its pty, in real time: the pty (None while ``disconnect`` has it
    unplugged), whether the host has it open (opening it resets the board, like DTR),
    and the control socket. State shared by the loop and the control requests."""

    def __init__(self, fw: Firmware, link: str | None, control_path: str | None,
                 seed: int) -> None:
        self.fw = fw
        self.link = link
        self.pty: Pty | None = Pty(link)
        self.control = Control(control_path) if control_path else None
        self.host_open = False
        self.reconnect_at = 0.0
        self.rng = np.random.default_rng(seed + 1)

    def on_request(self, req: dict) -> dict:
        """One control request (CONTROL_HELP); the reply carries the device's state."""
        fw, now = self.fw, time.monotonic()
        op = req["op"]
        if op == "place":
            fw.place_ball(tuple(float(v) for v in req["position_m"]), now,
                          bool(req.get("hold", False)))
        elif op == "garbage":
            if self.pty is not None and self.host_open:
                _write(self.pty,
                       self.rng.integers(0, 256, int(req["bytes"]), dtype=np.uint8).tobytes(),
                       fw)
        elif op == "drop":
            fw.faults.drop_frames += int(req["frames"])
        elif op == "corrupt":
            fw.faults.corrupt_frames += int(req["frames"])
        elif op == "stall":
            fw.faults.stall_until_s = now + float(req["seconds"])
        elif op == "disconnect":
            if self.pty is not None:
                self.pty.close()
                self.pty, self.host_open = None, False
            self.reconnect_at = now + float(req["seconds"])
        elif op != "status":
            raise ValueError(f"unknown op {op!r}")
        plant = fw.rig.plant
        return {"ok": True, "commands": fw.commands, "watchdog_trips": fw.trips,
                "watchdog": fw.watchdog, "pulses_us": list(fw.pulses),
                "ball_m": list(plant.ball_position[0]), "contact": bool(plant.contact[0]),
                "held_m": list(fw.held) if fw.held is not None else None,
                "path": self.pty.path if self.pty else None, "behind": fw.behind()}

    def run(self, stop: dict[str, bool]) -> None:
        try:
            while not stop["flag"]:
                self._turn()
        finally:
            self.close()

    def _turn(self) -> None:
        """Plug and watch the port, send what is due, then sleep until the next event
        or input and take in the host's bytes and the control requests."""
        now = time.monotonic()
        self._watch_port(now)
        # Until the host opens the port nobody waits for the samples: the start-up
        # (and the time between sessions) is no stall. Opening it reboots the device.
        out = self.fw.due(now, count_behind=self.host_open)
        if self.host_open and self.pty is not None:
            _write(self.pty, out, self.fw)
        # Sleep until the next event; while nobody has the port open, look again
        # every 50 ms (the master would report POLLHUP at once: no busy loop).
        wait = max(0.0, self.fw.next_event_s() - time.monotonic())
        readers = [*(self.control.sockets() if self.control else [])]
        if self.host_open and self.pty is not None:
            readers.append(self.pty.master)
        else:
            wait = min(wait, 0.05)
        try:
            ready, _, _ = select.select(readers, [], [], wait)
        except InterruptedError:
            return
        if self.pty is not None and self.pty.master in ready:
            self._read_host()
        if self.control:
            self.control.handle([r for r in ready if r is not getattr(self.pty, "master", None)],
                                self.on_request)

    def _watch_port(self, now: float) -> None:
        if self.pty is None and now >= self.reconnect_at:
            self.pty = Pty(self.link)  # plugged back in: a new device node, the link follows
            print(f"emulator: device on {self.pty.path} again", flush=True)
        if self.pty is not None:
            is_open = self.pty.host_has_it_open()
            if is_open and not self.host_open:
                _write(self.pty, self.fw.boot(now), self.fw)  # opening the port resets the board
            self.host_open = is_open

    def _read_host(self) -> None:
        try:
            data = os.read(self.pty.master, 4096)
        except (BlockingIOError, InterruptedError):
            data = b""
        except OSError:  # EIO: the host closed its end
            data, self.host_open = b"", False
        if data:
            _write(self.pty, self.fw.arrive(data, time.monotonic()), self.fw)

    def close(self) -> None:
        if self.control:
            self.control.close()
        if self.pty is not None:
            self.pty.close()
        if self.link:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.link)


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    try:
        fw = _firmware(args)
    except ValueError as exc:
        print(f"emulator: {exc}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    if args.hidden_rig_seed is not None:
        print(f"emulator: a hidden rig of Ξ (seed {args.hidden_rig_seed}) behind the protocol",
              flush=True)
    loop = _EmulatorLoop(fw, args.link, args.control, args.seed)
    print(f"emulator: device on {loop.pty.path}" + (f" (link {args.link})" if args.link else ""),
          flush=True)
    # A rig's Arduino never waits for the PC's other work: nor does its stand-in, once
    # it serves a port (a run that fails before has nothing to be on time for).
    print(f"emulator: {realtime.as_a_device()}", flush=True)
    loop.run(stop)
    print(fw.behind_summary(), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
