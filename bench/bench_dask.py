"""The robustness sweep on a real Dask cluster of 1 and of 2 workers, against this
process alone, in one run: the speed-up, and the figures equal bit for bit.

Run: ``python bench/bench_dask.py`` (200 plants × 30 s × the six gain sets of the
robustness table; writes bench/results.json and the "Dask" section of
docs/benchmarks.md). Each cluster is a ``dask scheduler`` and single-threaded ``dask
worker`` processes started on this machine (``ballplate_studies.distributed
.local_cluster``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_robustness
import machine

from ballplate_sim.uncertainty import sample_xi
from ballplate_studies.distributed import local_cluster, run_sets_on

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("stable", "rms_mm", "max_mm", "jitter_mrad", "saturation_share")


def _same(a: list, b: list) -> bool:
    return all(getattr(x, f).tobytes() == getattr(y, f).tobytes()
               for x, y in zip(a, b, strict=True) for f in FIELDS)


def measure(plants: int, duration_s: float, chunk: int) -> dict:
    sets, variants = bench_robustness.controller_sets(), sample_xi(20261214, plants)
    plant_s = len(sets) * plants * duration_s
    t0 = time.perf_counter()
    local = run_sets_on(sets, variants, duration_s)
    walls = {"local": time.perf_counter() - t0}
    same = {}
    with tempfile.TemporaryDirectory() as logs:
        for n in (1, 2):
            with local_cluster(n, Path(logs) / f"cluster{n}") as address:
                print(f"bench_dask: {n} worker(s) at {address}", file=sys.stderr, flush=True)
                t0 = time.perf_counter()
                remote = run_sets_on(sets, variants, duration_s, address, chunk=chunk)
                walls[f"{n} workers"] = time.perf_counter() - t0
                same[n] = _same(local, remote)
    return {"walls": walls, "same": same, "plant_s": plant_s}


def markdown(m: dict, plants: int, duration_s: float, chunk: int, command: str) -> str:
    w = m["walls"]
    lines = ["## Dask: the sweep on a cluster", "", f"Command: `{command}`.", "",
             machine.describe(),
             f"- the six gain sets of the robustness table on {plants} plants of Ξ "
             f"(seed 20261214), {duration_s:g} s each: {m['plant_s']:.0f} plant-seconds; "
             f"on a cluster in tasks of {chunk} plants × every set "
             "(`ballplate_studies.distributed.run_sets_on`);",
             "- each cluster a real `dask scheduler` and single-threaded `dask worker` "
             "processes on this machine, started for the run.", "",
             "| where | wall (s) | plant-s per wall-s | vs this process alone "
             "| figures bit-identical to it |", "|---|---:|---:|---:|---|"]
    for key, wall in w.items():
        n = None if key == "local" else int(key.split()[0])
        same = "–" if n is None else ("yes" if m["same"][n] else "NO")
        lines.append(f"| {'this process alone' if n is None else key} | {wall:.1f} | "
                     f"{m['plant_s'] / wall:.0f} | {w['local'] / wall:.2f}× | {same} |")
    lines += ["", f"Speed-up from 1 to 2 workers: {w['1 workers'] / w['2 workers']:.2f}× "
              "on this 2-core machine.", "",
              "On a real cluster: start `dask scheduler` on one machine and `dask worker "
              "tcp://<scheduler>:8786` on each of the others, each from an install of this "
              "project (`make setup`, then `source env.sh`); then give `--scheduler "
              "tcp://<scheduler>:8786` to `python -m ballplate_studies.tune` or "
              "`python bench/bench_robustness.py`. The figures do not depend on where the "
              "tasks ran.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=200)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--chunk", type=int, default=100, help="plants per task")
    args = ap.parse_args(argv)
    m = measure(args.plants, args.duration, args.chunk)
    full = (args.plants, args.duration, args.chunk) == (200, 30.0, 100)
    command = "python bench/bench_dask.py" + ("" if full else " " + " ".join(argv or sys.argv[1:]))
    text = markdown(m, args.plants, args.duration, args.chunk, command)
    print(text)
    if full:
        w = m["walls"]
        speedup = w["1 workers"] / w["2 workers"]
        machine.update_results({
            "dask_speedup_1_to_2_workers": {"value": speedup, "unit": "ratio",
                                            "goal": "report (2 cores)", "met": True},
            "dask_bit_identical_to_local": {"value": float(all(m["same"].values())),
                                            "unit": "bool", "goal": "every run",
                                            "met": all(m["same"].values())},
        }, ROOT / "bench" / "results.json", replace_prefix="dask_")
        machine.replace_section(ROOT / "docs" / "benchmarks.md", "dask", text)
    return 0 if all(m["same"].values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
