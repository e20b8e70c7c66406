"""The graph split across two machines over DDS, as a lab runs it: the rig's computer
(the plant or the serial path, and the recorder) and a workstation (the reference
and the controller).

Two network namespaces joined by a veth pair stand for the two machines, each with
its own address on TEST-NET-1 (192.0.2.0/24, RFC 5737, never a real network's), so
DDS discovers and talks across a network interface, not loopback. Each side runs
what a person runs there: on the rig's computer the demo's runner with
``--remote reference,controller``; on the workstation the ``ros2 run`` command lines
that runner prints. Every process loads the project's Fast DDS profile, as it does
on one machine.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from harness import STOP_TIMEOUT_S

from ballplate_bringup.demo import demo_setup
from ballplate_bringup.graph import Processes, find_executable
from ballplate_common.domains import DomainLease
from ballplate_studies import metrics
from ballplate_studies.closed_loop import simulate

ADDRESSES = {"rig": "192.0.2.1/24", "workstation": "192.0.2.2/24"}


class TwoHosts:
    """Two network namespaces joined by a veth pair; ``exec_argv`` runs a command on
    one of them, ``sent_bytes`` reads what its interface has sent."""

    def __init__(self) -> None:
        tag = os.getpid()
        self.ns = {host: f"bp-{host[:2]}-{tag}" for host in ADDRESSES}
        self.dev = {host: f"veth-{host[:2]}" for host in ADDRESSES}

    def _ip(self, *args: str) -> None:
        r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
        if r.returncode != 0:  # not skipped: a test that cannot run says why and fails
            pytest.fail(f"network namespaces refused here (`ip {' '.join(args)}`: "
                        f"{r.stderr.strip()}); this test needs root and iproute2",
                        pytrace=False)

    def up(self) -> None:
        rig, ws = self.ns["rig"], self.ns["workstation"]
        self._ip("netns", "add", rig)
        self._ip("netns", "add", ws)
        self._ip("link", "add", self.dev["rig"], "netns", rig, "type", "veth",
                 "peer", "name", self.dev["workstation"], "netns", ws)
        for host, ns in self.ns.items():
            self._ip("-n", ns, "addr", "add", ADDRESSES[host], "dev", self.dev[host])
            self._ip("-n", ns, "link", "set", "lo", "up")
            self._ip("-n", ns, "link", "set", self.dev[host], "up")
            # DDS discovery is multicast (SPDP): its group has a route on the link.
            self._ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", self.dev[host])

    def down(self) -> None:
        for ns in self.ns.values():  # the veth pair goes with its namespaces
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)

    def exec_argv(self, host: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns[host], *argv]

    def sent_bytes(self, host: str) -> int:
        r = subprocess.run(["ip", "-n", self.ns[host], "-j", "-s", "link", "show",
                            self.dev[host]], capture_output=True, text=True, check=True)
        return int(json.loads(r.stdout)[0]["stats64"]["tx"]["bytes"])


@pytest.fixture
def two_hosts():
    hosts = TwoHosts()
    try:
        hosts.up()
        yield hosts
    finally:
        hosts.down()


@pytest.fixture
def domain():
    lease = DomainLease()  # the namespaces are their own network; the lease is still
    try:                   # this machine's, so a demo here never shares it by chance
        yield lease.claim()
    finally:
        lease.release()


class SplitRun:
    """The runner on the rig's computer and, from the command lines it prints, the
    remote nodes on the workstation."""

    def __init__(self, hosts: TwoHosts, runner: list[str], domain_id: int, timeout_s: float):
        self.hosts = hosts
        env = {k: v for k, v in os.environ.items() if k != "ROS_AUTOMATIC_DISCOVERY_RANGE"}
        env.update(ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1")
        self.remote_env = dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
        # The runner's own default with --remote is SUBNET: it is left unset here.
        self.runner = subprocess.Popen(hosts.exec_argv("rig", runner), env=env,
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                       text=True)
        self.remote = Processes()  # the workstation's nodes, stopped as the demos stop theirs
        self.remote_logs: dict[str, Path] = {}
        self.lines: list[str] = []
        self.err = ""
        self._err_reader = threading.Thread(target=self._read_err, daemon=True)
        self._err_reader.start()
        self.timeout_s = timeout_s

    def _read_err(self) -> None:
        self.err = self.runner.stderr.read()

    def start_remote_nodes(self, log_dir: Path) -> None:
        """Read the runner's output up to its wait; start each ``ros2 run`` line it
        printed on the workstation, as `ros2 run` there would."""
        for line in self.runner.stdout:
            self.lines.append(line)
            words = shlex.split(line.strip()) if line.startswith("    ros2 run ") else []
            if words:
                package, executable = words[2], words[3]
                argv = [str(find_executable(package, executable)), *words[4:]]
                log = log_dir / f"workstation-{executable}.log"
                self.remote_logs[executable] = log
                with open(log, "wb") as out:
                    self.remote.start(executable, self.hosts.exec_argv("workstation", argv),
                                      self.remote_env, out)
            if line.startswith("  waiting up to"):
                return
        raise AssertionError("the runner never said what to start elsewhere:\n"
                             + "".join(self.lines) + self.err)

    def finish(self) -> tuple[int, str]:
        """The runner's exit code and output, once it has ended."""
        try:
            rest, _ = self.runner.communicate(timeout=self.timeout_s)
        finally:
            if self.runner.poll() is None:
                self.runner.kill()
                self.runner.wait()
        self._err_reader.join(timeout=5)
        return self.runner.returncode, "".join(self.lines) + (rest or "") + self.err

    def stop_remote(self) -> dict[str, int | None]:
        """Ctrl-C to each workstation node, as a person there would; their exit codes."""
        codes = self.remote.stop(timeout_s=STOP_TIMEOUT_S)
        for name, log in self.remote_logs.items():
            print(f"===== workstation {name}\n{log.read_text(errors='replace')}")
        return codes


