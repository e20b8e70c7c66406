"""A rig's parameters file runs in the graph, and `identify` gets the rig back from
the bag: `make demo RIG_PARAMS=…` → bag → `ros2 run ballplate_bringup identify`."""

from __future__ import annotations

import math
import subprocess

import pytest
import yaml
from harness import INSTALL, run_demo

from ballplate_sim.plant import PlantParams, nominal_linear_gain

IDENTIFY = INSTALL / "ballplate_bringup" / "lib" / "ballplate_bringup" / "identify"
# A built rig unlike the simulated one: tilted, a longer servo horn, some friction.
RIG = {"servo_arm_m": 0.024, "level_error_rad": [0.03, -0.02], "rolling_resistance": 0.002}


def test_a_rig_file_runs_in_the_graph_and_identify_gets_it_back_from_the_bag(graph, tmp_path):
    rig_file = tmp_path / "rig.yaml"
    b_hat = nominal_linear_gain(PlantParams(servo_arm_m=RIG["servo_arm_m"]))
    rig_file.write_text(yaml.safe_dump({
        "/**/plant": {"ros__parameters": RIG},
        "/**/controller": {"ros__parameters": {"b_hat": b_hat}},
    }))
    report, folder = run_demo(tmp_path, graph.domain_id, "--duration", "15",
                              "--rig-params", str(rig_file))
    # The nodes ran on the file: the ROS-free loop, given the same file, matches
    # them bit for bit (and the tilt it holds is the file's, below).
    assert report["bit_identical_to_ros_free_loop"] is True
    assert report["rig_params"] == str(rig_file)

    fitted = tmp_path / "fitted.yaml"
    proc = subprocess.run([str(IDENTIFY), "--from-bag", str(folder / "bag"), "--out",
                           str(fitted)], env=graph.env, capture_output=True, text=True,
                          timeout=300)
    print(proc.stdout, proc.stderr)
    assert proc.returncode == 0, proc.stderr
    assert "fitting axis y" in proc.stdout and f"wrote {fitted}" in proc.stdout
    plant = yaml.safe_load(fitted.read_text())["/**/plant"]["ros__parameters"]
    for axis in (0, 1):
        error = plant["level_error_rad"][axis] - RIG["level_error_rad"][axis]
        assert abs(error) < math.radians(0.2), plant
    assert abs(plant["servo_arm_m"] / RIG["servo_arm_m"] - 1) < 0.05, plant
    controller = yaml.safe_load(fitted.read_text())["/**/controller"]["ros__parameters"]
    assert abs(controller["b_hat"] / b_hat - 1) < 0.05


