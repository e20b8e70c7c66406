"""The serial-path demos quiet and beside the load harness, in one run: the RMS error
against the simulated demo's, and the commands too late for their servo frame.

Run: ``python bench/bench_realtime_load.py [--runs 1]`` in a shell where ``env.sh``
is sourced (writes bench/results.json and the "Real time beside other work" section
of docs/benchmarks.md).  For ``RIG=emulated`` and ``RIG=simavr`` in turn: the 30 s
demo (``ballplate_bringup.emulated_demo``) alone, then with ``load_harness.py``
running beside it (another lockstep graph recording to disk, short-lived ROS
processes on the demo's own domain, the unit suite on every core and a disk writer).
Each demo runs in a ROS domain this bench leases, which the harness's short-lived
processes join.  The goals are issue 27's: ≤ 1.2× (emulated) and ≤ 1.3× (simavr) the
simulated demo's RMS beside the harness.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine
from load_harness import LOADS, LoadHarness

from ballplate_common import realtime
from ballplate_common.domains import DomainLease

ROOT = Path(__file__).resolve().parents[1]
GOALS = {"emulator": 1.2, "simavr": 1.3}
RIG_NAMES = {"emulator": "emulated", "simavr": "simavr"}


class DemoNotRunError(RuntimeError):
    """A demo that wrote no report (its stderr says why)."""


def demo_run(device: str, domain: int, out: Path) -> dict:
    """One 30 s serial-path demo; its report, with the late commands where known and
    the CPU time the hypervisor stole meanwhile."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    stolen_before = machine.stolen_cpu_s()
    proc = subprocess.run([sys.executable, "-m", "ballplate_bringup.emulated_demo",
                           "--device", device, "--out", str(out), "--domain-id", str(domain)],
                          capture_output=True, text=True, timeout=600, env=env)
    stolen = machine.stolen_cpu_s() - stolen_before
    reports = list(out.glob("*/report.json"))
    if not reports:  # a run that fails its bound still reports: this one never ran
        raise DemoNotRunError(f"the {device} demo exited with {proc.returncode} and wrote "
                              f"no report:\n{proc.stderr[-2000:]}")
    report = json.loads(reports[0].read_text())
    log = reports[0].parent / "logs" / "simavr_rig.log"
    late = re.search(r"(\d+) of (\d+) commands came too late",
                     log.read_text()) if log.exists() else None
    report["late_commands"] = [int(late[1]), int(late[2])] if late else None
    report["exit_code"] = proc.returncode
    report["steal_s"] = stolen
    return report


def cases(each: bool) -> dict[str, tuple[str, ...]]:
    """What runs beside the demo, by name: nothing, the whole harness, and with
    ``each`` every load of it alone (to find which one disturbs the loop)."""
    out = {"nothing": (), "the load harness": LOADS}
    if each:
        out.update({f"{load} alone": (load,) for load in LOADS})
    return out


def measure(runs: int, each: bool) -> dict:
    lease = DomainLease()
    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench-realtime-load-") as tmp:
        for device in ("emulator", "simavr"):
            for beside, loads in cases(each).items():
                for i in range(runs):
                    domain = lease.claim()
                    folder = Path(tmp) / f"{device}-{beside.replace(' ', '_')}-{i}"
                    folder.mkdir()
                    print(f"bench_realtime_load: {device} beside {beside}, run {i + 1}",
                          file=sys.stderr, flush=True)
                    if not loads:
                        r = demo_run(device, domain, folder)
                    else:
                        with LoadHarness(domain, loads=loads) as harness:
                            r = demo_run(device, domain, folder)
                            r["harness_runs"] = dict(harness.runs)
                    out.setdefault(device, {}).setdefault(beside, []).append(r)
    lease.release()
    return out


def _row(device: str, beside: str, r: dict) -> str:
    late = r["late_commands"]
    late_text = f"{late[0]} of {late[1]}" if late else "–"
    ratio = r.get("rms_ratio_to_sim")
    return (f"| {RIG_NAMES[device]} | {beside} | {r.get('rms_error_mm', float('nan')):.2f} | "
            f"{r.get('max_error_mm', float('nan')):.2f} | "
            f"{ratio if ratio is None else f'{ratio:.2f}'} | {late_text} | "
            f"{r['steal_s']:.2f} | {r.get('failure') or 'none'} |")


def markdown(m: dict, command: str) -> str:
    lines = ["## Real time beside other work", "", f"Command: `{command}`.", "",
             machine.describe(),
             "- each row one 30 s serial-path demo (`make demo RIG=…`), the ratio against "
             "the simulated demo's loop at the same gains (0.81 mm); beside the load "
             "harness (`bench/load_harness.py`): another lockstep graph recording to "
             "disk, short-lived ROS processes joining the demo's own domain once a second, "
             "the unit suite on every core and a disk writer; the loop's nodes at "
             f"SCHED_FIFO {realtime.HOST_PRIORITY} and the device at "
             f"{realtime.DEVICE_PRIORITY} where allowed (each log says which)",
             "- stolen CPU s: the time the hypervisor took from this VM's CPUs during "
             "the run (/proc/stat), when nothing inside it runs, whatever its priority", "",
             "| rig | beside | RMS mm | max mm | ratio | late commands (simavr's count) | "
             "stolen CPU s | failure |", "|---|---|---:|---:|---:|---|---:|---|"]
    for device, by in m.items():
        for beside, reports in by.items():
            lines += [_row(device, beside, r) for r in reports]
    lines.append("")
    for device, goal in GOALS.items():
        worst = max(r.get("rms_ratio_to_sim") or float("inf")
                    for r in m[device]["the load harness"])
        lines.append(f"- goal: {RIG_NAMES[device]} beside the harness ≤ {goal:g}× the "
                     f"simulated demo: worst {worst:.2f}×, "
                     f"{'met' if worst <= goal else 'not met'}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=1, help="runs of each case (default 1)")
    ap.add_argument("--each", action="store_true",
                    help="also beside each load of the harness alone")
    args = ap.parse_args(argv)
    try:
        m = measure(args.runs, args.each)
    except DemoNotRunError as exc:
        print(f"bench_realtime_load: {exc}", file=sys.stderr)
        return 1
    command = "python bench/bench_realtime_load.py" + (
        f" --runs {args.runs}" if args.runs != 1 else "") + (" --each" if args.each else "")
    text = markdown(m, command)
    print(text)
    entries = {}
    for device, goal in GOALS.items():
        for beside in ("nothing", "the load harness"):
            worst = max(r.get("rms_ratio_to_sim") or float("inf") for r in m[device][beside])
            key = f"realtime_load.{RIG_NAMES[device]}.{beside.replace(' ', '_')}.rms_ratio"
            entries[key] = {"value": round(worst, 3), "unit": "× simulated demo RMS",
                            "goal": goal if beside != "nothing" else None,
                            "met": worst <= goal if beside != "nothing" else None}
    machine.update_results(entries, replace_prefix="realtime_load.")
    machine.replace_section(ROOT / "docs" / "benchmarks.md", "realtime_load", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
