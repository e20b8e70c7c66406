"""``level``: measure how far the rig's plate is off level and store it as servo trims.

    ros2 run ballplate_driver level [--out config/level.yaml] [--band-mm 1] [--timeout 120]

With the rig running (driver, controller with integral action — the shipped default
has it — and a setpoint reference, e.g. ``ros2 param set /reference trajectory
setpoint``), put the ball on the plate. Once it has stayed within ``--band-mm`` of the
setpoint for ``--settle`` seconds, ``level`` averages the servo commands for
``--average`` seconds: that mean angle is what levels the plate
(``ballplate_driver.leveling``). It reads the driver's servo map from the running
driver, writes the corrected ``servo.trim_us`` as a driver parameters file, and prints
the level error it found. ``servo.trim_us`` is read-only: restart the driver with
``--params-file`` of the written file. Progress is printed every second; Ctrl-C stops
without writing anything.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ballplate_common.validation import positive
from ballplate_driver.leveling import LevelFinder, trims_for_level
from ballplate_driver.servo_map import ServoMap

if TYPE_CHECKING:  # node_common imports rclpy, which main imports only when it runs
    from ballplate_common.node_common import StopRequest

SERVO_PARAMS = ("servo.center_pulse_us", "servo.trim_us", "servo.direction",
                "servo.pulse_us_per_rad")


def parse_args(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="level", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("level.yaml"),
                    help="driver parameters file to write (default: level.yaml)")
    ap.add_argument("--driver", default="driver", help="the driver node's name (default: driver)")
    ap.add_argument("--band-mm", type=float, default=1.0,
                    help="the ball counts as held within this of the setpoint (mm)")
    ap.add_argument("--settle", type=float, default=2.0, help="seconds held before averaging")
    ap.add_argument("--average", type=float, default=3.0, help="seconds of commands averaged")
    ap.add_argument("--timeout", type=float, default=120.0,
                    help="give up after this (s); the wait for the driver is at most 10 s")
    return ap.parse_args(argv)


# How long to wait for the driver's parameter service (or ``--timeout``, if shorter):
# discovery on one machine takes well under a second.
DRIVER_WAIT_S = 10.0


def driver_servo_map(node, driver: str, timeout_s: float) -> ServoMap:
    """The running driver's servo map, from its parameter service."""
    from ballplate_common import node_common as nc

    values = nc.remote_parameters(
        node, driver, SERVO_PARAMS, timeout_s, "driver",
        "is the rig's driver running? In simulation the plate is level by construction")
    fields = {n.split(".", 1)[1]: v for n, v in values.items()}
    return ServoMap(center_pulse_us=tuple(fields["center_pulse_us"]),
                    trim_us=tuple(fields["trim_us"]),
                    direction=tuple(int(d) for d in fields["direction"]),
                    pulse_us_per_rad=tuple(fields["pulse_us_per_rad"]))


def write_trims(path: Path, trims: tuple[float, float], angles: tuple[float, float],
                old: tuple[float, float]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        "# Written by `level` (ballplate_driver): the servo angles that held the ball at a\n"
        f"# setpoint were ({angles[0]:+.5f}, {angles[1]:+.5f}) rad; trims were "
        f"[{old[0]:g}, {old[1]:g}] µs.\n"
        "# Restart the driver with --params-file of this file (servo.trim_us is read-only).\n"
        "/**/driver:\n  ros__parameters:\n"
        f"    servo.trim_us: [{trims[0]:.1f}, {trims[1]:.1f}]\n")


