"""Realtime: sample → command latency, deadline misses, and N rigs on one machine.

Run: ``python bench/bench_realtime.py [--seconds 60] [--rig-seconds 30]`` in a shell
where ``env.sh`` is sourced (``make bench`` does it).  Every node is the installed
executable, on the wall clock (``mode:=realtime``), with the demo's gains
(config/sim_graph.yaml); the figures are the plant's own, read from ``/diagnostics``:

- **sample → command**: the plant publishing the measurement stamped t → the
  ``servo/command`` stamped t arriving back: DDS to the controller (which pairs it with
  the latest reference), the control law, DDS back.  Across processes (one per node).
  Percentiles over the last 10 000 samples.
- **deadline misses**: samples whose command had not arrived when the plant took the
  next sample, so the servos held the previous command for a whole period.  Counted
  over the measured window only, after the loop is up.

Part 1: one rig in separate processes at h = 20, 5 and 2 ms, ``--seconds`` each.
Part 2: N namespaced rigs (``/rig1`` … ``/rigN``: plant + reference + controller
each) at h = 20 ms, N = 1, 2, 4, 8, composed (one ``compose`` process per rig, the
launch default) and in separate processes (three per rig), ``--rig-seconds`` each:
the CPU share of the machine (user + system time of every node process from /proc,
over the window, per all cores) and the deadline misses of all rigs.

Goals: p99 ≤ 2 ms at h = 20 ms; 0 misses at h = 5 ms over 60 s; 8 rigs at h = 20 ms
on 2 cores with no misses.  The figures go into bench/results.json.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from ballplate_bringup.graph import Processes, find_executable, load_graph
from ballplate_bringup.rigs import launch_processes, launched_graph
from ballplate_common import node_common as nc

sys.path.insert(0, str(Path(__file__).resolve().parent))
import machine

ROOT = Path(__file__).resolve().parents[1]
SIM_GRAPH = ROOT / "config" / "sim_graph.yaml"
ARGUMENTS = {"mode": ("plant", "mode", "realtime")}
GOAL_P99_MS = 2.0
RIG_COUNTS = (1, 2, 4, 8)


def rig_graph(h: float, namespace: str):
    """The demo's graph in realtime at sample time h, in ``namespace``."""
    graph = launched_graph(load_graph(SIM_GRAPH), {"mode": "realtime"}, ARGUMENTS, namespace)
    nodes = tuple(replace(n, parameters={**n.parameters, "h": h}) for n in graph.nodes)
    return replace(graph, nodes=nodes)


