"""Lockstep speed-up: the composed graph, separate processes, the ROS-free loop.

Run: ``python bench/bench_lockstep.py [--runs N]`` in a shell where ``env.sh`` is
sourced (``make bench`` does it).  Alternates ``make demo``'s runner composed (the
default: plant, reference and controller in one ``compose`` process, the recorder
in another) and with ``--processes`` (one process per node), each recorded (as
``make demo`` runs) and with ``--no-record`` (the graph alone), N runs each, 30 s of
sim time each; the sim speed-up is sim seconds per wall second since t_0, as the
plant reports it (its last ``/diagnostics`` report of the run).  In the same run it times
``closed_loop.simulate`` (the same loop without ROS), the limit both approach.
Every recorded run must be bit-identical to that loop (an unrecorded one has no
bag to compare).  Goals: composed ≥ 40×, separate processes ≥ 20×, with and
without the recorder.  The medians go into bench/results.json.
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

GOALS = {"composed": 40.0, "processes": 20.0}


def demo(out: Path, domain: int, *extra: str) -> tuple[dict, float]:
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "ballplate_bringup.demo", "--out", str(out),
         "--domain-id", str(domain), *extra],
        capture_output=True, text=True, timeout=600,
    )
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        print(proc.stdout, proc.stderr, file=sys.stderr)
        raise SystemExit(1)
    (folder,) = out.iterdir()
    return json.loads((folder / "report.json").read_text()), wall


def ros_free_speedup(seconds: float = 30.0) -> float:
    from ballplate_bringup.demo import demo_setup
    from ballplate_studies.closed_loop import simulate

    setup = demo_setup("circle", "consecutive", seed=1)
    t0 = time.perf_counter()
    simulate(setup, seconds)
    return seconds / (time.perf_counter() - t0)


# (key, the runner's extra arguments, label, goal key)
VARIANTS = (
    ("composed", (), "composed graph (1 process + recorder)", "composed"),
    ("processes", ("--processes",), "separate processes (3 + recorder)", "processes"),
    ("composed_unrecorded", ("--no-record",), "composed graph, no recorder", "composed"),
    ("processes_unrecorded", ("--processes", "--no-record"),
     "separate processes, no recorder", "processes"),
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args(argv)
    rows: dict[str, list] = {key: [] for key, *_ in VARIANTS}
    free = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            for j, (key, extra, _, _) in enumerate(VARIANTS):
                r, wall = demo(Path(tmp) / f"{key}{i}", 150 + len(VARIANTS) * i + j, *extra)
                rows[key].append((r["sim_speedup"], wall, r.get("samples"),
                                  r["bit_identical_to_ros_free_loop"]))
                print(f"run {i + 1}/{args.runs} {key}: {r['sim_speedup']:.1f}× real time, "
                      f"{wall:.1f} s wall", file=sys.stderr, flush=True)
            free.append(ros_free_speedup())
    print("### Lockstep speed-up (make demo, 30 s of sim time)\n")
    print(machine.describe())
    print(f"- {args.runs} runs of each, alternating: `python -m ballplate_bringup.demo` "
          "(composed) and `… --processes`, each recorded (the recorder a process of its "
          "own) and with `--no-record`\n")
    print("| | median | min | max | goal | met |")
    print("|---|---:|---:|---:|---:|---|")
    medians = {}
    for key, _, label, goal in VARIANTS:
        speed = [r[0] for r in rows[key]]
        medians[key] = med = statistics.median(speed)
        print(f"| {label}, × real time | {med:.1f} | {min(speed):.1f} | {max(speed):.1f} "
              f"| ≥ {GOALS[goal]:g} | {'yes' if med >= GOALS[goal] else 'no'} |")
    print(f"| ROS-free loop (`closed_loop.simulate`), × real time | "
          f"{statistics.median(free):.1f} | {min(free):.1f} | {max(free):.1f} | limit | |")
    print(f"\nComposed / separate processes (medians): recorded "
          f"{medians['composed'] / medians['processes']:.2f}×, without the recorder "
          f"{medians['composed_unrecorded'] / medians['processes_unrecorded']:.2f}×.")
    results = {}
    for key, _, _, goal in VARIANTS:
        results[f"lockstep_{key}_speedup"] = {
            "value": medians[key], "unit": "× real time", "goal": f"≥ {GOALS[goal]:g}",
            "met": medians[key] >= GOALS[goal]}
    results["lockstep_ros_free_speedup"] = {
        "value": statistics.median(free), "unit": "× real time", "goal": None, "met": None}
    recorded = [r for key in ("composed", "processes") for r in rows[key]]
    identical = all(r[3] for r in recorded)
    results["lockstep_bit_identical_every_run"] = {
        "value": identical, "unit": "bool", "goal": "every run", "met": identical}
    machine.update_results(results)
    for key in ("composed", "processes"):
        samples = sorted({r[2] for r in rows[key]})
        same = all(r[3] for r in rows[key])
        print(f"{key}: samples per run {samples} (1501 = every t_k from 0 to 30 s); "
              f"bit-identical to the ROS-free loop in every run: {same}.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
