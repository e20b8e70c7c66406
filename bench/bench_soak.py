"""Soak: the simulated graph on the wall clock with a random live change every few
seconds, checked for rates, stale diagnostics and memory growth.

Run: ``python bench/bench_soak.py [--duration 3600] [--change-every 5] [--seed 1]
[--json FILE] [--plot FILE] [--no-docs]`` in a shell where ``env.sh`` is sourced
(``make bench`` runs it for the hour). Ctrl-C stops the graph and still writes what
was measured.

The plant (``mode: realtime``), the reference and the controller run as ``ros2 run``
starts them, in a ROS domain this run leases. Every ``--change-every`` seconds one of
these, drawn with ``--seed``: new gains (both axes' κ within ±20 % of the shipped
set), another law (consecutive, PID, LQR), another trajectory, a plant reset, or the
controller killed (SIGKILL) and started again. The checks are ``soak_checks``'s:
every periodic topic within 10 % of its rate, no node's diagnostics stale, and no
process's memory growing, except where a change explains it (the topics a killed
controller publishes while it is down, the measurements of a ball that rolled off).
Below its rate a topic is counted over the time the machine ran: a probe on each CPU
(``bench_cpu_freezes.py``, at SCHED_FIFO 90 where allowed) measures when the
hypervisor froze it. Exit 0 when every check holds, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from soak_checks import Cause, SoakLedger

from ballplate_bringup.demo import DEFAULT_GRAPH
from ballplate_bringup.graph import Processes, command, load_graph
from ballplate_bringup.rigs import LOOP_PRIORITY
from ballplate_common import realtime
from ballplate_common.domains import DomainLease

ROOT = Path(__file__).resolve().parents[1]
FREEZE_PROBE = Path(__file__).with_name("bench_cpu_freezes.py")
H_HZ = 50.0  # the graph's h = 20 ms
MARKERS_HZ = 10.0  # the plant's markers_rate_hz default
NOMINAL_HZ = {"servo/state": H_HZ, "reference": H_HZ, "servo/command": H_HZ,
              "ball/position": H_HZ, "plate/markers": MARKERS_HZ}
NODES = ("/plant: simulated rig", "/reference: reference", "/controller: controller")
# The changes and how often each is drawn: a restart excuses the controller's topics
# for RESTART_ALLOW_S, so it is drawn rarely enough that most windows are checked.
KINDS = {"gains": 3, "law": 2, "trajectory": 2, "reset": 1, "restart": 1}
RESTART_ALLOW_S = 10.0  # a restarted controller is up and answering again within this
RESTART_CAUSE = "controller killed and restarted"
LOST_BALL_S = 1.0  # no measurement this long: the ball is off the plate; reset it
# On the wall clock the plant plays the device and takes its priority; the controller
# and the reference take the host loop's, as on a rig (rigs.LOOP_PRIORITY). With every
# process at normal priority, beside two busy loops on 2 cores the plant made 93-98 %
# of its steps, and the short soak of make test failed 2 runs of 5 on rates it checks
# to 10 % (docs/testing.md says what the priorities did and did not change).
OVERRIDES = {"plant": {"mode": "realtime", "use_sim_time": False,
                       "realtime_priority": realtime.DEVICE_PRIORITY},
             "reference": {"use_sim_time": False, **LOOP_PRIORITY},
             "controller": {"use_sim_time": False, **LOOP_PRIORITY}}


class Monitor:
    """The soak's own node: hears every checked topic and sets parameters."""

    def __init__(self, domain_id: int, ledger: SoakLedger, t0: float):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState
        from visualization_msgs.msg import MarkerArray

        from ballplate_common import node_common as nc

        self._rclpy, self.ledger, self.t0 = rclpy, ledger, t0
        self.context = Context()
        nc.use_project_dds_profile()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("soak_monitor", context=self.context)
        types = {"servo/state": JointState, "reference": PointStamped,
                 "servo/command": JointState, "ball/position": PointStamped,
                 "plate/markers": MarkerArray}
        self.last_heard: dict[str, float] = {}
        for topic, msg_type in types.items():
            self.node.create_subscription(msg_type, topic, self._hearer(topic),
                                          nc.RECORDER_QOS, raw=True)
        self.node.create_subscription(DiagnosticArray, nc.DIAGNOSTICS, self._on_diagnostics,
                                      nc.DIAGNOSTICS_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def now(self) -> float:
        return time.monotonic() - self.t0

    def _hearer(self, topic: str):
        def heard(_raw) -> None:
            t = self.now()
            self.ledger.heard(topic, t)
            self.last_heard[topic] = t
        return heard

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name in NODES:
                self.ledger.reported(status.name, self.now())

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def call(self, client, request, timeout_s: float = 5.0):
        """A service call's response, or None if it did not answer in time."""
        if not client.wait_for_service(timeout_sec=timeout_s):
            return None
        future = client.call_async(request)
        end = time.monotonic() + timeout_s
        while not future.done() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
        return future.result() if future.done() else None

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


class Soak:
    """The graph, the changes and the ledger of one soak run."""

    def __init__(self, args: argparse.Namespace, domain_id: int, log_dir: Path):
        self.args, self.domain_id, self.log_dir = args, domain_id, log_dir
        self.rng = random.Random(args.seed)
        self.graph = load_graph(DEFAULT_GRAPH)
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1")
        self.env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.procs = Processes()
        self.alive: dict[str, object] = {}  # executable → its current Popen
        self.priorities: dict[str, int] = {}  # executable → its SCHED_FIFO priority, 0 none
        self.incarnation: dict[str, int] = {}
        self.probes: dict[int, subprocess.Popen] = {}  # CPU → its freeze probe
        self.freeze_probe = "not started"
        self.ledger = SoakLedger(NOMINAL_HZ, NODES)
        self.monitor = Monitor(domain_id, self.ledger, time.monotonic())
        self.changes: list[dict] = []
        self.kappa = self._shipped_kappa()

    def _shipped_kappa(self) -> dict[str, float]:
        from ballplate_common.params import values_from_file
        from ballplate_control.algorithms import SPECS

        values = values_from_file(SPECS, self.graph.params_files, "controller", {})
        return {f"consecutive.{a}.kappa": float(values[f"consecutive.{a}.kappa"])
                for a in "xy"}

    def start(self, executable: str) -> None:
        spec = self.graph.node(executable)
        n = self.incarnation[executable] = self.incarnation.get(executable, 0) + 1
        log = open(self.log_dir / f"{executable}-{n}.log", "wb")
        argv = command(spec, self.graph.params_file, OVERRIDES[executable])
        self.alive[executable] = self.procs.start(f"{executable}#{n}", argv, self.env, log)
        log.close()

    def wait_until_tracking(self, timeout_s: float = 60.0) -> None:
        """Until commands answer measurements (the graph is up)."""
        end = time.monotonic() + timeout_s
        while "servo/command" not in self.monitor.last_heard:
            if time.monotonic() > end or self.procs.dead():
                raise RuntimeError(f"the graph did not come up; logs in {self.log_dir}")
            self.monitor.spin_for(0.1)

    # ------------------------------------------------------------------ changes
    def change(self) -> None:
        """One random live change, and what it may disturb."""
        kind = self.rng.choices(tuple(KINDS), weights=tuple(KINDS.values()))[0]
        t = self.monitor.now()
        what = getattr(self, f"_change_{kind}")(t)
        self.changes.append({"t_s": round(t, 3), "kind": kind, "what": what})

    def _set(self, node: str, values: dict) -> str:
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.parameter import Parameter

        client = self.monitor.node.create_client(SetParametersAtomically,
                                                 f"/{node}/set_parameters_atomically")
        request = SetParametersAtomically.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        response = self.monitor.call(client, request)
        self.monitor.node.destroy_client(client)
        if response is None:
            return f"{node}: no answer"
        result = response.result
        return f"{values}: " + ("accepted" if result.successful else f"refused ({result.reason})")

    def _change_gains(self, _t: float) -> str:
        return self._set("controller", {k: v * self.rng.uniform(0.8, 1.2)
                                        for k, v in self.kappa.items()})

    def _change_law(self, _t: float) -> str:
        return self._set("controller", {"algorithm": self.rng.choice(("consecutive", "pid",
                                                                       "lqr"))})

    def _change_trajectory(self, _t: float) -> str:
        return self._set("reference", {"trajectory": self.rng.choice(("circle", "figure8",
                                                                       "square"))})

    def _change_reset(self, t: float) -> str:
        from std_srvs.srv import Trigger

        # The ball is put back at rest: the loop's own topics may pause while it settles.
        self.ledger.caused(Cause("plant reset", t, t + 2.0,
                                 frozenset({"ball/position", "servo/command"})))
        client = self.monitor.node.create_client(Trigger, "/plant/reset")
        response = self.monitor.call(client, Trigger.Request())
        self.monitor.node.destroy_client(client)
        return "no answer" if response is None else response.message

    def _change_restart(self, t: float) -> str:
        """SIGKILL the controller (no goodbye to its peers) and start it again."""
        proc = self.alive["controller"]
        self.ledger.caused(Cause(RESTART_CAUSE, t, t + RESTART_ALLOW_S,
                                 frozenset({"servo/command", "ball/position"}),
                                 frozenset({"/controller: controller"})))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        self.start("controller")
        return f"controller#{self.incarnation['controller']} started"

    def _reset_a_lost_ball(self) -> None:
        """No measurement for LOST_BALL_S: the ball rolled off; put it back."""
        t = self.monitor.now()
        last = self.monitor.last_heard.get("ball/position", 0.0)
        if t - last > LOST_BALL_S:
            self.ledger.caused(Cause("ball off the plate", last, t + 2.0,
                                     frozenset({"ball/position", "servo/command"})))
            self.changes.append({"t_s": round(t, 3), "kind": "lost ball",
                                 "what": self._change_reset(t)})
            self.monitor.last_heard["ball/position"] = t  # one reset per loss

    # ------------------------------------------------------------------ the run
    def sample_memory(self) -> None:
        t = self.monitor.now()
        for exe, proc in self.alive.items():
            rss = _rss_mb(proc.pid)
            if rss is not None:
                self.ledger.resident(f"{exe}#{self.incarnation[exe]}", t, rss)

    def start_freeze_probes(self) -> None:
        """A probe per CPU at SCHED_FIFO 90 (bench_cpu_freezes.py): when the hypervisor
        froze each CPU, which the rate check takes off its windows (soak_checks)."""
        for cpu in sorted(os.sched_getaffinity(0)):
            out = open(self.log_dir / f"freezes-cpu{cpu}.txt", "wb")
            self.probes[cpu] = subprocess.Popen(
                [sys.executable, str(FREEZE_PROBE), "--probe", str(self.args.duration + 3600),
                 "--cpu", str(cpu), "--stream"],
                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
            out.close()

    def read_freeze_probes(self) -> str:
        """Stop the probes and give the ledger their freezes; what came of them."""
        refused = []
        for cpu, proc in self.probes.items():
            proc.terminate()  # each freeze is on its line already
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            for line in (self.log_dir / f"freezes-cpu{cpu}.txt").read_text().splitlines():
                try:
                    start_s, duration_s = (float(f) for f in line.split())
                except ValueError:  # the probe's refusal, in one line
                    refused.append(f"CPU {cpu}: {line}")
                    continue
                self.ledger.froze(cpu, start_s - self.monitor.t0, duration_s)
        if refused or not self.probes:
            return "not measured: " + ("; ".join(refused) or "no probe ran")
        return "measured on CPUs " + ", ".join(str(cpu) for cpu in self.probes)

    def run(self) -> str | None:
        """The graph for ``--duration`` s with its changes; why it ended early, if it did."""
        self.start_freeze_probes()
        for exe in ("plant", "reference", "controller"):
            self.start(exe)
        self.wait_until_tracking()
        # What each process runs at, once up: a refused priority is one WARN in its log,
        # and the run goes on at normal priority, so the report says which it was.
        self.priorities = {exe: _priority_of(proc.pid) for exe, proc in self.alive.items()}
        # The run starts once the graph tracks: what came before is start-up.
        self.monitor.t0 = time.monotonic()
        self.ledger.arrivals.clear()
        self.ledger.reports.clear()
        self.monitor.last_heard.clear()
        args, t_change, t_sample, t_print = self.args, self.args.change_every, 0.0, 0.0
        while (t := self.monitor.now()) < args.duration:
            self.monitor.spin_for(0.05)
            if t >= t_sample:
                self.sample_memory()
                t_sample += self.ledger.window_s
            if t >= t_change:
                self.change()
                t_change += args.change_every
            self._reset_a_lost_ball()
            dead = [(n, c) for n, c in self.procs.dead() if c != -signal.SIGKILL]
            if dead:
                return ", ".join(f"{n} exited with code {c}" for n, c in dead)
            if t >= t_print:
                print(f"  {t:6.0f} / {args.duration:.0f} s, {len(self.changes)} changes",
                      flush=True)
                t_print += 30.0
        return None

    def stop(self) -> dict:
        codes = self.procs.stop()
        self.freeze_probe = self.read_freeze_probes()
        self.monitor.close()
        return codes


def _priority_of(pid: int) -> int:
    """The SCHED_FIFO priority of the process's main thread; 0 at normal priority."""
    try:
        policy, priority = realtime.policy_of(pid)
    except OSError:  # it has exited: the run says why
        return 0
    return priority if policy == os.SCHED_FIFO else 0


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def report(soak: Soak, end_s: float, failure: str | None, interrupted: bool,
           codes: dict) -> dict:
    """What the run showed; ``passed`` when every check held."""
    verdict = soak.ledger.verdict(end_s)
    restarts = [c for c in soak.ledger.causes if c.what == RESTART_CAUSE]
    unanswered = [c for c in soak.changes if ("no answer" in c["what"] or "refused" in c["what"])
                  and not any(r.covers(c["t_s"], c["t_s"]) for r in restarts)]
    bad_exits = {n: c for n, c in codes.items() if c not in (0, -signal.SIGKILL)}
    kinds = {k: sum(1 for c in soak.changes if c["kind"] == k) for k in (*KINDS, "lost ball")}
    return {"duration_s": round(end_s, 1), "seed": soak.args.seed,
            "change_every_s": soak.args.change_every, "changes_by_kind": kinds,
            "changes_unanswered": unanswered, "exit_codes": codes, "bad_exits": bad_exits,
            "failure": failure, "interrupted": interrupted, **verdict,
            "changes": soak.changes, "priorities": soak.priorities,
            "freeze_probe": soak.freeze_probe,
            "priorities_asked": {exe: o.get("realtime_priority", 0)
                                 for exe, o in OVERRIDES.items()},
            "passed": verdict["passed"] and not failure and not unanswered and not bad_exits}


def plot(soak: Soak, end_s: float, path: Path) -> None:
    """Each topic's rate against nominal per window, the changes' spans, and memory."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_rate, ax_mem) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    windows = soak.ledger.rate_windows(end_s)
    for topic in NOMINAL_HZ:
        rows = [w for w in windows if w["topic"] == topic]
        ax_rate.plot([w["start_s"] for w in rows], [w["ratio"] for w in rows], ".-",
                     label=topic)
    for c in soak.ledger.causes:
        ax_rate.axvspan(c.start_s, c.end_s, color="0.9", zorder=0)
    for bound in (0.9, 1.1):
        ax_rate.axhline(bound, color="k", lw=0.5, ls="--")
    ax_rate.set_ylabel("rate / nominal (5 s windows)")
    ax_rate.legend(fontsize=8, loc="lower left")
    ax_rate.set_title("soak: grey = a change's window (kill, reset, lost ball)")
    colours = {}  # one colour and one legend entry per executable, however many restarts
    for process, samples in soak.ledger.memory.items():
        exe = process.split("#")[0]
        first = exe not in colours
        colours.setdefault(exe, f"C{len(colours)}")
        ax_mem.plot([t for t, _m in samples], [m for _t, m in samples], color=colours[exe],
                    label=exe if first else None)
    ax_mem.set_ylabel("resident memory (MB)")
    ax_mem.set_xlabel("wall time since the graph tracked (s)")
    ax_mem.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def markdown(r: dict, command: str) -> str:
    import machine

    growth = _growth_by_executable(r["memory_growth_mb"])
    kinds = ", ".join(f"{k} {n}" for k, n in r["changes_by_kind"].items())
    frozen = ", ".join(f"CPU {cpu} {seconds:.2f} s"
                       for cpu, seconds in r["frozen_s_by_cpu"].items()) or "none"
    taken = ", ".join(f"{exe} {r['priorities'].get(exe, 0)} ({asked})"
                      for exe, asked in r["priorities_asked"].items())
    off = "; ".join(f"{w['start_s']:.0f} s {w['topic']} {w['ratio']:.2f}"
                    for w in r["rates_off"][:12]) or "none"
    return "\n".join([
        "## Soak: an hour of live changes", "", f"Command: `{command}`.", "",
        machine.describe(),
        "- the simulated graph on the wall clock (plant `mode: realtime` at the device's "
        "real-time priority, reference and controller at the host loop's, one process "
        "each), a random live change every "
        f"{r['change_every_s']:g} s; checks of `bench/soak_checks.py`", "",
        "| figure | value |", "|---|---|",
        f"| wall time | {r['duration_s']:.0f} s |",
        f"| SCHED_FIFO priority taken (asked), 0 = normal | {taken} |",
        f"| changes | {kinds} |",
        f"| topic × 5 s windows checked (excused by a change) | {r['windows']} "
        f"({r['windows_excused']}) |",
        f"| time each CPU was frozen (the hypervisor; {r['freeze_probe']}) | {frozen} |",
        f"| of them off their rate by more than 10 % (below it: over the time the "
        f"machine ran), unexcused | {len(r['rates_off'])} |",
        f"| below it over the whole window, within it over the time the machine ran | "
        f"{len(r['rates_off_but_for_freezes'])} |",
        f"| which (window start, topic, rate / nominal) | {off} |",
        f"| diagnostics gaps over 3 s (unexcused) | {len(r['stale_gaps'])} "
        f"({len(r['stale_unexcused'])}) |",
        f"| memory growth, 2nd quarter → last (MB) | {growth} |",
        f"| changes not answered outside a restart | {len(r['changes_unanswered'])} |",
        f"| passed | {'yes' if r['passed'] else 'no'} |", "",
        "![soak](img/soak.png)"])


def _growth_by_executable(growth: dict[str, float]) -> str:
    """Memory growth per executable; for one restarted many times, the largest over
    its processes."""
    by: dict[str, list[float]] = {}
    for process, g in growth.items():
        by.setdefault(process.split("#")[0], []).append(g)
    return ", ".join(f"{exe} {max(gs):+.2f}" + (f" (largest of {len(gs)} processes)"
                                                if len(gs) > 1 else "")
                     for exe, gs in sorted(by.items()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=3600.0, help="wall seconds (3600)")
    ap.add_argument("--change-every", type=float, default=5.0, help="seconds (5)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None, help="write the report here")
    ap.add_argument("--plot", type=Path, default=None, help="write the plot here (PNG)")
    ap.add_argument("--no-docs", dest="write_docs", action="store_false",
                    help="leave docs/benchmarks.md's soak section, docs/img/soak.png and "
                         "bench/results.json's soak.* keys as they are (written otherwise, "
                         "as by every bench of `make bench`)")
    args = ap.parse_args(argv)
    if not args.duration > 10.0 or not args.change_every > 0.5:
        ap.error("--duration must be over 10 s and --change-every over 0.5 s")
    return run(args)


def run(args: argparse.Namespace) -> int:
    import tempfile

    lease = DomainLease()
    log_dir = Path(tempfile.mkdtemp(prefix="ballplate-soak-"))
    soak = Soak(args, lease.claim(), log_dir)
    print(f"soak: {args.duration:.0f} s, a change every {args.change_every:g} s, seed "
          f"{args.seed}, ROS_DOMAIN_ID={soak.domain_id}; node logs in {log_dir}", flush=True)
    failure, interrupted = None, False
    try:
        failure = soak.run()
    except KeyboardInterrupt:
        interrupted = True
        print("\ninterrupted: stopping the graph and writing what was measured")
    except RuntimeError as exc:
        failure = str(exc)
    finally:
        end_s = soak.monitor.now()
        codes = soak.stop()
        lease.release()
    return conclude(soak, args, report(soak, end_s, failure, interrupted, codes), end_s)


def conclude(soak: Soak, args: argparse.Namespace, r: dict, end_s: float) -> int:
    summary = {k: r[k] for k in ("duration_s", "changes_by_kind", "windows", "windows_excused",
                                 "freeze_probe", "frozen_s_by_cpu",
                                 "rates_off_but_for_freezes",
                                 "memory_growth_mb", "failure", "passed")}
    print(json.dumps(summary, indent=1))
    for key in ("rates_off", "stale_unexcused", "changes_unanswered", "bad_exits"):
        if r[key]:
            print(f"{key}: {r[key]}", file=sys.stderr)
    if args.json:
        args.json.write_text(json.dumps(r, indent=1) + "\n")
    if args.plot or args.write_docs:
        plot(soak, end_s, args.plot or ROOT / "docs" / "img" / "soak.png")
    if args.write_docs:
        import machine

        cmd = "python bench/bench_soak.py" + (
            f" --duration {args.duration:g}" if args.duration != 3600.0 else "")
        machine.replace_section(ROOT / "docs" / "benchmarks.md", "soak", markdown(r, cmd))
        machine.update_results({
            "soak.unexcused_rate_windows": {"value": len(r["rates_off"]), "unit": "windows",
                                            "goal": 0, "met": not r["rates_off"]},
            "soak.unexcused_stale_gaps": {"value": len(r["stale_unexcused"]), "unit": "gaps",
                                          "goal": 0, "met": not r["stale_unexcused"]},
            "soak.max_memory_growth_mb": {
                "value": round(max(r["memory_growth_mb"].values(), default=0.0), 2),
                "unit": "MB", "goal": 20.0, "met": not r["memory_leaking"]}},
            replace_prefix="soak.")
    return 0 if r["passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
