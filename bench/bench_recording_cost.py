"""What recording costs the demo: the same figures, and the lockstep speed-up.

Run: ``python bench/bench_recording_cost.py [--pairs N]`` in a shell where ``env.sh``
is sourced.  Runs ``make demo``'s runner N times with the recorder and N times with
``--no-record``, in pairs (each pair's order alternating) so that load from
elsewhere on the machine hits both alike, and compares the sim speed-up (median).
The tracking figures of the recorded runs (from their bags) are compared with the
ROS-free loop of the same parameters, which no recorder can disturb.  The speed-up
swings by ±20 % and more on a shared machine; the CPU seconds the graph's process
spends per simulated second (the plant's own figure, ``process_cpu_per_sim_s``) are
compared as well, and so is the share of the loop's wall time the plant's physics
step takes (``physics_share``): the same work in both runs, it slows down and speeds
up with the machine, so what recording adds to the loop shows as a drop in that
share.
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


def _median_interval(ratios: list[float], level: float = 0.95) -> tuple[float, float]:
    """Bootstrap interval of the median of ``ratios`` (10 000 resamples, fixed seed)."""
    import numpy as np

    draws = np.random.default_rng(0).choice(np.asarray(ratios), (10_000, len(ratios)))
    low, high = np.quantile(np.median(draws, axis=1), [(1 - level) / 2, (1 + level) / 2])
    return float(low), float(high)


def _within_pairs(label: str, recorded: list[float], unrecorded: list[float]) -> str:
    ratios = [r / n for r, n in zip(recorded, unrecorded, strict=True)]
    low, high = _median_interval(ratios)
    return (f"{label}, per pair, recorded / not recorded: median "
            f"{100 * (statistics.median(ratios) - 1):+.1f} % (95 % interval of the median "
            f"{100 * (low - 1):+.1f} % … {100 * (high - 1):+.1f} %; pairs from "
            f"{100 * (min(ratios) - 1):+.1f} % to {100 * (max(ratios) - 1):+.1f} %).")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=5)
    args = ap.parse_args(argv)
    from ballplate_bringup.demo import demo_setup
    from ballplate_studies.closed_loop import simulate
    from ballplate_studies.metrics import compute

    offline = compute(simulate(demo_setup("circle", "consecutive", seed=1), 30.0), 5.0)
    figures = ("sim_speedup", "plant_process_cpu_per_sim_s", "plant_physics_share")
    recorded, unrecorded = {f: [] for f in figures}, {f: [] for f in figures}
    rms = set()
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.pairs):
            # Which run of a pair goes first alternates, so that whatever the
            # previous run leaves behind (its post-processing, the machine's state)
            # precedes each kind equally often.
            if i % 2:
                n = demo(Path(tmp) / f"none{i}", 151 + 2 * i, "--no-record")
                r = demo(Path(tmp) / f"rec{i}", 150 + 2 * i)
            else:
                r = demo(Path(tmp) / f"rec{i}", 150 + 2 * i)
                n = demo(Path(tmp) / f"none{i}", 151 + 2 * i, "--no-record")
            for f in figures:
                recorded[f].append(r[f])
                unrecorded[f].append(n[f])
            rms.add((r["rms_error_mm"], r["max_error_mm"], r["samples"]))
            print(f"pair {i + 1}/{args.pairs}: {r['sim_speedup']:.2f}× recorded, "
                  f"{n['sim_speedup']:.2f}× not recorded; physics share "
                  f"{r['plant_physics_share']:.4f} / {n['plant_physics_share']:.4f}",
                  file=sys.stderr, flush=True)
    print("### What recording costs the demo (30 s of sim time, circle, consecutive)\n")
    print(machine.describe())
    print(f"- {args.pairs} pairs (order alternating) of `python -m ballplate_bringup.demo` "
          "with and without `--no-record`\n")
    print("| | median | min | max |")
    print("|---|---:|---:|---:|")
    rows = (("sim_speedup", "speed-up", "× real time", ".2f"),
            ("plant_process_cpu_per_sim_s", "CPU s of the graph's process per sim s", "", ".4f"),
            ("plant_physics_share", "share of the loop's time in the physics step", "", ".4f"))
    for f, label, unit, fmt in rows:
        for runs, which in ((recorded, "recorded"), (unrecorded, "not recorded")):
            v = runs[f]
            print(f"| {label}, {which}{f' ({unit})' if unit else ''} | "
                  f"{statistics.median(v):{fmt}} | {min(v):{fmt}} | {max(v):{fmt}} |")
    a, b = statistics.median(recorded["sim_speedup"]), statistics.median(unrecorded["sim_speedup"])
    print(f"\nMedian speed-up with the recorder: {100 * (a / b - 1):+.1f} % of the one without.")
    # The machine's own speed drifts by more than the effect (the same run varies by
    # ±25 % from minute to minute here), so the ratio within each pair, whose two
    # runs are seconds apart, says more than the ratio of the medians; and the
    # physics' share of the loop's time, the same work in both runs, is a yardstick
    # that moves with the machine: recording costs the loop the drop in that share.
    print(_within_pairs("Speed-up", recorded["sim_speedup"], unrecorded["sim_speedup"]))
    print(_within_pairs("CPU per sim second", recorded["plant_process_cpu_per_sim_s"],
                        unrecorded["plant_process_cpu_per_sim_s"]))
    print(_within_pairs("Physics share", recorded["plant_physics_share"],
                        unrecorded["plant_physics_share"]))
    # speed-up / share = sim seconds per second of the physics step: how fast the
    # machine ran the same code in each run.  Recording slows the physics itself only
    # through the machine (the recorder's process beside it); within pairs it
    # mostly measures the machine's own drift.
    def physics_speed(runs):
        return [v / s for v, s in zip(runs["sim_speedup"], runs["plant_physics_share"],
                                      strict=True)]
    print(_within_pairs("Physics step speed (speed-up / share)", physics_speed(recorded),
                        physics_speed(unrecorded)))
    same = rms == {(offline.rms_error_mm, offline.max_error_mm, offline.samples)}
    print(f"RMS / max error / samples of every recorded run equal the ROS-free loop's "
          f"({offline.rms_error_mm!r} mm, {offline.max_error_mm!r} mm, {offline.samples}): "
          f"{same}." + ("" if same else f" Runs gave: {sorted(rms)}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
