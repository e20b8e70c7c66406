"""The live view (ballplate_live live) as Foxglove sees it: a client of the WebSocket
protocol subscribes to a running lockstep graph, decodes what comes with the
advertised schemas, and reads and sets the controller's parameters."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter

from ballplate_common.topics import CONTRACT_TYPES
from tests.integration.foxglove_client import FoxgloveClient, free_port

KAPPA = "consecutive.x.kappa"
FOX_KAPPA = f"/controller.{KAPPA}"
WATCHED = ["/controller/error", "/plate/markers", "/servo/command", "/diagnostics", "/clock"]


def _served_graph(graph) -> FoxgloveClient:
    """Plant (paced lockstep), reference, controller and the live view; a client
    connected to it and subscribed to WATCHED."""
    port = free_port()
    live = graph.start("ballplate_live", "live", params={"port": port, "use_sim_time": True})
    graph.start("ballplate_sim", "plant", params={"lockstep_pace": 2.0})
    graph.start("ballplate_control", "reference", params={"use_sim_time": True})
    graph.start("ballplate_control", "controller", params={"use_sim_time": True})
    client = FoxgloveClient(f"ws://127.0.0.1:{port}", 60.0, live.running)
    client.until(lambda: len(client.channels) == len(CONTRACT_TYPES), 20.0,
                 "every topic of the contract advertised")
    client.subscribe(WATCHED)
    return client


def _ros_parameter(probe, name: str):
    client = probe.node.create_client(GetParameters, "controller/get_parameters")
    return probe.call(client, GetParameters.Request(names=[name])).values[0].double_value


def _ros_refusal(probe, name: str, value: float) -> str:
    """What the controller's own parameter service answers to this value (the reason
    ``ros2 param set`` prints); the test expects it to refuse."""
    client = probe.node.create_client(SetParameters, "controller/set_parameters")
    result = probe.call(client, SetParameters.Request(
        parameters=[Parameter(name, value=value).to_parameter_msg()])).results[0]
    assert not result.successful, f"{name} = {value} was accepted"
    return result.reason


def test_a_foxglove_client_gets_every_topic_with_its_schema_and_the_bytes_ros_sends(
        graph, probe):
    client = _served_graph(graph)
    info = client.server_info
    assert {"parameters", "time"} <= set(info["capabilities"]), info
    assert info["supportedEncodings"] == ["cdr"]
    expected = {n if n.startswith("/") else f"/{n}": t for n, t in CONTRACT_TYPES.items()}
    assert {t: (c["schemaName"], c["encoding"], c["schemaEncoding"])
            for t, c in client.channels.items()} == {
        t: (ty, "cdr", "ros2msg") for t, ty in expected.items()}

    # Untouched: what the client gets is byte for byte what a ROS subscriber gets.
    ros_errors: dict[bytes, bytes] = {}  # stamp bytes → payload
    probe.node.create_subscription(Vector3Stamped, "controller/error",
                                   lambda data: ros_errors.setdefault(data[4:12], data), 10,
                                   raw=True)

    def common() -> list[tuple[bytes, bytes]]:
        return [(p, ros_errors[p[4:12]]) for _t, p in client.messages["/controller/error"]
                if p[4:12] in ros_errors]

    def both_have_20() -> bool:
        probe.executor.spin_once(timeout_sec=0.02)
        return len(common()) >= 20 and len(client.messages["/plate/markers"]) >= 3

    client.until(both_have_20, 60.0, "20 errors both over DDS and over the WebSocket")
    assert all(ours == theirs for ours, theirs in common())

    errors = [client.decode("/controller/error", p) for _t, p in
              client.messages["/controller/error"]]
    assert all(math.isfinite(e.vector.x) and math.isfinite(e.vector.y) for e in errors)
    assert len({(e.header.stamp.sec, e.header.stamp.nanosec) for e in errors}) == len(errors)
    markers = client.decode("/plate/markers", client.messages["/plate/markers"][-1][1])
    assert len(markers.markers) >= 2 and {m.header.frame_id for m in markers.markers} == {"plate"}
    command = client.decode("/servo/command", client.messages["/servo/command"][-1][1])
    assert list(command.name) == ["servo_x", "servo_y"]
    # The app's clock is the graph's sim time, which rises (lockstep, use_sim_time).
    client.until(lambda: len(client.times_ns) >= 10, 20.0, "time messages")
    assert client.times_ns == sorted(client.times_ns) and client.times_ns[-1] > 0
    assert client.times_ns[-1] < 10**12, "the time is the wall clock, not /clock"
    assert client.statuses == [], "every subscription taken, nothing refused"
    client.close()


def test_kappa_set_from_foxglove_meets_the_controllers_validation(graph, probe):
    client = _served_graph(graph)
    shipped = _ros_parameter(probe, KAPPA)
    got = client.request_parameters("getParameters", "g1", 20.0, parameterNames=[FOX_KAPPA])
    assert got == {FOX_KAPPA: shipped}
    every = client.request_parameters("getParameters", "g2", 20.0, parameterNames=[])
    assert FOX_KAPPA in every and "/reference.trajectory" in every, sorted(every)[:10]

    changed = client.request_parameters(
        "setParameters", "s1", 20.0, parameters=[{"name": FOX_KAPPA, "value": 6.5}])
    assert changed == {FOX_KAPPA: 6.5}
    assert _ros_parameter(probe, KAPPA) == 6.5

    reason = _ros_refusal(probe, KAPPA, -1.0)
    kept = client.request_parameters(
        "setParameters", "s2", 20.0, parameters=[{"name": FOX_KAPPA, "value": -1.0}])
    assert kept == {FOX_KAPPA: 6.5}
    refusal = [s for s in client.statuses if s["level"] == 2]
    assert refusal and refusal[-1]["message"] == \
        f"Setting parameter {FOX_KAPPA} failed: {reason}", client.statuses
    assert _ros_parameter(probe, KAPPA) == 6.5

    client.request_parameters(
        "setParameters", "s3", 20.0, parameters=[{"name": FOX_KAPPA, "value": "fast"}])
    assert "'fast' is not a double" in client.statuses[-1]["message"], client.statuses

    # A change made elsewhere reaches a client that watches the parameter.
    client.send(op="subscribeParameterUpdates", parameterNames=[FOX_KAPPA])
    set_client = probe.node.create_client(SetParameters, "controller/set_parameters")
    probe.call(set_client, SetParameters.Request(
        parameters=[Parameter(KAPPA, value=6.8).to_parameter_msg()]))
    client.until(lambda: any(p.get("value") == 6.8 for m in client.parameter_values
                             for p in m["parameters"] if p["name"] == FOX_KAPPA),
                 20.0, "the update of a change made over ROS")
    client.close()


@pytest.mark.realtime
def test_demo_live_paces_the_lockstep_graph_and_serves_it_without_changing_a_value(
        graph, tmp_path):
    """``make demo LIVE=1``: the run keeps the wall clock's pace, a client sees it, and
    it is still the ROS-free loop bit for bit."""
    port, duration_s = free_port(), 4.0
    out = tmp_path / "runs"
    demo = subprocess.Popen(
        [sys.executable, "-m", "ballplate_bringup.demo", "--live", "--live-port", str(port),
         "--duration", str(duration_s), "--transient", "1", "--out", str(out),
         "--domain-id", str(graph.domain_id)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    try:
        client = FoxgloveClient(f"ws://127.0.0.1:{port}", 60.0, lambda: demo.poll() is None)
        client.until(lambda: "/clock" in client.channels, 20.0, "the /clock channel")
        client.subscribe(["/clock"])
        client.until(lambda: len(client.messages["/clock"]) >= 10, 60.0, "10 clock ticks")
        client.close()
        output, _ = demo.communicate(timeout=120)
    finally:
        if demo.poll() is None:
            demo.kill()
    print(output)
    assert demo.returncode == 0 and "Traceback" not in output
    assert "bit-identical to the ROS-free loop: yes" in output
    (folder,) = list(out.iterdir())
    report = json.loads((folder / "report.json").read_text())
    assert report["exit_codes"]["live"] == 0, report["exit_codes"]
    # The plant's own figure, sim s per wall s since t_0: ~45 unpaced; load can only
    # lower it.
    assert report["sim_speedup"] <= 1.1, report["sim_speedup"]


def test_a_second_live_view_on_a_taken_port_exits_2_in_one_line(graph):
    port = free_port()
    first = graph.start("ballplate_live", "live", params={"port": port})
    FoxgloveClient(f"ws://127.0.0.1:{port}", 30.0, first.running).close()
    second = graph.start("ballplate_live", "live", params={"port": port})
    assert second.proc.wait(timeout=30) == 2, second.output()
    lines = [ln for ln in second.output().splitlines() if ln.strip()]
    assert lines[-1].startswith(f"live: refused to start: cannot serve on 127.0.0.1:{port}: ")
    assert "Traceback" not in second.output() and first.running()
