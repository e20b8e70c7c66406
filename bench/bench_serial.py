"""Latency of the serial path and CPU share of the driver (docs/benchmarks.md).

Run: ``python bench/bench_serial.py [--seconds 30]`` in a shell where ``env.sh`` is
sourced (``make bench`` does it).  For h = 20 ms and 5 ms it starts the emulator on a
pty, the driver, the reference and the controller (the demo's gains, realtime) as
installed executables, lets the loop run, and reads the driver's own figures from
``/diagnostics``:

- round trip: from the driver writing servo command n to the pty until it receives
  the first sample that reports command n applied.  It includes waiting for the
  device's next sample instant, so it is bounded below by the rest of the period;
- sample → command: from the sample instant (device clock mapped to host time) to
  the driver writing the command that answers it: pty, driver, DDS to the
  controller, the control law, DDS back, driver.

The emulator holds the ball at the centre (its control socket), so every sample is
answered and timed whatever the loop does.

Percentiles cover the last 10 000 commands.  CPU share of the driver is its user +
system time from /proc over the measured window, per one core.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from ballplate_bringup.graph import Processes, find_executable, ros_args
from ballplate_common import node_common as nc

sys.path.insert(0, str(Path(__file__).resolve().parent))
import machine

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "config" / "ballplate.yaml"


def controller_params(h: float) -> dict:
    graph = yaml.safe_load((ROOT / "config" / "sim_graph.yaml").read_text())
    (ctrl,) = [n for n in graph["nodes"] if n["executable"] == "controller"]
    return {**ctrl["parameters"], "use_sim_time": False, "h": h}


def run(h: float, seconds: float, domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    procs = Processes()
    quiet = open(os.devnull, "wb")  # the nodes' output is not part of the figures
    with tempfile.TemporaryDirectory() as tmp:
        link, control = Path(tmp) / "tty", Path(tmp) / "ctl"
        procs.start("emulator", [str(find_executable("ballplate_sim", "emulator")),
                                 *ros_args(None, "", {"link": str(link),
                                                      "control": str(control)})], env, quiet)
        end = time.monotonic() + 20
        while not (link.exists() and control.exists()):
            if time.monotonic() > end:
                raise RuntimeError("emulator did not start")
            time.sleep(0.05)
        # A hand holds the ball at the centre: every sample has contact and is answered,
        # whatever the loop does on a loaded machine, so every period is timed.
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.connect(str(control))
            s.sendall(json.dumps({"op": "place", "position_m": [0.0, 0.0],
                                  "hold": True}).encode() + b"\n")
            s.makefile().readline()
        nodes = {"driver": ("ballplate_driver", {"port": str(link), "h": h}),
                 "reference": ("ballplate_control", {"h": h}),
                 "controller": ("ballplate_control", controller_params(h))}
        pids = {}
        for exe, (pkg, params) in nodes.items():
            pids[exe] = procs.start(exe, [str(find_executable(pkg, exe)),
                                          *ros_args(PARAMS, "", params)], env, quiet).pid
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        node = Node("bench_serial", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        latest: dict = {}

        def on_diag(m):
            for s in m.status:
                if s.name.endswith("serial bridge"):
                    latest.clear()
                    latest.update({kv.key: kv.value for kv in s.values})

        node.create_subscription(DiagnosticArray, nc.DIAGNOSTICS, on_diag, nc.DIAGNOSTICS_QOS)
        try:
            end = time.monotonic() + 60
            while int(latest.get("commands_sent", 0)) < 100:
                if time.monotonic() > end:
                    raise RuntimeError(f"the loop did not start: {latest}")
                ex.spin_once(timeout_sec=0.1)
            cpu0, t0 = machine.cpu_seconds(pids["driver"]), time.monotonic()
            commands0 = int(latest["commands_sent"])
            end = t0 + seconds
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.1)
            cpu = (machine.cpu_seconds(pids["driver"]) - cpu0) / (time.monotonic() - t0)
            result = dict(latest, cpu_share=cpu, commands=int(latest["commands_sent"]) - commands0)
        finally:
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)
            codes = procs.stop()
            quiet.close()
    result["exit_codes"] = codes
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args(argv)
    rows = []
    machine_line = machine.describe()  # the load before this benchmark adds its own
    for i, h in enumerate((0.02, 0.005)):
        print(f"h = {h * 1e3:g} ms: {args.seconds:g} s of the loop", file=sys.stderr, flush=True)
        rows.append((h, run(h, args.seconds, 170 + i)))
    print("### Serial path: command → sample latency and driver CPU\n")
    print(machine_line)
    print(f"- emulator on a pty + driver + reference + controller, realtime, "
          f"{args.seconds:g} s measured per period after the loop is up\n")
    print("| h (ms) | round trip p50 (ms) | p99 (ms) | sample → command p50 (ms) | p99 (ms) "
          "| driver CPU (% of a core) | commands | CRC errors | seq gaps |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for h, r in rows:
        print(f"| {h * 1e3:g} | {r['round_trip_p50_ms']} | {r['round_trip_p99_ms']} | "
              f"{r['sample_to_command_p50_ms']} | {r['sample_to_command_p99_ms']} | "
              f"{100 * r['cpu_share']:.1f} | {r['commands']} | {r['crc_errors']} | "
              f"{r['sequence_gaps']} |")
    bad = {h: r["exit_codes"] for h, r in rows if any(c != 0 for c in r["exit_codes"].values())}
    if bad:
        print(f"\nnon-zero exit codes: {bad}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
