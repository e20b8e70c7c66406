"""`make demo`: the simulated rig tracks a scenario; metrics and a plot come out.

Starts the graph of ``config/sim_graph.yaml`` (plant in lockstep, reference,
controller) as separate processes exactly as ``ros2 run`` would, runs it for
``--duration`` seconds of simulated time with progress on the terminal, then writes
``runs/<timestamp>/`` with ``report.json``, ``plot.png``, ``series.npz`` (every
sample) and each node's log.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import struct
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from ballplate_bringup import metrics as metrics_mod
from ballplate_bringup.closed_loop import LoopSetup
from ballplate_bringup.graph import GraphSpec, Processes, command, load_graph
from ballplate_bringup.plots import plot_run
from ballplate_common import params as params_mod
from ballplate_control.algorithms import ALGORITHMS, build_config
from ballplate_control.algorithms import SPECS as CONTROLLER_SPECS

ROOT = Path(__file__).resolve().parents[3]
DEFAULT_GRAPH = ROOT / "config" / "sim_graph.yaml"

#: Scenario → reference-node parameter overrides (DESIGN §9 scenarios).
SCENARIOS: dict[str, dict] = {
    "circle": {"trajectory": "circle"},
    "figure8": {"trajectory": "figure8"},
    "square": {"trajectory": "square"},
    "setpoint": {"trajectory": "setpoint", "setpoint": [0.05, -0.03]},
    "point_to_point": {"trajectory": "min_jerk"},
}
CONTROLLERS = tuple(ALGORITHMS)
STALL_TIMEOUT_S = 15.0  # no sim-time progress this long (wall) → abort, never hang


def cdr_stamp_ns(data: bytes) -> int:
    """header.stamp of a serialized message that starts with a std_msgs/Header."""
    # 4-byte encapsulation header, then int32 sec and uint32 nanosec.
    sec, nanosec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nanosec


class _Collector:
    """The runner's own node: records what the graph publishes, in memory."""

    def __init__(self, domain_id: int):
        import rclpy
        from geometry_msgs.msg import PointStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState

        from ballplate_common import node_common as nc

        self._rclpy = rclpy
        self.context = Context()
        # Ctrl-C is the runner's to handle (it stops the graph and saves the run):
        # rclpy must not shut its context down underneath it.
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("demo_recorder", context=self.context)
        # Raw CDR is stored as it arrives and decoded after the run: the recorder
        # then costs the loop (which shares these 2 cores) as little as possible.
        self.raw: dict[str, list[bytes]] = {"meas": [], "ref": [], "cmd": []}
        self.clock_ns = 0
        self.first_clock_wall: float | None = None
        self.last_clock_wall: float | None = None
        self._types = {"meas": PointStamped, "ref": PointStamped, "cmd": JointState}

        def on_measurement(data: bytes):
            # Progress follows the measurement stamps (t_k in lockstep).
            now = time.monotonic()
            if self.first_clock_wall is None:
                self.first_clock_wall = now
            self.last_clock_wall = now
            self.raw["meas"].append(data)
            self.clock_ns = max(self.clock_ns, cdr_stamp_ns(data))

        n = self.node
        n.create_subscription(PointStamped, nc.BALL_POSITION, on_measurement, nc.RECORDER_QOS,
                              raw=True)
        n.create_subscription(PointStamped, nc.REFERENCE, self.raw["ref"].append,
                              nc.RECORDER_QOS, raw=True)
        n.create_subscription(JointState, nc.SERVO_COMMAND, self.raw["cmd"].append,
                              nc.RECORDER_QOS, raw=True)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)

    def wait_for_publishers(self, topics, procs: Processes, stop, timeout_s: float = 30.0):
        end = time.monotonic() + timeout_s
        while not all(self.node.count_publishers(t) > 0 for t in topics):
            if stop.requested:
                raise KeyboardInterrupt
            if procs.dead():
                return  # reported by the main loop
            if time.monotonic() > end:
                raise ValueError(f"no publisher on {', '.join(topics)} after {timeout_s} s")
            self.spin_once(0.05)

    def decoded(self, kind: str) -> list[tuple[int, float, float]]:
        """(stamp ns, x, y) rows of one stream; servo commands give (θx, θy)."""
        from rclpy.serialization import deserialize_message

        from ballplate_common import node_common as nc

        rows = []
        for data in self.raw[kind]:
            m = deserialize_message(data, self._types[kind])
            if kind == "cmd":
                if len(m.position) >= 2:
                    rows.append((nc.stamp_to_ns(m.header.stamp), m.position[0], m.position[1]))
            else:
                rows.append((nc.stamp_to_ns(m.header.stamp), m.point.x, m.point.y))
        return rows

    def spin_once(self, timeout: float) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def _series(rec: _Collector, h: float, duration: float, u_limit: float) -> metrics_mod.RunSeries:
    end_ns = round(duration * 1e9)

    def arr(rows):
        # Only what lies inside the run: the graph goes on a little while it stops.
        rows = sorted({r for r in rows if r[0] <= end_ns})
        if not rows:
            return np.zeros(0), np.zeros((0, 2))
        a = np.array(rows, dtype=float)
        return a[:, 0] * 1e-9, a[:, 1:3]

    tm, y = arr(rec.decoded("meas"))
    tr, ym = arr(rec.decoded("ref"))
    tc, u = arr(rec.decoded("cmd"))
    return metrics_mod.RunSeries(tm, y, tr, ym, tc, u, h, duration, u_limit)


