"""``simavr_rig``: the real firmware, on a simulated ATmega328P, balancing the simulated plate.

``python -m ballplate_sim.simavr_rig --link /tmp/tty --control /tmp/ctl``

The compiled firmware (``firmware/build/firmware.elf``) runs in the C harness
``firmware/build/simavr_rig`` on libsimavr: its UART is on a pty (``--link``), the
device the ``driver`` node opens; its ADC reads the voltages of the 4-wire touch
screen; its Timer1 pulses drive the servos. This process is the plant behind it:
:class:`ballplate_sim.rig.SimulatedRig` (plant + screen model), integrated to the
AVR's own clock. So ``driver`` + ``simavr_rig`` replace ``plant``, like the Python
``emulator``, but every byte, pulse and ADC read comes from the firmware.

Harness ↔ plant: the harness is this process's child, on a pair of pipes (its
stdin/stdout); the messages are listed at the top of ``firmware/sim/simavr_rig.c``
and in docs/firmware.md. The harness asks for a screen reading at each drive change
of the screen and reports each servo pulse as it ends; the plant integrates to
that AVR instant with the pulse widths last measured (a servo holds the last pulse
it saw), so plant time and AVR time are one clock, paced to the wall clock by the
harness. A host that stalls for more than 100 ms makes the harness hold AVR time
until it is back (docs/firmware.md, "A stalled host"); the waits are counted here.

The control socket (``--control``, JSON lines) reads the firmware's own status
frames as it sent them (its receive counters, watchdog), the timing the harness saw
(sample periods from the device timestamps, UART time per frame), and injects bytes
on the UART's input line (garbage, a frame with a bad CRC): ``status``, ``timing``,
``inject`` (``hex``), ``garbage`` (``bytes``), ``place`` (``position_m``).
"""

from __future__ import annotations

import argparse
import os
import select
import struct
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ballplate_common import protocol as p
from ballplate_common import realtime
from ballplate_sim.emulator import Control, stop_on_signals
from ballplate_sim.plant import PlantParams
from ballplate_sim.rig import SimulatedRig
from ballplate_sim.touchscreen import TouchScreenParams

# A source checkout (colcon --symlink-install resolves to it): firmware/build beside src/.
FIRMWARE_BUILD = Path(__file__).resolve().parents[3] / "firmware" / "build"
LEVEL_PULSE_US = 1500.0
BAUD = 115200
BYTE_S = 10 / BAUD  # start, 8 data, stop

# A command that reaches the UART later than this after its sample's Y read misses
# the servo frame that starts 17 ms after it (docs/firmware.md, "Servo frame phase"),
# less the ~0.2 ms the firmware takes to decode and apply it: it drives the next one.
LATE_COMMAND_S = 0.0168

_HEAD = struct.Struct("<cQ")
_PULSE = struct.Struct("<BI")
_COUNTS = struct.Struct("<cHHH")
_WAIT = struct.Struct("<IB")
_SIZES = {b"P": _HEAD.size + _PULSE.size, b"S": _HEAD.size, b"T": _HEAD.size + 1,
          b"R": _HEAD.size + 1, b"B": _HEAD.size, b"W": _HEAD.size + _WAIT.size}


