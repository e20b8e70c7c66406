"""The bound (19)–(21) computed (ballplate_studies.bound): the linearised loop is the
law the controller runs, the certificate's inequality holds, the bounds hold for every
admissible disturbance and the exact one is reached, and an unstable loop is named."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from ballplate_control.compensator import AxisCompensator, default_params
from ballplate_sim.plant import PlantParams, nominal_linear_gain
from ballplate_studies import bound

H = 0.02
PLANT = PlantParams()


def shipped_like(**changes):
    return default_params(4, **{"feedforward": True, "integral_rate": 1.4, "b_hat": 1.3,
                                **changes})


def test_the_plant_part_is_the_exact_zoh_of_ball_and_servo():
    b = nominal_linear_gain(PLANT)
    wn, z = PLANT.servo_bandwidth_rad_s, PLANT.servo_effective_damping_ratio
    a = [[0, 1, 0, 0], [0, 0, b, 0], [0, 0, 0, 1], [0, 0, -wn * wn, -2 * z * wn]]
    bb = [[0, 0, 0], [0, -1, 1], [0, 0, 0], [wn * wn, 0, 0]]
    ad, bd, *_ = scipy.signal.cont2discrete(
        (np.array(a, float), np.array(bb, float), np.eye(4), np.zeros((4, 3))), H)
    ap, bu, bw = bound._plant_zoh(PLANT, H)
    assert np.allclose(ap, ad, atol=1e-12)
    assert np.allclose(np.hstack([bu, bw]), bd, atol=1e-12)


@pytest.mark.parametrize("delay", [0, 2])
@pytest.mark.parametrize("changes", [{}, {"integral_rate": 0.0, "feedforward": False}])
def test_the_loop_matrices_are_the_controller_that_runs(delay, changes):
    """The same disturbances through (A, B, C) and through AxisCompensator (the node's
    law) driving the same ZOH plant and delay line give the same error, sample by sample."""
    p = shipped_like(u_limit_rad=1.5, **changes)
    loop = bound.closed_loop(p, PLANT, delay)
    ap, bu, bw = bound._plant_zoh(PLANT, H)
    rng = np.random.default_rng(3)
    w = rng.uniform(-1, 1, (400, 3)) * [0.06, 0.02, 0.0005]
    x, xp = np.zeros(len(loop.A)), np.zeros(4)
    ax = AxisCompensator(p)
    ax.initialize(0.0)
    ax.lost = False
    line, moved = [0.0] * delay, 0.0
    for k in range(len(w)):
        e_lin = float(loop.C @ x)
        assert xp[0] == pytest.approx(e_lin, abs=1e-12), k
        # The law's frame: θ = direction·u, so the plant is driven by direction·θ.
        u = p.direction * ax.step(k * H, xp[0] + w[k, 2], w[k, 0])
        assert not ax.saturated
        line.insert(0, u)
        applied = line.pop()
        xp = ap @ xp + bu[:, 0] * applied + bw @ w[k, :2]
        x = loop.A @ x + loop.B @ w[k]
        moved = max(moved, abs(xp[0]))
    assert moved > 1e-4  # the disturbances did move the ball


def test_the_certificate_inequality_holds_on_random_states_and_disturbances():
    loop = bound.closed_loop(shipped_like(), PLANT, 1)
    w_bar = bound.Disturbance(0.06, math.radians(1.0), 0.0015).bounds(PLANT)
    res = bound.axis_bound(loop, w_bar)
    assert res.stable and 0.0 < res.zeta < 1.0
    X = bound._invariant_ellipsoid(loop, loop.B * w_bar, res.zeta)
    P = np.linalg.inv(X)
    rng = np.random.default_rng(4)
    for _ in range(2000):
        x = rng.normal(size=len(loop.A)) * np.sqrt(np.diag(X)) * rng.uniform(0, 2)
        w = rng.uniform(-1, 1, 3) * w_bar
        v, v_next = x @ P @ x, (loop.A @ x + loop.B @ w) @ P @ (loop.A @ x + loop.B @ w)
        assert v_next <= (1 - res.zeta) * v + res.theta + 1e-9 * (1 + v)
    # |e| ≤ √(C X Cᵀ) is the largest error on the ellipsoid V ≤ θ/ζ = 1.
    assert res.bound_ellipsoid_m == pytest.approx(math.sqrt(loop.C @ X @ loop.C))


def test_the_bounds_hold_and_the_worst_disturbance_reaches_the_exact_one():
    loop = bound.closed_loop(shipped_like(), PLANT, 1)
    w_bar = bound.Disturbance(0.06, 0.0, 0.0015).bounds(PLANT)
    res = bound.axis_bound(loop, w_bar)
    assert res.bound_peak_m <= res.bound_ellipsoid_m <= res.bound_21_m
    rng = np.random.default_rng(5)
    steps = 3000
    # The worst case for e at sample N: w(k) = w̄ sign(C A^{N−1−k} B).
    impulse = [loop.B]
    for _ in range(steps - 1):
        impulse.append(loop.A @ impulse[-1])
    signs = np.sign(np.array([loop.C @ m for m in impulse]))[::-1]
    for w in (rng.uniform(-1, 1, (steps, 3)) * w_bar, signs * w_bar):
        x, peak = np.zeros(len(loop.A)), 0.0
        for k in range(steps):
            x = loop.A @ x + loop.B @ w[k]
            peak = max(peak, abs(float(loop.C @ x)))
        assert peak <= res.bound_peak_m * (1 + 1e-9)
    assert peak == pytest.approx(res.bound_peak_m, rel=1e-3)


def test_an_unstable_loop_is_named_and_gets_no_bound():
    hot = shipped_like(kappa=60.0)
    res = bound.axis_bound(bound.closed_loop(hot, PLANT, 3), np.array([0.06, 0.0, 0.001]))
    assert not res.stable and res.spectral_radius >= 1.0
    assert "not Schur stable" in res.reason and math.isnan(res.bound_ellipsoid_m)
    slow = PLANT.scaled(servo_bandwidth=0.5)
    assert bound.axis_bound(bound.closed_loop(shipped_like(), slow, 0),
                            np.array([0.06, 0.0, 0.001])).stable


def test_more_delay_or_noise_never_shrinks_the_bound():
    p = shipped_like()
    w_bar = bound.Disturbance(0.06, 0.0, 0.0015).bounds(PLANT)
    peaks = [bound.axis_bound(bound.closed_loop(p, PLANT, d), w_bar).bound_peak_m
             for d in (0, 1, 2)]
    assert peaks[0] < peaks[1] < peaks[2]
    louder = bound.Disturbance(0.06, 0.0, 0.003).bounds(PLANT)
    assert bound.axis_bound(bound.closed_loop(p, PLANT, 0), louder).bound_peak_m > peaks[0]
