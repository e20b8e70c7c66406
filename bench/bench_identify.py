"""Rig identification on hidden rigs of Ξ: how close the fit comes, and whether the
fitted rig runs like the hidden one.

For each rig (drawn from Ξ with --seed, plants 0 … --rigs − 1), the shipped
controller holds the ball on the experiment's path while the experiment's random
binary excitation rides on its commands (``identify.simulate_experiment``), for
--duration s. ``identify.fit_rig`` fits that run, with the ball's type and mass
stated (a lab knows its ball). The bench compares every fitted number with the rig's
own, and then runs the shipped set on the paper's circle for 30 s on the hidden rig
and on the fitted one (``identify.fitted_variant``): what `make demo RIG_PARAMS=…`
would show against the rig itself. Last, it tunes for the fitted rig as
`tune --controller consecutive_rho4_integral --around RIG_FILE --start
config/ballplate.yaml` would (the set around the rig file, CMA-ES from the shipped
set, --tune-budget evaluations on --tune-plants plants; with --jitter-not-above-start,
as the tuner's option of that name, no candidate commanding more jitter on the fitted
rig than the shipped set does there) and runs that set against the shipped one on the
hidden rig, circle, true ball.

    python bench/bench_identify.py [--rigs 12] [--duration 60] [--jobs 2]
                                   [--tune-budget 120] [--tune-plants 48]
                                   [--tune-margin 3] [--jitter-not-above-start]
                                   [--only K,K] [--no-write]

Writes the "Identification" section of docs/benchmarks.md and the
``identification.*`` keys of bench/results.json.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine
import numpy as np
from bench_robustness import configured_pair

from ballplate_sim.plant import PlantParams, nominal_linear_gain
from ballplate_sim.uncertainty import sample_xi
from ballplate_studies import around, identify, tune
from ballplate_studies.robustness import ControllerSet, run_batch, run_sets

ROOT = Path(__file__).resolve().parents[1]
H = 0.02
CIRCLE_S = 30.0
TUNED_LAW = "consecutive_rho4_integral"  # the shipped set's law and space
TUNE_SEED = 1
TRAIN_SEED = 101


def shipped() -> ControllerSet:
    return ControllerSet("shipped", "consecutive", *configured_pair("consecutive"))


def truth(v) -> dict[str, float]:
    base = PlantParams()
    p = v.plant
    return {
        "b": nominal_linear_gain(p),
        "servo_bandwidth": p.servo_bandwidth_rad_s / base.servo_bandwidth_rad_s,
        "servo_speed": base.servo_speed_s_per_60deg / p.servo_speed_s_per_60deg,
        "lag_s": v.extra_delay_samples * H
        + 2 * p.servo_effective_damping_ratio / p.servo_bandwidth_rad_s,
    }


@dataclass(frozen=True)
class Tuning:
    """How the bench tunes for each fitted rig (its command line's --tune-* options)."""

    budget: int
    plants: int
    jitter_not_above_start: bool
    margin: float = around.DEFAULT_MARGIN


def tuned_for(fit, stated: PlantParams, tuning: Tuning) -> ControllerSet:
    """The set `tune --around` picks for the fitted rig, from the shipped set."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "rig.yaml"
        path.write_text(identify.rig_file_text(fit, "the bench", stated))
        model = around.read_rig_file(path)
    start = tune.start_values(TUNED_LAW, ROOT / "config" / "ballplate.yaml")
    train = around.sample_around(model, TRAIN_SEED, tuning.plants, tuning.margin)
    objective = tune.Objective()
    if tuning.jitter_not_above_start:  # as the tuner's option: the start's own jitter
        first = tune.build(TUNED_LAW, start, True, tune.Shaping(), model.b_hat)
        objective = tune.no_more_jitter_than(first, objective, model.fitted_variant())
    result = tune.tune(TUNED_LAW, tuning.budget, TUNE_SEED, train, objective=objective,
                       shaping=tune.Shaping(), start=start, b_hat=model.b_hat)
    return tune.build(TUNED_LAW, result.best, True, tune.Shaping(), model.b_hat)


def one_rig(seed: int, k: int, duration_s: float, tuning: Tuning) -> dict:
    """The experiment, the fit, the tuning and the circle runs of plant k: one row."""
    v = sample_xi(seed, 1, start=k)[0]
    v = replace(v, initial_position_m=identify.EXPERIMENT_WAYPOINTS_M[:2])
    cset = shipped()
    t0 = time.perf_counter()
    series = identify.simulate_experiment(cset, v, duration_s, h=H)
    on_plate = bool(np.all(np.abs(series.y_true) < np.array(v.plant.plate_half_size_m)))
    stated = PlantParams(ball=v.plant.ball, ball_mass_kg=v.plant.ball_mass_kg)
    fit = identify.fit_rig(series, stated)
    fit_s = time.perf_counter() - t0
    t = truth(v)
    row: dict = {"k": k, "rig": v.describe(), "on_plate": on_plate, "fit_s": fit_s}
    for a in fit.axes:
        key = "xy"[a.axis]
        e = a.estimates
        row[f"{key}.b_err"] = a.b_m_s2_per_rad.value / t["b"] - 1
        row[f"{key}.b_covered"] = a.b_m_s2_per_rad.low <= t["b"] <= a.b_m_s2_per_rad.high
        row[f"{key}.level_err_deg"] = math.degrees(e["level_error_rad"].value
                                                   - v.level_error_rad[a.axis])
        row[f"{key}.delay_whole_ok"] = (round(e["dead_time_samples"].value)
                                        == v.extra_delay_samples)
        row[f"{key}.delay_determined"] = not e["dead_time_samples"].poorly_determined
        row[f"{key}.bandwidth_err"] = e["servo_bandwidth"].value / t["servo_bandwidth"] - 1
        row[f"{key}.slew_err"] = e["servo_speed"].value / t["servo_speed"] - 1
        row[f"{key}.lag_err_ms"] = (a.lag_s.value - t["lag_s"]) * 1e3
        row[f"{key}.lag_covered"] = a.lag_s.low <= t["lag_s"] <= a.lag_s.high
        row[f"{key}.noise_err"] = fit.noise_std_m[a.axis] / v.screen.noise_std_m - 1
        q = fit.quantisation_m[a.axis]
        row[f"{key}.step_ok"] = q is not None and math.isclose(
            q, 1 / v.screen.counts_per_m[a.axis], rel_tol=1e-6)
    row["pooled_delay_ok"] = identify.dead_time_samples(fit) == v.extra_delay_samples
    hidden = replace(v, initial_position_m=(0.0, 0.0))
    fitted = identify.fitted_variant(fit, stated, v.screen, seed=v.screen_seed + 1)
    res = run_batch(cset, [hidden, fitted], CIRCLE_S, h=H)
    row["circle_rms_hidden_mm"] = float(res.rms_mm[0])
    row["circle_rms_fitted_mm"] = float(res.rms_mm[1])
    row["circle_jitter_hidden_mrad"] = float(res.jitter_mrad[0])
    mine = run_sets([tuned_for(fit, stated, tuning)], [hidden], CIRCLE_S, h=H)[0]
    row["circle_rms_tuned_mm"] = float(mine.rms_mm[0])
    row["circle_jitter_tuned_mrad"] = float(mine.jitter_mrad[0])
    return row


def command_line(args) -> str:
    """The command that gives these rows; the margin, the jitter limit and --only are
    shown when they are not the default."""
    return (f"python bench/bench_identify.py --rigs {args.rigs} --duration {args.duration:g} "
            f"--jobs {args.jobs} --tune-budget {args.tune_budget} --tune-plants "
            f"{args.tune_plants}"
            + ("" if args.tune_margin == around.DEFAULT_MARGIN
               else f" --tune-margin {args.tune_margin:g}")
            + (" --jitter-not-above-start" if args.jitter_not_above_start else "")
            + ("" if args.only is None else " --only " + ",".join(map(str, args.only))))


def table(rows: list[dict], args, wall_s: float) -> str:
    lines = [
        f"`{command_line(args)}`, {time.strftime('%Y-%m-%d')}, {wall_s / 60:.1f} min wall:",
        "",
        machine.describe(),
        "",
        f"Hidden rigs: plants 0 … {args.rigs - 1} of Ξ with seed {args.seed}; the experiment "
        f"runs {args.duration:g} s with the shipped set and "
        f"±{identify.EXPERIMENT_AMPLITUDE_RAD:g} rad of excitation; ball type and mass stated.",
        "",
        "| rig | b err x / y | level err x / y (°) | dead time whole x / y | "
        "lag err x / y (ms) | bandwidth err x / y | slew err x / y | noise err x / y | "
        "circle RMS hidden → fitted (mm) | shipped → rig-tuned on the hidden rig, "
        "RMS (mm), jitter (mrad) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    def pair(r, name, fmt):
        return " / ".join(fmt.format(r[f"{a}.{name}"]) for a in "xy")

    for r in rows:

        ok = " / ".join(("yes" if r[f"{a}.delay_whole_ok"] else "no")
                        + ("" if r[f"{a}.delay_determined"] else "?") for a in "xy")
        lines.append(
            f"| {r['k']} | {pair(r, 'b_err', '{:+.1%}')} | {pair(r, 'level_err_deg', '{:+.3f}')} | "
            f"{ok} | {pair(r, 'lag_err_ms', '{:+.1f}')} | {pair(r, 'bandwidth_err', '{:+.0%}')} | "
            f"{pair(r, 'slew_err', '{:+.0%}')} | {pair(r, 'noise_err', '{:+.0%}')} | "
            f"{r['circle_rms_hidden_mm']:.2f} → {r['circle_rms_fitted_mm']:.2f} | "
            f"{r['circle_rms_hidden_mm']:.2f} → {r['circle_rms_tuned_mm']:.2f}, "
            f"{r['circle_jitter_hidden_mrad']:.1f} → {r['circle_jitter_tuned_mrad']:.1f} |")
    lines += ["", "Each rig's factors:", ""]
    lines += [f"- {r['k']}: {r['rig']}" for r in rows]
    lines += ["", "A `?` after the dead time: the fit reported it poorly determined.",
              f"Rig-tuned: `{TUNED_LAW}` tuned around the rig file (margin "
              f"{args.tune_margin:g}), CMA-ES from the shipped set, "
              f"{args.tune_budget} evaluations on {args.tune_plants} plants (seed "
              f"{TRAIN_SEED}), with the file's b̂"
              + (", no candidate commanding more jitter on the fitted rig than the shipped "
                 "set there." if args.jitter_not_above_start else ".")]
    return "\n".join(lines)


def summary(rows: list[dict]) -> dict:
    axes = [(r, a) for r in rows for a in "xy"]

    def share(name):
        return float(np.mean([bool(r[f"{a}.{name}"]) for r, a in axes]))

    def worst(name):
        return float(max(abs(r[f"{a}.{name}"]) for r, a in axes))

    ratio = [abs(r["circle_rms_fitted_mm"] / r["circle_rms_hidden_mm"] - 1) for r in rows
             if math.isfinite(r["circle_rms_hidden_mm"])]
    gain = [1 - r["circle_rms_tuned_mm"] / r["circle_rms_hidden_mm"] for r in rows]
    calmer = [r["circle_jitter_tuned_mrad"] <= r["circle_jitter_hidden_mrad"] for r in rows]
    goals = {
        "b_within_5pct_share": (float(np.mean([abs(r[f"{a}.b_err"]) <= 0.05 for r, a in axes])),
                                "share", "1.0 (b within 5 %)"),
        "b_worst_error": (worst("b_err"), "relative", "≤ 0.05"),
        "b_interval_coverage": (share("b_covered"), "share", "≈ 0.95"),
        "level_worst_error_deg": (worst("level_err_deg"), "°", "≤ 0.2"),
        "dead_time_whole_exact_share": (share("delay_whole_ok"), "share", "1.0"),
        "lag_interval_coverage": (share("lag_covered"), "share", "≈ 0.95"),
        "bandwidth_within_20pct_share": (float(np.mean([abs(r[f"{a}.bandwidth_err"]) <= 0.2
                                                        for r, a in axes])), "share", "1.0"),
        "slew_within_20pct_share": (float(np.mean([abs(r[f"{a}.slew_err"]) <= 0.2
                                                   for r, a in axes])), "share", "1.0"),
        "noise_worst_error": (worst("noise_err"), "relative", "≤ 0.2"),
        "screen_step_exact_share": (share("step_ok"), "share", "1.0"),
        "ball_on_plate_share": (float(np.mean([r["on_plate"] for r in rows])), "share", "1.0"),
        "circle_rms_fitted_vs_hidden_median": (float(np.median(ratio)) if ratio else math.nan,
                                               "relative", "≤ 0.2"),
        # nan (not met) when a hidden run lost the ball: no ratio to take.
        "rig_tuned_rms_reduction_median": (float(np.median(gain)), "relative", "≥ 0.25"),
        "rig_tuned_jitter_not_higher_share": (float(np.mean(calmer)), "share",
                                              "1.0 (no more jitter)"),
    }
    met = {
        "b_within_5pct_share": lambda v: v == 1.0, "b_worst_error": lambda v: v <= 0.05,
        "b_interval_coverage": lambda v: v >= 0.85,
        "level_worst_error_deg": lambda v: v <= 0.2,
        "dead_time_whole_exact_share": lambda v: v == 1.0,
        "lag_interval_coverage": lambda v: v >= 0.85,
        "bandwidth_within_20pct_share": lambda v: v == 1.0,
        "slew_within_20pct_share": lambda v: v == 1.0,
        "noise_worst_error": lambda v: v <= 0.2, "screen_step_exact_share": lambda v: v == 1.0,
        "ball_on_plate_share": lambda v: v == 1.0,
        "circle_rms_fitted_vs_hidden_median": lambda v: v <= 0.2,
        "rig_tuned_rms_reduction_median": lambda v: v >= 0.25,
        "rig_tuned_jitter_not_higher_share": lambda v: v == 1.0,
    }
    return {f"identification.{k}": {"value": round(v, 4), "unit": unit, "goal": goal,
                                    "met": bool(met[k](v))}
            for k, (v, unit, goal) in goals.items()}


def plant_list(text: str) -> list[int]:
    """``--only``'s plants: "1,6,10"."""
    return [int(k) for k in text.split(",")]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rigs", type=int, default=12)
    ap.add_argument("--seed", type=int, default=20261224)
    ap.add_argument("--duration", type=float, default=60.0, help="experiment length (s)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--tune-budget", type=int, default=120, help="evaluations of each tuning")
    ap.add_argument("--tune-plants", type=int, default=48,
                    help="plants around the fitted rig each candidate runs on")
    ap.add_argument("--tune-margin", type=float, default=around.DEFAULT_MARGIN,
                    help="the set around the fitted rig, as `tune --margin`")
    ap.add_argument("--jitter-not-above-start", action="store_true",
                    help="tune as `tune --jitter-not-above-start` does")
    ap.add_argument("--only", type=plant_list, default=None,
                    metavar="K,K", help="a probe: these plants of the sample only, printed, "
                                        "nothing written")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    if min(args.rigs, args.jobs, args.tune_budget, args.tune_plants) < 1 or args.duration <= 10 \
            or not args.tune_margin >= 0 or min(args.only or [0]) < 0:
        ap.error("--rigs, --jobs, --tune-budget and --tune-plants must be ≥ 1, --duration "
                 "> 10 s, --tune-margin and --only ≥ 0")
    t0 = time.perf_counter()
    rows = []
    try:
        with ProcessPoolExecutor(args.jobs) as pool:
            tuning = Tuning(args.tune_budget, args.tune_plants, args.jitter_not_above_start,
                            args.tune_margin)
            futures = [pool.submit(one_rig, args.seed, k, args.duration, tuning)
                       for k in (args.only or range(args.rigs))]
            for done, f in enumerate(futures, 1):
                rows.append(f.result())
                print(f"bench_identify: rig {done}/{len(futures)} fitted "
                      f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        print("bench_identify: interrupted; nothing written", file=sys.stderr)
        return 130
    text = table(rows, args, time.perf_counter() - t0)
    machine.publish_goals("identification", "Identification", text, summary(rows),
                          not (args.no_write or args.only))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
