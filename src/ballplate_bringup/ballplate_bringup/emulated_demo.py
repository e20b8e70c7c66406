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

It runs ``--duration`` seconds in real time, then writes
``runs/<timestamp>-<device>-…/`` with ``report.json``, ``plot.png``, ``series.npz``
and each process's log.  Times in the report count from the first measurement.  The
report compares the RMS error with the simulated demo's loop at the same gains
(``sim_rms_error_mm``, computed offline by ``closed_loop.simulate``): the firmware
in the loop is meant to stay within twice it.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from ballplate_bringup.demo import (
    Progress,
    add_arguments,
    scenario_overrides,
)
from ballplate_bringup.graph import Processes, command, load_graph
from ballplate_bringup.rigs import device_graph, emulated_graph
from ballplate_studies import metrics as metrics_mod
from ballplate_studies.plots import plot_run

# The firmware in the loop must track within this factor of the simulated demo's RMS.
SIMAVR_RMS_FACTOR = 2.0
RIG_NAMES = {"emulator": "emulated", "simavr": "simavr"}

ROOT = Path(__file__).resolve().parents[3]


class _Recorder:
    """The runner's node: measurements, references and commands, in memory.

    It is the demo's own progress node (``demo.Progress``) with three more
    subscriptions; the lockstep plant it follows there is not in this graph.
    """

    def __init__(self, domain_id: int):
        from geometry_msgs.msg import PointStamped
        from sensor_msgs.msg import JointState

        from ballplate_common import node_common as nc

        self._base = Progress(domain_id)
        self.executor = self._base.executor
        self.rows: dict[str, list] = {"meas": [], "ref": [], "cmd": []}

        def point(kind):
            return lambda m: self.rows[kind].append(
                (nc.stamp_to_ns(m.header.stamp), m.point.x, m.point.y))

        def joints(m):
            if len(m.position) >= 2:
                self.rows["cmd"].append((nc.stamp_to_ns(m.header.stamp), *m.position[:2]))

        node, q = self._base.node, nc.RECORDER_QOS
        node.create_subscription(PointStamped, nc.BALL_POSITION, point("meas"), q)
        node.create_subscription(PointStamped, nc.REFERENCE, point("ref"), q)
        node.create_subscription(JointState, nc.SERVO_COMMAND, joints, q)

    def elapsed_s(self) -> float:
        m = self.rows["meas"]
        return (m[-1][0] - m[0][0]) * 1e-9 if m else 0.0

    def series(self, h: float, duration: float, u_limit: float) -> metrics_mod.RunSeries:
        if not self.rows["meas"]:
            raise ValueError("no measurement arrived")
        t0 = self.rows["meas"][0][0]
        # Mapped device stamps are k·h to within microseconds (the clock map's offset
        # moves a little), so the sample of t = duration may land a hair past it.
        end_s = duration + h / 2

        def arr(rows):
            rows = sorted(r for r in rows if 0 <= (r[0] - t0) * 1e-9 <= end_s)
            a = np.array(rows, dtype=float).reshape(-1, 3)
            return (a[:, 0] - t0) * 1e-9, a[:, 1:3]

        t_meas, y = arr(self.rows["meas"])
        return metrics_mod.RunSeries(t_meas, y, *arr(self.rows["ref"]),
                                     *arr(self.rows["cmd"]), h, float(t_meas[-1]), u_limit)

    def close(self) -> None:
        self._base.close()


