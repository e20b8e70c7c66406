"""Integration harness: real node processes over real DDS.

Nodes are started exactly as ``ros2 run`` would start them: the installed
executable ``ros2_ws/install/<pkg>/lib/<pkg>/<exe>`` with ``--ros-args``.  Each test
gets its own ``ROS_DOMAIN_ID`` (and LOCALHOST discovery), so tests never hear each
other.  The test side is a real rclpy node in the pytest process.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import rclpy
from harness import CONFIG, INSTALL, SHARED_DEMO_ARGS, STOP_TIMEOUT_S, run_demo
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from ballplate_bringup.graph import ros_args
from ballplate_bringup.rigs import loop_environment
from ballplate_common import node_common as nc
from ballplate_common.domains import DomainLease  # the demos' leases too: see there


def pytest_collection_modifyitems(items):
    for item in items:
        if "integration" in str(item.fspath):
            item.add_marker(pytest.mark.integration)


class NodeProcess:
    """One node process; its output goes to a file shown when the test fails."""

    def __init__(self, pkg: str, exe: str, arguments: list[str], env: dict, log_dir: Path,
                 wrapper: tuple[str, ...] = ()):
        self.name = exe
        self.path = INSTALL / pkg / "lib" / pkg / exe
        if not self.path.exists():
            raise FileNotFoundError(f"{self.path} is not installed; run `make setup`")
        self.log_path = log_dir / f"{exe}-{time.monotonic_ns()}.log"
        self._log = open(self.log_path, "wb")
        self.argv = [*wrapper, str(self.path), *arguments]  # wrapper: e.g. setpriv …
        self.proc = subprocess.Popen(
            self.argv, env=env, stdout=self._log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def running(self) -> bool:
        return self.proc.poll() is None

    def interrupt(self) -> int | None:
        """SIGINT, as Ctrl-C would; returns the exit code or None if it hung."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return None
        finally:
            self._log.close()

    def kill(self, sig: int = signal.SIGKILL) -> int:
        """Send sig (SIGKILL: no goodbye to its DDS peers) and reap the process."""
        self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()


class Graph:
    """Starts node processes in one isolated ROS domain and stops them cleanly."""

    def __init__(self, lease: DomainLease, log_dir: Path):
        self._lease = lease
        self._spares: list[int] = []
        domain_id = lease.claim()
        self.domain_id = domain_id
        self.log_dir = log_dir
        self.env = dict(os.environ)
        self.env["ROS_DOMAIN_ID"] = str(domain_id)
        self.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.env["PYTHONUNBUFFERED"] = "1"
        self.processes: list[NodeProcess] = []

    def start(
        self,
        pkg: str,
        exe: str,
        *,
        params_file: Path | None = CONFIG,
        namespace: str | None = None,
        params: dict | None = None,
        extra: list[str] | None = None,
        arguments: list[str] | None = None,
        wrapper: tuple[str, ...] = (),
    ) -> NodeProcess:
        """``extra`` continues the ``--ros-args`` block; ``arguments`` replaces the
        whole command line (what a launch file passes, for one); ``wrapper`` runs the
        executable under a command (``setpriv …``)."""
        # The same argv builder the demo runner uses: exactly what `ros2 run` gets.
        if arguments is None:
            arguments = ros_args(params_file, namespace or "", params) + (extra or [])
        p = NodeProcess(pkg, exe, arguments, self.env, self.log_dir, wrapper)
        self.processes.append(p)
        return p

    def as_the_rig_runs(self) -> None:
        """The processes started from here on run as the rig's launch runs its
        wall-clock loop: Fast DDS on UDP alone (``rigs.loop_environment``), not its
        shared-memory transport. The probe, in the pytest process, keeps the default."""
        self.env = loop_environment(self.env)

    def spare_domain(self, i: int) -> int:
        """Another domain for a second graph in the same test (the i-th; claimed once)."""
        while len(self._spares) <= i:
            self._spares.append(self._lease.claim())
        return self._spares[i]

    def stop(self, p: NodeProcess) -> int | None:
        return p.interrupt()

    def dump(self) -> str:
        return "\n".join(
            f"===== {p.name}: {' '.join(p.argv)}\n{p.output()}" for p in self.processes
        )


