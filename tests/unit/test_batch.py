"""Every law batched: row i of a BatchController gives the bits of the one-plant
controller fed row i's samples, on every parameter set config/ holds."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from ballplate_control.algorithms import ALGORITHMS
from ballplate_control.batch import BatchController

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

import bench_robustness  # noqa: E402  (the bench's own reading of config/)

H = 0.02
ROWS = 6
STEPS = 600


def config_sets() -> list[tuple[str, str, object, object]]:
    """(label, algorithm, params_x, params_y) of config/ballplate.yaml for each law and
    of every file in config/tuned (and its folders) and config/profiles, as the controller
    node reads them."""
    out = [(f"ballplate.yaml {law}", law, *bench_robustness.configured_pair(law))
           for law in ALGORITHMS]
    for path in sorted((ROOT / "config" / "tuned").rglob("*.yaml")) + sorted(
            (ROOT / "config" / "profiles").glob("*.yaml")):
        values = yaml.safe_load(path.read_text())["/**/controller"]["ros__parameters"]
        law = values.get("algorithm", "consecutive")
        out.append((path.name, law, *bench_robustness.configured_pair(law, path)))
    return out


def variants() -> list[tuple[str, str, object, object]]:
    """Branches config/ does not reach: the other anti-windups, zoh, no shaping."""
    sets = config_sets()
    law_sets = {law: (px, py) for label, law, px, py in sets if label.startswith("ball")}
    pid_x, _ = law_sets["pid"]
    comp_x, _ = law_sets["consecutive"]
    lqr_x, _ = law_sets["lqr"]
    extra = [
        ("pid back-calculation", "pid", pid_x.replace(anti_windup="back_calculation")),
        ("pid no anti-windup", "pid", pid_x.replace(anti_windup="none")),
        ("consecutive zoh, no shaping", "consecutive",
         comp_x.replace(discretization="zoh", outlier_gate_m=0.0, approach_accel=0.0)),
        ("lqr without servo lag", "lqr", lqr_x.replace(servo_tau_s=0.0)),
        # A dead zone below the stream's errors, so κ̂ grows, meets its range and leaks.
        ("consecutive adapting κ", "consecutive",
         comp_x.replace(adaptation="kappa", adapt_rate=3e4, adapt_dead_zone_m=0.004,
                        adapt_leakage=0.5, adapt_kappa_range=(0.8, 1.6))),
    ]
    return sets + [(label, law, p, p) for label, law, p in extra]


def stream(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(called (STEPS, ROWS), y (STEPS, ROWS, 2)): readings around a moving reference
    with noise, outliers, NaNs, dropouts the controller never sees, and spells of
    unusable readings long enough to lose the ball and re-acquire it elsewhere."""
    rng = np.random.default_rng(seed)
    t = np.arange(STEPS) * H
    y = 0.02 * np.sin(0.7 * t)[:, None, None] + rng.normal(0.0, 0.03, (1, ROWS, 2)) * \
        np.exp(-t / 3.0)[:, None, None] + rng.normal(0.0, 0.0005, (STEPS, ROWS, 2))
    y[rng.random((STEPS, ROWS, 2)) < 0.03] += 0.05                  # outliers
    y[rng.random((STEPS, ROWS, 2)) < 0.01] = np.nan                 # broken readings
    for row in range(ROWS):                                          # lose the ball
        start = int(rng.integers(100, 400))
        y[start:start + 20, row, :] = np.nan
        y[start + 20:start + 40, row, :] += rng.normal(0.0, 0.05, 2)
    called = rng.random((STEPS, ROWS)) > 0.05
    return called, y


def reference(k: int) -> tuple[tuple[float, float], tuple[float, float]]:
    t = k * H
    w = 0.7
    return (0.02 * math.sin(w * t), 0.0), (-0.02 * w * w * math.sin(w * t), 0.0)


@pytest.mark.parametrize("label, law, params_x, params_y", variants(),
                         ids=[v[0] for v in variants()])
def test_a_batch_row_is_the_one_plant_controller_bit_for_bit(label, law, params_x,
                                                             params_y):
    called, y = stream(seed=len(label))
    batch = BatchController(law, params_x, params_y, ROWS)
    singles = [ALGORITHMS[law][1](params_x, params_y) for _ in range(ROWS)]
    held = np.zeros((ROWS, 2))
    lost_seen = False
    for k in range(STEPS):
        y_m, ydd_m = reference(k)
        out = batch.step(k * H, called[k], y[k], y_m, ydd_m)
        for row, ctrl in enumerate(singles):
            if called[k, row]:
                held[row] = ctrl.step(k * H, tuple(y[k, row]), y_m, ydd_m)
        assert out.tobytes() == held.tobytes(), (label, k, out, held)
        lost = np.array([c.lost for c in singles])
        assert np.array_equal(batch.lost, lost), (label, k)
        lost_seen |= bool(lost.any()) and k > 50
    assert lost_seen, "the stream never lost a ball: the re-acquisition went untested"
    if law == "consecutive" and params_x.adaptation != "none":
        kappa_hat = batch.axes[0].kappa_hat
        assert np.array_equal(kappa_hat, [c.x.kappa_hat for c in singles])
        assert kappa_hat.max() > params_x.kappa, kappa_hat  # the adaptation did act
    assert batch.outliers_rejected == sum(c.outliers_rejected for c in singles)


def test_bad_batches_are_refused():
    params = ALGORITHMS["pid"][0]()
    with pytest.raises(ValueError, match="algorithm"):
        BatchController("mpc", params, params, 3)
    with pytest.raises(ValueError, match="at least one"):
        BatchController("pid", params, params, 0)
