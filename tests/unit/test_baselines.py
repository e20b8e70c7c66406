"""Baselines (PID, LQR + observer): they stabilise and track the nominal plant, honour
the same interface as the compensator (limits, lost ball, bumpless switch, parameter
sets), and their anti-windup / estimator details do what they claim."""

from __future__ import annotations

import math

import linear_loop
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from linear_loop import circle, rms_after, still

from ballplate_control.baselines import (
    LQRAxis,
    LQRController,
    LQRParams,
    PIDAxis,
    PIDController,
    PIDParams,
    lqr_design,
    nominal_axis_model,
    validate_lqr_params,
    validate_pid_params,
)
from ballplate_control.compensator import default_params
from ballplate_control.law import NOMINAL_B_HAT

TAU = 0.03  # nominal servo lag (s)


def run(ctrl, T, ref=still, x0=(0.0, 0.0), noise=0.0, h=0.02, seed=3):
    """Closed loop with the servo-lag plant (τ = TAU)."""
    return linear_loop.run(ctrl, h, T, ref, tau=TAU, noise=noise, x0=x0, seed=seed)


CONTROLLERS = {
    "pid": lambda **kw: PIDController(PIDParams(**kw)),
    "lqr": lambda **kw: LQRController(LQRParams(**kw)),
}


# One axis of each baseline: (class, a parameter set, a different one).
AXES = {
    "pid": (PIDAxis, PIDParams(), PIDParams(kp=20.0)),
    "lqr": (LQRAxis, LQRParams(), LQRParams(q_pos=300.0)),
}


# --------------------------------------------------------------------------- closed loop


@pytest.mark.parametrize("name", ["pid", "lqr"])
def test_baseline_stabilises_the_nominal_plant(name):
    ctrl = CONTROLLERS[name]()
    ts, errs, ths = run(ctrl, 20.0, x0=(0.02, -0.015))
    assert np.max(np.abs(errs[ts > 3.0])) < 1e-3  # inside 5 % after 3 s
    # The PID's small integral gain leaves a slow (≈ kp/ki) but converging tail.
    assert np.max(np.abs(errs[ts > 18.0])) < 1e-4
    assert np.max(np.abs(errs)) <= 0.0201 * 1.3  # modest overshoot only
    assert np.all(np.abs(ths) <= 0.35)


@pytest.mark.parametrize(("name", "bound_mm"), [("pid", 4.5), ("lqr", 3.0)])
def test_baseline_tracks_the_paper_circle(name, bound_mm):
    ctrl = CONTROLLERS[name]()
    ts, errs, _ = run(ctrl, 20.0, circle, noise=0.0005)
    assert rms_after(ts, errs) < bound_mm * 1e-3
    ctrl_ff = CONTROLLERS[name](feedforward=True)
    ts, errs, _ = run(ctrl_ff, 20.0, circle, noise=0.0005)
    assert rms_after(ts, errs) < 0.6e-3  # the feed-forward sign helps here too


def overshoot_after_saturating_step(anti_windup: str) -> tuple[float, float]:
    ctrl = PIDController(PIDParams(ki=8.0, anti_windup=anti_windup))
    ts, errs, ths = run(ctrl, 10.0, x0=(0.1, 0.0))
    assert np.mean(np.abs(ths[:, 0]) >= 0.35) > 0.02  # it really saturated
    ex = errs[:, 0]
    late = np.where(np.abs(ex) > 0.002)[0]
    return float(max(0.0, -ex.min())), float(ts[late[-1]] if len(late) else 0.0)


def test_anti_windup_recovers_without_large_overshoot():
    none, t_none = overshoot_after_saturating_step("none")
    assert none > 0.02  # without anti-windup the 0.1 m step overshoots by > 2 cm
    for method in ("back_calculation", "conditional"):
        over, t_settle = overshoot_after_saturating_step(method)
        assert over < 0.4 * none, method
        assert t_settle < t_none, method


def test_pid_derivative_filter_is_first_order_with_tf():
    p = PIDParams(kp=1.0, ki=0.0, kd=2.0, tf_s=0.05, direction=1, u_limit_rad=100.0)
    ax = PIDAxis(p)
    ax.step(0.0, 0.0)
    out = [ax.step(0.02 * k, 1.0) for k in range(1, 6)]  # unit step in e at k = 1
    d = [-(u) - p.kp * 1.0 for u in out]  # u = −(kp e + D) with ki = 0
    a = p.tf_s / (p.tf_s + p.h)
    assert d[0] == pytest.approx(p.kd / (p.tf_s + p.h))
    for k in range(1, 5):
        assert d[k] == pytest.approx(a * d[k - 1])


