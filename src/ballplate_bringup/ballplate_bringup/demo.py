"""`make demo`: the simulated rig tracks a scenario; metrics and a plot come out.

Starts the graph of ``config/sim_graph.yaml`` (plant in lockstep, reference,
controller) in one ``compose`` process, or with ``--processes`` as separate
processes exactly as ``ros2 run`` would (the recorder is a process of its own
either way; composed, it takes the topics published every step and the markers
from the graph's process over a tap, ``bag_tap``), runs it for ``--duration``
seconds of simulated time with progress on the terminal, checks the run against
the ROS-free loop, then writes ``runs/<timestamp>/`` with ``bag/`` (every topic of
the graph, recorded by the ``record`` executable), ``report.json`` and ``plot.png``
(both from ``inspect`` of that bag), ``series.npz`` (the samples the metrics use)
and each node's log.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import shutil
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from ballplate_bag import bag_inspect
from ballplate_bag.bag_io import BagError, open_bag, write_metadata
from ballplate_bringup import compose
from ballplate_bringup.graph import GraphSpec, Processes, command, find_executable, load_graph
from ballplate_common import cdr
from ballplate_common import params as params_mod
from ballplate_common.domains import DomainLease, run_domain
from ballplate_common.topics import CONTRACT_TYPES
from ballplate_control.algorithms import ALGORITHMS, build_config
from ballplate_control.algorithms import SPECS as CONTROLLER_SPECS
from ballplate_studies.closed_loop import LoopSetup
from ballplate_studies.plots import plot_run

ROOT = Path(__file__).resolve().parents[3]
DEFAULT_GRAPH = ROOT / "config" / "sim_graph.yaml"

#: Scenario → reference-node parameter overrides (the scenarios of docs/benchmarks.md).
SCENARIOS: dict[str, dict] = {
    "circle": {"trajectory": "circle"},
    "figure8": {"trajectory": "figure8"},
    "square": {"trajectory": "square"},
    "setpoint": {"trajectory": "setpoint", "setpoint": [0.05, -0.03]},
    "point_to_point": {"trajectory": "min_jerk"},
}
CONTROLLERS = tuple(ALGORITHMS)
LIVE_LAYOUT = ROOT / "config" / "foxglove" / "ballplate.json"
# --live: the lockstep graph at the wall clock's pace, so that a person can watch it.
LIVE_PACE = 1.0
#: The nodes ``--remote`` can leave to another machine. The plant stays here: it owns
#: /clock and starts last, once the recorder has matched everything else.
REMOTE_CAPABLE = ("reference", "controller")
REMOTE_WAIT_S = 300.0  # a person starts the remote nodes by hand
DISCOVERY_RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
STALL_TIMEOUT_S = 15.0  # no sim-time progress this long (wall) → abort, never hang
# The recorder yields to the loop, but not so far that a machine busy with other work
# at normal priority starves it: at 19 it got ~1 % of a core next to two busy loops
# and did not even match the graph in 30 s.
RECORDER_NICENESS = 10
# What the composed graph hands its recorder over the tap instead of DDS: every
# topic published each step (a subscriber in another process would cost the loop
# a transport send per message), and the markers; relative names are in the graph's
# namespaces.  /diagnostics, /rosout and /parameter_events, which other processes
# publish too, stay on DDS.
TAPPED_TOPICS = ("/clock", "ball/position", "ball/true_position", "servo/state",
                 "servo/command", "reference", "reference/accel", "controller/error",
                 "controller/kappa", "plate/markers")


class Progress:
    """The runner's own node: follows the plant's diagnostics for progress and the
    speed-up; the bag holds the data.

    It does not follow ``/clock``: a callback per tick (over a thousand a second)
    would cost the loop a share of the machine, and a runner starved by other work
    would fall behind the graph it has to stop.  The plant reports its sim time and
    speed-up (sim seconds per wall second since t_0) four times a second.
    """

    def __init__(self, domain_id: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions

        from ballplate_common import node_common as nc

        self._rclpy = rclpy
        self.context = Context()
        # Ctrl-C is the runner's to handle (it stops the graph and saves the run):
        # rclpy must not shut its context down underneath it.
        nc.use_project_dds_profile()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("demo_progress", context=self.context)
        self.clock_ns = 0  # the plant's sim time at its latest report
        self.speedup: float | None = None  # the plant's figure at that report
        self.cpu_per_sim_s: float | None = None  # CPU s of the plant's process per sim s
        self.physics_share: float | None = None  # of the loop's wall time
        # The recorder's reports: which of its subscriptions have matched a publisher.
        self.recorder_report: dict[str, str] = {}

        def on_diagnostics(msg):
            for status in msg.status:
                values = {kv.key: kv.value for kv in status.values}
                if status.name.endswith(": recorder"):
                    self.recorder_report = values
                elif status.name.endswith(": simulated rig") and "speedup" in values:
                    t_ns = round(float(values["sim_time_s"]) * 1e9)
                    if t_ns > self.clock_ns:  # from t_1 on: the speed-up is measured
                        self.clock_ns, self.speedup = t_ns, float(values["speedup"])
                        cpu = values.get("process_cpu_per_sim_s")
                        self.cpu_per_sim_s = None if cpu is None else float(cpu)
                        share = values.get("physics_share")
                        self.physics_share = None if share is None else float(share)

        from diagnostic_msgs.msg import DiagnosticArray

        self.node.create_subscription(DiagnosticArray, nc.DIAGNOSTICS, on_diagnostics,
                                      nc.DIAGNOSTICS_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def wait_for(self, ready, procs: Processes, stop, what: str, timeout_s: float = 30.0):
        end = time.monotonic() + timeout_s
        while not ready():
            if stop.requested:
                raise KeyboardInterrupt
            if procs.dead():
                return  # reported by the main loop
            if time.monotonic() > end:
                raise ValueError(f"{what} after {timeout_s} s")
            self.spin_once(0.05)

    def start_held_node(self, procs: Processes, stop) -> None:
        """Call ``/compose/start_last``: the composed graph creates its plant now."""
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, "/compose/start_last")
        self.wait_for(client.service_is_ready, procs, stop,
                      "the composed graph offered no /compose/start_last")
        future = client.call_async(Trigger.Request())
        self.wait_for(future.done, procs, stop, "/compose/start_last did not answer")
        self.node.destroy_client(client)

    def recorder_matched(self, topics) -> bool:
        """Whether the recorder reports a matched publisher on every topic."""
        return all(int(self.recorder_report.get(f"publishers {t}", 0)) > 0 for t in topics)

    def spin_once(self, timeout: float) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def _progress(sim_s: float, total: float, speed: float, tty: bool) -> None:
    bar = int(30 * min(sim_s / total, 1.0))
    line = (f"  sim {sim_s:5.1f} / {total:.0f} s  [{'#' * bar}{'.' * (30 - bar)}]  "
            f"{speed:5.1f}× real time")
    if tty:
        print("\r" + line, end="", flush=True)
    else:
        print(line, flush=True)


def scenario_overrides(scenario: str, controller: str, seed: int,
                       record_over_dds: bool = True) -> dict[str, dict]:
    """Per-executable parameter overrides (`-p`) that select a scenario and a law."""
    return {
        "reference": SCENARIOS[scenario],
        "controller": {"algorithm": controller},
        # Controller + the recorder must both hear t_0 (over the tap, the recorder
        # has every message from the first one on).
        "plant": {"seed": seed, "lockstep_subscribers": 2 if record_over_dds else 1},
    }


def tapped_topics(graph: GraphSpec) -> list[str]:
    """``TAPPED_TOPICS`` fully qualified, in every namespace of the graph's nodes."""
    spaces = sorted({"/" + n.namespace.strip("/") if n.namespace.strip("/") else ""
                     for n in graph.nodes})
    return sorted({t if t.startswith("/") else f"{ns}/{t}"
                   for t in TAPPED_TOPICS for ns in spaces})


