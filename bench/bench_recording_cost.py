"""What recording costs the demo: the same figures, and the lockstep speed-up.

Run: ``python bench/bench_recording_cost.py [--pairs N]`` in a shell where ``env.sh``
is sourced.  Runs ``make demo``'s runner N times with the recorder and N times with
``--no-record``, alternating so that load from elsewhere on the machine hits both
alike, and compares the sim speed-up (median).  The tracking figures of the
recorded runs (from their bags) are compared with the ROS-free loop of the same
parameters, which no recorder can disturb.  The speed-up swings by ±20 % and more
on a shared machine; the CPU seconds the graph's process spends per simulated
second (the plant's own figure, ``process_cpu_per_sim_s``) are compared as well.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import machine  # noqa: E402


def demo(out: Path, domain: int, *extra: str) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "ballplate_bringup.demo", "--out", str(out),
         "--domain-id", str(domain), *extra], capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise SystemExit(f"demo failed:\n{proc.stdout}\n{proc.stderr}")
    (folder,) = out.iterdir()
    return json.loads((folder / "report.json").read_text())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=5)
    args = ap.parse_args(argv)
    from ballplate_bringup.closed_loop import simulate
    from ballplate_bringup.demo import demo_setup
    from ballplate_bringup.metrics import compute

    offline = compute(simulate(demo_setup("circle", "consecutive", seed=1), 30.0), 5.0)
    with_rec, without, rms = [], [], set()
    cpu_rec, cpu_none = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.pairs):
            r = demo(Path(tmp) / f"rec{i}", 150 + 2 * i)
            n = demo(Path(tmp) / f"none{i}", 151 + 2 * i, "--no-record")
            with_rec.append(r["sim_speedup"])
            without.append(n["sim_speedup"])
            cpu_rec.append(r["plant_process_cpu_per_sim_s"])
            cpu_none.append(n["plant_process_cpu_per_sim_s"])
            rms.add((r["rms_error_mm"], r["max_error_mm"], r["samples"]))
            print(f"pair {i + 1}/{args.pairs}: {r['sim_speedup']:.2f}× recorded, "
                  f"{n['sim_speedup']:.2f}× not recorded", file=sys.stderr, flush=True)
    a, b = statistics.median(with_rec), statistics.median(without)
    print("### What recording costs the demo (30 s of sim time, circle, consecutive)\n")
    print(machine.describe())
    print(f"- {args.pairs} alternating pairs of `python -m ballplate_bringup.demo` with and "
          "without `--no-record`\n")
    print("| | median | min | max |")
    print("|---|---:|---:|---:|")
    print(f"| speed-up, recorded (× real time) | {a:.2f} | {min(with_rec):.2f} | "
          f"{max(with_rec):.2f} |")
    print(f"| speed-up, not recorded (× real time) | {b:.2f} | {min(without):.2f} | "
          f"{max(without):.2f} |")
    print(f"| CPU s of the graph's process per sim s, recorded | {statistics.median(cpu_rec):.4f}"
          f" | {min(cpu_rec):.4f} | {max(cpu_rec):.4f} |")
    print(f"| CPU s of the graph's process per sim s, not recorded | "
          f"{statistics.median(cpu_none):.4f} | {min(cpu_none):.4f} | {max(cpu_none):.4f} |")
    print(f"\nMedian speed-up with the recorder: {100 * (a / b - 1):+.1f} % of the one without.")
    # The machine's own speed drifts by more than the effect (the same run varies by
    # ±20 % from minute to minute here), so the ratio within each pair, whose two
    # runs are seconds apart, says more than the ratio of the medians.
    ratios = [r / n for r, n in zip(with_rec, without, strict=True)]
    print(f"Per pair, recorded / not recorded: median "
          f"{100 * (statistics.median(ratios) - 1):+.1f} % (pairs from "
          f"{100 * (min(ratios) - 1):+.1f} % to {100 * (max(ratios) - 1):+.1f} %).")
    cpu = [r / n for r, n in zip(cpu_rec, cpu_none, strict=True)]
    print(f"CPU per sim second, per pair, recorded / not recorded: median "
          f"{100 * (statistics.median(cpu) - 1):+.1f} % (pairs from {100 * (min(cpu) - 1):+.1f} %"
          f" to {100 * (max(cpu) - 1):+.1f} %).")
    same = rms == {(offline.rms_error_mm, offline.max_error_mm, offline.samples)}
    print(f"RMS / max error / samples of every recorded run equal the ROS-free loop's "
          f"({offline.rms_error_mm!r} mm, {offline.max_error_mm!r} mm, {offline.samples}): "
          f"{same}." + ("" if same else f" Runs gave: {sorted(rms)}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