def test_identify_refuses_what_it_cannot_fit_in_one_line(graph, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    cases = [
        (["--from-bag", str(tmp_path / "nothing")], "identify:"),
        (["--from-bag", str(empty)], "identify:"),
        (["--from-bag", str(empty), "--ball-mass-kg", "-1"], "--ball-mass-kg"),
        (["--from-bag", str(empty), "--segment-s", "0"], "--segment-s"),
        # The experiment's options, checked before it looks for a graph.
        (["--amplitude-rad", "1"], "--amplitude-rad"),
        (["--duration", "0"], "--duration"),
        (["--bag", str(empty)], "exists"),
    ]
    for argv, word in cases:
        proc = subprocess.run([str(IDENTIFY), *argv], env=graph.env, capture_output=True,
                              text=True, timeout=60)
        assert proc.returncode == 2, (argv, proc.stderr)
        assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr
        lines = [line for line in proc.stderr.splitlines() if word in line]
        assert lines, (argv, proc.stderr)
    assert not (tmp_path / "config").exists()


def _held_rig(graph, probe, tmp_path, hidden_rig_seed: int):
    """The emulated rig (a hidden rig of Ξ) with the driver on its screen map from
    `calibrate --auto`, as on a new rig, a setpoint reference and the controller; the
    ball put down and let go once the controller answers it."""
    from test_serial_path import INSTALL as SERIAL_INSTALL
    from test_serial_path import Device, Watch, controller_gains, put_the_ball_down

    dev = Device(graph, tmp_path, hidden_rig_seed=hidden_rig_seed)
    calibration = tmp_path / "calibration.yaml"
    exe = SERIAL_INSTALL / "ballplate_driver" / "lib" / "ballplate_driver" / "calibrate"
    done = subprocess.run([str(exe), "--port", str(dev.link), "--auto", "--control",
                           str(dev.control), "--points", "6", "--out", str(calibration)],
                          capture_output=True, text=True, timeout=120, env=graph.env)
    assert done.returncode == 0, done.stderr
    extra = ["--params-file", str(calibration)]
    graph.start("ballplate_driver", "driver", params={"port": str(dev.link)}, extra=extra)
    graph.start("ballplate_control", "reference", params={"trajectory": "setpoint"})
    graph.start("ballplate_control", "controller", params=controller_gains())
    watch = Watch(probe)
    put_the_ball_down(probe, dev, watch)
    probe.spin_until(lambda: watch.ref, 60.0, "the reference")
    return dev, watch


def _hidden_rig():
    """A hidden rig of Ξ for the emulator, drawn by the test (from a fixed generator,
    so a failure can be run again): the first draw whose ROS-free experiment under the
    shipped set keeps the ball on the plate (``identify.held_hidden_rigs``; the bench
    bench/bench_identify_emulated.py runs the next ones too)."""
    from ballplate_bringup.demo import demo_setup
    from ballplate_studies import identify
    from ballplate_studies.robustness import ControllerSet

    setup = demo_setup("circle", "consecutive")
    shipped = ControllerSet("shipped", "consecutive", setup.params_x, setup.params_y)
    ((seed, truth),) = identify.held_hidden_rigs(shipped, 1, 20261224)
    return seed, truth


@pytest.mark.realtime
def test_the_experiment_on_a_hidden_rig_refuses_fits_and_stops_on_ctrl_c(graph, probe, tmp_path):
    """`identify` on the running rig: a ball not held refused; then held ball,
    excitation, bag, fit, the reference put back; then Ctrl-C in a second one. Behind
    the driver's pty, a rig of Ξ the test drew and the emulator hides, its screen map
    calibrated first (`calibrate --auto`)."""
    seed, truth = _hidden_rig()
    print(f"hidden rig: seed {seed}: {truth.describe()}")
    _, watch = _held_rig(graph, probe, tmp_path, seed)
    refused = graph.start("ballplate_bringup", "identify", arguments=[
        "--bag", str(tmp_path / "never"), "--hold-band-mm", "0.001", "--wait-timeout", "2"])
    assert refused.proc.wait(timeout=60) == 1
    assert "was not held within 0.001 mm" in refused.output(), refused.output()
    assert not (tmp_path / "never").exists()  # nothing recorded, nothing moved

    bag, out = tmp_path / "bag", tmp_path / "rig.yaml"
    tool = graph.start("ballplate_bringup", "identify", arguments=[
        "--duration", "20", "--bag", str(bag), "--out", str(out), "--wait-timeout", "60",
        "--ball", truth.plant.ball, "--ball-mass-kg", repr(truth.plant.ball_mass_kg)])
    assert tool.proc.wait(timeout=300) == 0, tool.output()
    text = tool.output()
    print(text)
    assert "Traceback" not in text
    # The fit took the pulses the device held (servo/state): on a busy host a tenth
    # of the commands sent reach the servos a sample or more late, or not as sent.
    in_force = ("fitted to the commands servo/state reports in force, most of them "
                f"{truth.extra_delay_samples + 1} samples after the command's stamp")
    for said in ("exciting ±0.1 rad for 20 s", "excitation off, the reference back to setpoint",
                 in_force, f"wrote {out}"):
        assert said in text, text
    rig = yaml.safe_load(out.read_text())
    plant = rig["/**/plant"]["ros__parameters"]
    for axis in (0, 1):
        error = plant["level_error_rad"][axis] - truth.level_error_rad[axis]
        assert abs(error) < math.radians(0.2), plant
    b_hat = rig["/**/controller"]["ros__parameters"]["b_hat"]
    assert abs(b_hat / nominal_linear_gain(truth.plant) - 1) < 0.08, b_hat
    assert abs(plant["screen.noise_std_m"] / truth.screen.noise_std_m - 1) < 0.25, plant
    # The dead time in whole samples, exact: the hidden rig's extra delay (the host's
    # answer and the link take under a sample), measured from servo/state. Its
    # fraction the fit trades against the servo's lag (on a busy host 2.0 to 2.75
    # samples for this rig); their sum, the lag, it determines on both axes.
    fitted = rig["/**/identification"]["ros__parameters"]
    assert fitted["dead_time_samples"] == truth.extra_delay_samples, fitted
    for axis in "xy":
        lag_s, half_width_s = fitted[f"{axis}.lag_s"]
        assert 0 < half_width_s < 0.2 * lag_s, fitted  # not poorly determined
    # The bag, read by an independent reader: the excitation every sample, and the
    # commands carry it (they swing by its ±0.1 rad around what holds the ball).
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        topics = {c.topic: c for c in reader.connections}
        excitation = [reader.deserialize(raw, c.msgtype).position for c, _, raw in
                      reader.messages(connections=[topics["/servo/excitation"]])]
        commands = [reader.deserialize(raw, c.msgtype).position[0] for c, _, raw in
                    reader.messages(connections=[topics["/servo/command"]])]
    busy = [e for e in excitation if abs(e[0]) == 0.1]
    assert len(busy) > 0.8 * 20 / 0.02, len(busy)
    assert max(commands) - min(commands) > 0.15
    _ctrl_c_stops_the_experiment(graph, probe, tmp_path, watch)


def _ctrl_c_stops_the_experiment(graph, probe, tmp_path, watch) -> None:
    import signal

    from diagnostic_msgs.msg import DiagnosticArray

    from ballplate_common import node_common as nc

    excitation: list[str] = []

    def on_diag(m):
        excitation.extend(kv.value for s in m.status if s.name.endswith(": controller")
                          for kv in s.values if kv.key == "excitation_rad")

    probe.node.create_subscription(DiagnosticArray, nc.DIAGNOSTICS, on_diag,
                                   nc.DIAGNOSTICS_QOS)
    bag = tmp_path / "stopped"
    tool = graph.start("ballplate_bringup", "identify", arguments=[
        "--duration", "600", "--bag", str(bag), "--wait-timeout", "60"])
    probe.spin_until(lambda: any(e != "off" for e in excitation), 60.0,
                     "the controller adding the excitation")
    tool.proc.send_signal(signal.SIGINT)
    assert tool.proc.wait(timeout=60) == 130, tool.output()
    text = tool.output()
    assert "Traceback" not in text and "aborted: stopped" in text, text
    assert "the reference back to setpoint" in text and f"the bag {bag} is kept" in text
    assert (bag / "metadata.yaml").exists()  # closed, not needing --repair
    n = len(excitation)
    probe.spin_until(lambda: len(excitation) > n + 2, 10.0, "controller diagnostics")
    assert excitation[-1] == "off"
    n = len(watch.ref)
    probe.spin_until(lambda: len(watch.ref) > n + 10, 10.0, "references")
    assert all(x == 0.0 and y == 0.0 for _, x, y in watch.ref[-5:])  # the setpoint again
