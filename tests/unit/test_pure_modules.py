"""The math and models never import rclpy (nodes are thin adapters over them)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PURE = [
    "ballplate_control.trajectories", "ballplate_control.compensator",
    "ballplate_control.baselines", "ballplate_control.algorithms", "ballplate_control.law",
    "ballplate_common.params", "ballplate_common.validation", "ballplate_common.realtime",
    "ballplate_sim.plant", "ballplate_sim.touchscreen", "ballplate_sim.rig",
    "ballplate_sim.lockstep",
    "ballplate_common.protocol",
    "ballplate_driver.servo_map", "ballplate_driver.clock_map", "ballplate_driver.link",
    "ballplate_driver.calibrate", "ballplate_common.calibration", "ballplate_sim.emulator",
    "ballplate_bringup.rigs",
    "ballplate_studies.metrics", "ballplate_bringup.graph", "ballplate_studies.closed_loop",
    "ballplate_bag.bag_schema", "ballplate_bag.bag_io", "ballplate_bag.bag_inspect",
    "ballplate_bag.bag_schedule",
    "ballplate_sim.uncertainty", "ballplate_studies.robustness", "ballplate_studies.tune",
]


@pytest.mark.parametrize("module", PURE)
def test_module_imports_without_ros(module):
    code = (
        f"import sys; import {module}; "
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('rclpy', 'rcl_interfaces', 'geometry_msgs', 'sensor_msgs')); "
        "sys.exit(', '.join(bad) if bad else 0)"
    )
    packages = ("ballplate_common", "ballplate_control", "ballplate_sim", "ballplate_driver",
                "ballplate_studies", "ballplate_bag", "ballplate_bringup")
    paths = [str(ROOT / "src" / p) for p in packages]
    env = {"PYTHONPATH": ":".join(paths), "PATH": "/usr/bin:/bin"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode == 0, f"{module} pulls in ROS: {r.stderr or r.stdout}"
