"""A rig's parameters file runs in the graph, and `identify` gets the rig back from
the bag: `make demo RIG_PARAMS=…` → bag → `ros2 run ballplate_bringup identify`."""

from __future__ import annotations

import math
import subprocess

import yaml
from conftest import INSTALL, run_demo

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
    ]
    for argv, word in cases:
        proc = subprocess.run([str(IDENTIFY), *argv], env=graph.env, capture_output=True,
                              text=True, timeout=60)
        assert proc.returncode == 2, (argv, proc.stderr)
        assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr
        lines = [line for line in proc.stderr.splitlines() if word in line]
        assert lines, (argv, proc.stderr)
    assert not (tmp_path / "config").exists()