class FirmwarePlant:
    """The plant side of the harness: messages in, screen readings out."""

    def __init__(self, rig: SimulatedRig, pulse_us_per_rad: float) -> None:
        self.rig = rig
        self.pulse_us_per_rad = pulse_us_per_rad
        self.t_ns = 0
        self.pulses_us = [LEVEL_PULSE_US, LEVEL_PULSE_US]
        self.boots = 0
        self.held: tuple[float, float] | None = None
        # A hand keeps the ball here until the servos first move: the plate's
        # level pulses do not hold a free ball still (the servos sag under it), and
        # the host opens the port only seconds after this process starts.
        self.hold_until_driven: bool | None = None
        self.deframer = p.Deframer()
        self.rx_deframer = p.Deframer()  # what the host sent, as the UART received it
        self.boot_ns = 0
        self.command_lag_s: list[float] = []  # last Y read → servo command received
        # Watchdog, in AVR time: the last servo command the UART received, and the
        # first sample after it that reports the level pulses of the host's config.
        self.last_command_ns: int | None = None
        self.levelled_ns: int | None = None
        self.level_pulses_us = (int(LEVEL_PULSE_US), int(LEVEL_PULSE_US))
        self.status: p.Status | None = None
        self.samples = 0
        self.sample_t_us: list[int] = []     # device timestamps, in order
        self.frame_s: dict[str, list[float]] = {}  # UART time per frame, by type
        self._frame_start_ns: int | None = None
        # The harness's waits for a stalled host (wall time, s), and how often it gave
        # up on a silent one ("Waiting for a stalled host" in firmware/sim/simavr_rig.c).
        self.host_waits_s: list[float] = []
        self.host_silences = 0
        self._buf = b""

    def angles_rad(self) -> tuple[float, float]:
        return tuple((u - LEVEL_PULSE_US) / self.pulse_us_per_rad for u in self.pulses_us)

    def advance(self, t_ns: int) -> None:
        if t_ns > self.t_ns:
            self.rig.hold(self.angles_rad(), (t_ns - self.t_ns) * 1e-9)
            self.t_ns = t_ns
            if self.held is not None:
                self.rig.plant.reset(self.held, (0.0, 0.0), self.angles_rad())

    def feed(self, data: bytes) -> bytes:
        """Handle the harness's messages; returns the replies to send it."""
        self._buf += data
        out = b""
        buf = self._buf
        i = 0
        while i < len(buf):
            kind = buf[i:i + 1]
            size = _SIZES.get(kind)
            if size is None:
                raise RuntimeError(f"simavr_rig: unknown message {kind!r} from the harness")
            if len(buf) - i < size:
                break
            _, t_ns = _HEAD.unpack_from(buf, i)
            self.advance(t_ns)
            if kind == b"P":
                axis, width_ns = _PULSE.unpack_from(buf, i + _HEAD.size)
                self.pulses_us[axis] = width_ns * 1e-3
                if self.hold_until_driven and abs(self.pulses_us[axis] - LEVEL_PULSE_US) > 1.0:
                    self.held = self.hold_until_driven = None  # the hand lets go
            elif kind == b"S":
                out += _COUNTS.pack(b"V", *self.screen_counts())
            elif kind == b"T":
                self._on_tx(buf[i + _HEAD.size], t_ns)
            elif kind == b"R":
                self._on_rx(buf[i + _HEAD.size], t_ns)
            elif kind == b"W":
                wait_us, gone = _WAIT.unpack_from(buf, i + _HEAD.size)
                if gone:
                    self.host_silences += 1
                else:
                    self.host_waits_s.append(wait_us * 1e-6)
            else:
                self.boots += 1  # the host opened the port: the AVR was reset
                self.boot_ns = t_ns
                self.command_lag_s.clear()
                self.deframer.discard_partial()
                self.rx_deframer.discard_partial()  # the harness empties its input line too
                self._frame_start_ns = None
                self.sample_t_us.clear()  # the device clock starts again
            i += size
        self._buf = buf[i:]
        return out

    def screen_counts(self) -> tuple[int, int, int]:
        plant = self.rig.plant
        x, y = plant.ball_position[0]
        counts = self.rig.screen.read(float(x), float(y), bool(plant.contact[0]),
                                      float(plant.normal_force_n[0]))
        return tuple(int(c) for c in counts)

    def _on_tx(self, byte: int, t_ns: int) -> None:
        if byte and self._frame_start_ns is None:
            self._frame_start_ns = t_ns
        frames = self.deframer.feed(bytes((byte,)))
        if byte == 0:
            start, self._frame_start_ns = self._frame_start_ns, None
            for f in frames:
                kind = type(f.message).__name__
                # First byte written to the UART until the delimiter has left it.
                self.frame_s.setdefault(kind, []).append((t_ns - start) * 1e-9 + BYTE_S)
                if isinstance(f.message, p.Status):
                    self.status = f.message
                elif isinstance(f.message, p.Sample):
                    m = f.message
                    self.samples += 1
                    self.sample_t_us.append(m.t_us)
                    # The first sample since the last command that reports level pulses.
                    if (self.levelled_ns is None and self.last_command_ns is not None
                            and (m.pulse_x_us, m.pulse_y_us) == self.level_pulses_us):
                        self.levelled_ns = t_ns

    def _on_rx(self, byte: int, t_ns: int) -> None:
        for f in self.rx_deframer.feed(bytes((byte,))):
            m = f.message
            if isinstance(m, p.ServoCommand):
                self.last_command_ns, self.levelled_ns = t_ns, None
                if self.sample_t_us:
                    y_ns = self.boot_ns + self.sample_t_us[-1] * 1000
                    self.command_lag_s.append((t_ns - y_ns) * 1e-9)
            elif isinstance(m, p.Config):
                self.level_pulses_us = (m.level_pulse_x_us, m.level_pulse_y_us)

    def timing(self) -> dict:
        t = np.unwrap(np.array(self.sample_t_us, dtype=float), period=2.0**32)
        periods = np.diff(t)
        out: dict = {"samples": len(t)}
        if len(periods):
            out["period_us"] = {"mean": float(periods.mean()), "std": float(periods.std()),
                                "min": float(periods.min()), "max": float(periods.max())}
        if self.command_lag_s:
            lag = np.array(self.command_lag_s) * 1e3
            out["command_lag_ms"] = {"p50": float(np.median(lag)),
                                     "p90": float(np.percentile(lag, 90)),
                                     "max": float(lag.max())}
        out["frame_ms"] = {k: {"n": len(v), "mean": 1e3 * float(np.mean(v)),
                               "max": 1e3 * float(np.max(v))} for k, v in self.frame_s.items()}
        out["late_commands"] = {"n": sum(lag > LATE_COMMAND_S for lag in self.command_lag_s),
                                "of": len(self.command_lag_s)}
        out["host_waits"] = {"n": len(self.host_waits_s),
                             "total_s": float(sum(self.host_waits_s)),
                             "max_ms": 1e3 * max(self.host_waits_s, default=0.0),
                             "silences": self.host_silences}
        return out

    def waits_summary(self) -> str:
        t = self.timing()
        w, late = t["host_waits"], t["late_commands"]
        return (f"simavr_rig: the AVR waited for a stalled host {w['n']} times, "
                f"{w['total_s']:.2f} s in all (longest {w['max_ms']:.0f} ms), in "
                f"{self.samples} samples; the host fell silent {w['silences']} times; "
                f"{late['n']} of {late['of']} commands came too late for their servo frame")


