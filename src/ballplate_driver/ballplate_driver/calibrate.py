"""``calibrate``: fit the touch screen's counts → plate metres map from N ≥ 4 points.

    ros2 run ballplate_driver calibrate --port /dev/ttyACM0 [--out config/calibration.yaml]

For each marked point it asks you to put the ball there and press Enter, averages the
screen counts while the ball rests (the device levels the plate itself: no commands
are sent, so its watchdog holds it level), fits the affine map by least squares and
writes it as the driver's parameters file, reporting the residual RMS in mm.  Stop
the driver first: the port is opened exclusively.

``--auto --control SOCKET`` runs against the device emulator, which places the ball
itself through its control socket (for tests), and at the end, however it ends,
lets it go at rest in the centre, where the next graph expects it.
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time
from pathlib import Path

import numpy as np

from ballplate_common import protocol as p
from ballplate_common.calibration import fit_affine, write_parameters_file
from ballplate_driver.link import LinkError, SerialLink

# Corners first (they fix the map), then the centre and the edge midpoints (m).
POINTS_M = ((-0.1, -0.075), (0.1, -0.075), (0.1, 0.075), (-0.1, 0.075), (0.0, 0.0),
            (0.0, -0.075), (0.1, 0.0), (0.0, 0.075), (-0.1, 0.0))
CONTACT_THRESHOLD_COUNTS = 60


def collect(link: SerialLink, samples: int, settle_s: float, timeout_s: float):
    """Mean (x, y) counts of ``samples`` contact samples after ``settle_s``; None if the
    screen reports no contact within ``timeout_s``."""
    start = time.monotonic()
    got: list[tuple[int, int]] = []
    while len(got) < samples:
        if time.monotonic() - start > timeout_s:
            return None
        for frame in link.read_frames():
            m = frame.message
            if not isinstance(m, p.Sample) or time.monotonic() - start < settle_s:
                continue
            if p.pressure_counts(m.z1_counts, m.z2_counts) >= CONTACT_THRESHOLD_COUNTS:
                got.append((m.x_counts, m.y_counts))
                if len(got) == samples:  # one read may bring several: take as many as asked
                    break
    return np.mean(np.array(got, dtype=float), axis=0)


def place_via_emulator(control: str, position_m: tuple[float, float],
                       hold: bool = True) -> None:
    """The emulator's hand puts the ball at ``position_m``; ``hold``: and keeps it
    there while the screen is read (else it lets go: the ball at rest, free)."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.connect(control)
        request = {"op": "place", "position_m": list(position_m), "hold": hold}
        s.sendall(json.dumps(request).encode() + b"\n")
        reply = json.loads(s.makefile().readline())
    if not reply.get("ok"):
        raise LinkError(f"emulator refused to place the ball: {reply}")


def _release_ball(control: str) -> None:
    """After --auto, however it ended: the hand lets the ball go at rest in the centre,
    where a graph expects it (held at the last point, the next graph's controller
    would fight the hand)."""
    try:
        place_via_emulator(control, (0.0, 0.0), hold=False)
        print("calibrate: the emulator's ball is released at the centre")
    except (OSError, ValueError, LinkError) as exc:
        print(f"calibrate: could not release the emulator's ball ({exc}); release it "
              f"with {{\"op\": \"place\", \"position_m\": [0, 0]}} on {control}",
              file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="calibrate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--port", default="/dev/ttyACM0")
    ap.add_argument("--baud", type=int, default=115200)
    ap.add_argument("--points", type=int, default=len(POINTS_M),
                    help=f"how many of the marked points to use (4..{len(POINTS_M)})")
    ap.add_argument("--samples", type=int, default=25, help="samples averaged per point")
    ap.add_argument("--out", type=Path, default=Path("config/calibration.yaml"))
    ap.add_argument("--auto", action="store_true", help="the emulator places the ball")
    ap.add_argument("--control", help="the emulator's control socket (with --auto)")
    args = ap.parse_args(argv)
    if not 4 <= args.points <= len(POINTS_M):
        ap.error(f"--points must be in 4..{len(POINTS_M)}")
    if args.auto and not args.control:
        ap.error("--auto needs --control (the emulator's control socket)")
    link = SerialLink(args.port, args.baud)
    try:
        link.open()
        hello = link.wait_for_hello(3.0)
        print(f"calibrate: device on {args.port}, firmware "
              f"{hello.firmware_major}.{hello.firmware_minor}")
        counts, targets = [], []
        for i, target in enumerate(POINTS_M[:args.points]):
            label = f"point {i + 1}/{args.points} at ({target[0] * 1e3:+.0f}, " \
                    f"{target[1] * 1e3:+.0f}) mm"
            if args.auto:
                place_via_emulator(args.control, target)
            else:
                input(f"Put the ball on {label} and press Enter ")
            mean = collect(link, args.samples, settle_s=0.3, timeout_s=10.0)
            if mean is None:
                print(f"calibrate: no contact at {label}; is the ball on the screen?",
                      file=sys.stderr)
                return 1
            print(f"  {label}: counts ({mean[0]:.1f}, {mean[1]:.1f})")
            counts.append(mean)
            targets.append(target)
        fit = fit_affine(np.array(counts), np.array(targets))
    except LinkError as exc:
        print(f"calibrate: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        print(f"calibrate: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, EOFError):
        print("\ncalibrate: interrupted; nothing written", file=sys.stderr)
        return 0
    finally:
        link.close()
        if args.auto:
            _release_ball(args.control)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_parameters_file(args.out, fit, comment=f"port {args.port}, {args.samples} samples "
                          "per point")
    print(f"calibrate: residual RMS {fit.residual_rms_m * 1e3:.3f} mm over {len(counts)} "
          f"points; wrote {args.out}")
    for target, r in zip(targets, fit.residuals_m, strict=True):
        print(f"  ({target[0] * 1e3:+.0f}, {target[1] * 1e3:+.0f}) mm: {r * 1e3:.3f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
