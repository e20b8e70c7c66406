"""The other work a lab's laptop or a CI machine does beside the rig, on demand.

Run: ``python bench/load_harness.py --domain-id N [--seconds S] [--loads …]`` in a
shell where ``env.sh`` is sourced (Ctrl-C stops it and everything it started).  These
loads at once (``--loads graph,cli,tests,disk``, all by default), each restarted as
soon as it ends:

- **another lockstep graph with a recorder**: ``ballplate_bringup.demo --processes``
  (plant, reference, controller and ``record`` writing a bag to disk, one process
  each) in a ROS domain it leases for itself, run after run;
- **short-lived ROS processes on the loop's own domain** (``--domain-id``), as
  ``ros2 topic list`` or ``ros2 param get`` would be: each joins the graph, lists
  its topics, hears ``/diagnostics`` for half a second and leaves, one a second;
- **a CPU-heavy test run** (``tests``): the unit suite on every core
  (``pytest -n auto tests/unit``);
- **disk writes** (``disk``): a writer that writes and fsyncs 64 MB files.

``LoadHarness`` is the same as a context manager, for the benchmarks
(``bench_realtime_load.py``).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# A `ros2` command's lifetime on the loop's domain: join, look, hear, leave.
CLI_PROBE = """
import time, rclpy
from diagnostic_msgs.msg import DiagnosticArray
rclpy.init()
node = rclpy.create_node("cli_probe")
node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: None, 10)
end = time.monotonic() + 0.5
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
node.get_topic_names_and_types()
node.destroy_node()
rclpy.shutdown()
"""
CLI_PERIOD_S = 1.0
DISK_FILE_BYTES = 64 * 1024 * 1024
LOADS = ("graph", "cli", "tests", "disk")


class LoadHarness:
    """The three loads, restarted as they end, until ``stop`` (or the ``with`` ends)."""

    def __init__(self, domain_id: int, log_dir: Path | None = None,
                 loads: tuple[str, ...] = LOADS) -> None:
        unknown = set(loads) - set(LOADS)
        if unknown:
            raise ValueError(f"unknown loads {sorted(unknown)}: choose from {', '.join(LOADS)}")
        self.domain_id = domain_id
        self.loads = tuple(loads)
        self._tmp = tempfile.TemporaryDirectory(prefix="ballplate-load-")
        self.log_dir = Path(log_dir or self._tmp.name)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._procs: set[subprocess.Popen] = set()
        self._lock = threading.Lock()
        self.runs = {"graph": 0, "cli": 0, "tests": 0, "disk_files": 0}

    def __enter__(self) -> LoadHarness:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> None:
        env_graph = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
        env_cli = dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id),
                       ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        runs = Path(self._tmp.name) / "runs"
        loads = {
            "graph": ([sys.executable, "-m", "ballplate_bringup.demo", "--processes",
                       "--out", str(runs)], env_graph, 0.0),
            "cli": ([sys.executable, "-c", CLI_PROBE], env_cli, CLI_PERIOD_S),
            "tests": ([sys.executable, "-m", "pytest", "-q", "-n", "auto", "-p",
                       "no:randomly", "-p", "no:cacheprovider", str(ROOT / "tests" / "unit")],
                      dict(os.environ), 0.0),
        }
        for name, (argv, env, period) in loads.items():
            if name in self.loads:
                self._spawn_loop(name, argv, env, period)
        if "disk" in self.loads:
            t = threading.Thread(target=self._disk, daemon=True)
            t.start()
            self._threads.append(t)

    def _spawn_loop(self, name: str, argv: list[str], env: dict, period_s: float) -> None:
        def loop() -> None:
            log = open(self.log_dir / f"{name}.log", "ab")
            while not self._stop.is_set():
                began = time.monotonic()
                p = subprocess.Popen(argv, env=env, stdout=log, stderr=log,
                                     start_new_session=True)
                with self._lock:
                    self._procs.add(p)
                p.wait()
                with self._lock:
                    self._procs.discard(p)
                    self.runs[name] += 1
                self._stop.wait(max(0.0, period_s - (time.monotonic() - began)))
            log.close()

        t = threading.Thread(target=loop, daemon=True)
        t.start()
        self._threads.append(t)

    def _disk(self) -> None:
        block = os.urandom(1024 * 1024)
        path = Path(self._tmp.name) / "disk.bin"
        while not self._stop.is_set():
            with open(path, "wb") as f:
                for _ in range(DISK_FILE_BYTES // len(block)):
                    if self._stop.is_set():
                        break
                    f.write(block)
                f.flush()
                os.fsync(f.fileno())
            path.unlink()
            self.runs["disk_files"] += 1

    def stop(self) -> None:
        """SIGINT to every load's process group, SIGKILL after 10 s; then the files."""
        self._stop.set()
        with self._lock:
            procs = list(self._procs)
        for p in procs:
            _signal_group(p, signal.SIGINT)
        deadline = time.monotonic() + 10.0
        for p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(p, signal.SIGKILL)
                p.wait()
        for t in self._threads:
            t.join(timeout=15.0)
        self._tmp.cleanup()


def _signal_group(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:
        pass


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--domain-id", type=int, required=True,
                    help="the ROS domain of the loop the short-lived processes join")
    ap.add_argument("--seconds", type=float, default=0.0,
                    help="stop after this long (default: at Ctrl-C)")
    ap.add_argument("--loads", default=",".join(LOADS),
                    help=f"which loads, comma-separated (default all: {','.join(LOADS)})")
    args = ap.parse_args(argv)
    if not 0 <= args.domain_id <= 232:
        ap.error("--domain-id must be in 0..232")
    try:
        harness = LoadHarness(args.domain_id, loads=tuple(args.loads.split(",")))
    except ValueError as exc:
        ap.error(str(exc))
    # Started in the background of a script, a process inherits SIGINT ignored, and
    # SIGTERM would kill it without stopping its loads: both end it through stop().
    def interrupt(_signum, _frame):
        raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, interrupt)
    harness.start()
    print(f"load harness: running beside ROS domain {args.domain_id} (Ctrl-C stops it)",
          flush=True)
    end = time.monotonic() + args.seconds if args.seconds > 0 else None
    try:
        while end is None or time.monotonic() < end:
            time.sleep(5.0)
            print(f"  runs so far: {harness.runs}", flush=True)
    except KeyboardInterrupt:
        print("\nload harness: stopping")
    finally:
        harness.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