def run(args: argparse.Namespace) -> int:
    from ballplate_common import node_common as nc
    from ballplate_common.node_common import StopRequest
    from ballplate_common.params import values_from_file
    from ballplate_control.algorithms import SPECS as CONTROLLER_SPECS

    domain = args.domain_id if args.domain_id is not None else random.randint(1, 100)
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    rig = RIG_NAMES[args.device]
    out = Path(args.out) / f"{stamp}-{rig}-{args.scenario}-{args.controller}"
    (out / "logs").mkdir(parents=True, exist_ok=True)
    link = out / "tty"
    sim = load_graph(args.graph)
    graph = (emulated_graph(sim, link, args.seed) if args.device == "emulator"
             else device_graph(sim, link))
    overrides = scenario_overrides(args.scenario, args.controller, args.seed)
    ctrl = graph.node("controller")
    ctrl_values = values_from_file(CONTROLLER_SPECS, graph.params_file, "controller",
                                   {**ctrl.parameters, **overrides["controller"]})
    h, u_limit = float(ctrl_values["h"]), float(ctrl_values["u_limit_rad"])
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    what = ("emulated rig" if args.device == "emulator"
            else "the firmware on simavr")
    print(f"ballplate demo ({what}, serial path): {args.scenario} with the "
          f"{args.controller} controller, {args.duration:.0f} s in real time "
          f"(ROS_DOMAIN_ID={domain})")
    rec = _Recorder(domain)
    stop = StopRequest()
    procs = Processes()
    logs = []
    interrupted, failure = False, None
    try:
        def start(spec):
            log = open(out / "logs" / f"{spec.executable}.log", "wb")
            logs.append(log)
            procs.start(spec.executable,
                        command(spec, graph.params_file, overrides.get(spec.executable)), env,
                        log)

        def wait(ready, what: str) -> None:
            end = time.monotonic() + 60
            while not ready():
                if stop.requested:
                    raise KeyboardInterrupt
                if procs.dead() or time.monotonic() > end:
                    raise ValueError(f"{what} did not come up; logs in {out / 'logs'}")
                rec.executor.spin_once(timeout_sec=0.05)

        if args.device == "simavr":
            from ballplate_sim.simavr_rig import FIRMWARE_BUILD
            missing = [f for f in ("firmware.elf", "simavr_rig")
                       if not (FIRMWARE_BUILD / f).exists()]
            if missing:
                raise FileNotFoundError(f"{', '.join(missing)} not built in {FIRMWARE_BUILD}: "
                                        "run `make firmware` (it says what is missing)")
            log = open(out / "logs" / "simavr_rig.log", "wb")
            logs.append(log)
            procs.start("simavr_rig", [sys.executable, "-m", "ballplate_sim.simavr_rig",
                                       "--link", str(link), "--seed", str(args.seed)],
                        env, log)
            wait(link.exists, "the firmware on simavr (its pty)")
        # The reference starts last, once the loop's other nodes are up, so that its
        # t = 0 meets a ball at rest in the centre, as in the lockstep demo, however
        # long the processes take to start on a busy machine.
        reference = [n for n in graph.nodes if n.executable == "reference"]
        for spec in graph.nodes:
            if spec in reference:
                continue
            start(spec)
            if spec.executable == "emulator":  # the driver needs its pty
                wait(link.exists, "the emulator's pty")
        node = rec._base.node
        wait(lambda: rec.rows["meas"] and node.count_subscribers(nc.BALL_POSITION) >= 2
             and node.count_publishers(nc.SERVO_COMMAND) >= 1, "the driver and controller")
        rec.rows["meas"].clear()  # the run starts with the reference
        for spec in reference:
            start(spec)
        wait(lambda: bool(rec.rows["ref"]), "the reference")
        rec.rows["meas"].clear()
        last_print = 0.0
        end = time.monotonic() + args.duration + 60  # start-up allowance, never hang
        while rec.elapsed_s() < args.duration:
            rec.executor.spin_once(timeout_sec=0.05)
            if stop.requested:
                raise KeyboardInterrupt
            dead = procs.dead()
            if dead or time.monotonic() > end:
                failure = (", ".join(f"{n} exited with code {c}" for n, c in dead)
                           or f"no measurement after t = {rec.elapsed_s():.1f} s: the ball "
                           "left the plate (or the loop never started)")
                break
            if time.monotonic() - last_print > 5.0:
                print(f"  {rec.elapsed_s():5.1f} / {args.duration:.0f} s", flush=True)
                last_print = time.monotonic()
    except KeyboardInterrupt:
        interrupted = True
        print("\ninterrupted: stopping the graph and saving what was recorded")
    finally:
        codes = procs.stop()
        for log in logs:
            log.close()
    duration = min(rec.elapsed_s(), args.duration)
    series = m = None
    try:
        series = rec.series(h, duration, u_limit)  # kept even when the metrics fail
        m = metrics_mod.compute(series, transient_s=args.transient)
    except ValueError as exc:
        failure = failure or str(exc)
    rec.close()
    comparison = {}
    if m is not None:
        sim_rms = sim_rms_error_mm(args, duration)
        comparison = {"sim_rms_error_mm": round(sim_rms, 6),
                      "rms_ratio_to_sim": round(m.rms_error_mm / sim_rms, 6)}
        if args.device == "simavr":
            comparison["within_2x_of_sim"] = m.rms_error_mm <= SIMAVR_RMS_FACTOR * sim_rms
    report = {"rig": rig, "scenario": args.scenario, "controller": args.controller,
              "duration_s": round(duration, 6), "transient_s": args.transient,
              **(m.as_dict() if m else {"metrics": None}), **comparison, "seed": args.seed,
              "ros_domain_id": domain, "interrupted": interrupted, "failure": failure,
              "exit_codes": codes}
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    if series is not None:
        np.savez(out / "series.npz", t_meas=series.t_meas, y=series.y, t_ref=series.t_ref,
                 y_m=series.y_m, t_cmd=series.t_cmd, u=series.u)
    if m is None:
        print(f"demo failed: {failure}; logs in {out / 'logs'}", file=sys.stderr)
        return 130 if interrupted else 1
    plot_run(series, m, f"{args.scenario} — {args.controller} controller ({what}, "
             "serial path)", out / "plot.png")
    print(f"  RMS error {m.rms_error_mm:.2f} mm, max {m.max_error_mm:.2f} mm after "
          f"{args.transient:g} s; lost contact {m.lost_contact_s:.2f} s")
    print(f"  the simulated demo's loop at the same gains: RMS "
          f"{comparison['sim_rms_error_mm']:.2f} mm (ratio {comparison['rms_ratio_to_sim']:.2f})")
    if comparison.get("within_2x_of_sim") is False:
        failure = failure or (f"RMS error {m.rms_error_mm:.2f} mm is more than "
                              f"{SIMAVR_RMS_FACTOR:g}× the simulated demo's")
    print(f"results: {out}")
    if failure:
        print(f"demo failed: {failure}", file=sys.stderr)
    return 1 if failure else (130 if interrupted else 0)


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
    problem = (None if args.duration > args.transient >= 0
               else "--duration must be longer than --transient, which must be ≥ 0")
    if problem:
        ap.error(problem)
    try:
        return run(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"emulated demo: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