def _s(t_ns: int | None) -> float | None:
    return None if t_ns is None else t_ns * 1e-9


def _parse(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="simavr_rig", description=__doc__.split("\n\n")[0])
    ap.add_argument("--link", required=True, help="symlink to the device's pty (the port)")
    ap.add_argument("--control", help="path of the JSON-lines control socket")
    ap.add_argument("--firmware", type=Path, default=FIRMWARE_BUILD / "firmware.elf")
    ap.add_argument("--harness", type=Path, default=FIRMWARE_BUILD / "simavr_rig")
    ap.add_argument("--seed", type=int, default=1, help="touch-screen noise seed")
    ap.add_argument("--initial-position", type=float, nargs=2, default=(0.0, 0.0),
                    metavar=("X_M", "Y_M"))
    ap.add_argument("--no-hold-until-driven", dest="hold_until_driven", action="store_false",
                    help="let the ball roll from the start instead of holding it at its "
                    "initial position until the servos first move")
    return ap.parse_args(argv)


def _start_harness(args: argparse.Namespace) -> subprocess.Popen:
    # The simulated device is hardware on a real rig: it must not queue behind the
    # host's processes for the CPU, or its replies to the harness (a few per
    # sample) stall AVR time. The harness inherits this process's priority.
    print(f"simavr_rig: {realtime.as_a_device()}", file=sys.stderr, flush=True)
    return subprocess.Popen([str(args.harness), str(args.firmware), args.link],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)