def node_values(graph: GraphSpec, executable: str, overrides: dict[str, dict]) -> dict:
    """The parameter values a node of the graph runs with (defaults < file < -p)."""
    from ballplate_control import reference_node
    from ballplate_sim import plant_node

    specs = {"controller": CONTROLLER_SPECS, "reference": reference_node.SPECS,
             "plant": plant_node.SPECS}[executable]
    spec = graph.node(executable)
    return params_mod.values_from_file(
        specs, graph.params_files, executable,
        {**spec.parameters, **overrides.get(executable, {})},
    )


def demo_setup(scenario: str, controller: str, seed: int = 1,
               graph_path: Path = DEFAULT_GRAPH, rig_params: Path | None = None) -> LoopSetup:
    """The ROS-free loop with exactly the parameters the demo's processes get
    (``rig_params``: a rig's parameters file on top of the graph's, as --rig-params)."""
    from ballplate_control import reference_node
    from ballplate_sim.plant import PlantParams
    from ballplate_sim.touchscreen import TouchScreenParams

    graph = load_graph(graph_path)
    if rig_params is not None:
        graph = graph.with_params_file(rig_params)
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
        h_ns=round(plant["h"] * 1e9), level_error_rad=tuple(plant["level_error_rad"]),
        rolling_resistance=plant["rolling_resistance"],
    )