def _progress(sim_s: float, total: float, speed: float, tty: bool) -> None:
    bar = int(30 * min(sim_s / total, 1.0))
    line = (f"  sim {sim_s:5.1f} / {total:.0f} s  [{'#' * bar}{'.' * (30 - bar)}]  "
            f"{speed:5.1f}× real time")
    if tty:
        print("\r" + line, end="", flush=True)
    else:
        print(line, flush=True)


def scenario_overrides(scenario: str, controller: str, seed: int) -> dict[str, dict]:
    """Per-executable parameter overrides (`-p`) that select a scenario and a law."""
    return {
        "reference": SCENARIOS[scenario],
        "controller": {"algorithm": controller},
        # Controller + the runner's recorder must both hear t_0.
        "plant": {"seed": seed, "lockstep_subscribers": 2},
    }


def node_values(graph: GraphSpec, executable: str, overrides: dict[str, dict]) -> dict:
    """The parameter values a node of the graph runs with (defaults < file < -p)."""
    from ballplate_control import reference_node
    from ballplate_sim import plant_node

    specs = {"controller": CONTROLLER_SPECS, "reference": reference_node.SPECS,
             "plant": plant_node.SPECS}[executable]
    spec = graph.node(executable)
    return params_mod.values_from_file(
        specs, graph.params_file, executable,
        {**spec.parameters, **overrides.get(executable, {})},
    )


def demo_setup(scenario: str, controller: str, seed: int = 1,
               graph_path: Path = DEFAULT_GRAPH) -> LoopSetup:
    """The ROS-free loop with exactly the parameters the demo's processes get."""
    from ballplate_control import reference_node
    from ballplate_sim.plant import PlantParams
    from ballplate_sim.touchscreen import TouchScreenParams

    graph = load_graph(graph_path)
    ov = scenario_overrides(scenario, controller, seed)
    ctrl = build_config(node_values(graph, "controller", ov))
    ref = reference_node.build_config(node_values(graph, "reference", ov))
    plant = node_values(graph, "plant", ov)
    return LoopSetup(
        reference=ref, algorithm=controller,
        params_x=ctrl.params[controller][0], params_y=ctrl.params[controller][1],
        plant=PlantParams(**params_mod.dataclass_values(PlantParams, plant)),
        screen=TouchScreenParams(**params_mod.dataclass_values(TouchScreenParams, plant,
                                                               "screen.")),
        seed=plant["seed"], initial_position=tuple(plant["initial_position"]),
        h_ns=round(plant["h"] * 1e9),
    )


