"""Lockstep speed-up of the whole multi-process graph (docs/benchmarks.md, runtime).

Run: ``python bench/bench_lockstep.py [--runs N]`` in a shell where ``env.sh`` is
sourced (``make bench`` does it).  Starts ``make demo``'s runner N times (30 s of sim
time each: plant in lockstep, reference, controller and the runner's recorder, four
processes on this machine) and reports the sim speed-up (sim seconds per wall
second, measured by the runner between the first and last sample), the wall time of
a whole run including start-up, and whether every sample arrived.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import machine


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            out = Path(tmp) / str(i)
            t0 = time.monotonic()
            proc = subprocess.run(
                [sys.executable, "-m", "ballplate_bringup.demo", "--out", str(out),
                 "--domain-id", str(150 + i)],
                capture_output=True, text=True, timeout=600,
            )
            wall = time.monotonic() - t0
            if proc.returncode != 0:
                print(proc.stdout, proc.stderr, file=sys.stderr)
                return 1
            (folder,) = out.iterdir()
            r = json.loads((folder / "report.json").read_text())
            rows.append((r["sim_speedup"], wall, r["samples"], r["rms_error_mm"]))
            print(f"run {i + 1}/{args.runs}: {r['sim_speedup']:.1f}× real time, "
                  f"{wall:.1f} s wall", file=sys.stderr, flush=True)
    speed = [r[0] for r in rows]
    print("### Lockstep graph speed-up (make demo, 30 s of sim time)\n")
    print(machine.describe())
    print(f"- {args.runs} runs of `python -m ballplate_bringup.demo` (4 processes)\n")
    print("| | median | min | max |")
    print("|---|---:|---:|---:|")
    print(f"| sim speed-up (× real time) | {statistics.median(speed):.1f} | {min(speed):.1f} "
          f"| {max(speed):.1f} |")
    walls = [r[1] for r in rows]
    print(f"| wall time of a run incl. start-up (s) | {statistics.median(walls):.1f} | "
          f"{min(walls):.1f} | {max(walls):.1f} |")
    samples = {r[2] for r in rows}
    rms = {round(r[3], 9) for r in rows}
    print(f"\nSamples per run: {sorted(samples)} (1501 = every t_k from 0 to 30 s); "
          f"RMS error identical in every run: {len(rms) == 1}.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
