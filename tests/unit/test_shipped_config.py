"""The gain set config/ballplate.yaml ships, as the controller node reads it."""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import yaml

from ballplate_control.trajectories import ReferenceConfig
from ballplate_sim.uncertainty import nominal_variant
from ballplate_studies.robustness import ControllerSet, run_batch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

import bench_robustness  # noqa: E402  (the bench's own reading of config/)


def controller_file(path: Path) -> dict:
    return yaml.safe_load(path.read_text())["/**/controller"]["ros__parameters"]


@pytest.mark.parametrize("law", ["pid", "lqr"])
def test_the_baselines_ship_the_tuners_sets(law):
    shipped = controller_file(ROOT / "config" / "ballplate.yaml")
    tuned = controller_file(ROOT / "config" / "tuned" / f"{law}.yaml")
    gains = {k: v for k, v in tuned.items() if k.startswith(f"{law}.")}
    assert gains and all(shipped[k] == v for k, v in gains.items()), (gains, shipped)
    for common in ("feedforward", "outlier_gate_m", "approach_accel"):
        assert shipped[common] == tuned[common]


def shipped() -> ControllerSet:
    return ControllerSet("shipped", "consecutive",
                         *bench_robustness.configured_pair("consecutive"))


def test_the_shipped_set_meets_the_nominal_rows():
    # Nominal simulated rig, 0.5 mm screen noise, paper circle, true ball after 5 s.
    res = run_batch(shipped(), [nominal_variant(seed=s, noise_std_m=0.0005)
                                for s in (1, 2, 3)], 30.0)
    assert res.rms_mm.max() <= 0.5 and res.max_mm.max() <= 1.5, (res.rms_mm, res.max_mm)
    assert res.jitter_mrad.max() <= 30.0, res.jitter_mrad


def test_the_shipped_set_removes_a_2_degree_tilt_within_5_s():
    tilt = math.radians(2.0)
    rig = replace(nominal_variant(seed=1, noise_std_m=0.0005), level_error_rad=(tilt, -tilt))
    res = run_batch(shipped(), [rig], 12.0, reference=ReferenceConfig(trajectory="setpoint"),
                    trace=True)
    assert res.settled_after(0.001)[0] <= 5.0
