"""The wall-clock loop's nodes take real-time priority from their ``realtime_priority``
parameter, started as `ros2 run` starts them: every thread of the process, rclpy's and
DDS's included; so does the plant in realtime mode, where it plays the device. A user
who may not have it is told how to grant it and the node runs on; on sim time, and in
the lockstep plant that makes it, the parameter is ignored, with a warning."""

from __future__ import annotations

import os

import pytest
from diagnostic_msgs.msg import DiagnosticArray

from ballplate_common import realtime

# Root without CAP_SYS_NICE and with an rtprio limit of 0: what a user gets by default.
UNPRIVILEGED = ("setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice",
                "prlimit", "--rtprio=0", "--")
NODES = [("ballplate_control", "controller"), ("ballplate_control", "reference"),
         ("ballplate_driver", "driver"), ("ballplate_sim", "plant")]


def _policies(pid: int) -> dict[int, tuple[int, int]]:
    return {int(t): realtime.policy_of(int(t)) for t in os.listdir(f"/proc/{pid}/task")}


def _started(graph, probe, pkg: str, exe: str, *, wrapper=(), **params):
    """The node, once its diagnostics are heard (its DDS threads exist by then)."""
    node = graph.start(pkg, exe, params={"realtime_priority": 20, **params}, wrapper=wrapper)
    heard = []
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", heard.append, 10)
    probe.spin_until(lambda: any(s.name.startswith(f"/{exe}") for m in heard for s in m.status),
                     30.0, f"the {exe}'s diagnostics")
    return node


@pytest.mark.parametrize(("pkg", "exe"), NODES)
def test_every_thread_of_a_loop_node_runs_fifo_at_its_priority(graph, probe, tmp_path,
                                                               pkg, exe):
    params = {}
    if exe == "driver":  # it needs a device behind its port: the emulator, which as a
        link = tmp_path / "tty"  # stand-in for the rig's Arduino runs above the host
        device = graph.start("ballplate_sim", "emulator", params_file=None,
                             params={"link": str(link)})
        probe.spin_until(link.exists, 20.0, "the emulator's pty")
        assert set(_policies(device.proc.pid).values()) == {
            (os.SCHED_FIFO, realtime.DEVICE_PRIORITY)}, device.output()
        params = {"port": str(link)}
    if exe == "plant":
        params = {"mode": "realtime", "use_sim_time": False}
    _assert_fifo_everywhere(_started(graph, probe, pkg, exe, **params))


def _assert_fifo_everywhere(node) -> None:
    assert "real time: SCHED_FIFO priority 20 on this process's" in node.output()
    policies = _policies(node.proc.pid)
    assert len(policies) >= 8, policies  # the executor's and DDS's threads, not main alone
    assert set(policies.values()) == {(os.SCHED_FIFO, 20)}, node.output()


def test_a_user_who_may_not_have_it_is_told_how_to_grant_it_and_the_node_runs_on(graph, probe):
    node = _started(graph, probe, "ballplate_control", "controller", wrapper=UNPRIVILEGED)
    lines = [ln for ln in node.output().splitlines() if "running at normal priority" in ln]
    assert len(lines) == 1, node.output()
    assert "[WARN]" in lines[0]
    assert "SCHED_FIFO priority 20 refused (this user's rtprio limit is 0)" in lines[0]
    assert "/etc/security/limits.d/" in lines[0]
    assert set(_policies(node.proc.pid).values()) == {(os.SCHED_OTHER, 0)}


def test_on_sim_time_the_priority_is_ignored_with_a_warning(graph, probe):
    node = _started(graph, probe, "ballplate_control", "controller", use_sim_time=True)
    assert "realtime_priority 20 ignored: this node runs on sim time" in node.output()
    assert set(_policies(node.proc.pid).values()) == {(os.SCHED_OTHER, 0)}


def test_the_lockstep_plant_that_makes_sim_time_ignores_it_with_a_warning(graph, probe):
    node = _started(graph, probe, "ballplate_sim", "plant", mode="lockstep",
                    use_sim_time=False)
    assert "realtime_priority 20 ignored: this node makes sim time (lockstep)" in node.output()
    assert set(_policies(node.proc.pid).values()) == {(os.SCHED_OTHER, 0)}