def feed_answered_commands(node, finder: LevelFinder) -> None:
    """Subscribe ``node`` so that ``finder`` gets each servo command together with the
    measurement it answers and the reference in force."""
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState

    from ballplate_common import node_common as nc

    # A command carries the stamp of the measurement it answers; the reference is
    # the latest one (on the rig it runs on its own timer, with its own stamps).
    meas: dict[int, tuple[float, float]] = {}
    ref: list[tuple[float, float]] = []

    def on_measurement(m):
        meas[nc.stamp_to_ns(m.header.stamp)] = (m.point.x, m.point.y)

    def on_reference(m):
        ref[:] = [(m.point.x, m.point.y)]

    def on_command(m):
        t_ns = nc.stamp_to_ns(m.header.stamp)
        if t_ns in meas and ref and len(m.position) >= 2:
            finder.feed(t_ns * 1e-9, meas.pop(t_ns), ref[0], tuple(m.position[:2]))
        for old in [k for k in meas if k < t_ns - 1_000_000_000]:
            del meas[old]  # never answered

    q = nc.CONTROL_QOS
    node.create_subscription(PointStamped, nc.BALL_POSITION, on_measurement, q)
    node.create_subscription(PointStamped, nc.REFERENCE, on_reference, q)
    node.create_subscription(JointState, nc.SERVO_COMMAND, on_command, q)


def wait_until_averaged(node, finder: LevelFinder, args: argparse.Namespace,
                        stop: StopRequest) -> int | None:
    """Spin ``node`` until ``finder`` is done (None), printing progress every second;
    the exit code if a signal (130) or ``--timeout`` (1) ends the wait first."""
    import rclpy

    start = next_report = time.monotonic()
    while not finder.done:
        if stop.requested:
            print("level: stopped; nothing written", file=sys.stderr)
            return 130
        now = time.monotonic()
        if now - start > args.timeout:
            print(f"level: the ball was not held within {args.band_mm:g} mm of a setpoint "
                  f"for {args.settle + args.average:g} s in {args.timeout:g} s: is the "
                  "reference a setpoint and the controller's integral_rate > 0?",
                  file=sys.stderr)
            return 1
        if now >= next_report:
            err = finder.error_m
            where = ("no answered samples yet" if err is None
                     else f"ball {err * 1e3:.1f} mm from the setpoint")
            print(f"level: {now - start:5.1f} s, {where}, averaged "
                  f"{finder.averaged_s:.1f} of {args.average:g} s", flush=True)
            next_report += 1.0
        rclpy.spin_once(node, timeout_sec=0.1)
    return None


def store_trims(finder: LevelFinder, servo: ServoMap, out: Path) -> None:
    """Write the trims that level the plate to ``out`` and print what was found."""
    result = finder.result()
    trims = trims_for_level(servo, result.angles_rad)
    write_trims(out, trims, result.angles_rad, servo.trim_us)
    deg = tuple(math.degrees(a) for a in result.angles_rad)
    print(f"level: servo angles that level the plate: x {deg[0]:+.2f}°, y {deg[1]:+.2f}° "
          f"(± {math.degrees(max(result.std_rad)):.2f}° over {result.samples} samples)")
    print(f"level: servo.trim_us {list(servo.trim_us)} → [{trims[0]:.1f}, {trims[1]:.1f}] "
          f"µs, written to {out}")


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.utilities import remove_ros_args

    from ballplate_common import node_common as nc

    argv = sys.argv if argv is None else argv
    args = parse_args(remove_ros_args(argv)[1:])
    try:
        finder = LevelFinder(args.band_mm * 1e-3, args.settle, args.average)
        positive("--timeout", args.timeout, "s")  # a negative wait would never end
    except ValueError as exc:
        print(f"level: {exc}", file=sys.stderr)
        return 2
    # The flag, not rclpy's handler: Ctrl-C must end the wait without writing a file.
    node, stop = nc.start_tool_node(argv, "level")
    try:
        try:
            servo = driver_servo_map(node, args.driver, min(DRIVER_WAIT_S, args.timeout))
        except (RuntimeError, ValueError) as exc:
            print(f"level: {exc}", file=sys.stderr)
            return 1
        feed_answered_commands(node, finder)
        print(f"level: hold the ball at the setpoint (within {args.band_mm:g} mm for "
              f"{args.settle:g} s, then {args.average:g} s of averaging)", flush=True)
        stopped = wait_until_averaged(node, finder, args, stop)
        if stopped is not None:
            return stopped
        store_trims(finder, servo, args.out)
        return 0
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