def run(args: argparse.Namespace) -> int:
    graph = load_graph(args.graph)
    params_file = graph.params_file
    overrides = scenario_overrides(args.scenario, args.controller, args.seed)
    h = float(node_values(graph, "plant", overrides)["h"])
    u_limit = float(node_values(graph, "controller", overrides)["u_limit_rad"])
    domain = args.domain_id
    if domain is None:
        env_domain = os.environ.get("ROS_DOMAIN_ID", "")
        domain = int(env_domain) if env_domain.isdigit() else random.randint(1, 100)
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) / f"{stamp}-{args.scenario}-{args.controller}"
    (out / "logs").mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    print(f"ballplate demo: {args.scenario} with the {args.controller} controller, "
          f"{args.duration:.0f} s of sim time (ROS_DOMAIN_ID={domain})")
    rec = _Collector(domain)
    from ballplate_common.node_common import StopRequest

    stop = StopRequest()  # Ctrl-C / SIGTERM, checked between callbacks
    procs = Processes()
    logs = []
    t_wall0 = time.monotonic()
    interrupted = False
    failure = None
    try:
        def start(spec):
            log = open(out / "logs" / f"{spec.executable}.log", "wb")
            logs.append(log)
            argv = command(spec, params_file, overrides.get(spec.executable))
            procs.start(spec.executable, argv, env, log)

        # The clock owner starts last, once this recorder hears the other nodes:
        # discovery can take seconds, and what it missed before t_0 would be lost.
        plants = [n for n in graph.nodes if n.executable == "plant"]
        for spec in graph.nodes:
            if spec not in plants:
                start(spec)
        rec.wait_for_publishers(("reference", "servo/command"), procs, stop)
        for spec in plants:
            start(spec)
        # The loop's nodes come first on these 2 cores; this recorder only has to
        # keep up on average (its queue is deep), so it yields to them.
        os.nice(19)
        tty = sys.stdout.isatty()
        last_print, last_progress_ns, last_progress_wall = 0.0, -1, time.monotonic()
        total_ns = int(args.duration * 1e9)
        while rec.clock_ns < total_ns:
            rec.spin_once(0.02)
            if stop.requested:
                raise KeyboardInterrupt
            now = time.monotonic()
            if rec.clock_ns != last_progress_ns:
                last_progress_ns, last_progress_wall = rec.clock_ns, now
            elif now - last_progress_wall > STALL_TIMEOUT_S:
                failure = f"simulated time stopped at {rec.clock_ns * 1e-9:.2f} s"
                break
            dead = procs.dead()
            if dead:
                failure = ", ".join(f"{n} exited with code {c}" for n, c in dead)
                break
            if now - last_print > (0.5 if tty else 5.0) and rec.first_clock_wall is not None:
                elapsed = max(now - rec.first_clock_wall, 1e-9)
                _progress(rec.clock_ns * 1e-9, args.duration, rec.clock_ns * 1e-9 / elapsed, tty)
                last_print = now
        # Collect what is still in flight for the last sample.
        end = time.monotonic() + 0.3
        while time.monotonic() < end and not stop.requested:
            rec.spin_once(0.02)
    except KeyboardInterrupt:
        interrupted = True
        print("\ninterrupted: stopping the graph and saving what was recorded")
    finally:
        codes = procs.stop()
        for log in logs:
            log.close()
    wall = time.monotonic() - t_wall0
    sim_s = rec.clock_ns * 1e-9
    if rec.first_clock_wall is not None and rec.last_clock_wall is not None:
        speedup = sim_s / max(rec.last_clock_wall - rec.first_clock_wall, 1e-9)
    else:
        speedup = 0.0
    print()
    if failure:
        print(f"demo failed: {failure}; node logs are in {out / 'logs'}", file=sys.stderr)
        for name, _code in procs.dead():
            tail = (out / "logs" / f"{name}.log").read_text(errors="replace")[-2000:]
            print(f"----- {name}.log (end)\n{tail}", file=sys.stderr)
    series = _series(rec, h, min(sim_s, args.duration), u_limit)
    rec.close()
    # The raw series first, so nothing the run saw is lost whatever follows.
    np.savez(out / "series.npz", t_meas=series.t_meas, y=series.y, t_ref=series.t_ref,
             y_m=series.y_m, t_cmd=series.t_cmd, u=series.u)
    try:
        m = metrics_mod.compute(series, transient_s=args.transient)
    except ValueError as exc:
        m, no_metrics = None, str(exc)
    report = {
        "scenario": args.scenario,
        "controller": args.controller,
        "duration_s": round(min(sim_s, args.duration), 6),
        "transient_s": args.transient,
        **(m.as_dict() if m else {"metrics": None, "no_metrics_because": no_metrics}),
        "sim_speedup": speedup,
        "wall_time_s": wall,
        "seed": args.seed,
        "ros_domain_id": domain,
        "interrupted": interrupted,
        "failure": failure,
        "exit_codes": codes,
        "source": "live subscription in the runner",
    }
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    if m is None:
        print(f"no metrics: {no_metrics}; the recorded series is in {out}", file=sys.stderr)
        return 130 if interrupted else 1
    plot_run(series, m, f"{args.scenario} — {args.controller} controller (simulated rig)",
             out / "plot.png")
    _summary(report, out)
    bad_exit = {n: c for n, c in codes.items() if c not in (0, None) or c is None}
    if bad_exit and not failure:
        print(f"warning: node exit codes {bad_exit}", file=sys.stderr)
    return 1 if failure else (130 if interrupted else 0)