# --------------------------------------------------------------------------- LQR design


def test_lqr_gain_matches_riccati_value_iteration_and_is_stabilising():
    # An independent check of the DARE solution: iterate the Riccati difference equation.
    p = LQRParams()
    d = lqr_design(p)
    A, B = d.A, d.B.reshape(-1, 1)
    Q, R = np.diag([p.q_pos, p.q_vel, 0.0]), np.array([[p.r_u]])
    P = Q.copy()
    for _ in range(4000):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
    assert np.allclose(d.K, K.ravel(), rtol=1e-6)
    assert np.max(np.abs(np.linalg.eigvals(d.A - np.outer(d.B, d.K)))) < 1.0
    C = np.array([1.0, 0.0, 0.0])
    assert np.max(np.abs(np.linalg.eigvals((np.eye(3) - np.outer(d.L, C)) @ d.A))) < 1.0


def test_nominal_model_sign_and_servo_lag():
    _A, B, E = nominal_axis_model(0.02, NOMINAL_B_HAT, -1, 0.0)
    assert B[1] == pytest.approx(-NOMINAL_B_HAT * 0.02)  # ẍ = −b̂θ with direction −1
    assert E[1] == pytest.approx(-0.02)  # ë = … − ÿ_m
    A3, _B3, _ = nominal_axis_model(0.02, NOMINAL_B_HAT, -1, TAU)
    assert A3[2, 2] == pytest.approx(math.exp(-0.02 / TAU))


def test_lqr_without_servo_state_also_works():
    ctrl = LQRController(LQRParams(servo_tau_s=0.0))
    assert ctrl.x.design.A.shape == (2, 2)
    ts, errs, _ = run(ctrl, 8.0, x0=(0.02, 0.0))
    assert np.max(np.abs(errs[ts > 6.0])) < 5e-4


def test_lqr_estimator_coasts_through_a_short_dropout():
    ax = LQRAxis(LQRParams(direction=1, feedforward=False))
    for k in range(50):
        ax.step(0.02 * k, 0.0, ydd_m=0.0)
    prior = ax.estimate
    ax.step(1.0, None, ydd_m=1.0)  # no measurement but a known reference acceleration
    assert ax.estimate[1] == pytest.approx(prior[1] - 0.02, abs=2e-3)  # ė̂ −= h·ÿ_m


# --------------------------------------------------------------------------- interface


@pytest.mark.parametrize("name", ["pid", "lqr"])
@pytest.mark.parametrize("ff", [False, True])
def test_bumpless_from_continues_the_previous_output(name, ff):
    ctrl = CONTROLLERS[name](feedforward=ff)
    for k in range(25):
        ctrl.step(0.02 * k, (0.01, -0.02), (0.0, 0.0), (0.2, -0.1))
    u_prev = (-0.21, 0.07)
    t, y, ym, ydd = 0.5, (0.012, -0.018), (0.002, 0.001), (0.3, -0.2)
    ctrl.bumpless_from(u_prev, t, y, ym, ydd)
    assert ctrl.step(t, y, ym, ydd) == pytest.approx(u_prev, abs=1e-12)


@pytest.mark.parametrize("name", ["pid", "lqr"])
def test_bumpless_from_without_ydd_means_no_reference_acceleration(name):
    ax = AXES[name][0](AXES[name][1].replace(feedforward=True))
    ax.bumpless_from(0.1, 0.0, 0.01)
    assert ax.step(0.0, 0.01) == pytest.approx(0.1, abs=1e-12)


def test_lqr_bumpless_from_with_weak_gains():
    # Cheap state, dear control, a noisy screen: |K(I − LC)| < 1, and the shift that
    # reaches the target is still taken in full.
    p = LQRParams(q_pos=1.0, q_vel=0.0, r_u=1e4, meas_noise_m=0.005)
    ax = LQRAxis(p)
    K, L = ax.design.K, ax.design.L
    m = K - (K @ L) * np.array([1.0, 0.0, 0.0])
    assert float(m @ m) < 1.0
    ax.bumpless_from(0.1, 0.0, 0.01)
    assert ax.step(0.0, 0.01) == pytest.approx(0.1, abs=1e-12)


