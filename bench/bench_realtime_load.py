"""The serial-path demos quiet and beside the load harness, in one run: the RMS error
against the simulated demo's, the commands too late for their servo frame, and where
each sample's time went on its way through the loop (ballplate_common.hops).

Run: ``python bench/bench_realtime_load.py [--runs 1]`` in a shell where ``env.sh``
is sourced (writes bench/results.json and the "Real time beside other work" section
of docs/benchmarks.md).  For ``RIG=emulated`` and ``RIG=simavr`` in turn: the
demo (``ballplate_bringup.emulated_demo``, ``--duration`` s, 60 by default) alone,
then with ``load_harness.py`` running beside it (another lockstep graph recording to
disk, short-lived ROS processes on the demo's own domain, the unit suite on every core
and a disk writer).
Each demo runs in a ROS domain this bench leases, which the harness's short-lived
processes join.  The goals are issue 27's, beside the harness: ≤ 1.2× (emulated) and
≤ 1.3× (simavr) the simulated demo's RMS, no deadline misses and a sample → command
p99 of at most 5 ms.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine
from load_harness import LOADS, LoadHarness

from ballplate_bringup.rigs import FASTDDS_TRANSPORTS
from ballplate_common import realtime
from ballplate_common.domains import DomainLease
from ballplate_common.hops import LOOP_MARKS

ROOT = Path(__file__).resolve().parents[1]
GOALS = {"emulator": 1.2, "simavr": 1.3}
P99_GOAL_MS = 5.0  # sample → command, beside the harness
DEFAULT_DURATION_S = 60.0  # the deadline-miss goal's window
RIG_NAMES = {"emulator": "emulated", "simavr": "simavr"}


class DemoNotRunError(RuntimeError):
    """A demo that wrote no report (its stderr says why)."""


#: The /diagnostics status name of each node that marks a sample's way.
STATUS_NAMES = {"driver": "serial bridge", "controller": "controller"}


def last_diagnostics(bag_dir: Path) -> dict[str, dict[str, str]]:
    """The last /diagnostics values the bag holds of each status name's node."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from ballplate_bag.bag_io import open_bag

    last: dict[str, dict[str, str]] = {}
    for m in open_bag(bag_dir).messages({"/diagnostics"}):
        for status in deserialize_message(m.data, DiagnosticArray).status:
            last[status.name.split(": ")[-1]] = {kv.key: kv.value for kv in status.values}
    return last


def loop_figures(bag_dir: Path) -> dict:
    """Each hop mark's p50 and p99 (ms, None where not reported), and the driver's late
    commands (count, share), from the run's last diagnostics."""
    diag = last_diagnostics(bag_dir)
    hops = {}
    for node, mark in LOOP_MARKS:
        values = diag.get(STATUS_NAMES[node], {})
        got = [values.get(f"{mark}_p{q}_ms", "n/a") for q in (50, 99)]
        hops[mark] = None if "n/a" in got else [float(v) for v in got]
    driver = diag.get(STATUS_NAMES["driver"], {})
    late = (int(driver["late_commands"]), float(driver["late_command_share"])) \
        if "late_commands" in driver else None
    return {"hops_ms": hops, "driver_late": late}