def _summary(r: dict, out: Path) -> None:
    def f(v, unit="", fmt="{:.2f}"):
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return "n/a"
        return fmt.format(v) + unit

    print(f"  scenario            {r['scenario']}  ({r['controller']} controller)")
    print(f"  sim time            {f(r['duration_s'], ' s', '{:.1f}')}  "
          f"(metrics after {r['transient_s']:.0f} s)")
    print(f"  RMS error           {f(r['rms_error_mm'], ' mm')}   "
          f"(x {f(r['rms_error_mm_x'], ' mm')}, y {f(r['rms_error_mm_y'], ' mm')})")
    print(f"  max error           {f(r['max_error_mm'], ' mm')}")
    print(f"  saturation          {f(r['saturation_share'] * 100, ' %', '{:.1f}')}")
    print(f"  lost contact        {f(r['lost_contact_s'], ' s')}")
    print(f"  sim speed-up        {f(r['sim_speedup'], '× real time', '{:.1f}')}")
    print(f"results: {out}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ballplate-demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="circle", choices=sorted(SCENARIOS))
    parser.add_argument("--controller", default="consecutive", choices=CONTROLLERS)
    parser.add_argument("--duration", type=float, default=30.0, help="sim seconds (default 30)")
    parser.add_argument("--transient", type=float, default=5.0,
                        help="seconds excluded from the metrics (default 5)")
    parser.add_argument("--seed", type=int, default=1, help="plant noise seed")
    parser.add_argument("--graph", type=Path, default=DEFAULT_GRAPH)
    parser.add_argument("--out", type=Path, default=ROOT / "runs")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID for the graph (default: $ROS_DOMAIN_ID, else random)")
    args = parser.parse_args(argv)
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        parser.error("--domain-id must be in 0..232 (DDS port range)")
    if not args.duration > args.transient >= 0:
        parser.error("--duration must be longer than --transient, which must be ≥ 0")
    try:
        return run(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
