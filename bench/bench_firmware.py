"""The firmware on simavr in the loop: tracking, sample timing, UART time per frame.

Run: ``python bench/bench_firmware.py [--seconds 30]`` in a shell where ``env.sh`` is
sourced (``make bench`` does it), after ``make firmware``. It starts ``simavr_rig``
(firmware/build/firmware.elf on a simulated ATmega328P wired to the simulated plate),
the driver on its pty, the reference (paper circle) and the controller with the demo's
gains, all in real time, and reports:

- RMS tracking error after a 5 s transient, from ``ball/position`` and ``reference``
  (measurement stamps are the device clock mapped to host time); the reference starts
  once the measurements flow;
- the sample period from the firmware's own timestamps (``t_us`` of every sample
  frame it wrote to its UART), and its spread: the jitter of the timer-driven sampling;
- the UART time per frame, from the first byte the firmware writes to UDR0 until its
  delimiter has left (simavr's UART model);
- the command lag: from a sample's Y read (device clock) until the servo command
  answering it has reached the UART (AVR time), which decides whether the answer makes
  the next servo frame.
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

import numpy as np
import rclpy
import yaml
from geometry_msgs.msg import PointStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from ballplate_bringup.graph import Processes, find_executable, ros_args
from ballplate_common import node_common as nc
from ballplate_studies import metrics

sys.path.insert(0, str(Path(__file__).resolve().parent))
import machine

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "config" / "ballplate.yaml"


def ctl(path: Path, op: str) -> dict:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.connect(str(path))
        s.sendall(json.dumps({"op": op}).encode() + b"\n")
        return json.loads(s.makefile().readline())


def run(seconds: float, domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    graph = yaml.safe_load((ROOT / "config" / "sim_graph.yaml").read_text())
    (ctrl,) = [n for n in graph["nodes"] if n["executable"] == "controller"]
    procs = Processes()
    quiet = open(os.devnull, "wb")
    with tempfile.TemporaryDirectory() as tmp:
        link, control = Path(tmp) / "tty", Path(tmp) / "ctl"
        procs.start("simavr_rig", [sys.executable, "-m", "ballplate_sim.simavr_rig",
                                   "--link", str(link), "--control", str(control)], env, quiet)
        end = time.monotonic() + 30
        while not (link.exists() and control.exists()):
            if time.monotonic() > end:
                raise RuntimeError("simavr_rig did not start")
            time.sleep(0.05)
        def start(pkg: str, exe: str, params: dict) -> None:
            procs.start(exe, [str(find_executable(pkg, exe)), *ros_args(PARAMS, "", params)],
                        env, quiet)

        start("ballplate_driver", "driver", {"port": str(link)})
        start("ballplate_control", "controller", {**ctrl["parameters"], "use_sim_time": False})
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        node = Node("bench_firmware", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        rows: dict[str, list] = {"meas": [], "ref": []}

        def point(kind):
            return lambda m: rows[kind].append(
                (nc.stamp_to_ns(m.header.stamp), m.point.x, m.point.y))

        node.create_subscription(PointStamped, nc.BALL_POSITION, point("meas"), nc.CONTROL_QOS)
        node.create_subscription(PointStamped, nc.REFERENCE, point("ref"), nc.CONTROL_QOS)
        try:
            # The reference starts once the measurements flow, so its t = 0 meets the
            # ball at rest, as in `make demo`.
            for kind in ("meas", "ref"):
                end = time.monotonic() + 60
                if kind == "ref":
                    start("ballplate_control", "reference", {})
                while not rows[kind]:
                    if time.monotonic() > end:
                        raise RuntimeError(f"no {kind} arrived")
                    ex.spin_once(timeout_sec=0.1)
            first = rows["ref"][0][0]
            end = time.monotonic() + seconds + 30
            lost = False
            while rows["meas"][-1][0] - first < seconds * 1e9:
                if time.monotonic() > end:
                    lost = True  # the ball left the plate: no more measurements
                    break
                ex.spin_once(timeout_sec=0.1)
            timing = ctl(control, "timing")
            status = ctl(control, "status")["status"]
        finally:
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)
            codes = procs.stop()
            quiet.close()
    m = np.array([row for row in rows["meas"] if row[0] >= first], dtype=float)
    r = np.array(rows["ref"], dtype=float)
    tm, tr = (m[:, 0] - first) * 1e-9, (r[:, 0] - first) * 1e-9
    series = metrics.RunSeries(tm, m[:, 1:], tr, r[:, 1:], tr, 0 * r[:, 1:], 0.02,
                               float(tm[-1]), 0.35)
    rms = float("nan") if lost else metrics.compute(series, transient_s=5.0).rms_error_mm
    return {"rms_mm": rms, "timing": timing, "status": status, "exit_codes": codes}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args(argv)
    machine_line = machine.describe()  # the load before this benchmark adds its own
    r = run(args.seconds, 180)
    t = r["timing"]
    per, lag = t["period_us"], t.get("command_lag_ms", {})
    print("### Firmware on simavr in the loop\n")
    print(machine_line)
    print(f"- simavr_rig + driver + reference + controller (demo gains), realtime, "
          f"{args.seconds:g} s after the first measurement\n")
    print("| RMS error (mm) | samples | period mean (µs) | period std (µs) | min…max (µs) "
          "| sample frame on the UART (ms) | status frame (ms) | command lag p50 / p90 / max (ms) "
          "| commands | firmware CRC / framing errors | waits for a stalled host (n, s) |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    fr = t["frame_ms"]
    st = r["status"]
    rms = "ball lost" if r["rms_mm"] != r["rms_mm"] else f"{r['rms_mm']:.2f}"
    print(f"| {rms} | {t['samples']} | {per['mean']:.2f} | {per['std']:.2f} | "
          f"{per['min']:.0f}…{per['max']:.0f} | {fr['Sample']['mean']:.3f} | "
          f"{fr['Status']['mean']:.3f} | {lag.get('p50', float('nan')):.1f} / "
          f"{lag.get('p90', float('nan')):.1f} / {lag.get('max', float('nan')):.1f} | "
          f"{st['commands']} | {st['crc_errors']} / {st['framing_errors']} | "
          f"{t['host_waits']['n']}, {t['host_waits']['total_s']:.2f} |")
    if any(c != 0 for c in r["exit_codes"].values()):
        print(f"\nnon-zero exit codes: {r['exit_codes']}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