@pytest.mark.parametrize("name", ["pid", "lqr"])
def test_lost_ball_levels_and_reacquires(name):
    ctrl = CONTROLLERS[name]()
    for k in range(50):
        ctrl.step(0.02 * k, (0.01, 0.01), (0.0, 0.0), (0.0, 0.0))
    held = ctrl.step(1.0, None, (0.0, 0.0), (0.0, 0.0))
    assert held != (0.0, 0.0) and not ctrl.lost
    assert ctrl.step(1.3, None, (0.0, 0.0), (0.0, 0.0)) == (0.0, 0.0)
    assert ctrl.lost
    u = ctrl.step(1.5, (0.005, -0.005), (0.0, 0.0), (0.0, 0.0))
    assert not ctrl.lost
    assert all(abs(v) < 0.35 for v in u)  # no derivative kick into the limit


def test_pid_reacquisition_has_no_derivative_kick():
    p = PIDParams(ki=0.0)
    ax = PIDAxis(p)
    ax.step(0.0, 0.0)
    ax.step(0.02, None)
    ax.step(1.0, None)  # lost
    assert ax.lost
    theta = ax.step(1.02, 0.01)
    assert theta == pytest.approx(p.kp * 0.01)  # only the P term: D starts from zero


@pytest.mark.parametrize("name", ["pid", "lqr"])
def test_set_params_applies_at_next_step(name):
    ctrl = CONTROLLERS[name]()
    ctrl.step(0.0, (0.01, 0.0), (0.0, 0.0), (0.0, 0.0))
    new = PIDParams(kp=20.0) if name == "pid" else LQRParams(q_pos=300.0)
    ctrl.set_params(new)
    assert ctrl.params[0] is not new
    ctrl.step(0.02, (0.01, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert ctrl.params == (new, new)
    with pytest.raises(TypeError):
        ctrl.set_params(default_params(2))


@pytest.mark.parametrize("ff", [False, True])
def test_lqr_model_size_change_is_bumpless(ff):
    ydd = (0.3, -0.2)  # a moving reference: with feed-forward it is part of the output
    ctrl = LQRController(LQRParams(servo_tau_s=0.0, feedforward=ff))
    for k in range(30):
        last = ctrl.step(0.02 * k, (0.01, 0.004), (0.0, 0.0), ydd)
    ctrl.set_params(LQRParams(feedforward=ff))
    u = ctrl.step(0.6, (0.01, 0.004), (0.0, 0.0), ydd)
    assert len(ctrl.x.estimate) == 3
    assert u == pytest.approx(last, abs=1e-12)


def test_lqr_retuning_keeps_the_estimate_and_applies_the_new_gains():
    ax = LQRAxis(LQRParams())
    for k in range(30):
        ax.step(0.02 * k, 0.01 - 0.0002 * k)
    prior = np.array(ax.estimate)
    new = LQRParams(q_pos=300.0)
    ax.set_params(new)
    e = 0.004
    theta = ax.step(0.6, e)
    d = lqr_design(new)
    posterior = prior + d.L * (e - prior[0])  # the current estimator's update
    assert theta == pytest.approx(-float(d.K @ posterior), rel=1e-9)  # θ = −K x̂
    assert not ax.saturated


def test_lqr_model_size_change_while_lost_starts_like_a_new_axis():
    ax = LQRAxis(LQRParams(servo_tau_s=0.0))  # lost: no ball yet
    ax.set_params(LQRParams())
    fresh = LQRAxis(LQRParams())
    for k, e in enumerate((0.01, 0.012, 0.011)):
        assert ax.step(0.02 * k, e) == pytest.approx(fresh.step(0.02 * k, e), rel=1e-12)
    assert ax.estimate == pytest.approx(fresh.estimate, rel=1e-12)
    assert ax.step(0.06, 0.01) != 0.0  # it really commands something


@pytest.mark.parametrize("name", sorted(AXES))
def test_reset_returns_to_the_start_state_with_a_pending_set(name):
    axis, old, new = AXES[name]
    ax = axis(old)
    for k in range(30):
        ax.step(0.02 * k, 0.01)
    ax.step(0.6, 0.5)  # clipped
    assert ax.saturated
    ax.set_params(new)
    ax.reset()
    assert ax.params is new
    assert ax.lost is True and ax.saturated is False and ax.output == 0.0
    assert ax.step(0.62, None) == 0.0
    fresh = axis(new)  # from here on the axis is a new one: nothing of the past is left
    for k, e in enumerate((0.01, 0.012, 0.011)):
        assert ax.step(1.0 + 0.02 * k, e) == pytest.approx(fresh.step(1.0 + 0.02 * k, e),
                                                           rel=1e-12)
    ax.reset()  # nothing pending: the set in force stays
    assert ax.params is new and ax.lost is True


@pytest.mark.parametrize(("name", "expected"), [("pid", "PIDParams"), ("lqr", "LQRParams")])
def test_set_params_names_the_wrong_type(name, expected):
    with pytest.raises(TypeError, match=f"expected {expected}, got CompensatorParams"):
        AXES[name][0]().set_params(default_params(2))


@settings(max_examples=40, deadline=None)
@given(
    name=st.sampled_from(["pid", "lqr"]),
    limit=st.floats(0.01, 1.0),
    ys=st.lists(st.one_of(st.none(), st.floats(-1.0, 1.0), st.just(math.nan)),
                min_size=1, max_size=30),
)
def test_output_always_within_limits(name, limit, ys):
    ctrl = CONTROLLERS[name](u_limit_rad=limit, feedforward=True)
    for k, y in enumerate(ys):
        meas = None if y is None else (y, -y)
        u = ctrl.step(0.02 * k, meas, (0.0, 0.0), (5.0, -5.0))
        assert all(math.isfinite(v) and abs(v) <= limit for v in u)


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"kp": 0.0}, r"kp must be > 0 \(rad/m\), got 0.0"),
        ({"ki": -1.0}, r"ki must be ≥ 0, got -1.0"),
        ({"kd": math.nan}, r"kd must be finite, got nan"),
        ({"tf_s": 0.0}, r"tf_s must be > 0"),
        ({"anti_windup": "clamp"}, r"anti_windup must be one of"),
        ({"anti_windup": "back_calculation", "tt_s": 0.01},
         r"tt_s = 0.01 s is shorter than the sample time h = 0.02 s"),
        ({"gain": 1.0}, r"unknown PIDParams field\(s\) \['gain'\]"),
    ],
)
def test_pid_validation_rejects_with_reason(fields, message):
    with pytest.raises(ValueError, match=message):
        validate_pid_params(**fields)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"q_pos": 0.0}, r"q_pos must be > 0"),
        ({"q_vel": -1.0}, r"q_vel must be ≥ 0"),
        ({"r_u": math.inf}, r"r_u must be finite"),
        ({"meas_noise_m": 0.0}, r"meas_noise_m must be > 0"),
        ({"servo_tau_s": -0.03}, r"servo_tau_s must be ≥ 0"),
    ],
)
def test_lqr_validation_rejects_with_reason(fields, message):
    with pytest.raises(ValueError, match=message):
        validate_lqr_params(**fields)


_anything = st.one_of(
    st.none(), st.booleans(), st.integers(-3, 3), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=3), st.lists(st.floats(), max_size=2),
)


@settings(max_examples=150, deadline=None)
@given(
    which=st.sampled_from(["pid", "lqr"]),
    fields=st.dictionaries(
        st.sampled_from(["kp", "ki", "kd", "tf_s", "tt_s", "anti_windup", "q_pos", "q_vel",
                         "r_u", "servo_tau_s", "accel_noise", "meas_noise_m", "h",
                         "direction", "u_limit_rad", "b_hat", "feedforward"]),
        _anything, max_size=4),
)
# Noise levels whose squares overflow a float (found by this test).
@example(which="lqr", fields={"q_pos": 1, "meas_noise_m": 1.3407807929942597e154})
@example(which="lqr", fields={"q_pos": 1, "accel_noise": 1.3407807929942597e154})
def test_validation_only_ever_raises_value_error(which, fields):
    build = validate_pid_params if which == "pid" else validate_lqr_params
    try:
        build(**fields)
    except ValueError as exc:
        assert str(exc)
