"""The serial-path loop on each Fast DDS transport beside ``ros2``-style processes that
come and go: what the shared-memory transport does to it.

Run: ``python bench/bench_loop_transport.py`` in a shell where ``env.sh`` is sourced
(writes bench/results.json and the "Loop transport" section of docs/benchmarks.md).
For ``RIG=emulated`` and ``RIG=simavr``, the demo (``--duration`` s, 60 by default)
with its loop's processes on ``FASTDDS_BUILTIN_TRANSPORTS=DEFAULT`` (shared memory
and UDP, Fast DDS's own default) and then on ``UDPv4`` (what the demos and the
hardware launch set, ``ballplate_bringup.rigs.loop_environment``), each beside the
load harness's short-lived processes alone (``load_harness.py --loads cli``: a node
that joins the loop's domain, listens to /diagnostics for 0.5 s, lists the topics
and leaves, once a second, on Fast DDS's default transports as a user's ``ros2``
commands are). The demo's recorder runs on the loop's transports too.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine
from bench_realtime_load import (
    P99_GOAL_MS,
    RIG_NAMES,
    DemoNotRunError,
    demo_run,
    driver_late_cell,
    hop_cell,
)
from load_harness import LoadHarness

from ballplate_common.domains import DomainLease
from ballplate_common.hops import LOOP_MARKS

ROOT = Path(__file__).resolve().parents[1]
TRANSPORTS = ("DEFAULT", "UDPv4")


def measure(duration_s: float) -> list[dict]:
    lease = DomainLease()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-loop-transport-") as tmp:
        for device in ("emulator", "simavr"):
            for transports in TRANSPORTS:
                domain = lease.claim()
                folder = Path(tmp) / f"{device}-{transports}"
                folder.mkdir()
                print(f"bench_loop_transport: {device} on {transports}", file=sys.stderr,
                      flush=True)
                with LoadHarness(domain, loads=("cli",)) as harness:
                    r = demo_run(device, domain, folder, duration_s, transports)
                    r["cli_runs"] = harness.runs["cli"]
                rows.append({"device": device, "transports": transports, **r})
    lease.release()
    return rows


def _row(r: dict) -> str:
    cells = [hop_cell(r, mark) for _, mark in (LOOP_MARKS[0], LOOP_MARKS[-1])]
    ratio = r.get("rms_ratio_to_sim")
    return (f"| {RIG_NAMES[r['device']]} | {r['transports']} | "
            f"{ratio if ratio is None else f'{ratio:.2f}'} | "
            f"{r.get('max_error_mm', math.nan):.2f} | {' | '.join(cells)} | "
            f"{driver_late_cell(r)} | {r['cli_runs']} | {r.get('failure') or 'none'} |")


def markdown(rows: list[dict], command: str) -> str:
    lines = ["## Loop transport", "", f"Command: `{command}`.", "", machine.describe(),
             f"- each row one {rows[0]['duration_s']:.0f} s serial-path demo beside "
             "short-lived ROS processes joining and leaving its domain (`load_harness.py "
             "--loads cli`, once a second, on Fast DDS's default transports); the loop's "
             "processes on the transports named (`FASTDDS_BUILTIN_TRANSPORTS`); the "
             "ratio against the simulated demo's RMS; read and command: the delay from "
             "each sample's instant to its frame read off the port and to its answer "
             "written back, p50 / p99 ms (`ballplate_common.hops`); late: the driver's "
             "count of commands that missed their servo frame", "",
             "| rig | loop transports | RMS ratio | max mm | read | command | late (share) "
             "| ros2-style processes | failure |",
             "|---|---|---:|---:|---:|---:|---:|---:|---|"]
    lines += [_row(r) for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0,
                    help="seconds of each demo (default 60)")
    args = ap.parse_args(argv)
    try:
        rows = measure(args.duration)
    except DemoNotRunError as exc:
        print(f"bench_loop_transport: {exc}", file=sys.stderr)
        return 1
    command = "python bench/bench_loop_transport.py" + (
        f" --duration {args.duration:g}" if args.duration != 60.0 else "")
    text = markdown(rows, command)
    print(text)
    entries = {}
    for r in rows:
        key = f"loop_transport.{RIG_NAMES[r['device']]}.{r['transports']}"
        p99 = ((r.get("hops_ms") or {}).get("sample_to_command") or [None, None])[1]
        late = r["driver_late"][0] if r.get("driver_late") else None
        entries[f"{key}.sample_to_command_p99_ms"] = {
            "value": p99, "unit": "ms", "goal": P99_GOAL_MS,
            "met": p99 is not None and p99 <= P99_GOAL_MS}
        entries[f"{key}.late_commands"] = {"value": late, "unit": "commands", "goal": 0,
                                           "met": late == 0}
    machine.update_results(entries, replace_prefix="loop_transport.")
    machine.replace_section(ROOT / "docs" / "benchmarks.md", "loop_transport", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