def _run_split(hosts: TwoHosts, runner: list[str], domain_id: int, tmp_path: Path,
               timeout_s: float) -> tuple[dict, Path, dict, int]:
    """(report, results folder, the remote nodes' exit codes, bytes the workstation
    sent over its interface) of one split run."""
    out = tmp_path / "runs"
    run = SplitRun(hosts, [*runner, "--remote", "reference,controller", "--out", str(out),
                           "--domain-id", str(domain_id)], domain_id, timeout_s)
    sent_before = hosts.sent_bytes("workstation")
    try:
        run.start_remote_nodes(tmp_path)
        assert {n for n, _p in run.remote.procs} == {"reference", "controller"}, run.lines
        code, output = run.finish()
    finally:
        remote_codes = run.stop_remote()
    sent = hosts.sent_bytes("workstation") - sent_before
    print(output)
    assert code == 0 and "Traceback" not in output, output
    (folder,) = list(out.iterdir())
    return json.loads((folder / "report.json").read_text()), folder, remote_codes, sent


def test_the_lockstep_graph_across_two_machines_is_the_ros_free_loop_bit_for_bit(
        two_hosts, domain, tmp_path):
    """The plant and the recorder on one host, the reference and the controller on the
    other: the same run as on one machine, to the last bit, over the network."""
    report, folder, remote_codes, sent = _run_split(
        two_hosts, [sys.executable, "-m", "ballplate_bringup.demo", "--duration", "10",
                    "--transient", "1", "--seed", "7", "--scenario", "figure8",
                    "--controller", "pid"], domain, tmp_path, 300.0)
    assert report["processes"] == "one per node"
    assert set(report["exit_codes"]) == {"plant", "record"}, report["exit_codes"]
    assert all(c == 0 for c in report["exit_codes"].values()), report["exit_codes"]
    assert remote_codes == {"reference": 0, "controller": 0}
    recorded = np.load(folder / "series.npz")
    # Not the defaults, so the scenario and the law reach the workstation's nodes
    # through the command lines the runner printed.
    offline = simulate(demo_setup("figure8", "pid", seed=7), 10.0)
    assert recorded["u"].shape[0] == 501  # a command for each of t_0 … t_500
    for key, value in (("t_meas", offline.t_meas), ("y", offline.y), ("u", offline.u)):
        assert np.array_equal(recorded[key], value), key
    assert report["bit_identical_to_ros_free_loop"] is True
    # The commands crossed the veth: each of the 501 servo/command messages (a
    # JointState of two joints, over 100 bytes serialized) and the controller's
    # error, from the workstation's interface.
    assert sent > 501 * 2 * 100, sent


@pytest.mark.realtime
def test_the_serial_path_across_two_machines_tracks_as_on_one(two_hosts, domain, tmp_path):
    """The emulated rig and its driver on the rig's computer, on the wall clock; the
    reference and the controller on the workstation, their commands over the
    network: the loop tracks within the bound of the one-machine serial-path test."""
    report, folder, remote_codes, sent = _run_split(
        two_hosts, [sys.executable, "-m", "ballplate_bringup.emulated_demo", "--duration",
                    "20"], domain, tmp_path, 240.0)
    assert set(report["exit_codes"]) == {"emulator", "driver", "record"}, report["exit_codes"]
    assert all(c == 0 for c in report["exit_codes"].values()), report["exit_codes"]
    assert remote_codes == {"reference": 0, "controller": 0}
    t = np.load(folder / "series.npz")["t_meas"]
    assert np.allclose(np.diff(t), 0.02, atol=1e-4) and t.size >= 1000
    one_machine = simulate(demo_setup("circle", "consecutive", seed=1), 20.0)
    bound = 1.5 * metrics.compute(one_machine, transient_s=5.0).rms_error_mm
    assert report["rms_error_mm"] <= bound, (report["rms_error_mm"], bound,
                                             report["device_timing"])
    assert report["lost_contact_s"] == 0.0
    assert sent > t.size * 2 * 100, sent
