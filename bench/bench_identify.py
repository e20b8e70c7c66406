"""Rig identification on hidden rigs of Ξ: how close the fit comes, and whether the
fitted rig runs like the hidden one.

For each rig (drawn from Ξ with --seed, plants 0 … --rigs − 1), the shipped
controller holds the ball on the experiment's path while the experiment's random
binary excitation rides on its commands (``identify.simulate_experiment``), for
--duration s. ``identify.fit_rig`` fits that run, with the ball's type and mass
stated (a lab knows its ball). The bench compares every fitted number with the rig's
own, and then runs the shipped set on the paper's circle for 30 s on the hidden rig
and on the fitted one (``identify.fitted_variant``): what `make demo RIG_PARAMS=…`
would show against the rig itself.

    python bench/bench_identify.py [--rigs 12] [--duration 60] [--jobs 2]

Writes the "Identification" section of docs/benchmarks.md and the
``identification.*`` keys of bench/results.json.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine
import numpy as np
from bench_robustness import configured_pair

from ballplate_sim.plant import PlantParams, nominal_linear_gain
from ballplate_sim.uncertainty import sample_xi
from ballplate_studies import identify
from ballplate_studies.robustness import ControllerSet, run_batch

ROOT = Path(__file__).resolve().parents[1]
H = 0.02
CIRCLE_S = 30.0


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


def one_rig(seed: int, k: int, duration_s: float) -> dict:
    """The experiment, the fit and the circle runs of plant k: the figures of one row."""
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
    return row


def table(rows: list[dict], args, wall_s: float) -> str:
    lines = [
        f"`python bench/bench_identify.py --rigs {args.rigs} --duration {args.duration:g} "
        f"--jobs {args.jobs}`, {time.strftime('%Y-%m-%d')}, {wall_s / 60:.1f} min wall:",
        "",
        machine.describe(),
        "",
        f"Hidden rigs: plants 0 … {args.rigs - 1} of Ξ with seed {args.seed}; the experiment "
        f"runs {args.duration:g} s with the shipped set and "
        f"±{identify.EXPERIMENT_AMPLITUDE_RAD:g} rad of excitation; ball type and mass stated.",
        "",
        "| rig | b err x / y | level err x / y (°) | dead time whole x / y | "
        "lag err x / y (ms) | bandwidth err x / y | slew err x / y | noise err x / y | "
        "circle RMS hidden → fitted (mm) |",
        "|---|---|---|---|---|---|---|---|---|",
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
            f"{r['circle_rms_hidden_mm']:.2f} → {r['circle_rms_fitted_mm']:.2f} |")
    lines += ["", "Each rig's factors:", ""]
    lines += [f"- {r['k']}: {r['rig']}" for r in rows]
    lines += ["", "A `?` after the dead time: the fit reported it poorly determined."]
    return "\n".join(lines)


def summary(rows: list[dict]) -> dict:
    axes = [(r, a) for r in rows for a in "xy"]

    def share(name):
        return float(np.mean([bool(r[f"{a}.{name}"]) for r, a in axes]))

    def worst(name):
        return float(max(abs(r[f"{a}.{name}"]) for r, a in axes))

    ratio = [abs(r["circle_rms_fitted_mm"] / r["circle_rms_hidden_mm"] - 1) for r in rows
             if math.isfinite(r["circle_rms_hidden_mm"])]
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
    }
    return {f"identification.{k}": {"value": round(v, 4), "unit": unit, "goal": goal,
                                    "met": bool(met[k](v))}
            for k, (v, unit, goal) in goals.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rigs", type=int, default=12)
    ap.add_argument("--seed", type=int, default=20261224)
    ap.add_argument("--duration", type=float, default=60.0, help="experiment length (s)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    if args.rigs < 1 or args.jobs < 1 or args.duration <= 10:
        ap.error("--rigs and --jobs must be ≥ 1 and --duration > 10 s")
    t0 = time.perf_counter()
    rows = []
    try:
        with ProcessPoolExecutor(args.jobs) as pool:
            futures = [pool.submit(one_rig, args.seed, k, args.duration)
                       for k in range(args.rigs)]
            for done, f in enumerate(futures, 1):
                rows.append(f.result())
                print(f"bench_identify: rig {done}/{args.rigs} fitted "
                      f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        print("bench_identify: interrupted; nothing written", file=sys.stderr)
        return 130
    text = table(rows, args, time.perf_counter() - t0)
    results = summary(rows)
    print(text)
    for k, v in results.items():
        print(f"{k}: {v['value']} {v['unit']} (goal {v['goal']}, met {v['met']})")
    if not args.no_write:
        machine.replace_section(ROOT / "docs" / "benchmarks.md", "identification",
                                "## Identification\n\n" + text + "\n\n" + "\n".join(
                                    f"- `{k}`: {v['value']} {v['unit']} (goal {v['goal']}; "
                                    f"{'met' if v['met'] else 'not met'})"
                                    for k, v in results.items()))
        machine.update_results(results, ROOT / "bench" / "results.json",
                               replace_prefix="identification.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