# Held for the life of the demo's process: the lock goes with it.
_DOMAIN_LEASE = DomainLease()


def graph_domain_id(requested: int | None) -> int:
    """``--domain-id``, else ``$ROS_DOMAIN_ID``, else a domain leased on this machine
    (ballplate_common.domains, as the test suite's), so that no other graph of this
    project, a test suite's included, is on it."""
    return run_domain(requested, _DOMAIN_LEASE)


def graph_env(domain: int, remote: tuple[str, ...] = ()) -> dict[str, str]:
    """The environment of the graph's processes: the run's domain, logs written as
    they come, and discovery kept on this machine unless the caller chose otherwise.

    With nodes on another machine (``remote``), discovery reaches the subnet (Jazzy's
    own default); a caller's LOCALHOST would never find them, and is refused.
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    if remote and env.get(DISCOVERY_RANGE, "").upper() in ("LOCALHOST", "OFF"):
        raise ValueError(f"--remote: {DISCOVERY_RANGE}={env[DISCOVERY_RANGE]} keeps "
                         "discovery on this machine; unset it or set SUBNET")
    env.setdefault(DISCOVERY_RANGE, "SUBNET" if remote else "LOCALHOST")
    return env


def remote_nodes(text: str) -> tuple[str, ...]:
    """``--remote``'s value: a comma-separated subset of ``REMOTE_CAPABLE``."""
    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    wrong = [n for n in names if n not in REMOTE_CAPABLE]
    if wrong or not names:
        raise argparse.ArgumentTypeError(
            f"{', '.join(wrong) or repr(text)}: --remote takes "
            f"{' and/or '.join(REMOTE_CAPABLE)}, comma-separated")
    return names


class GraphRun:
    """What this runner and the serial path's (``emulated_demo``) share: the graph's
    processes started with their logs, Ctrl-C, and how the run ended.

    A runner sets ``out``, ``graph``, ``overrides``, ``env`` and ``procs``, and has
    ``_start_and_follow`` (start the graph, follow it to the end of the run) and
    ``_stop_everything``.
    """

    def __init__(self, remote: tuple[str, ...] = ()) -> None:
        self.remote = remote  # the graph's nodes another machine runs (--remote)
        self.logs: list = []
        self.interrupted = False
        self.failure: str | None = None  # why the run ended before it should have
        self.codes: dict[str, int | None] = {}  # each process's exit code

    def run_graph(self) -> None:
        """Start the graph, follow it to the end of the run and stop it whatever happens.

        Ctrl-C ends the run early and keeps what was recorded; an error on the way
        (a process that never came up) reaches the caller once every process is stopped.
        """
        try:
            self._start_and_follow()
        except KeyboardInterrupt:
            self.interrupted = True
            print("\ninterrupted: stopping the graph and saving what was recorded")
        finally:
            self._stop_everything()

    def _start_and_follow(self) -> None:
        raise NotImplementedError

    def _stop_everything(self) -> None:
        raise NotImplementedError

    def _open_log(self, name: str):
        log = open(self.out / "logs" / f"{name}.log", "wb")
        self.logs.append(log)
        return log

    def _start_node(self, spec) -> None:
        """Start a node of the graph here, unless it runs on another machine."""
        if spec.executable in self.remote:
            return
        log = self._open_log(spec.executable)
        argv = command(spec, self.graph.params_file, self.overrides.get(spec.executable),
                       self.graph.extra_params_files)
        self.procs.start(spec.executable, argv, self.env, log)

    def _start_live(self, sim_time: bool) -> None:
        """``--live``: the live view beside the graph, on its domain (docs/live.md)."""
        if not self.args.live:
            return
        self.procs.start("live", [
            str(find_executable("ballplate_live", "live")), "--ros-args",
            "-p", f"port:={self.args.live_port}",
            "-p", f"use_sim_time:={'true' if sim_time else 'false'}"],
            self.env, self._open_log("live"))
        print(f"  live view on ws://127.0.0.1:{self.args.live_port}: in Foxglove, Open "
              f"connection → Foxglove WebSocket, then import the layout {LIVE_LAYOUT}",
              flush=True)

    def _announce_remote(self, domain: int) -> None:
        """The command line of each node left to another machine, as `ros2 run` there
        takes it, with the domain and discovery range it must share with this one."""
        if not self.remote:
            return
        print(f"  on the other machine, with ROS_DOMAIN_ID={domain} and "
              f"{DISCOVERY_RANGE}={self.env[DISCOVERY_RANGE]} (paths are this "
              "checkout's: give yours there), start:")
        for spec in self.graph.nodes:
            if spec.executable in self.remote:
                argv = command(spec, self.graph.params_file,
                               self.overrides.get(spec.executable),
                               self.graph.extra_params_files)
                print("    " + shlex.join(["ros2", "run", spec.package, spec.executable,
                                            *argv[1:]]))
        print(f"  waiting up to {REMOTE_WAIT_S:.0f} s for them", flush=True)

    def _close_logs(self) -> None:
        for log in self.logs:
            log.close()

    def _exit_code(self) -> int:
        """1 after a failure, else 130 after Ctrl-C, else 0."""
        return 1 if self.failure else (130 if self.interrupted else 0)


