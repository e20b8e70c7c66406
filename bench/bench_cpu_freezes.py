"""Whole-machine freezes: what no priority inside a virtual machine can help.

Run: ``python bench/bench_cpu_freezes.py [--seconds 40]`` (writes bench/results.json and
the "CPU freezes" section of docs/benchmarks.md).  A probe thread at SCHED_FIFO 90,
above every process of the loop, sleeps 1 ms at a time and counts the wake-ups that
come more than 5 ms late, first on a quiet machine, then beside one busy loop per CPU
at nice 19 (the lowest priority there is).  A thread at that priority is late only
when its CPU does not run at all: the hypervisor has taken it, which /proc/stat counts
as stolen time.  Such a freeze stops the loop's nodes too, whatever their priority;
on a real rig the ball rolls on meanwhile.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine

from ballplate_common import realtime

ROOT = Path(__file__).resolve().parents[1]
PROBE_PRIORITY = 90
SLEEP_S = 0.001
LATE_S = 0.005  # a wake-up later than this is a freeze, not scheduling noise
HOG = "import os\nos.nice(19)\nwhile True: pass"


def probe(seconds: float, cpu: int | None = None, stream=None) -> dict:
    """In this process, at SCHED_FIFO PROBE_PRIORITY (on ``cpu`` alone if given): the
    late wake-ups for ``seconds``. With ``stream``, each freeze is written there as it
    is seen, as ``start duration`` in seconds on CLOCK_MONOTONIC (the soak's clock)."""
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    _threads, refusal = realtime.use_fifo(PROBE_PRIORITY)
    if refusal:
        raise SystemExit(f"bench_cpu_freezes: the probe needs SCHED_FIFO: {refusal}")
    freezes_ms: list[float] = []
    stolen0, start = machine.stolen_cpu_s(), time.monotonic()
    before = start
    while before - start < seconds:
        time.sleep(SLEEP_S)
        now = time.monotonic()
        if now - before - SLEEP_S > LATE_S:
            freezes_ms.append((now - before - SLEEP_S) * 1e3)
            if stream is not None:
                print(f"{before + SLEEP_S:.6f} {now - before - SLEEP_S:.6f}", file=stream,
                      flush=True)
        before = now
    return {"seconds": before - start, "freezes_ms": freezes_ms,
            "stolen_s": machine.stolen_cpu_s() - stolen0}


def measured(seconds: float, hogs: int) -> dict:
    """The probe in a process of its own, beside ``hogs`` busy loops at nice 19."""
    busy = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(hogs)]
    try:
        out = subprocess.run([sys.executable, __file__, "--probe", str(seconds)],
                             capture_output=True, text=True, timeout=seconds + 60)
    finally:
        for p in busy:
            p.kill()
            p.wait()
    if out.returncode != 0:
        raise SystemExit(out.stderr.strip() or f"the probe exited with {out.returncode}")
    return json.loads(out.stdout)


def markdown(rows: dict, seconds: float, command: str) -> str:
    lines = ["## CPU freezes", "", f"Command: `{command}`.", "", machine.describe(),
             f"- a probe thread at SCHED_FIFO {PROBE_PRIORITY} sleeps {SLEEP_S * 1e3:g} ms "
             f"at a time for {seconds:g} s; a freeze is a wake-up more than "
             f"{LATE_S * 1e3:g} ms late; stolen = the CPU time the hypervisor took "
             "(/proc/stat), over both CPUs", "",
             "| beside | freezes | per minute | longest (ms) | stolen CPU s |",
             "|---|---:|---:|---:|---:|"]
    for beside, r in rows.items():
        f = r["freezes_ms"]
        lines.append(f"| {beside} | {len(f)} | {len(f) * 60 / r['seconds']:.1f} | "
                     f"{max(f, default=0.0):.0f} | {r['stolen_s']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=40.0, help="each case (default 40)")
    ap.add_argument("--probe", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--cpu", type=int, help=argparse.SUPPRESS)  # the probe on this CPU
    ap.add_argument("--stream", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.probe is not None:
        try:
            r = probe(args.probe, args.cpu, sys.stdout if args.stream else None)
        except KeyboardInterrupt:  # Ctrl-C of the soak reaches its probes too
            return 0
        if not args.stream:
            print(json.dumps(r))
        return 0
    cpus = os.cpu_count() or 1
    rows = {}
    for beside, hogs in (("nothing", 0), (f"{cpus} busy loops at nice 19", cpus)):
        print(f"bench_cpu_freezes: beside {beside}, {args.seconds:g} s", file=sys.stderr,
              flush=True)
        rows[beside] = measured(args.seconds, hogs)
    command = "python bench/bench_cpu_freezes.py" + (
        f" --seconds {args.seconds:g}" if args.seconds != 40.0 else "")
    text = markdown(rows, args.seconds, command)
    print(text)
    entries = {}
    for key, beside in (("quiet", "nothing"), ("saturated", list(rows)[1])):
        r = rows[beside]
        entries[f"cpu_freezes.{key}.per_minute"] = {
            "value": round(len(r["freezes_ms"]) * 60 / r["seconds"], 2),
            "unit": f"wake-ups > {LATE_S * 1e3:g} ms late at SCHED_FIFO {PROBE_PRIORITY}",
            "goal": None, "met": None}
        entries[f"cpu_freezes.{key}.stolen_share"] = {
            "value": round(r["stolen_s"] / (r["seconds"] * cpus), 4),
            "unit": "share of CPU time", "goal": None, "met": None}
    machine.update_results(entries, replace_prefix="cpu_freezes.")
    machine.replace_section(ROOT / "docs" / "benchmarks.md", "cpu_freezes", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