def demo_run(device: str, domain: int, out: Path, duration_s: float,
             loop_transports: str | None = None) -> dict:
    """One serial-path demo (its loop on Fast DDS's ``loop_transports``, None: the
    demo's own choice); its report, with the late commands where known, where each
    sample's time went, and the CPU time the hypervisor stole meanwhile."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    if loop_transports is not None:
        env[FASTDDS_TRANSPORTS] = loop_transports
    stolen_before = machine.stolen_cpu_s()
    proc = subprocess.run([sys.executable, "-m", "ballplate_bringup.emulated_demo",
                           "--device", device, "--out", str(out), "--domain-id", str(domain),
                           "--duration", str(duration_s)],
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
    stalls = re.search(r"fell behind the wall clock (\d+) times, ([\d.]+) s",
                       report.get("device_timing") or "")
    report["emulator_stalls"] = [int(stalls[1]), float(stalls[2])] if stalls else None
    report.update(loop_figures(reports[0].parent / "bag"))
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


def measure(runs: int, each: bool, duration_s: float) -> dict:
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
                        r = demo_run(device, domain, folder, duration_s)
                    else:
                        with LoadHarness(domain, loads=loads) as harness:
                            r = demo_run(device, domain, folder, duration_s)
                            r["harness_runs"] = dict(harness.runs)
                    out.setdefault(device, {}).setdefault(beside, []).append(r)
    lease.release()
    return out


def _row(device: str, beside: str, r: dict) -> str:
    late = r["late_commands"]
    late_text = f"{late[0]} of {late[1]}" if late else "–"
    stalls = r.get("emulator_stalls")
    stall_text = f"{stalls[0]}, {stalls[1]:.2f}" if stalls else "–"
    ratio = r.get("rms_ratio_to_sim")
    return (f"| {RIG_NAMES[device]} | {beside} | {r.get('rms_error_mm', float('nan')):.2f} | "
            f"{r.get('max_error_mm', float('nan')):.2f} | "
            f"{ratio if ratio is None else f'{ratio:.2f}'} | {late_text} | {stall_text} | "
            f"{r['steal_s']:.2f} | {r.get('failure') or 'none'} |")


def hop_cell(r: dict, mark: str) -> str:
    """A run's p50 / p99 (ms) at ``mark``, for a table cell."""
    got = (r.get("hops_ms") or {}).get(mark)
    return "–" if got is None else "{:.2f} / {:.2f}".format(*got)


def driver_late_cell(r: dict) -> str:
    """A run's commands late by the driver's count, with their share."""
    late = r.get("driver_late")
    return "–" if late is None else f"{late[0]} ({late[1]:.2%})"


def _hop_row(device: str, beside: str, r: dict) -> str:
    cells = [hop_cell(r, mark) for _, mark in LOOP_MARKS]
    return f"| {RIG_NAMES[device]} | {beside} | {' | '.join(cells)} | {driver_late_cell(r)} |"


def hop_table(m: dict) -> list[str]:
    """Where each sample's time went, row by row: the marks' p50 / p99 from the
    sample's instant, as the driver and controller reported them at the run's end."""
    head = " | ".join(mark.removeprefix("sample_to_").replace("_", " ")
                      for _, mark in LOOP_MARKS)
    lines = ["", "Each sample's way through the loop (`ballplate_common.hops`): the delay "
             "from its instant to each point, p50 / p99 in ms over the run's last "
             "10 000 samples, from the driver's and the controller's last /diagnostics "
             "in the run's bag; late: the driver's count of commands that missed their "
             "servo frame (deadline misses; a lower bound, docs/interfaces.md).", "",
             f"| rig | beside | {head} | late (share) |",
             "|---|---|" + "---:|" * (len(LOOP_MARKS) + 1)]
    for device, by in m.items():
        for beside, reports in by.items():
            lines += [_hop_row(device, beside, r) for r in reports]
    return lines


def loop_goals(m: dict) -> dict[str, tuple[float, bool]]:
    """Per rig, beside the harness: the worst run's deadline misses (goal 0) and
    sample → command p99 (goal ≤ P99_GOAL_MS); inf where a run did not report it."""
    out = {}
    for device in m:
        runs = m[device]["the load harness"]
        misses = max((r["driver_late"][0] if r.get("driver_late") else math.inf)
                     for r in runs)
        p99 = max(((r.get("hops_ms") or {}).get("sample_to_command") or [0, math.inf])[1]
                  for r in runs)
        out[f"{RIG_NAMES[device]}.deadline_misses"] = (misses, misses == 0)
        out[f"{RIG_NAMES[device]}.sample_to_command_p99_ms"] = (p99, p99 <= P99_GOAL_MS)
    return out