@pytest.fixture
def graph(request):
    """A fresh ROS domain with process management.

    At teardown every process still running gets SIGINT and must exit 0 within
    5 s without a traceback or a Fast DDS profile error; the captured output is
    printed (pytest shows it when the test fails).
    """
    lease = DomainLease()
    try:
        with tempfile.TemporaryDirectory(prefix="ballplate-it-") as d:
            g = Graph(lease, Path(d))
            yield g
            problems = []
            for p in g.processes:
                if p.running():
                    code = p.interrupt()
                    if code is None:
                        problems.append(
                            f"{p.name} did not exit within {STOP_TIMEOUT_S} s of SIGINT"
                        )
                    elif code != 0:
                        problems.append(f"{p.name} exited {code} on SIGINT")
                if "Traceback" in p.output():
                    problems.append(f"{p.name} printed a traceback")
                if "XMLPARSER" in p.output():  # Fast DDS refused the project's profile
                    problems.append(f"{p.name}: Fast DDS could not load its XML profile")
            print(g.dump())
            assert not problems, "; ".join(problems)
    finally:
        lease.release()  # only after every process of the test has gone


class TestNode:
    """The test's own rclpy node in this process, on the graph's domain."""

    def __init__(self, domain_id: int, name: str = "test_probe"):
        self.context = Context()
        nc.use_project_dds_profile()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate: Callable[[], bool], timeout: float, what: str = "") -> None:
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                raise AssertionError(f"timed out after {timeout} s waiting for {what or predicate}")
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, client, request, timeout: float = 20.0):
        """Call a service; resend if no reply comes within 2 s.

        Right after discovery a DDS service can take a request before its reply
        writer has matched this client, and that reply is lost.  Every request the
        tests send is idempotent, so sending it again is safe.
        """
        end = time.monotonic() + timeout
        if not client.wait_for_service(timeout_sec=timeout):
            raise AssertionError(f"service {client.srv_name} not available after {timeout} s")
        while time.monotonic() < end:
            future = client.call_async(request)
            try:
                self.spin_until(future.done, min(2.0, max(0.1, end - time.monotonic())))
                return future.result()
            except AssertionError:
                client.remove_pending_request(future)
        raise AssertionError(f"no reply from {client.srv_name} within {timeout} s")

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def probe(graph):
    node = TestNode(graph.domain_id)
    yield node
    node.close()


@contextlib.contextmanager
def busy_cores():
    """Both cores busy, as on a shared CI machine, while it is held.

    The hogs run at nice 19: they take every cycle the graph leaves idle, and keep
    the loaded tests' run time near a minute. (At normal priority the same tests pass
    too, the demo's recorder at nice 10 keeping up, but take four times as long.)
    """
    hogs = [subprocess.Popen([sys.executable, "-c", "import os; os.nice(19)\nwhile True: pass"])
            for _ in range(os.cpu_count() or 2)]
    try:
        yield
    finally:
        for h in hogs:
            h.kill()
            h.wait()


@pytest.fixture
def cpu_hog():
    """Both cores busy for the length of a test."""
    with busy_cores():
        yield


@pytest.fixture(scope="session")
def shared_demo_run(tmp_path_factory) -> tuple[dict, Path]:
    """``make demo``'s runner (composed) for 10 s with plant seed 7, under load, once
    per session in a domain of its own; returns its report and results folder. The
    tests that use it only read the folder."""
    lease = DomainLease()
    try:
        with busy_cores():
            return run_demo(tmp_path_factory.mktemp("shared-demo"), lease.claim(),
                            *SHARED_DEMO_ARGS)
    finally:
        lease.release()  # the demo's processes have all exited by now
