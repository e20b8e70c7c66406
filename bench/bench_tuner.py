"""The tuner's optimizer against random search, at the same budget on the same plants.

Run: ``python bench/bench_tuner.py`` (500 training plants of Ξ, budget 40, the shipped
compensator's search space and constraints; the picks validated on 1,000 held-out
plants; writes bench/results.json and the "Tuner" section of docs/benchmarks.md), or
with ``--train-plants``, ``--test-plants``, ``--budget`` for a smaller run that only
prints. Both searches run side by side, one per core; each is deterministic.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine

from ballplate_studies.tune import (
    OPTIMIZERS,
    Objective,
    training_and_test_samples,
    tune,
    validate,
)

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER = "consecutive_rho4_integral"  # the shipped default's law and space
TRAIN_SEED, TEST_SEED = 101, 20261214     # the test plants: the robustness table's Ξ


def _search(job: tuple[str, int, int, int, int]) -> dict:
    optimizer, budget, n_train, n_test, seed = job
    train, test = training_and_test_samples(TRAIN_SEED, TEST_SEED, n_train, n_test)
    obj = Objective(nominal_jitter_limit_mrad=30.0, tilt_settle_limit_s=5.0)

    def show(done: int, cost: float, best: float) -> None:
        print(f"bench_tuner: {optimizer} {done}/{budget}: CVaR {cost:.4g} (best {best:.4g})",
              file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    result = tune(CONTROLLER, budget, seed, train, objective=obj, progress=show,
                  optimizer=optimizer)
    validate(result, test, obj)
    feasible = sum(1 for _, c in result.history if math.isfinite(c))
    return {"optimizer": optimizer, "best": result.best, "train_cvar": result.best_cost,
            "feasible": feasible, "test": result.test["tuned"],
            "wall_s": time.perf_counter() - t0}


def markdown(runs: list[dict], budget: int, n_train: int, n_test: int, command: str,
             wall_s: float) -> str:
    lines = ["## Tuner: CMA-ES against random search", "",
             f"Command: `{command}` ({wall_s / 60:.1f} min wall, the two searches side by "
             "side).", "", machine.describe(),
             f"- `{CONTROLLER}` (the shipped default's law and search space), feed-forward, "
             "outlier gate 8 mm, approach 0.3 m/s², constraints nominal jitter ≤ 30 mrad "
             "and 2° tilt settled within 5 s, as the shipped set was tuned;",
             f"- each search: exactly {budget} evaluations on the same {n_train} training "
             f"plants of Ξ (seed {TRAIN_SEED}), evaluation 0 the documented default; the "
             f"pick validated on {n_test} held-out plants (seed {TEST_SEED}, the robustness "
             "table's).", "",
             "| optimizer | feasible candidates | training CVaR | test CVaR | test stable "
             "| test RMS median / worst (mm) | test jitter median (mrad) |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in runs:
        t = r["test"]
        worst = f"{t['rms_worst_mm']:.2f}" if math.isfinite(t["rms_worst_mm"]) else "fell off"
        lines.append(f"| {r['optimizer']} | {r['feasible']} / {budget} | "
                     f"{r['train_cvar']:.4g} | {t['cvar']:.4g} | {t['stable_share']:.1%} | "
                     f"{t['rms_median_mm']:.2f} / {worst} | {t['jitter_median_mrad']:.0f} |")
    lines += ["", "Picks: " + "; ".join(
        f"{r['optimizer']}: " + ", ".join(f"{k} {v:.4g}" for k, v in r["best"].items())
        for r in runs), ""]
    return "\n".join(lines)


def results(runs: list[dict]) -> dict:
    by = {r["optimizer"]: r for r in runs}
    out = {}
    for name, r in by.items():
        for key, value in (("train_cvar", r["train_cvar"]), ("test_cvar", r["test"]["cvar"]),
                           ("test_stable_share", r["test"]["stable_share"])):
            out[f"tuner_{name}.{key}"] = {"value": value if math.isfinite(value) else None,
                                          "unit": "share" if "share" in key else "mm",
                                          "goal": None, "met": None}
    ratio = by["cmaes"]["train_cvar"] / by["random"]["train_cvar"]
    out["tuner_cmaes_over_random_train_cvar"] = {
        "value": ratio if math.isfinite(ratio) else None, "unit": "ratio",
        "goal": "report both (optimizer vs random search at equal budget)", "met": True}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=40)
    ap.add_argument("--train-plants", type=int, default=500)
    ap.add_argument("--test-plants", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1, help="search seed of both optimizers")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    jobs = [(opt, args.budget, args.train_plants, args.test_plants, args.seed)
            for opt in sorted(OPTIMIZERS)]
    with ProcessPoolExecutor(len(jobs), mp_context=multiprocessing.get_context("spawn")) as pool:
        runs = list(pool.map(_search, jobs))
    full = (args.budget, args.train_plants, args.test_plants, args.seed) == (40, 500, 1000, 1)
    command = "python bench/bench_tuner.py" + ("" if full else " " + " ".join(argv or sys.argv[1:]))
    text = markdown(runs, args.budget, args.train_plants, args.test_plants, command,
                    time.perf_counter() - t0)
    print(text)
    if full:
        machine.update_results(results(runs), ROOT / "bench" / "results.json",
                               replace_prefix="tuner_")
        machine.replace_section(ROOT / "docs" / "benchmarks.md", "tuner", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
