"""``identify``: run the identification experiment on the rig, or fit a recorded run.

Without ``--from-bag`` it runs the experiment on the running graph first
(``ballplate_bringup.experiment``: the ball held, a known excitation on the servo
commands, everything recorded to a bag) and then fits that bag.

The fit (``ballplate_studies.identify``, docs/identification.md) takes the run's
servo commands (where the driver recorded servo/state, the pulses the device held)
and ball readings and fits the project's own plant to them, per axis:
the linkage gain for the stated ball (the data give b = k g G, the controller's b̂),
the servo's bandwidth and slew, the dead time, the plate's level error and the
rolling resistance, each with a 95 % interval, and, from the readings alone, the
screen's noise and step and the contact dropout rate. It says which numbers the run
does not determine: a run whose commands barely move excites too little.

It writes a ROS parameters file (default ``config/rig.yaml``) that the plant node
reads on top of config/ballplate.yaml, so the simulator runs the identified rig.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ballplate_bag.bag_inspect import run_series
from ballplate_bag.bag_io import BagError, open_bag
from ballplate_bringup import experiment
from ballplate_sim.plant import BALL_TYPES, PlantParams
from ballplate_studies import identify as fit_mod

ROWS = (  # (label, unit scale, unit, key, decimals)
    ("b = k·g·G", 1.0, "m/s² per rad", "b", 3),
    ("linkage gain × (stated ball)", 1.0, "", "linkage_gain", 3),
    ("servo bandwidth ×", 1.0, "", "servo_bandwidth", 2),
    ("servo slew ×", 1.0, "", "servo_speed", 2),
    ("dead time", 1.0, "samples", "dead_time_samples", 2),
    ("dead time + servo lag", 1e3, "ms", "lag", 1),
    ("plate level error", math.degrees(1.0), "°", "level_error_rad", 3),
    ("rolling resistance c_rr", 1.0, "", "rolling_resistance", 4),
)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="identify", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--from-bag", type=Path, default=None, metavar="BAG",
                   help="fit this bag directory or .mcap file of a run (servo/command "
                        "and ball/position recorded) instead of running the experiment")
    p.add_argument("--ball", choices=tuple(BALL_TYPES), default="solid",
                   help="the rig's ball: it sets k, which position data cannot tell "
                        "from the linkage gain (default solid)")
    p.add_argument("--ball-mass-kg", type=float, default=PlantParams().ball_mass_kg,
                   help="the ball's mass (kg): its weight makes the servos droop, which "
                        "the fit models (default %(default)s, the simulated rig's)")
    p.add_argument("--namespace", default="/", help="namespace of the rig's topics")
    p.add_argument("--segment-s", type=float, default=fit_mod.SEGMENT_S,
                   help="length of the fit's segments (s, default %(default)s)")
    p.add_argument("--out", type=Path, default=Path("config/rig.yaml"),
                   help="the parameters file to write (default config/rig.yaml)")
    experiment.add_arguments(p)
    return p


def _estimate(axis: fit_mod.AxisFit, key: str) -> fit_mod.Estimate:
    if key == "b":
        return axis.b_m_s2_per_rad
    if key == "lag":
        return axis.lag_s
    return axis.estimates[key]


def print_fit(fit: fit_mod.RigFit) -> None:
    x, y = fit.axes
    print(f"identify: {x.readings} / {y.readings} readings in {x.segments} / {y.segments} "
          f"segments (x / y), ball {fit.ball} (stated)")
    print(f"{'':30s} {'x':>22s} {'y':>22s}")
    for label, scale, unit, key, decimals in ROWS:
        cells = []
        for axis in fit.axes:
            e = _estimate(axis, key)
            mark = " ?" if e.poorly_determined else "  "
            half = (f"{e.half_width * scale:.{decimals}f}" if e.half_width * scale < 1e4
                    else "∞")
            cells.append(f"{e.value * scale:.{decimals}f} ± {half}{mark}")
        print(f"{label:30s} {cells[0]:>22s} {cells[1]:>22s}  {unit}")
    noise = ", ".join(f"{n * 1e3:.3f}" for n in fit.noise_std_m)
    steps = ", ".join("none" if q is None else f"{q * 1e3:.3f}" for q in fit.quantisation_m)
    print(f"screen noise std (x, y): {noise} mm; step: {steps} mm; "
          f"dropouts: {fit.dropout_rate:.2%} of samples start one")
    print("(± is the 95 % interval; ? marks what this run does not determine: the file "
          "keeps the base rig's value there)")
    for note in fit.notes:
        print(f"identify: {note}")


def _fit(args: argparse.Namespace, base: PlantParams) -> fit_mod.RigFit:
    """The bag's run, fitted; BagError or ValueError with the reason."""
    series = run_series(open_bag(args.from_bag), args.namespace)
    if series is None or series.t_meas.size < 2 or series.t_cmd.size == 0:
        raise ValueError(f"{args.from_bag} holds no servo/command and ball/position of a "
                         f"run under {args.namespace}")
    return fit_mod.fit_rig(series, base, segment_s=args.segment_s,
                           progress=lambda m: print(f"identify: {m}", flush=True))


def main(argv: list[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if argv is None else argv
    ap = parser()
    args = ap.parse_args(remove_ros_args(argv)[1:])
    if not (math.isfinite(args.segment_s) and args.segment_s > 0):
        ap.error(f"--segment-s must be > 0 (got {args.segment_s})")
    try:
        base = PlantParams(ball=args.ball, ball_mass_kg=args.ball_mass_kg)
        if args.from_bag is None:
            experiment.check_options(args)
    except ValueError as exc:
        ap.error(str(exc).replace("PlantParams.ball_mass_kg", "--ball-mass-kg"))
    if args.from_bag is None:
        code, bag = experiment.run(argv, args)
        if code != 0:
            if bag is not None and bag.exists():
                print(f"identify: the bag {bag} is kept; nothing fitted", file=sys.stderr)
            return code
        args.from_bag = bag
    return fit_and_write(args, base)


def fit_and_write(args: argparse.Namespace, base: PlantParams) -> int:
    """Fit ``args.from_bag``, print the fit and write the rig file; the exit code."""
    try:
        fit = _fit(args, base)
    except (BagError, ValueError) as exc:
        print(f"identify: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("identify: interrupted; nothing written", file=sys.stderr)
        return 130
    print_fit(fit)
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(fit_mod.rig_file_text(fit, str(args.from_bag), base))
    except OSError as exc:
        print(f"identify: cannot write {args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    print(f"identify: wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
