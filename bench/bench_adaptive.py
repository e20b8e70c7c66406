"""Remark 2: the compensator adapting κ against the shipped fixed set and the tuned PID,
and the bound (21) computed against the measured error.

Run: ``python bench/bench_adaptive.py`` (1000 plants of the Ξ test sample, 30 s each;
writes bench/results.json, docs/img/adaptive_*.png and the "Adaptation and the bound
(21)" section of docs/benchmarks.md) or ``--plants 100 --noise-s 60`` for a quick look
(prints only, unless ``--out`` is given). The adaptive sets: the shipped set with
``adaptation: kappa`` and the module's default adaptation settings
(``ballplate_control.compensator``, docs/tuning.md §16) and the tuner's adaptive set
(config/tuned/remark2/); the bound is
``ballplate_studies.bound`` (docs/tuning.md §17).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine
import numpy as np
from bench_robustness import PID, SHIPPED, TEST_SEED, configured_pair, controller_sets, goal

from ballplate_control.trajectories import ReferenceConfig, ReferenceGenerator
from ballplate_sim.plant import nominal_linear_gain
from ballplate_sim.uncertainty import nominal_variant, sample_xi
from ballplate_studies.bound import Disturbance, axis_bound, closed_loop
from ballplate_studies.robustness import ControllerSet, run_batch, run_sets, summarise

ROOT = Path(__file__).resolve().parents[1]
ADAPTIVE = "consecutive ρ = 4 adapting κ, tuned (CMA-ES from the shipped set)"
RETUNED = "consecutive ρ = 4 fixed, re-tuned the same way (CMA-ES from the shipped set)"
H = 0.02
#: The two tuner runs of docs/tuning.md §16, the same command but for the controller.
TUNED = ROOT / "config" / "tuned" / "remark2"
#: The shipped set with κ scaled and fixed: where on Ξ a different fixed κ would help.
KAPPA_SCALES = (0.5, 0.7, 1.4)


def sets() -> list[ControllerSet]:
    """The shipped fixed set, the tuned adaptive set, the tuned PID, the fixed set
    re-tuned like the adaptive one, the shipped set adapting with the module's
    defaults and with a fast adaptation, then the shipped set at other fixed κ."""
    px, py = configured_pair("consecutive")
    pid = next(s for s in controller_sets() if s.name == PID)
    fast = {"adaptation": "kappa", "adapt_rate": 5000.0, "adapt_dead_zone_m": 0.015,
            "adapt_kappa_range": (0.5, 3.0)}
    return [ControllerSet(SHIPPED, "consecutive", px, py),
            ControllerSet(ADAPTIVE, "consecutive", *configured_pair(
                "consecutive", TUNED / "consecutive_rho4_integral_adaptive.yaml")),
            pid,
            ControllerSet(RETUNED, "consecutive", *configured_pair(
                "consecutive", TUNED / "consecutive_rho4_integral.yaml")),
            ControllerSet("the shipped set adapting κ, module defaults", "consecutive",
                          px.replace(adaptation="kappa"), py.replace(adaptation="kappa")),
            ControllerSet("the shipped set adapting κ fast (γ 5000, z_0 15 mm, r_max 3)",
                          "consecutive", px.replace(**fast), py.replace(**fast)),
            *(ControllerSet(f"the shipped set with κ × {f:g}, fixed", "consecutive",
                            px.replace(kappa=px.kappa * f), py.replace(kappa=py.kappa * f))
              for f in KAPPA_SCALES)]


def reference_accel_bound(duration_s: float) -> float:
    """max |ÿ_m| per axis of the paper circle the studies run (m/s²)."""
    ref = ReferenceGenerator(ReferenceConfig(trajectory="circle", h=H), time_origin=0.0)
    return max(float(np.max(np.abs(ref.sample(k * H).acceleration)))
               for k in range(round(duration_s / H)))


def noise_bound(variant) -> float:
    """3σ of the screen noise plus half a count: the w̄ the bound takes for the noise
    (the sim's noise is Gaussian, so it exceeds this on 0.3 % of the samples)."""
    step = 1.0 / min(variant.screen.counts_per_m)
    return 3.0 * variant.screen.noise_std_m + 0.5 * step


def plant_bound(cset: ControllerSet, variant, accel: float) -> tuple[bool, float, float]:
    """(linear loop stable on both axes, ellipsoid bound, exact peak bound) of |e| (m)."""
    out = []
    for axis, params in enumerate((cset.params_x, cset.params_y)):
        dist = Disturbance(accel, variant.level_error_rad[axis], noise_bound(variant))
        out.append(axis_bound(closed_loop(params, variant.plant, variant.extra_delay_samples),
                              dist.bounds(variant.plant)))
    stable = all(r.stable for r in out)
    return (stable, math.hypot(*(r.bound_ellipsoid_m for r in out)),
            math.hypot(*(r.bound_peak_m for r in out)))


def slices(variants) -> dict[str, np.ndarray]:
    """The issue's slices: slow servo with extra delay, and low actuator gain."""
    nominal_b = nominal_linear_gain(nominal_variant().plant)
    bw = np.array([v.plant.servo_bandwidth_rad_s / nominal_variant().plant.servo_bandwidth_rad_s
                   for v in variants])
    delay = np.array([v.extra_delay_samples for v in variants])
    gain = np.array([nominal_linear_gain(v.plant) / nominal_b for v in variants])
    return {"servo bandwidth ≤ 0.6 and extra delay ≥ 1": (bw <= 0.6) & (delay >= 1),
            "actuator gain b ≤ 0.8 of nominal": gain <= 0.8}


def _worst_over_both(a, b) -> tuple[float, float]:
    """Worst RMS of two results over the plants both hold on the plate."""
    both = np.isfinite(a.rms_mm) & np.isfinite(b.rms_mm)
    return float(a.rms_mm[both].max()), float(b.rms_mm[both].max())


def xi_figures(results, variants) -> tuple[dict, list[str]]:
    fixed, adaptive = results[:2]
    s_fixed, s_adapt = summarise(fixed), summarise(adaptive)
    share_f, share_a = s_fixed["stable_share"], s_adapt["stable_share"]
    out = {"adaptive_xi_stable_share": goal(
        share_a * 100, "%", f"not lower than the fixed set's {share_f * 100:.1f} %",
        share_a >= share_f)}
    w_fixed, w_adapt = _worst_over_both(fixed, adaptive)
    out["adaptive_xi_worst_rms_over_fixed"] = goal(
        w_adapt / w_fixed, "ratio", "≤ 0.7 (over the plants both hold)", w_adapt / w_fixed <= 0.7)
    w_retuned, w_adapt2 = _worst_over_both(results[3], adaptive)
    out["adaptive_xi_worst_rms_over_retuned_fixed"] = {
        "value": w_adapt2 / w_retuned, "unit": "ratio", "goal": None, "met": None}
    lines = []
    for name, rows in slices(variants).items():
        both = rows & np.isfinite(fixed.rms_mm) & np.isfinite(adaptive.rms_mm)
        med_f, med_a = (float(np.median(r.rms_mm[both])) if both.any() else math.nan
                        for r in (fixed, adaptive))
        ratio = med_a / med_f
        key = "adaptive_slice_" + ("servo_delay" if "servo" in name else "gain") + "_median_ratio"
        out[key] = goal(ratio, "ratio", "≤ 0.7", math.isfinite(ratio) and ratio <= 0.7)
        lines.append(f"| {name} | {int(rows.sum())} ({int(both.sum())} held by both) | "
                     f"{med_f:.2f} | {med_a:.2f} | {ratio:.2f} | "
                     f"{int((fixed.stable & rows).sum())} / "
                     f"{int((adaptive.stable & rows).sum())} |")
    rng = adaptive.kappa_ratio_range
    out["adaptive_xi_kappa_ratio_max"] = {"value": float(rng[:, 1].max()), "unit": "κ̂/κ",
                                          "goal": None, "met": None}
    out["adaptive_xi_kappa_moved_share"] = {"value": float((rng[:, 1] > 1.0 + 1e-9).mean()),
                                            "unit": "share", "goal": None, "met": None}
    top = rng[:, 1]
    lines.append("")
    lines.append(f"κ̂/κ of the tuned adaptive set over each run (the largest per plant): "
                 f"median {np.median(top):.3f}, p90 {np.percentile(top, 90):.3f}, "
                 f"max {top.max():.3f}; the least on any plant {rng[:, 0].min():.3f}.")
    return out, lines


def nominal_figures(csets: list[ControllerSet], duration_s: float,
                    noise_s: float) -> tuple[dict, dict]:
    fixed, adaptive = csets[:2]
    nominal = [nominal_variant(seed=1, noise_std_m=0.0005)]
    rows = {c.name: summarise(run_batch(c, nominal, duration_s)) for c in (fixed, adaptive)}
    s = rows[ADAPTIVE]
    out = {"adaptive_nominal_rms_mm": goal(s["rms_worst_mm"], "mm", "≤ 0.5",
                                           s["rms_worst_mm"] <= 0.5),
           "adaptive_nominal_jitter_mrad": goal(s["jitter_median_mrad"], "mrad", "≤ 30",
                                                s["jitter_median_mrad"] <= 30.0)}
    # Noise alone: the ball at rest at the centre, held there, 2 mm of screen noise.
    still = [nominal_variant(seed=2, noise_std_m=0.002)]
    hold = ReferenceConfig(trajectory="setpoint", h=H)
    r = run_batch(adaptive, still, noise_s + 5.0, reference=hold)
    lo, hi = r.kappa_ratio_range[0]
    drift = max(hi - 1.0, 1.0 - lo)
    out["adaptive_noise_alone_kappa_drift"] = goal(
        drift * 100, "%", f"≤ 10 % over {noise_s / 60:g} min", drift <= 0.10)
    return out, rows


def bound_figures(csets: list[ControllerSet], results, variants, accel: float,
                  duration_s: float) -> tuple[dict, dict]:
    fixed_set = csets[0]
    nominal = nominal_variant(seed=1, noise_std_m=0.0005)
    measured = summarise(run_batch(fixed_set, [nominal], duration_s))["max_worst_mm"]
    stable, ellipsoid, peak = plant_bound(fixed_set, nominal, accel)
    out = {"bound21_nominal_ellipsoid_mm": goal(
        ellipsoid * 1e3, "mm", f"≥ the measured max {measured:.2f} mm",
        stable and ellipsoid * 1e3 >= measured),
        "bound21_nominal_peak_mm": goal(peak * 1e3, "mm", f"≥ the measured max {measured:.2f} mm",
                                        stable and peak * 1e3 >= measured)}
    fixed = results[0]
    per = [plant_bound(fixed_set, v, accel) for v in variants]
    lin = np.array([p[0] for p in per])
    peak_mm = np.array([p[2] for p in per]) * 1e3
    ell_mm = np.array([p[1] for p in per]) * 1e3
    held = lin & fixed.on_plate
    holds = held & (peak_mm >= fixed.max_mm)
    out["bound21_xi_linear_stable_share"] = {"value": float(lin.mean()), "unit": "share",
                                             "goal": None, "met": None}
    out["bound21_xi_bound_holds_share"] = goal(
        float(holds.sum() / max(held.sum(), 1)), "share",
        "1 (exact peak ≥ measured max on every plant where the conditions hold)",
        holds.sum() == held.sum())
    detail = {"measured_nominal_max_mm": measured, "lin": lin, "peak_mm": peak_mm,
              "ellipsoid_mm": ell_mm, "agree": float((lin == fixed.stable).mean()),
              "held": int(held.sum()), "holds": int(holds.sum()),
              "lin_but_lost": int((lin & ~fixed.on_plate).sum()),
              "unstable_but_held": int((~lin & fixed.stable).sum())}
    return out, detail


def bound_plot(results, detail, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fixed = results[0]
    ok = detail["lin"] & fixed.on_plate
    fig, ax = plt.subplots(figsize=(5.5, 4), constrained_layout=True)
    ax.loglog(fixed.max_mm[ok], detail["peak_mm"][ok], ".", ms=3, label="exact peak bound")
    ax.loglog(fixed.max_mm[ok], detail["ellipsoid_mm"][ok], ".", ms=3, alpha=0.5,
              label="ellipsoid (19)–(21)")
    lim = [0.3, max(1e3, float(np.nanmax(detail["ellipsoid_mm"][ok])) if ok.any() else 1e3)]
    ax.plot(lim, lim, "k--", lw=0.8, label="bound = measured")
    ax.set(xlabel="measured max |e| after T (mm)", ylabel="bound on |e| (mm)",
           title="The shipped set over Ξ: the bound (21) against the run")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="upper left")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(rows, nominal_rows, figures, slice_lines, detail, args, wall_s, command) -> str:
    def f(v):
        return f"{v:.2f}" if math.isfinite(v) else "fell off"

    lines = [
        "## Adaptation and the bound (21)", "",
        f"Command: `{command}` ({wall_s / 60:.1f} min wall).", "", machine.describe(),
        f"- {args.plants} plants of the Ξ test sample (seed {TEST_SEED}, the robustness "
        f"table's), {args.duration:g} s of the paper circle each; figures after T = 5 s "
        "from the true ball, as in \"Robustness over Ξ\".",
        "- The tuned sets: `python -m ballplate_studies.tune --controller C --budget 40 "
        "--train-plants 200 --test-plants 200 --nominal-jitter-limit 30 --tilt-settle-limit 5 "
        "--start config/ballplate.yaml --out config/tuned/remark2` for C = "
        "consecutive_rho4_integral_adaptive and, for a fair comparison, "
        "consecutive_rho4_integral (docs/tuning.md §16): the same budget, training sample "
        "(seed 101) and constraints, CMA-ES from the shipped set.",
        "", "| gain set | stable | RMS median / p90 / worst (mm) | jitter median (mrad) |",
        "|---|---:|---:|---:|"]
    for name, s in rows.items():
        lines.append(f"| {name} | {s['stable_share'] * 100:.1f} % | {f(s['rms_median_mm'])} / "
                     f"{f(s['rms_p90_mm'])} / {f(s['rms_worst_mm'])} | "
                     f"{s['jitter_median_mrad']:.0f} |")
    lines += ["", "The slices: the shipped fixed set against the tuned adaptive one (RMS median "
              "over the plants both hold on the plate):", "",
              "| slice | plants | fixed (mm) | adaptive (mm) | ratio | stable fixed / adaptive |",
              "|---|---:|---:|---:|---:|---:|", *slice_lines, "",
              "On the nominal rig (0.5 mm noise): " + "; ".join(
                  f"{n}: RMS {s['rms_worst_mm']:.2f} mm, max {s['max_worst_mm']:.2f} mm, "
                  f"jitter {s['jitter_median_mrad']:.1f} mrad" for n, s in nominal_rows.items()),
              "",
              f"The bound, for the shipped set: on the nominal rig the measured max is "
              f"{detail['measured_nominal_max_mm']:.2f} mm. Over Ξ the linearised loop is Schur "
              f"stable on {detail['lin'].mean() * 100:.1f} % of the plants; the linear verdict "
              f"matches the run's stable flag on {detail['agree'] * 100:.1f} % "
              f"({detail['lin_but_lost']} plants stable in the linear model lose the ball, "
              f"{detail['unstable_but_held']} unstable in it are held). Where the linear loop is "
              f"stable and the ball stays on, the exact peak bound is at least the measured "
              f"max on {detail['holds']} of {detail['held']} plants. "
              "[Plot](img/adaptive_bound.png).", "",
              "| figure | value | goal | met |", "|---|---:|---|---|"]
    for key, g in figures.items():
        v = "–" if g["value"] is None else f"{g['value']:.3g} {g['unit']}"
        met = "–" if g["met"] is None else ("met" if g["met"] else "NOT met")
        lines.append(f"| {key} | {v} | {g['goal'] or '–'} | {met} |")
    return "\n".join([*lines, ""])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=30.0, help="sim seconds per plant")
    ap.add_argument("--noise-s", type=float, default=600.0,
                    help="sim seconds of the noise-alone run (the ball held still)")
    ap.add_argument("--out", type=Path, default=None,
                    help="results directory (default: bench/ for a full run, none otherwise)")
    args = ap.parse_args(argv)
    full = args.plants >= 1000 and args.noise_s >= 600.0
    out = args.out or (ROOT / "bench" if full else None)
    extra = "" if full else " " + " ".join(argv or sys.argv[1:])
    command = "python bench/bench_adaptive.py" + extra
    t0 = time.perf_counter()
    variants = sample_xi(TEST_SEED, args.plants)
    csets = sets()
    print(f"bench_adaptive: {len(csets)} gain sets × {args.plants} plants × {args.duration:g} s",
          file=sys.stderr, flush=True)
    results = run_sets(csets, variants, args.duration, progress=lambda share: print(
        f"bench_adaptive: Ξ {share:.0%}", file=sys.stderr, flush=True))
    rows = {c.name: summarise(r) for c, r in zip(csets, results, strict=True)}
    figures, slice_lines = xi_figures(results, variants)
    print("bench_adaptive: the nominal rig and the noise-alone run", file=sys.stderr, flush=True)
    nominal, nominal_rows = nominal_figures(csets, args.duration, args.noise_s)
    figures.update(nominal)
    print("bench_adaptive: the bound on every plant", file=sys.stderr, flush=True)
    accel = reference_accel_bound(args.duration)
    bound, detail = bound_figures(csets, results, variants, accel, args.duration)
    figures.update(bound)
    text = markdown(rows, nominal_rows, figures, slice_lines, detail, args,
                    time.perf_counter() - t0, command)
    print(text)
    if out is not None:
        machine.update_results(figures, out / "results.json", replace_prefix="adaptive_")
        img = ROOT / "docs" / "img"
        bound_plot(results, detail, img / "adaptive_bound.png")
        machine.replace_section(ROOT / "docs" / "benchmarks.md", "adaptive", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