class _HarnessLoop:
    """This process's side of the harness pipes and the control socket: harness
    messages go to ``plant`` and its replies back; control requests read the plant and
    inject bytes on the UART's input line."""

    def __init__(self, plant: FirmwarePlant, harness: subprocess.Popen,
                 control_path: str | None, seed: int) -> None:
        self.plant = plant
        self.harness = harness
        self.control = Control(control_path) if control_path else None
        self.rng = np.random.default_rng(seed + 1)
        self.to_harness = harness.stdin.fileno()
        self.from_harness = harness.stdout.fileno()

    def inject(self, data: bytes) -> None:
        """Bytes on the UART's input line, as if the host sent them (255 per message)."""
        for k in range(0, len(data), 255):
            chunk = data[k:k + 255]
            os.write(self.to_harness, b"I" + bytes((len(chunk),)) + chunk)

    def on_request(self, req: dict) -> dict:
        """One control request (see the module docstring); the reply carries the state."""
        plant, rig_plant = self.plant, self.plant.rig.plant
        op = req["op"]
        if op == "inject":
            self.inject(bytes.fromhex(req["hex"]))
        elif op == "garbage":
            self.inject(self.rng.integers(0, 256, int(req["bytes"]), dtype=np.uint8).tobytes())
        elif op == "place":
            pos = tuple(float(v) for v in req["position_m"])
            rig_plant.reset(pos, (0.0, 0.0), plant.angles_rad())
            plant.held = pos if req.get("hold") else None
        elif op == "timing":
            return {"ok": True, **plant.timing()}
        elif op != "status":
            raise ValueError(f"unknown op {op!r}")
        return {"ok": True, "boots": plant.boots, "samples": plant.samples,
                "status": asdict(plant.status) if plant.status else None,
                "pulses_us": plant.pulses_us, "ball_m": list(rig_plant.ball_position[0]),
                "contact": bool(rig_plant.contact[0]), "avr_time_s": plant.t_ns * 1e-9,
                "last_command_s": _s(plant.last_command_ns), "levelled_s": _s(plant.levelled_ns)}

    def run(self, stop: dict[str, bool]) -> int:
        """Serve the harness until a signal (0) or until it exits (its code, or 1)."""
        code = 0
        try:
            while not stop["flag"]:
                readers = [self.from_harness, *(self.control.sockets() if self.control else [])]
                try:
                    ready, _, _ = select.select(readers, [], [], 0.5)
                except InterruptedError:
                    continue
                if self.from_harness in ready:
                    data = os.read(self.from_harness, 65536)
                    if not data:
                        code = self.harness.wait()
                        print(f"simavr_rig: the harness exited with {code}", file=sys.stderr)
                        code = code or 1
                        break
                    reply = self.plant.feed(data)
                    if reply:
                        os.write(self.to_harness, reply)
                if self.control:
                    self.control.handle([r for r in ready if r is not self.from_harness],
                                        self.on_request)
        finally:
            self.close()
        return code

    def close(self) -> None:
        print(self.plant.waits_summary(), file=sys.stderr)
        if self.control:
            self.control.close()
        if self.harness.poll() is None:
            self.harness.terminate()
            try:
                self.harness.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.harness.kill()
                self.harness.wait()


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    for path in (args.firmware, args.harness):
        if not path.exists():
            print(f"simavr_rig: {path} is missing; run `make firmware`", file=sys.stderr)
            return 2
    plant_params = PlantParams()
    rig = SimulatedRig(plant_params, TouchScreenParams(), seed=args.seed)
    rig.reset(tuple(args.initial_position))
    plant = FirmwarePlant(rig, plant_params.pulse_us_per_rad)
    if args.hold_until_driven:
        plant.held, plant.hold_until_driven = tuple(args.initial_position), True
    stop = stop_on_signals()
    harness = _start_harness(args)
    return _HarnessLoop(plant, harness, args.control, args.seed).run(stop)


if __name__ == "__main__":
    raise SystemExit(main())