class DemoRun(GraphRun):
    """One run of the demo, from the processes it starts to the results it writes.

    A class because every step (start the recorder and the graph, follow the plant,
    stop everything, read the bag, report) needs what the steps before it set up:
    the graph's parameters, the processes and their logs, and how the run ended.
    """

    def __init__(self, args: argparse.Namespace):
        super().__init__(args.remote)
        self.args = args
        self.graph = load_graph(args.graph)
        if args.rig_params is not None:
            self.graph = self.graph.with_params_file(args.rig_params)
        # Composed and recorded, the graph hands its recorder the busy topics over a
        # tap instead of DDS (TAPPED_TOPICS).
        self.tap = args.record and args.composed
        self.overrides = scenario_overrides(args.scenario, args.controller, args.seed,
                                            args.record and not self.tap)
        # The plant steps no further than the run: the bag ends with its last step
        # instead of growing while the recorder drains and the graph stops.
        self.overrides["plant"]["stop_at_s"] = float(args.duration)
        if args.live:
            self.overrides["plant"]["lockstep_pace"] = LIVE_PACE
        self.h = float(node_values(self.graph, "plant", self.overrides)["h"])
        self.u_limit = float(node_values(self.graph, "controller",
                                         self.overrides)["u_limit_rad"])
        self.domain = graph_domain_id(args.domain_id)
        self.env = graph_env(self.domain, self.remote)
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        self.out = Path(args.out) / f"{stamp}-{args.scenario}-{args.controller}"
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        print(f"ballplate demo: {args.scenario} with the {args.controller} controller, "
              f"{args.duration:.0f} s of sim time (ROS_DOMAIN_ID={self.domain})")
        self.rec = Progress(self.domain)
        from ballplate_common.node_common import StopRequest

        self.stop = StopRequest()  # Ctrl-C / SIGTERM, checked between callbacks
        self.procs = Processes()
        self.recorder = Processes()  # stopped after the graph, so it hears the last samples
        self.bag_dir = self.out / "bag"
        self.tap_dir = Path(tempfile.mkdtemp(prefix="ballplate-tap-")) if self.tap else None
        self.tap_pipe = self.tap_dir / "tap" if self.tap_dir else None
        self.tap_hold: int | None = None  # this process's read end of the tap's pipe
        self.title = f"{args.scenario} — {args.controller} controller (simulated rig)"
        self.wall_s = 0.0

    def run_graph(self) -> None:
        t_wall0 = time.monotonic()  # report.json's wall_time_s
        super().run_graph()
        self.wall_s = time.monotonic() - t_wall0

    def _start_and_follow(self) -> None:
        self._start_graph()
        self._follow_plant()
        self._let_recorder_catch_up()

    def _start_graph(self) -> None:
        """The recorder, the nodes, and once the bag can hear them, the clock owner.

        The clock owner starts last, once the recorder is subscribed and the other
        nodes are up: discovery can take seconds, and what the bag missed before t_0
        would be lost.
        """
        if self.args.record:
            self._start_recorder()
        self._start_live(sim_time=True)
        plants = [n for n in self.graph.nodes if n.executable == "plant"]
        if self.args.composed:
            self._start_composed(plants)
        else:
            for spec in self.graph.nodes:
                if spec not in plants:
                    self._start_node(spec)
        self._announce_remote(self.domain)
        both = Processes()
        both.procs = self.procs.procs + self.recorder.procs
        self._wait_until_heard(both)
        if self.args.composed:
            self.rec.start_held_node(both, self.stop)
        else:
            for spec in plants:
                self._start_node(spec)

    def _start_recorder(self) -> None:
        """The recorder first; it subscribes to every topic of the contract at once.

        The loop's nodes come first on these 2 cores: the recorder only has to keep
        up on average (its queues are deep), so it runs at a lower priority.
        """
        log = self._open_log("record")
        if self.tap_pipe is not None:
            # Made and held open for reading here, never read: compose's end
            # opens whether or not the recorder has got that far yet.
            os.mkfifo(self.tap_pipe)
            self.tap_hold = os.open(self.tap_pipe, os.O_RDONLY | os.O_NONBLOCK)
        tap_argv = ["--tap", str(self.tap_pipe)] if self.tap_pipe else []
        self.recorder.start("record", recorder_argv(
            self.bag_dir, self.h, self.u_limit, self.title, tap_argv), self.env, log)

    def _start_composed(self, plants: list) -> None:
        """One process for the whole graph (``compose``), its plant held back until it
        is told to start, as the plant process of ``--processes`` starts last."""
        if len(plants) != 1:
            raise ValueError("a composed graph needs exactly one plant (or use --processes)")
        log = self._open_log("compose")
        blocks = compose.block_argv(compose.graph_blocks(self.graph, self.overrides))
        tap_argv = (["--tap", str(self.tap_pipe), ",".join(tapped_topics(self.graph))]
                    if self.tap else [])
        self.procs.start("compose", [str(find_executable("ballplate_bringup", "compose")),
                                     *tap_argv, "--hold-last", *blocks], self.env, log)

    def _wait_until_heard(self, both: Processes) -> None:
        """Until what the controller and the reference publish from t_0 on reaches the
        bag (or, unrecorded, until they are up).

        Matched, not only discovered.  (Over DDS the plant's own topics are matched
        before it steps: it waits for the recorder on ball/position.  Tapped, these
        topics count as matched once the tap has declared them, and the tap has every
        message from the first one on.)
        """
        rec = self.rec
        wait_s = REMOTE_WAIT_S if self.remote else 30.0
        if self.args.record:
            rec.wait_for(lambda: rec.recorder_matched((
                "/reference", "/reference/accel", "/servo/command", "/controller/error")),
                both, self.stop, "the recorder did not match the controller and the reference",
                wait_s)
        else:
            rec.wait_for(lambda: all(rec.node.count_publishers(t) > 0
                                     for t in ("reference", "servo/command")),
                         both, self.stop, "the controller and the reference were not up",
                         wait_s)

    def _follow_plant(self) -> None:
        """Progress on the terminal until the plant reports ``--duration``; a stalled
        sim clock or a process that exited ends the run as a failure."""
        rec = self.rec
        tty = sys.stdout.isatty()
        last_print, last_progress_ns, last_progress_wall = 0.0, -1, time.monotonic()
        total_ns = int(self.args.duration * 1e9)
        while rec.clock_ns < total_ns:
            rec.spin_once(0.02)
            if self.stop.requested:
                raise KeyboardInterrupt
            now = time.monotonic()
            if rec.clock_ns != last_progress_ns:
                last_progress_ns, last_progress_wall = rec.clock_ns, now
            elif now - last_progress_wall > STALL_TIMEOUT_S:
                self.failure = f"simulated time stopped at {rec.clock_ns * 1e-9:.2f} s"
                return
            dead = self.procs.dead() + self.recorder.dead()
            if dead:
                self.failure = ", ".join(f"{n} exited with code {c}" for n, c in dead)
                return
            if now - last_print > (0.5 if tty else 5.0) and rec.speedup is not None:
                _progress(rec.clock_ns * 1e-9, self.args.duration, rec.speedup, tty)
                last_print = now

    def _let_recorder_catch_up(self) -> None:
        """Before the graph stops, let the recorder take every step: it runs at nice
        10 and may lag.  Wait (at most 10 s) until it reports a servo/state for each
        step up to the plant's last report."""
        steps = self.rec.clock_ns // round(self.h * 1e9)
        end = time.monotonic() + 10.0
        while (time.monotonic() < end and not self.stop.requested and self.args.record
               and int(self.rec.recorder_report.get("count /servo/state", 0)) < steps):
            self.rec.spin_once(0.02)

    def _stop_everything(self) -> None:
        """The graph, then the recorder, then the tap's pipe and the logs."""
        # Tapped, the composed process hands the recorder what it still holds
        # before it exits (bag_tap.TapWriter.close waits up to 10 s for it).
        self.codes = self.procs.stop(timeout_s=30.0 if self.tap else 5.0)
        self.codes.update(stop_recorder(self.recorder))
        if self.tap_hold is not None:
            os.close(self.tap_hold)
        if self.tap_dir is not None:
            shutil.rmtree(self.tap_dir, ignore_errors=True)
        self._close_logs()

    def save_results(self) -> int:
        """Metrics from the bag into ``report.json``, ``series.npz`` and ``plot.png``,
        the summary on the terminal; returns the exit code."""
        sim_s = self.rec.clock_ns * 1e-9
        print()
        if self.failure:
            self._print_failure()
        self.rec.close()
        duration, series, m, no_metrics = self._read_bag(min(sim_s, self.args.duration))
        identical = None
        if series is not None:
            identical = same_as_ros_free_loop(series, self.args, duration)
            np.savez(self.out / "series.npz", t_meas=series.t_meas, y=series.y,
                     t_ref=series.t_ref, y_m=series.y_m, t_cmd=series.t_cmd, u=series.u,
                     t_true=series.t_true, y_true=series.y_true)
        report = self._report(duration, m, no_metrics, identical)
        (self.out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        return self._conclude(report, series, m, no_metrics)

    def _print_failure(self) -> None:
        """Why the run failed, and the end of each exited process's log."""
        logs = self.out / "logs"
        print(f"demo failed: {self.failure}; node logs are in {logs}", file=sys.stderr)
        for name, _code in self.procs.dead():
            tail = (logs / f"{name}.log").read_text(errors="replace")[-2000:]
            print(f"----- {name}.log (end)\n{tail}", file=sys.stderr)

    def _read_bag(self, duration: float):
        """(The run's length, its series, its metrics, why there are none) from the bag.

        The length is the bag's (``finish_bag``) once the bag could be finished.
        """
        series = m = None
        try:
            if not self.args.record:
                return duration, None, None, "nothing recorded (--no-record)"
            bag, duration = finish_bag(self.bag_dir, "/servo/state", duration)
            _facts, series, m, no_metrics = bag_inspect.report(bag, self.args.transient)
        except (BagError, OSError) as exc:
            no_metrics = f"the bag could not be read: {exc}"
        return duration, series, m, no_metrics

    def _report(self, duration: float, m, no_metrics: str | None,
                identical: bool | None) -> dict:
        """What ``report.json`` holds."""
        args, rec = self.args, self.rec
        return {
            "scenario": args.scenario,
            "controller": args.controller,
            "rig_params": None if args.rig_params is None else str(args.rig_params),
            "duration_s": round(duration, 6),
            "transient_s": args.transient,
            **(m.as_dict() if m else {"metrics": None, "no_metrics_because": no_metrics}),
            "sim_speedup": rec.speedup or 0.0,
            # CPU seconds of the plant's process per sim second (the whole graph composed).
            "plant_process_cpu_per_sim_s": rec.cpu_per_sim_s,
            "plant_physics_share": rec.physics_share,
            "bit_identical_to_ros_free_loop": identical,
            "wall_time_s": self.wall_s,
            "processes": "composed" if args.composed else "one per node",
            "seed": args.seed,
            "ros_domain_id": self.domain,
            "interrupted": self.interrupted,
            "failure": self.failure,
            "exit_codes": self.codes,
            "source": f"inspect of {self.bag_dir}" if args.record else None,
        }

    def _conclude(self, report: dict, series, m, no_metrics: str | None) -> int:
        """The plot and the summary where there are metrics; the exit code: 1 after a
        failure (or, recorded, without metrics), else 130 after Ctrl-C, else 0."""
        if m is None and not self.args.record:
            print(f"  sim speed-up        {report['sim_speedup']:.1f}× real time "
                  "(nothing recorded)")
            print(f"results: {self.out}")
            return self._exit_code()
        if m is None:
            print(f"no metrics: {no_metrics}; what was recorded is in {self.out}",
                  file=sys.stderr)
            return 130 if self.interrupted else 1
        plot_run(series, m, self.title, self.out / "plot.png")
        _summary(report, self.out)
        bad_exit = {n: c for n, c in self.codes.items() if c != 0}  # None: it was killed
        if bad_exit and not self.failure:
            print(f"warning: node exit codes {bad_exit}", file=sys.stderr)
        return self._exit_code()


def run(args: argparse.Namespace) -> int:
    """One demo: the graph run to ``--duration`` (or Ctrl-C), then its results."""
    demo = DemoRun(args)
    demo.run_graph()
    return demo.save_results()


def recorder_argv(bag_dir: Path, h: float, u_limit_rad: float, title: str,
                  extra: list[str] | None = None) -> list[str]:
    """The demos' recorder: every topic of the contract at a lower priority (the loop's
    nodes come first; the recorder only has to keep up on average, its queues are
    deep), with the run's sample period, servo limit and title in ``custom_data``
    for ``inspect``."""
    custom = [f"{bag_inspect.KEY_H}={h!r}", f"{bag_inspect.KEY_U_LIMIT}={u_limit_rad!r}",
              f"{bag_inspect.KEY_TITLE}={title}"]
    return ["nice", "-n", str(RECORDER_NICENESS),
            str(find_executable("ballplate_bag", "record")), *CONTRACT_TYPES, "--all",
            "-o", str(bag_dir), *(extra or []), "--custom-data", *custom,
            "--ros-args", "-r", "__node:=demo_recorder"]


def stop_recorder(recorder: Processes) -> dict[str, int | None]:
    """Stop the demo's recorder once the graph has stopped; its exit codes.

    It finalises the bag now. Niced on a saturated machine it gets almost no CPU,
    so it gets its priority back where the system allows that, and time: killed,
    it would leave a bag that needs --repair.
    """
    for _name, p in recorder.procs:
        try:
            os.setpriority(os.PRIO_PROCESS, p.pid, 0)
        except OSError:
            pass
    return recorder.stop(timeout_s=120.0)


def finish_bag(bag_dir: Path, every_step: str, duration_s: float,
               start_ns: int | None = None, slack_s: float = 0.0):
    """Store the run's window in the bag, so ``inspect`` alone gives this report.

    The run starts at ``start_ns`` (absent: the bag's first measurement, t = 0 of a
    sim-time run) and ends at the last message on ``every_step`` (a topic published
    every step, with or without contact) within ``duration_s`` (+ ``slack_s``) of it:
    on sim time /clock announces t_{k+1} before the plant gets there, so after Ctrl-C
    the clock can be a step ahead; a rig's stamps are k·h to within the clock map's
    microseconds. Returns the bag and the run's length.
    """
    bag = open_bag(bag_dir)
    origin_ns = start_ns or 0
    stamps = [cdr.read_stamp(m.data) - origin_ns for m in bag.messages({every_step})]
    end_ns = round((duration_s + slack_s) * 1e9)
    inside = [s for s in stamps if 0 <= s <= end_ns]
    if inside:
        duration_s = max(inside) * 1e-9
    info = dict(bag.metadata)
    window = {bag_inspect.KEY_DURATION: repr(duration_s)}
    if start_ns is not None:
        window[bag_inspect.KEY_START] = str(start_ns)
    info["custom_data"] = {**(info.get("custom_data") or {}), **window}
    write_metadata(bag_dir, info)
    return open_bag(bag_dir), duration_s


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
    print(f"  max error           {f(r['max_error_mm'], ' mm')}   (measured position)")
    if r.get("true_rms_error_mm") is not None:
        print(f"  true ball           RMS {f(r['true_rms_error_mm'], ' mm')}, "
              f"max {f(r['true_max_error_mm'], ' mm')}")
    print(f"  saturation          {f(r['saturation_share'] * 100, ' %', '{:.1f}')}")
    print(f"  command jitter      {f(r['command_jitter_mrad'], ' mrad', '{:.1f}')}")
    print(f"  lost contact        {f(r['lost_contact_s'], ' s')}")
    print(f"  sim speed-up        {f(r['sim_speedup'], '× real time', '{:.1f}')}")
    same = {True: "yes", False: "no"}.get(r.get("bit_identical_to_ros_free_loop"), "–")
    print(f"  bit-identical to the ROS-free loop: {same}")
    print(f"results: {out}")


def same_as_ros_free_loop(series, args: argparse.Namespace, duration: float) -> bool:
    """Whether every recorded measurement and command equals, bit for bit, those of
    ``closed_loop.simulate`` with the same parameters (the lockstep protocol's promise).
    """
    from ballplate_studies.closed_loop import simulate

    offline = simulate(demo_setup(args.scenario, args.controller, args.seed, args.graph,
                                  args.rig_params), duration)
    return all(np.array_equal(a, b) for a, b in (
        (series.t_meas, offline.t_meas), (series.y, offline.y), (series.u, offline.u)))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The runner's options (shared with the emulated-rig runner)."""
    parser.add_argument("--scenario", default="circle", choices=sorted(SCENARIOS))
    parser.add_argument("--controller", default="consecutive", choices=CONTROLLERS)
    parser.add_argument("--duration", type=float, default=30.0, help="sim seconds (default 30)")
    parser.add_argument("--transient", type=float, default=5.0,
                        help="seconds excluded from the metrics (default 5)")
    parser.add_argument("--seed", type=int, default=1, help="plant noise seed")
    parser.add_argument("--no-record", dest="record", action="store_false",
                        help="run the graph without the recorder (no bag, no metrics): "
                             "for measuring what recording costs")
    parser.add_argument("--graph", type=Path, default=DEFAULT_GRAPH)
    parser.add_argument("--rig-params", type=Path, default=None, metavar="FILE",
                        help="a rig's parameters file loaded on top of the graph's, e.g. "
                             "config/rig.yaml from `identify`")

    parser.add_argument("--out", type=Path, default=ROOT / "runs")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID for the graph (default: $ROS_DOMAIN_ID, else a "
                             "domain no other ballplate graph on this machine holds)")
    parser.add_argument("--remote", type=remote_nodes, default=(), metavar="NODES",
                        help="reference and/or controller, comma-separated: they run on "
                             "another machine on the same ROS domain; the run prints their "
                             "command lines and waits for them (up to 5 min). Discovery "
                             "then reaches the subnet")
    parser.add_argument("--live", action="store_true",
                        help="serve the graph to Foxglove while it runs (docs/live.md); "
                             "the simulated rig then keeps the wall clock's pace")
    parser.add_argument("--live-port", type=int, default=8765, metavar="PORT",
                        help="the live view's WebSocket port (default 8765)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ballplate-demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    parser.add_argument("--processes", dest="composed", action="store_false",
                        help="one process per node, as `ros2 run` starts them, instead of "
                             "the whole graph in one `compose` process (the default)")
    args = parser.parse_args(argv)
    check_arguments(parser, args)
    if args.remote:
        args.composed = False  # nodes on two machines are processes of their own
    return run_or_explain(run, args, "demo")


def check_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """The checks of the options every runner shares (add_arguments): exit 2 on a bad one."""
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        parser.error("--domain-id must be in 0..232 (DDS port range)")
    if not 0 < args.live_port <= 65535:
        parser.error("--live-port must be in 1..65535")
    if not args.duration > args.transient >= 0:
        parser.error("--duration must be longer than --transient, which must be ≥ 0")


def run_or_explain(run_graph, args: argparse.Namespace, name: str) -> int:
    """``run_graph(args)``; a refused parameter file or value is one line and exit 2."""
    try:
        return run_graph(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
