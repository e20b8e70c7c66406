"""Robustness over Ξ: each gain set on the same seeded sample of plants, and the goals.

Run: ``python bench/bench_robustness.py`` (1000 plants, 30 s each, writes
bench/results.json, docs/img/robustness_*.png and the "Robustness over Ξ" section of
docs/benchmarks.md) or ``--quick`` (100 plants; prints only, unless ``--out`` is given).
``make bench QUICK=1`` runs the quick one. Ξ is ``ballplate_sim.uncertainty``; the loop
and the figures are ``ballplate_studies.robustness``.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine
import numpy as np
import yaml

from ballplate_bringup.demo import DEFAULT_GRAPH, demo_setup, node_values
from ballplate_bringup.graph import load_graph
from ballplate_control.algorithms import build_config
from ballplate_sim.uncertainty import nominal_variant, sample_xi
from ballplate_studies.closed_loop import simulate
from ballplate_studies.distributed import run_sets_on
from ballplate_studies.distributed import workers as run_sets_on_workers
from ballplate_studies.robustness import (
    DELTA_M,
    TRANSIENT_S,
    ControllerSet,
    run_batch,
    run_sets,
    summarise,
    worst,
)
from ballplate_studies.tune import tilt_settle_s

ROOT = Path(__file__).resolve().parents[1]
#: The Ξ test sample's seed (the tuner's training sample would use another).
TEST_SEED = 20261214
UNITS = {"plants": "plants", "stable_share": "share", "rms_median_mm": "mm",
         "rms_p90_mm": "mm", "rms_worst_mm": "mm", "max_worst_mm": "mm",
         "jitter_median_mrad": "mrad", "saturation_share": "share",
         "plant_s_per_wall_s": "plant-s/wall-s"}


SHIPPED, PID = "consecutive ρ = 4, shipped default (tuner's pick)", "PID, tuned"


def configured_pair(algorithm: str, over: Path | None = None) -> tuple:
    """The (x, y) parameter sets of ``algorithm`` exactly as the controller node runs
    them from config/ballplate.yaml (as `make demo` starts it), with the values of the
    params file ``over`` on top."""
    extra = {}
    if over is not None:
        extra = yaml.safe_load(over.read_text())["/**/controller"]["ros__parameters"]
    values = node_values(load_graph(DEFAULT_GRAPH), "controller",
                         {"controller": {**extra, "algorithm": algorithm}})
    return build_config(values).params[algorithm]


def controller_sets() -> list[ControllerSet]:
    def pair(name, algo, over=None):
        return ControllerSet(name, algo, *configured_pair(algo, over))

    tuned = ROOT / "config" / "tuned"
    profiles = ROOT / "config" / "profiles"
    return [
        pair(SHIPPED, "consecutive"),
        pair("consecutive ρ = 3, tuner's pick", "consecutive",
             tuned / "consecutive_rho3_integral.yaml"),
        pair("consecutive ρ = 2, hand-picked profile", "consecutive",
             profiles / "rho2_soft.yaml"),
        pair(PID, "pid"),
        pair("LQR + Kalman, tuned", "lqr"),
        pair("consecutive, nominal-plant profile, FF off", "consecutive",
             profiles / "nominal_sim.yaml"),
    ]


def goal(value: float, unit: str, goal_text: str, met: bool) -> dict:
    return {"value": value if math.isfinite(value) else None, "unit": unit,
            "goal": goal_text, "met": bool(met)}


def nominal_figures(duration_s: float) -> dict:
    """The nominal-rig rows of the goals, all for the shipped default."""
    out = {}
    shipped = controller_sets()[0]
    nominal = [nominal_variant(seed=1, noise_std_m=0.0005)]
    r = run_batch(shipped, nominal, duration_s)
    s = summarise(r)
    out["nominal_circle_rms_mm"] = goal(s["rms_worst_mm"], "mm", "≤ 0.5",
                                        s["rms_worst_mm"] <= 0.5)
    out["nominal_circle_max_mm"] = goal(s["max_worst_mm"], "mm", "≤ 1.5",
                                        s["max_worst_mm"] <= 1.5)
    out["nominal_jitter_mrad"] = goal(s["jitter_median_mrad"], "mrad", "≤ 30",
                                      s["jitter_median_mrad"] <= 30.0)
    no_ff = [p.replace(feedforward=False) for p in (shipped.params_x, shipped.params_y)]
    fb = ControllerSet("shipped default, FF off", "consecutive", *no_ff)
    s_fb = summarise(run_batch(fb, nominal, duration_s))
    out["nominal_circle_feedback_only_integral_rms_mm"] = goal(
        s_fb["rms_worst_mm"], "mm", "≤ 1.5", s_fb["rms_worst_mm"] <= 1.5)
    settle = tilt_settle_s(shipped)  # the tuner's own tilt check, the same definition
    out["tilt_2deg_setpoint_settle_s"] = goal(settle, "s", "≤ 5 (within 1 mm)", settle <= 5.0)
    return out


def cdf_plot(res, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6), constrained_layout=True)
    for metric, label in ((res.rms_mm, "RMS |e|"), (res.max_mm, "max |e|")):
        v = np.sort(np.where(np.isfinite(metric), metric, 1e3))
        ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", label=label)
    ax.axvline(DELTA_M * 1e3, color="k", ls="--", lw=0.8, label="δ = 10 mm")
    ax.set(xscale="log", xlabel="error after T = 5 s (mm); fallen balls at 1000",
           ylabel="share of plants", title=res.name)
    ax.set_xlim(0.1, 1.2e3)
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="lower right")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _run_group(job: tuple[list[int], int, float, int]) -> list:
    indices, plants, duration_s, seed = job
    sets = controller_sets()
    names = ", ".join(sets[i].name.split(",")[0] for i in indices)

    def progress(share: float) -> None:
        print(f"bench_robustness: [{names}] {share:.0%}", file=sys.stderr, flush=True)

    return run_sets([sets[i] for i in indices], sample_xi(seed, plants), duration_s,
                    progress=progress)


def run(plants: int, duration_s: float, seed: int,
        scheduler: str | None = None) -> tuple[list, dict, dict]:
    """Every gain set on the same sample: the sets split into one group per core, each
    group one joint batch (``run_sets``: a set's figures are those it gets alone); or,
    with ``scheduler``, every set on chunks of the plants as tasks on that Dask cluster
    (``distributed.run_sets_on``: the same figures, bit for bit)."""
    if scheduler is not None:
        return _run_on_cluster(plants, duration_s, seed, scheduler)
    sets = controller_sets()
    workers = min(len(sets), os.cpu_count() or 1)
    groups = [list(range(len(sets)))[w::workers] for w in range(workers)]
    jobs = [(g, plants, duration_s, seed) for g in groups]
    print(f"bench_robustness: {len(sets)} gain sets × {plants} plants × {duration_s:g} s, "
          f"in {workers} joint batches", file=sys.stderr, flush=True)
    results = [None] * len(sets)
    t0 = time.perf_counter()
    if workers == 1:
        done = [_run_group(job) for job in jobs]
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            done = list(pool.map(_run_group, jobs))
    for group, group_results in zip(groups, done, strict=True):
        for i, res in zip(group, group_results, strict=True):
            results[i] = res
            print(f"bench_robustness: {sets[i].name}: stable {res.stable.mean():.1%}",
                  file=sys.stderr, flush=True)
    table_wall_s = time.perf_counter() - t0
    rows = {cset.name: summarise(res) for cset, res in zip(sets, results, strict=True)}
    print("bench_robustness: the nominal rows", file=sys.stderr, flush=True)
    figures = nominal_figures(duration_s)
    figures.update(throughput_figures(len(sets) * plants * duration_s, table_wall_s,
                                      workers, plants))
    return results, rows, figures


def _run_on_cluster(plants: int, duration_s: float, seed: int,
                    scheduler: str) -> tuple[list, dict, dict]:
    sets = controller_sets()
    print(f"bench_robustness: {len(sets)} gain sets × {plants} plants × {duration_s:g} s "
          f"on the Dask cluster at {scheduler}", file=sys.stderr, flush=True)

    def progress(share: float) -> None:
        print(f"bench_robustness: {share:.0%} of the tasks", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    results = run_sets_on(sets, sample_xi(seed, plants), duration_s, scheduler,
                          progress=progress)
    table_wall_s = time.perf_counter() - t0
    rows = {cset.name: summarise(res) for cset, res in zip(sets, results, strict=True)}
    figures = nominal_figures(duration_s)
    figures.update(throughput_figures(len(sets) * plants * duration_s, table_wall_s,
                                      len(run_sets_on_workers(scheduler)), plants))
    return results, rows, figures


def throughput_figures(plant_seconds: float, wall_s: float, workers: int,
                       plants: int) -> dict:
    """The table's throughput on every core, against one plant at a time on one core
    in this same run: the demo's ROS-free loop (``closed_loop.simulate``: plant, screen
    and the one-axis controllers on Python floats, as the nodes run them)."""
    setup, walls = demo_setup("circle", "consecutive"), []
    for _ in range(2):  # the faster of two: the first also pays for warming caches
        t0 = time.perf_counter()
        simulate(setup, 10.0)
        walls.append(time.perf_counter() - t0)
    one_at_a_time = 10.0 / min(walls)
    batched = plant_seconds / wall_s
    return {
        "xi_table_plant_s_per_wall_s": goal(batched, "plant-s/wall-s",
                                            f"≥ 3000 ({workers} cores)", batched >= 3000),
        "xi_table_wall_s": goal(wall_s, "s", "≤ 60 at 1,000 plants, all sets",
                                plants >= 1000 and wall_s <= 60),
        "one_plant_at_a_time_plant_s_per_wall_s": _figure(one_at_a_time, "plant-s/wall-s"),
        "xi_table_speedup_over_one_plant_at_a_time": _figure(batched / one_at_a_time,
                                                             "ratio"),
    }


def _figure(value: float, unit: str) -> dict:
    """A measured figure with no goal of its own."""
    return {"value": value, "unit": unit, "goal": None, "met": None}


def markdown(results, rows, nominal, plants, duration_s, seed, wall_s, command) -> str:
    lines = [
        "## Robustness over Ξ",
        "",
        f"Command: `{command}` ({wall_s / 60:.1f} min wall).",
        "",
        machine.describe(),
        f"- {plants} plants of Ξ (`ballplate_sim.uncertainty`, seed {seed}), "
        f"{duration_s:g} s of the paper circle each, h = 20 ms, full-fidelity plant;",
        f"  figures after T = {TRANSIENT_S:g} s from the ball's true position; stable = "
        f"on the plate and |e| < δ = {DELTA_M * 1e3:g} mm for every t ≥ T; jitter = RMS "
        "of the sample-to-sample change of the command vector; plant-s per wall-s: "
        "of the joint batch the set ran in (three sets on the same plants, one core), "
        "the plant's ODE compiled (`ballplate_sim.plant_ode`), every row's controller "
        "stepped at once (`ballplate_control.batch`).",
        "",
        "Ξ, per plant, drawn independently (uniform unless noted): solid or hollow ball, "
        "ball mass ×0.5–2 (log-uniform), linkage gain ×0.7–1.3, plate level error ±2° per "
        "axis, servo bandwidth ×0.5–2 (log-uniform) and slew ×0.5–1, 0–2 samples of extra "
        "command delay, screen noise 0.5–2 mm, quantisation from the native 0.36 mm to 1 mm, "
        "contact dropouts (0–5 % of samples start one, 1–3 samples long), rolling "
        "resistance c_rr 0–0.004, ball starting at rest anywhere within 70 % of the plate's "
        "half sizes; cross-axis coupling (30a)–(30d) always on. The sets are those of "
        "config/ (docs/tuning.md, \"The shipped default\"): chosen on Ξ samples drawn "
        "with other seeds (the tuner's training seed 101 and validation seed 202), never "
        "on this one. Every set but the nominal-plant profile has feed-forward, the "
        "outlier gate and the approach path on.",
        "",
        "| gain set | stable | RMS median / p90 / worst (mm) | worst max (mm) "
        "| jitter median (mrad) | saturated | plant-s per wall-s |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]

    def f(v):
        return f"{v:.2f}" if math.isfinite(v) else "fell off"

    for name, s in rows.items():
        lines.append(
            f"| {name} | {s['stable_share'] * 100:.1f} % | {f(s['rms_median_mm'])} / "
            f"{f(s['rms_p90_mm'])} / {f(s['rms_worst_mm'])} | {f(s['max_worst_mm'])} | "
            f"{s['jitter_median_mrad']:.0f} | {s['saturation_share'] * 100:.1f} % | "
            f"{s['plant_s_per_wall_s']:.0f} |")
    lines += ["", "Goals (docs: each met or not, with the figure):", "",
              "| figure | value | goal | met |", "|---|---:|---|---|"]
    for key, g in goals(rows, nominal).items():
        v = "–" if g["value"] is None else f"{g['value']:.3g} {g['unit']}"
        met = "–" if g["met"] is None else ("met" if g["met"] else "NOT met")
        lines.append(f"| {key} | {v} | {g['goal'] or '–'} | {met} |")
    lines += ["", "The five worst plants per gain set (by RMS):", ""]
    for res in results:
        lines.append(f"- **{res.name}**")
        for v, rms, mx in worst(res):
            figs = f"RMS {rms:.2f} mm, max {mx:.2f} mm" if math.isfinite(rms) else "fell off"
            lines.append(f"  - #{v.index}: {figs} — {v.describe()}")
    lines += ["", "CDF plots: " + ", ".join(
        f"[{r.name}](img/{_slug(r.name)}.png)" for r in results), ""]
    return "\n".join(lines)


def _slug(name: str) -> str:
    keep = "".join(c if c.isascii() and c.isalnum() else "_"
                   for c in name.lower().replace("ω_i", "integral"))
    return "robustness_" + "_".join(p for p in keep.split("_") if p)[:60]


def goals(rows: dict, nominal: dict) -> dict:
    shipped = rows[SHIPPED]
    pid = rows[PID]
    out = dict(nominal)
    out["xi_stable_share_consecutive"] = goal(shipped["stable_share"] * 100, "%", "100 %",
                                              shipped["stable_share"] == 1.0)
    ratio = shipped["rms_worst_mm"] / pid["rms_worst_mm"] if math.isfinite(
        pid["rms_worst_mm"]) else math.nan
    out["xi_worst_rms_consecutive_over_pid"] = goal(
        ratio, "ratio", "≤ 0.5 (shipped default vs the tuned PID)",
        math.isfinite(ratio) and ratio <= 0.5)
    return out


def write_outputs(results, rows, nominal, text: str, out_dir: Path, docs: Path | None) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    # One key per figure: the goal rows, then every table cell (no goal of its own).
    data = dict(goals(rows, nominal))
    for name, s in rows.items():
        for key, v in s.items():
            data[f"{_slug(name)}.{key}"] = {"value": v if math.isfinite(v) else None,
                                            "unit": UNITS[key], "goal": None, "met": None}
    machine.update_results(data, out_dir / "results.json", replace_prefix="robustness_")
    img = (docs.parent / "img") if docs is not None else out_dir
    img.mkdir(parents=True, exist_ok=True)
    for old in img.glob("robustness_*.png"):  # sets no longer in the table
        old.unlink()
    for res in results:
        cdf_plot(res, img / f"{_slug(res.name)}.png")
    if docs is not None:
        machine.replace_section(docs, "robustness", text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="100 plants, print only")
    ap.add_argument("--plants", type=int, default=None)
    ap.add_argument("--duration", type=float, default=30.0, help="sim seconds per plant")
    ap.add_argument("--seed", type=int, default=TEST_SEED)
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run the table on the Dask cluster at this scheduler (tcp://host:port)")
    ap.add_argument("--out", type=Path, default=None,
                    help="write results.json and plots here (full run: bench/)")
    args = ap.parse_args(argv)
    plants = args.plants or (100 if args.quick else 1000)
    t0 = time.perf_counter()
    try:
        results, rows, nominal = run(plants, args.duration, args.seed, args.scheduler)
    except OSError as exc:  # the cluster: no scheduler there, or it went away
        print(f"bench_robustness: the Dask scheduler {args.scheduler}: {exc}",
              file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    command = "python bench/bench_robustness.py" + (" --quick" if args.quick else "")
    if args.plants is not None:
        command += f" --plants {plants}"
    if args.duration != 30.0:
        command += f" --duration {args.duration:g}"
    if args.scheduler is not None:
        command += f" --scheduler {args.scheduler}"
    text = markdown(results, rows, nominal, plants, args.duration, args.seed, wall, command)
    print(text)
    full = not args.quick and args.plants is None and args.out is None and not args.scheduler
    if full:
        write_outputs(results, rows, nominal, text, ROOT / "bench", ROOT / "docs" / "benchmarks.md")
    elif args.out is not None:
        write_outputs(results, rows, nominal, text, args.out, None)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