class PlantReports:
    """The latest diagnostics values of every plant, by namespace."""

    def __init__(self, domain: int) -> None:
        # Discovery as the nodes have it: this machine only, the project's profile.
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        nc.use_project_dds_profile()
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = Node("bench_realtime", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.latest: dict[str, dict] = {}
        self.node.create_subscription(DiagnosticArray, nc.DIAGNOSTICS, self._on_diag,
                                      nc.DIAGNOSTICS_QOS)

    def _on_diag(self, msg) -> None:
        for s in msg.status:
            path, _, what = s.name.partition(": ")
            if what == "simulated rig":
                self.latest[path.rsplit("/", 1)[0] or "/"] = {kv.key: kv.value
                                                              for kv in s.values}

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def wait_answered(self, namespaces: list[str], timeout_s: float = 120.0) -> None:
        """Until every plant has had commands answering its samples."""
        end = time.monotonic() + timeout_s
        while not all(self.latest.get(ns, {}).get("sample_to_command_p50_ms", "n/a") != "n/a"
                      for ns in namespaces):
            if time.monotonic() > end:
                raise RuntimeError(f"the loops did not start: {self.latest}")
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def measure(h: float, rigs: int, composed: bool, seconds: float, domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    namespaces = [f"/rig{i + 1}" for i in range(rigs)] if rigs > 1 else ["/"]
    procs = Processes()
    quiet = open(os.devnull, "wb")  # the nodes' output is not part of the figures
    reports = PlantReports(domain)
    try:
        pids = []
        for ns in namespaces:
            for p in launch_processes(rig_graph(h, "" if ns == "/" else ns), composed):
                argv = [str(find_executable(p.package, p.executable)), *p.arguments]
                pids.append(procs.start(p.executable, argv, env, quiet).pid)
        reports.wait_answered(namespaces)
        reports.spin_for(1.0)  # past the start-up
        before = {ns: dict(reports.latest[ns]) for ns in namespaces}
        cpu0, t0 = sum(machine.cpu_seconds(pid) for pid in pids), time.monotonic()
        reports.spin_for(seconds)
        wall = time.monotonic() - t0
        cpu = (sum(machine.cpu_seconds(pid) for pid in pids) - cpu0) / wall / os.cpu_count()
        after = {ns: dict(reports.latest[ns]) for ns in namespaces}
    finally:
        reports.close()
        codes = procs.stop()
        quiet.close()
    if any(c != 0 for c in codes.values()):
        raise RuntimeError(f"a node exited badly: {codes}")
    misses = sum(int(after[ns]["deadline_misses"]) - int(before[ns]["deadline_misses"])
                 for ns in namespaces)
    steps = sum(int(after[ns]["steps"]) - int(before[ns]["steps"]) for ns in namespaces)
    first = after[namespaces[0]]
    return {"h_ms": h * 1e3, "rigs": rigs, "composed": composed, "seconds": wall,
            "cpu_share": cpu, "misses": misses, "samples": steps,
            "p50_ms": first["sample_to_command_p50_ms"],
            "p99_ms": first["sample_to_command_p99_ms"],
            "contact": all(after[ns]["contact"] == "True" for ns in namespaces)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0,
                    help="measured window per period of part 1 (s)")
    ap.add_argument("--rig-seconds", type=float, default=30.0,
                    help="measured window per rig count of part 2 (s)")
    args = ap.parse_args(argv)
    machine_line = machine.describe()
    domain = 180
    periods = []
    for h in (0.02, 0.005, 0.002):
        print(f"one rig, h = {h * 1e3:g} ms: {args.seconds:g} s", file=sys.stderr, flush=True)
        periods.append(measure(h, 1, composed=False, seconds=args.seconds, domain=domain))
        domain += 1
    rigs = []
    for composed in (True, False):
        for n in RIG_COUNTS:
            print(f"{n} rig(s), {'composed' if composed else 'separate processes'}: "
                  f"{args.rig_seconds:g} s", file=sys.stderr, flush=True)
            rigs.append(measure(0.02, n, composed, args.rig_seconds, domain))
            domain += 1

    print("### Realtime: sample → command latency and deadline misses\n")
    print(machine_line)
    print(f"- one rig, plant + reference + controller in separate processes, realtime, "
          f"{args.seconds:g} s measured per period after the loop is up\n")
    print("| h (ms) | sample → command p50 (ms) | p99 (ms) | samples | deadline misses "
          "| CPU (% of the machine) | ball on the plate |")
    print("|---:|---:|---:|---:|---:|---:|---|")
    for r in periods:
        print(f"| {r['h_ms']:g} | {r['p50_ms']} | {r['p99_ms']} | {r['samples']} | "
              f"{r['misses']} | {100 * r['cpu_share']:.1f} | {r['contact']} |")
    print(f"\n### N rigs at h = 20 ms on {os.cpu_count()} cores\n")
    print(f"- {args.rig_seconds:g} s measured per row after every loop is up\n")
    print("| rigs | layout | CPU (% of the machine) | samples | deadline misses "
          "| rig 1 p50 (ms) | rig 1 p99 (ms) |")
    print("|---:|---|---:|---:|---:|---:|---:|")
    for r in rigs:
        layout = "composed (1 process per rig)" if r["composed"] else "3 processes per rig"
        print(f"| {r['rigs']} | {layout} | {100 * r['cpu_share']:.1f} | {r['samples']} | "
              f"{r['misses']} | {r['p50_ms']} | {r['p99_ms']} |")

    by_h = {r["h_ms"]: r for r in periods}
    p99 = float(by_h[20.0]["p99_ms"])
    clean = [r["rigs"] for r in rigs if r["misses"] == 0]
    most = {layout: max([r["rigs"] for r in rigs if r["misses"] == 0
                         and r["composed"] == (layout == "composed")], default=0)
            for layout in ("composed", "processes")}
    entries = {
        "realtime_latency_p99_ms_h20": {"value": p99, "unit": "ms", "goal": f"<= {GOAL_P99_MS}",
                                        "met": p99 <= GOAL_P99_MS},
        "realtime_latency_p50_ms_h20": {"value": float(by_h[20.0]["p50_ms"]), "unit": "ms",
                                        "goal": None, "met": None},
        "realtime_latency_p99_ms_h2": {"value": float(by_h[2.0]["p99_ms"]), "unit": "ms",
                                       "goal": None, "met": None},
        "realtime_latency_p50_ms_h2": {"value": float(by_h[2.0]["p50_ms"]), "unit": "ms",
                                       "goal": None, "met": None},
    }
    for h_ms, r in by_h.items():
        goal = h_ms == 5.0
        entries[f"realtime_deadline_misses_h{h_ms:g}"] = {
            "value": r["misses"], "unit": f"misses in {r['seconds']:.0f} s",
            "goal": "0" if goal else None, "met": (r["misses"] == 0) if goal else None}
    for layout, n in most.items():
        entries[f"realtime_rigs_without_misses_{layout}"] = {
            "value": n, "unit": "rigs at h = 20 ms", "goal": ">= 8", "met": n >= 8}
    machine.update_results(entries)
    print(f"\nrigs with no misses: {clean}; results in {machine.RESULTS.name}",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
