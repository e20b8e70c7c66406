"""Where the demo's recorder should run: in the composed graph's process, or beside it.

Run: ``python bench/bench_recorder_placement.py [--runs N]`` in a shell where
``env.sh`` is sourced.  One harness for every variant, alternating, N runs each:
the demo's composed graph (plant, reference, controller under one EventsExecutor in
this process, the demo's parameters) runs 60 s of lockstep sim time

- ``none``: with no recorder;
- ``thread``: with the recorder (``bag_record.Recorder``, every topic) in this
  process, on a thread of its own that takes messages in batches, as ``record``'s
  loop does;
- ``process``: with the installed ``record --all`` in a process of its own at
  ``nice 10``, as ``make demo`` runs it.

The speed-up is sim seconds per wall second from the first step to the last.
Every recorded bag must hold every step's measurement.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import rclpy
from rclpy.node import Node

from ballplate_bag.bag_record import BURST, DISCOVERY_PERIOD_S, POLL_S, BagWriter, Recorder
from ballplate_bringup import compose
from ballplate_bringup.demo import RECORDER_NICENESS, scenario_overrides
from ballplate_bringup.graph import find_executable, load_graph
from ballplate_common import node_common as nc

sys.path.insert(0, str(Path(__file__).resolve().parent))
import machine

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ("none", "thread", "process")
TOPICS = 8  # the graph's topics a recorder must have subscribed before t_0


class ThreadRecorder:
    """bag_record's loop on a thread of this process, on a node of its own."""

    def __init__(self, bag: Path) -> None:
        self.node = Node("recorder")
        self.writer = BagWriter(bag, "none", 0, 0, {})
        self.recorder = Recorder(self.node, self.writer, [], True, 5000)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop)
        self.thread.start()

    def _loop(self) -> None:
        next_discovery = time.monotonic()
        while not self.stop.is_set():
            if self.recorder.drain_all() < BURST:
                time.sleep(POLL_S)
            if time.monotonic() >= next_discovery:
                self.recorder.discover()
                next_discovery = time.monotonic() + DISCOVERY_PERIOD_S

    def ready(self) -> bool:
        return len(self.recorder.topics) >= TOPICS

    def close(self) -> int:
        self.stop.set()
        self.thread.join()
        self.recorder.drain_all()
        count = self.writer.topics[self.recorder.topics["/ball/position"].index].count
        self.writer.close()
        self.node.destroy_node()
        return count


class ProcessRecorder:
    """The installed ``record --all``, niced as ``make demo`` runs it."""

    def __init__(self, bag: Path, env: dict) -> None:
        self.bag = bag
        self.proc = subprocess.Popen(
            ["nice", "-n", str(RECORDER_NICENESS),
             str(find_executable("ballplate_bag", "record")), "--all", "-o", str(bag)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        self.subscribed = 0
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
            self.subscribed += "subscribed to" in line

    def ready(self) -> bool:
        return self.subscribed >= TOPICS

    def close(self) -> int:
        from ballplate_bag.bag_io import open_bag

        self.proc.send_signal(signal.SIGINT)
        if self.proc.wait(timeout=60) != 0:
            raise RuntimeError("record failed:\n" + "".join(self.lines))
        return open_bag(self.bag).topics["/ball/position"].count


def run(variant: str, seconds: float, domain: int, bag: Path) -> tuple[float, int | None]:
    """(speed-up, measurements in the bag) of one run."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    nc.use_project_dds_profile()
    rclpy.init(args=["bench"], domain_id=domain)
    executor = nc.make_executor("events")
    graph = load_graph(ROOT / "config" / "sim_graph.yaml")
    overrides = scenario_overrides("circle", "consecutive", 1, variant != "none")
    made = compose.factories(compose.graph_blocks(graph, overrides))
    nodes = [factory() for _, factory in made[:-1]]  # the plant (clock owner) comes last
    for node in nodes:
        executor.add_node(node)
    recorder = None
    if variant == "thread":
        recorder = ThreadRecorder(bag)
    elif variant == "process":
        recorder = ProcessRecorder(bag, env)
    end = time.monotonic() + 60
    while recorder is not None and not recorder.ready():
        if time.monotonic() > end:
            raise RuntimeError(f"the {variant} recorder did not subscribe in time")
        executor.spin_once(timeout_sec=0.05)
    plant = made[-1][1]()
    nodes.append(plant)
    executor.add_node(plant)
    steps = round(seconds / float(plant.get_parameter("h").value))
    stepper = plant.stepper
    while stepper.k == 0:  # t_0 is answered once the graph has connected
        executor.spin_once(timeout_sec=0.05)
    t0, sim0_ns = time.monotonic(), stepper.t_ns
    while stepper.k < steps:
        executor.spin_once(timeout_sec=0.2)
    speed = (stepper.t_ns - sim0_ns) * 1e-9 / (time.monotonic() - t0)
    recorded = None
    try:
        if recorder is not None:
            recorded = recorder.close()
    finally:
        for node in nodes:
            node.destroy_node()
        executor.shutdown()
        rclpy.shutdown()
    return speed, recorded


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=60.0, help="sim time per run (s)")
    args = ap.parse_args(argv)
    machine_line = machine.describe()
    speeds: dict[str, list[float]] = {v: [] for v in VARIANTS}
    counts: dict[str, list[int]] = {v: [] for v in VARIANTS[1:]}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            for j, variant in enumerate(VARIANTS):
                print(f"run {i + 1}/{args.runs}: {variant}", file=sys.stderr, flush=True)
                # The recorder says what it subscribes to; the tables go to stdout.
                with contextlib.redirect_stdout(sys.stderr):
                    speed, recorded = run(variant, args.seconds, 190 + j,
                                          Path(tmp) / f"{variant}{i}")
                speeds[variant].append(speed)
                if recorded is not None:
                    counts[variant].append(recorded)
    print("### Where the demo's recorder runs\n")
    print(machine_line)
    print(f"- {args.runs} runs of each, alternating; {args.seconds:g} s of lockstep sim "
          f"time, the demo's composed graph in the benchmark's process\n")
    print("| recorder | speed-up median (× real time) | min | max | vs no recorder "
          "| measurements in the bag |")
    print("|---|---:|---:|---:|---:|---|")
    base = statistics.median(speeds["none"])
    names = {"none": "none", "thread": "in the graph's process (a thread)",
             "process": f"a process of its own (nice {RECORDER_NICENESS})"}
    expected = round(args.seconds / 0.02) + 1
    for variant in VARIANTS:
        s = speeds[variant]
        med = statistics.median(s)
        held = ", ".join(str(c) for c in counts.get(variant, [])) or "–"
        print(f"| {names[variant]} | {med:.1f} | {min(s):.1f} | {max(s):.1f} | "
              f"{100 * (med / base - 1):+.1f} % | {held} |")
    print(f"\n{expected} measurements = every t_k from 0 to {args.seconds:g} s.")
    lost = [c for v in counts.values() for c in v if c != expected]
    return 1 if lost else 0


if __name__ == "__main__":
    raise SystemExit(main())