def _sim_rms_mm(m: dict) -> float:
    """The simulated demo's RMS the ratios are taken against (the same in every run)."""
    return next(r["sim_rms_error_mm"] for by in m.values() for runs in by.values()
                for r in runs if "sim_rms_error_mm" in r)


def markdown(m: dict, command: str, duration_s: float) -> str:
    lines = ["## Real time beside other work", "", f"Command: `{command}`.", "",
             machine.describe(),
             f"- each row one {duration_s:g} s serial-path demo (`make demo RIG=…`), the "
             "ratio against the simulated demo's loop at the same gains "
             f"({_sim_rms_mm(m):.2f} mm); beside the load "
             "harness (`bench/load_harness.py`): another lockstep graph recording to "
             "disk, short-lived ROS processes joining the demo's own domain once a second, "
             "the unit suite on every core and a disk writer; the loop's nodes at "
             f"SCHED_FIFO {realtime.HOST_PRIORITY} and the device at "
             f"{realtime.DEVICE_PRIORITY} where allowed (each log says which)",
             "- stolen CPU s: the time the hypervisor took from this VM's CPUs during "
             "the run (/proc/stat), when nothing inside it runs, whatever its priority",
             "- the emulator's stalls: its own turns more than 5 ms late, and their sum "
             "(docs/interfaces.md)", "",
             "| rig | beside | RMS mm | max mm | ratio | late commands (simavr's count) | "
             "the emulator's stalls (n, s) | stolen CPU s | failure |",
             "|---|---|---:|---:|---:|---|---|---:|---|"]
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
    lines += hop_table(m)
    lines.append("")
    for key, (value, met) in loop_goals(m).items():
        rig, figure = key.split(".")
        goal = "0" if figure == "deadline_misses" else f"≤ {P99_GOAL_MS:g} ms"
        name = "deadline misses" if figure == "deadline_misses" else "sample → command p99"
        lines.append(f"- goal: {rig}, {name} beside the harness {goal}: {value:g}, "
                     f"{'met' if met else 'not met'}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=1, help="runs of each case (default 1)")
    ap.add_argument("--duration", type=float, default=DEFAULT_DURATION_S,
                    help=f"seconds of each demo (default {DEFAULT_DURATION_S:g})")
    ap.add_argument("--each", action="store_true",
                    help="also beside each load of the harness alone")
    args = ap.parse_args(argv)
    try:
        m = measure(args.runs, args.each, args.duration)
    except DemoNotRunError as exc:
        print(f"bench_realtime_load: {exc}", file=sys.stderr)
        return 1
    command = "python bench/bench_realtime_load.py" + (
        f" --runs {args.runs}" if args.runs != 1 else "") + (" --each" if args.each else "") + (
        f" --duration {args.duration:g}" if args.duration != DEFAULT_DURATION_S else "")
    text = markdown(m, command, args.duration)
    print(text)
    entries = {}
    for device, goal in GOALS.items():
        for beside in ("nothing", "the load harness"):
            worst = max(r.get("rms_ratio_to_sim") or float("inf") for r in m[device][beside])
            key = f"realtime_load.{RIG_NAMES[device]}.{beside.replace(' ', '_')}.rms_ratio"
            entries[key] = {"value": round(worst, 3), "unit": "× simulated demo RMS",
                            "goal": goal if beside != "nothing" else None,
                            "met": worst <= goal if beside != "nothing" else None}
    for key, (value, met) in loop_goals(m).items():
        misses = key.endswith("deadline_misses")
        entries[f"realtime_load.{key}"] = {
            "value": value if math.isfinite(value) else None,
            "unit": "commands" if misses else "ms", "goal": 0 if misses else P99_GOAL_MS,
            "met": met}
    machine.update_results(entries, replace_prefix="realtime_load.")
    machine.replace_section(ROOT / "docs" / "benchmarks.md", "realtime_load", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
