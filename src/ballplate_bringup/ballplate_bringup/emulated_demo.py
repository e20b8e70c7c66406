"""`make demo RIG=emulated` / `RIG=simavr`: the demo's graph through the serial path.

The graph of ``config/sim_graph.yaml`` with its ``plant`` swapped for a device on a
pty and the ``driver`` on that pty; reference and controller keep their parameters
and run on the wall clock (``use_sim_time: false``), as they would against the real
rig. The device (``--device``) is

* ``emulator``: the Python device emulator (a virtual bridge backed by the simulated
  rig);
* ``simavr``: the compiled firmware (``firmware/build/firmware.elf``) on a simulated
  ATmega328P, its ADC and servo pulses wired to the same simulated rig
  (``ballplate_sim.simavr_rig``; ``make firmware`` builds it).

It runs ``--duration`` seconds in real time, recording every topic with the
``record`` executable, then writes ``runs/<timestamp>-<device>-…/`` with ``bag/``,
``report.json`` and ``plot.png`` (both from ``inspect`` of that bag, as ``make demo``
does), ``series.npz`` and each process's log.  The run starts with the first
measurement after the reference started and the recorder recorded one; the bag notes
that stamp and the run's length in its ``custom_data``, so ``inspect`` of the bag
alone gives the figures this run prints.  The report compares the RMS error with
the simulated demo's loop at the same gains (``sim_rms_error_mm``, computed offline
by ``closed_loop.simulate``): the firmware in the loop is meant to stay within
twice it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from ballplate_bag import bag_inspect
from ballplate_bag.bag_io import BagError
from ballplate_bringup.demo import (
    REMOTE_WAIT_S,
    GraphRun,
    Progress,
    add_arguments,
    check_arguments,
    finish_bag,
    graph_domain_id,
    graph_env,
    recorder_argv,
    run_or_explain,
    scenario_overrides,
    stop_recorder,
)
from ballplate_bringup.graph import Processes, load_graph
from ballplate_bringup.rigs import (
    FASTDDS_TRANSPORTS,
    device_graph,
    emulated_graph,
    loop_environment,
)
from ballplate_studies import metrics as metrics_mod
from ballplate_studies.plots import plot_run

# The firmware in the loop must track within this factor of the simulated demo's RMS.
SIMAVR_RMS_FACTOR = 2.0
RIG_NAMES = {"emulator": "emulated", "simavr": "simavr"}

ROOT = Path(__file__).resolve().parents[3]


class _Follower:
    """The runner's node: the demo's own progress node (``demo.Progress``, which
    hears the recorder's reports) with the measurements and references it needs to
    know when the run starts and how far it has got; the bag holds the data."""

    def __init__(self, domain_id: int):
        from geometry_msgs.msg import PointStamped

        from ballplate_common import node_common as nc

        self._base = Progress(domain_id)
        self.executor = self._base.executor
        self.node = self._base.node
        self.meas: list[int] = []  # stamps (ns)
        self.refs = 0
        q = nc.RECORDER_QOS
        self.node.create_subscription(PointStamped, nc.BALL_POSITION,
                                      lambda m: self.meas.append(nc.stamp_to_ns(m.header.stamp)), q)
        self.node.create_subscription(PointStamped, nc.REFERENCE, self._on_reference, q)

    def _on_reference(self, _msg) -> None:
        self.refs += 1

    def recorder_matched(self, topics) -> bool:
        return self._base.recorder_matched(topics)

    def recorded(self, topic: str) -> int:
        """How many messages on ``topic`` the recorder last reported recorded."""
        return int(self._base.recorder_report.get(f"count {topic}", 0))

    def elapsed_s(self) -> float:
        return (self.meas[-1] - self.meas[0]) * 1e-9 if self.meas else 0.0

    def close(self) -> None:
        self._base.close()


class SerialPathRun(GraphRun):
    """One run of the graph through the serial path, from its processes to its results.

    A class because every step (start the device and the nodes, follow the run, stop
    everything, report) needs what the steps before it set up: the graph, its pty,
    the processes and their logs, and how the run ended.
    """

    def __init__(self, args: argparse.Namespace):
        from ballplate_common.node_common import StopRequest

        super().__init__(args.remote)
        self.args = args
        self.domain = graph_domain_id(args.domain_id)
        self.env = loop_environment(graph_env(self.domain, self.remote))
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        self.rig = RIG_NAMES[args.device]
        self.out = Path(args.out) / f"{stamp}-{self.rig}-{args.scenario}-{args.controller}"
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        self.link = self.out / "tty"  # the device's pty, which the driver opens
        sim = load_graph(args.graph)
        self.graph = (emulated_graph(sim, self.link, args.seed) if args.device == "emulator"
                      else device_graph(sim, self.link))
        self.overrides = scenario_overrides(args.scenario, args.controller, args.seed)
        self.h, self.u_limit = self._controller_step_and_limit()
        self.what = ("emulated rig" if args.device == "emulator"
                     else "the firmware on simavr")
        print(f"ballplate demo ({self.what}, serial path): {args.scenario} with the "
              f"{args.controller} controller, {args.duration:.0f} s in real time "
              f"(ROS_DOMAIN_ID={self.domain})")
        self.rec = _Follower(self.domain)
        self.stop = StopRequest()  # Ctrl-C / SIGTERM, checked between callbacks
        self.procs = Processes()
        self.recorder = Processes()  # stopped after the graph, so it hears the last samples
        self.bag_dir = self.out / "bag"
        self.title = (f"{args.scenario} — {args.controller} controller ({self.what}, "
                      "serial path)")
        self.start_ns: int | None = None  # the run's first measurement

    def _controller_step_and_limit(self) -> tuple[float, float]:
        """(h, u_limit_rad) the controller runs with: the series and metrics use them."""
        from ballplate_common.params import values_from_file
        from ballplate_control.algorithms import SPECS as CONTROLLER_SPECS

        ctrl = self.graph.node("controller")
        values = values_from_file(CONTROLLER_SPECS, self.graph.params_file, "controller",
                                  {**ctrl.parameters, **self.overrides["controller"]})
        return float(values["h"]), float(values["u_limit_rad"])

    def _start_and_follow(self) -> None:
        self.recorder.start("record", recorder_argv(
            self.bag_dir, self.h, self.u_limit, self.title), self.env, self._open_log("record"))
        if self.args.device == "simavr":
            self._start_simavr()
        self._start_live(sim_time=False)
        self._start_nodes()
        self._follow()

    def _stop_everything(self) -> None:
        """The graph, then the recorder (which finalises the bag), then the logs."""
        self.codes = self.procs.stop()
        self.codes.update(stop_recorder(self.recorder))
        self._close_logs()

    def _dead(self) -> list:
        return self.procs.dead() + self.recorder.dead()

    def _wait(self, ready, what: str) -> None:
        """Spin until ``ready()``; a process that exited, or a minute without it (five
        while nodes on another machine are awaited), is an error that names ``what``
        did not come up."""
        end = time.monotonic() + (REMOTE_WAIT_S if self.remote else 60.0)
        while not ready():
            if self.stop.requested:
                raise KeyboardInterrupt
            if self._dead() or time.monotonic() > end:
                raise ValueError(f"{what} did not come up; logs in {self.out / 'logs'}")
            self.rec.executor.spin_once(timeout_sec=0.05)

    def _start_simavr(self) -> None:
        """The firmware on simavr behind the pty, before the driver that opens it."""
        from ballplate_sim.simavr_rig import FIRMWARE_BUILD

        missing = [f for f in ("firmware.elf", "simavr_rig")
                   if not (FIRMWARE_BUILD / f).exists()]
        if missing:
            raise FileNotFoundError(f"{', '.join(missing)} not built in {FIRMWARE_BUILD}: "
                                    "run `make firmware` (it says what is missing)")
        log = self._open_log("simavr_rig")
        self.procs.start("simavr_rig", [sys.executable, "-m", "ballplate_sim.simavr_rig",
                                        "--link", str(self.link), "--seed", str(self.args.seed)],
                         self.env, log)
        self._wait(self.link.exists, "the firmware on simavr (its pty)")

    def _start_nodes(self) -> None:
        """The graph's nodes, the reference last; the run starts with the reference.

        The reference starts once the loop's other nodes are up, so that its t = 0
        meets a ball at rest in the centre, as in the lockstep demo, however long
        the processes take to start on a busy machine.
        """
        from ballplate_common import node_common as nc

        rec = self.rec
        reference = [n for n in self.graph.nodes if n.executable == "reference"]
        for spec in self.graph.nodes:
            if spec in reference:
                continue
            self._start_node(spec)
            if spec.executable == "emulator":  # the driver needs its pty
                self._wait(self.link.exists, "the emulator's pty")
        self._announce_remote(self.domain)
        self._wait(lambda: rec.meas and rec.node.count_subscribers(nc.BALL_POSITION) >= 3
                   and rec.node.count_publishers(nc.SERVO_COMMAND) >= 1
                   and rec.recorder_matched(("/ball/position", "/servo/command")),
                   "the driver, the controller and the recorder")
        for spec in reference:
            self._start_node(spec)
        # The run starts once the reference is heard here and the recorder reports
        # one recorded, so that the bag holds a reference for the run's first
        # measurement (a matched publisher alone is not yet a recorded message).
        self._wait(lambda: rec.refs and rec.recorded("/reference") > 0, "the reference")
        rec.meas.clear()
        self._wait(lambda: bool(rec.meas), "the first measurement of the run")
        self.start_ns = rec.meas[0]

    def _follow(self) -> None:
        """Progress on the terminal until ``--duration`` of measurements; a process
        that exited, or measurements that stop coming, end the run as a failure."""
        rec, duration = self.rec, self.args.duration
        last_print = 0.0
        end = time.monotonic() + duration + 60  # start-up allowance, never hang
        while rec.elapsed_s() < duration:
            rec.executor.spin_once(timeout_sec=0.05)
            if self.stop.requested:
                raise KeyboardInterrupt
            dead = self._dead()
            if dead or time.monotonic() > end:
                self.failure = (", ".join(f"{n} exited with code {c}" for n, c in dead)
                                or f"no measurement after t = {rec.elapsed_s():.1f} s: the "
                                "ball left the plate (or the loop never started)")
                return
            if time.monotonic() - last_print > 5.0:
                print(f"  {rec.elapsed_s():5.1f} / {duration:.0f} s", flush=True)
                last_print = time.monotonic()

    def save_results(self) -> int:
        """Metrics from the bag into ``report.json``, ``series.npz`` and ``plot.png``,
        the summary on the terminal; the exit code."""
        duration = min(self.rec.elapsed_s(), self.args.duration)
        self.rec.close()
        duration, series, m = self._read_bag(duration)
        comparison = {} if m is None else self._comparison(m, duration)
        report = {"rig": self.rig, "scenario": self.args.scenario,
                  "controller": self.args.controller, "duration_s": round(duration, 6),
                  "transient_s": self.args.transient,
                  **(m.as_dict() if m else {"metrics": None}), **comparison,
                  "seed": self.args.seed, "ros_domain_id": self.domain,
                  "fastdds_builtin_transports": self.env.get(FASTDDS_TRANSPORTS, "default"),
                  "device_timing": self._device_timing(),
                  "interrupted": self.interrupted, "failure": self.failure,
                  "exit_codes": self.codes, "source": f"inspect of {self.bag_dir}"}
        (self.out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        if series is not None:
            np.savez(self.out / "series.npz", t_meas=series.t_meas, y=series.y,
                     t_ref=series.t_ref, y_m=series.y_m, t_cmd=series.t_cmd, u=series.u)
        if m is None:
            print(f"demo failed: {self.failure}; logs in {self.out / 'logs'}", file=sys.stderr)
            return 130 if self.interrupted else 1
        return self._conclude(series, m, comparison)

    def _device_timing(self) -> str | None:
        """The device's own account of its clock, the last such line of its log: the
        emulator's own stalls, or how often the AVR waited for a stalled host, to lay
        beside a run's figure (the host's half of the loop has its own, in the bag)."""
        device = "emulator" if self.rig == "emulated" else "simavr_rig"
        try:
            lines = (self.out / "logs" / f"{device}.log").read_text(errors="replace")
        except OSError:
            return None
        said = [line for line in lines.splitlines() if line.startswith(f"{device}: ")
                and ("fell behind" in line or "waited for a stalled host" in line)]
        return said[-1] if said else None

    def _read_bag(self, duration: float):
        """(The run's length, its series, its metrics) from the bag, its window noted
        in it first; a run without metrics is a failure (the series is kept)."""
        series = m = None
        try:
            if self.start_ns is None:
                raise ValueError("the run never started")
            # Mapped device stamps are k·h to within microseconds (the clock map's
            # offset moves a little): the sample of t = duration may land a hair past it.
            bag, duration = finish_bag(self.bag_dir, "/ball/position", duration,
                                       self.start_ns, slack_s=self.h / 2)
            _facts, series, m, reason = bag_inspect.report(bag, self.args.transient)
            if m is None:
                raise ValueError(reason)
        except (ValueError, BagError, OSError) as exc:
            self.failure = self.failure or str(exc)
        return duration, series, m

    def _comparison(self, m: metrics_mod.Metrics, duration: float) -> dict:
        """The RMS error against the simulated demo's loop at the same gains; the
        firmware in the loop must stay within ``SIMAVR_RMS_FACTOR`` of it."""
        sim_rms = sim_rms_error_mm(self.args, duration)
        comparison = {"sim_rms_error_mm": round(sim_rms, 6),
                      "rms_ratio_to_sim": round(m.rms_error_mm / sim_rms, 6)}
        if self.args.device == "simavr":
            comparison["within_2x_of_sim"] = m.rms_error_mm <= SIMAVR_RMS_FACTOR * sim_rms
        return comparison

    def _conclude(self, series, m, comparison: dict) -> int:
        """The plot and the summary; the exit code (the firmware outside its bound is
        a failure)."""
        args = self.args
        plot_run(series, m, self.title, self.out / "plot.png")
        print(f"  RMS error {m.rms_error_mm:.2f} mm, max {m.max_error_mm:.2f} mm after "
              f"{args.transient:g} s; lost contact {m.lost_contact_s:.2f} s")
        print(f"  the simulated demo's loop at the same gains: RMS "
              f"{comparison['sim_rms_error_mm']:.2f} mm "
              f"(ratio {comparison['rms_ratio_to_sim']:.2f})")
        if comparison.get("within_2x_of_sim") is False:
            self.failure = self.failure or (f"RMS error {m.rms_error_mm:.2f} mm is more than "
                                            f"{SIMAVR_RMS_FACTOR:g}× the simulated demo's")
        print(f"results: {self.out}")
        if self.failure:
            print(f"demo failed: {self.failure}", file=sys.stderr)
        return self._exit_code()


def run(args: argparse.Namespace) -> int:
    """One run through the serial path: the graph to ``--duration`` (or Ctrl-C), then
    its results."""
    demo = SerialPathRun(args)
    demo.run_graph()
    return demo.save_results()


def sim_rms_error_mm(args: argparse.Namespace, duration: float) -> float:
    """The RMS error of the simulated demo's loop (same graph, gains, seed) offline."""
    from ballplate_bringup.demo import demo_setup
    from ballplate_studies.closed_loop import simulate

    series = simulate(demo_setup(args.scenario, args.controller, args.seed, args.graph),
                      duration)
    return metrics_mod.compute(series, transient_s=args.transient).rms_error_mm


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ballplate-demo-emulated", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)  # the simulated demo's options; --duration is wall seconds here
    ap.add_argument("--device", choices=sorted(RIG_NAMES), default="emulator",
                    help="what serves the pty: the Python emulator or the firmware on "
                         "simavr (default emulator)")
    args = ap.parse_args(argv)
    check_arguments(ap, args)
    if args.rig_params is not None:
        # The emulated rigs take their plant from the emulator's own options.
        ap.error("--rig-params runs the simulated rig's plant node on a rig file: "
                 "use it with the simulated demo (make demo RIG=sim)")
    return run_or_explain(run, args, "emulated demo")


if __name__ == "__main__":
    raise SystemExit(main())
