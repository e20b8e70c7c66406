"""Which plants of Ξ no fixed gain set can hold: each plant the shipped set loses gets a
set tuned for it alone, with the tuner's budget; if even that set loses it, the plant
is beyond a fixed law at this servo limit.

Run: ``python bench/bench_holdable.py`` (the robustness table's 1,000 plants, 30 s
each; writes bench/results.json and the "Holdable" section of docs/benchmarks.md), or
``--plants N`` for a smaller run that only prints. The per-plant searches run on every
core. A per-plant search has no nominal-rig constraints (jitter, tilt): they are about
the nominal rig, and the question here is only whether any fixed set holds this one.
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

import bench_robustness
import machine

from ballplate_sim.uncertainty import sample_xi
from ballplate_studies.robustness import run_batch
from ballplate_studies.tune import Objective, Shaping, build, tune  # Shaping(): shipped

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER = "consecutive_rho4_integral"  # the shipped default's law and search space
BUDGET = 40                               # the tuner's budget (docs/tuning.md)
DURATION_S = 30.0


def _tune_for(job: tuple[int, int]) -> dict:
    """Tune for plant ``index`` of the sample alone; is it held then?"""
    index, plants = job
    plant = sample_xi(bench_robustness.TEST_SEED, plants)[index]
    result = tune(CONTROLLER, BUDGET, seed=1, train=[plant],
                  objective=Objective(duration_s=DURATION_S))
    res = run_batch(build(CONTROLLER, result.best, True, Shaping()), [plant], DURATION_S)
    print(f"bench_holdable: plant #{plant.index}: "
          f"{'held' if res.stable[0] else 'not held'} by its own set "
          f"(RMS {res.rms_mm[0]:.2f} mm)", file=sys.stderr, flush=True)
    return {"index": plant.index, "held": bool(res.stable[0]), "rms_mm": float(res.rms_mm[0]),
            "max_mm": float(res.max_mm[0]), "best": result.best,
            "describe": plant.describe()}


def run(plants: int) -> tuple[float, list[dict]]:
    shipped = bench_robustness.controller_sets()[0]
    res = run_batch(shipped, sample_xi(bench_robustness.TEST_SEED, plants), DURATION_S)
    lost = [i for i in range(plants) if not res.stable[i]]
    print(f"bench_holdable: the shipped set loses {len(lost)} of {plants}; tuning for "
          "each alone", file=sys.stderr, flush=True)
    workers = min(os.cpu_count() or 1, max(len(lost), 1))
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        found = list(pool.map(_tune_for, [(i, plants) for i in lost]))
    return float(res.stable.mean()), found


def markdown(share: float, found: list[dict], plants: int, command: str,
             wall_s: float) -> str:
    beyond = [f for f in found if not f["held"]]
    holdable = plants - len(beyond)
    held_by_shipped = round(share * plants)
    lines = ["## Holdable: which plants no fixed gain set holds", "",
             f"Command: `{command}` ({wall_s / 60:.1f} min wall).", "", machine.describe(),
             f"- the robustness table's {plants} plants of Ξ, {DURATION_S:g} s of the paper "
             "circle, the shipped default;",
             f"- for each plant it loses, `{CONTROLLER}` tuned for that plant alone (CMA-ES, "
             f"budget {BUDGET}, shipped shaping and feed-forward, no nominal-rig "
             "constraints); held = on the plate and |e| < 10 mm after 5 s.", "",
             "| figure | value |", "|---|---:|",
             f"| plants the shipped set holds | {held_by_shipped} of {plants} "
             f"({share:.1%}) |",
             f"| lost plants a set tuned for them holds | {len(found) - len(beyond)} of "
             f"{len(found)} |",
             f"| plants no fixed set found holds | {len(beyond)} |",
             f"| stable share over the plants some fixed set holds | "
             f"{held_by_shipped / holdable:.1%} of {holdable} |", "",
             "The plants no set tuned for them alone holds (in this search: a budget of 40 from "
             "the default, not a proof that no fixed set exists):", ""]
    lines += [f"- #{f['index']}: " + (f"RMS {f['rms_mm']:.2f} mm, max {f['max_mm']:.2f} mm"
                                      if math.isfinite(f["rms_mm"]) else "fell off")
              + f" — {f['describe']}" for f in beyond] or ["- none"]
    return "\n".join([*lines, ""])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=1000)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    share, found = run(args.plants)
    full = args.plants == 1000
    command = "python bench/bench_holdable.py" + ("" if full else f" --plants {args.plants}")
    text = markdown(share, found, args.plants, command, time.perf_counter() - t0)
    print(text)
    if full:
        beyond = sum(1 for f in found if not f["held"])
        holdable = args.plants - beyond
        over = round(share * args.plants) / holdable
        machine.update_results({
            "holdable_plants_no_fixed_set_holds": {"value": beyond, "unit": "plants",
                                                   "goal": None, "met": None},
            "holdable_stable_share_consecutive": {
                "value": over * 100, "unit": "%",
                "goal": "100 % of the plants some fixed set holds", "met": over == 1.0},
        }, ROOT / "bench" / "results.json", replace_prefix="holdable_")
        machine.replace_section(ROOT / "docs" / "benchmarks.md", "holdable", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
