"""Consecutive compensator (paper §II): observer, law, limits, lost ball,
bumpless switching, parameter validation — checked on what the ball would do."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from linear_loop import circle, plant_matrices, rms_after, run, still  # noqa: F401

from ballplate_control.compensator import (
    AxisCompensator,
    CompensatorParams,
    ConsecutiveCompensator,
    _format_root,
    default_params,
    euler_max_h_sigma,
    observer_matrices,
    validate_compensator_params,
)
from ballplate_control.law import NOMINAL_B_HAT, PlateController

C_OF = {2: (1.0,), 3: (1.0, 2.0), 4: (1.0, 3.0, 3.0)}  # (λ + 1)^{ρ−1}


# --------------------------------------------------------------------------- helpers


def observe(ax: AxisCompensator, signal, scale, h: float, T: float, window: float):
    """Feed e(t) to the axis; worst |ê^{(j)} − e^{(j)}| / scale[j] over t > window."""
    worst = [0.0] * ax.params.rho
    for k in range(round(T / h)):
        t = k * h
        truth = signal(t)
        if k and t > window:
            est = ax.estimates(truth[0])
            for j in range(len(worst)):
                worst[j] = max(worst[j], abs(est[j] - truth[j]) / scale[j])
        ax.step(t, truth[0])
    return worst


# --------------------------------------------------------------------------- observer (5), (10)


def sine(w):
    def signal(t):
        return [math.sin(w * t), w * math.cos(w * t), -w * w * math.sin(w * t),
                -(w**3) * math.cos(w * t)]
    return signal, [w**j for j in range(4)]


def observer_params(rho: int, sigma: float, h: float) -> CompensatorParams:
    return CompensatorParams(rho=rho, sigma=sigma, c=C_OF[rho], d=(1.0,) * rho, h=h,
                             discretization="zoh")


@pytest.mark.parametrize("rho", [2, 3, 4])
def test_observer_tracks_sine_and_lower_derivatives_better_as_sigma_grows(rho):
    # hσ = 0.01 fixed, so the lag of the filter (∝ ω/σ) is what changes.
    signal, scale = sine(2.0)
    errs = {}
    for sigma in (20.0, 80.0):
        p = observer_params(rho, sigma, 0.01 / sigma)
        errs[sigma] = observe(AxisCompensator(p), signal, scale, p.h, 2.5, 1.0)
    for j in range(rho - 1):  # ê^{(j)} = σ^j ξ_{j+1}: relative error ≈ (ρ−1)ω/σ
        assert 3.0 < errs[20.0][j] / errs[80.0][j] < 5.0, (j, errs)
        assert errs[80.0][j] < 0.1, (j, errs)


@pytest.mark.parametrize("rho", [2, 3])
def test_highest_derivative_estimate_converges_when_h_shrinks_with_sigma(rho):
    # ê^{(ρ−1)} carries a sampling error ≈ σ^{ρ−1}h·ė/2 (Remark 1), so hold σ^{ρ−1}h.
    signal, scale = sine(2.0)
    errs = {}
    for sigma in (20.0, 60.0):
        p = observer_params(rho, sigma, 0.02 / sigma ** (rho - 1))
        errs[sigma] = observe(AxisCompensator(p), signal, scale, p.h, 0.5, 0.3)[rho - 1]
    assert errs[20.0] / errs[60.0] > 2.5, errs
    assert errs[60.0] < 0.1, errs


def test_observer_on_polynomials_lag_and_sampling_error_as_predicted():
    """Ramp (ρ = 2) and parabola (ρ = 3): the estimate below the top lags by exactly
    (ρ − 1)/σ (the c polynomial (λ + 1)^{ρ−1}); the top one is exact in continuous time
    and carries only the sampling error σ^{ρ−1}h·ė/2 of the right-hand difference."""
    cases = ((2, lambda t: [t, 1.0]), (3, lambda t: [t * t / 2, t, 1.0]))
    T, window = 0.6, 0.4
    for rho, signal in cases:
        for sigma in (20.0, 80.0):
            p = observer_params(rho, sigma, 0.01 / sigma)
            err = observe(AxisCompensator(p), signal, [1.0] * rho, p.h, T, window)
            assert err[rho - 2] == pytest.approx((rho - 1) / sigma, rel=0.05)
            e_dot_max = 1.0 if rho == 2 else T
            sampling = sigma ** (rho - 1) * p.h * e_dot_max / 2
            assert err[rho - 1] == pytest.approx(sampling, rel=0.1)


def test_euler_and_zoh_agree_for_small_h_sigma():
    states = {}
    for disc in ("euler", "zoh"):
        p = CompensatorParams(rho=3, sigma=1.0, c=(1.0, 2.0), d=(1.0, 1.0, 1.0), h=1e-4,
                              discretization=disc)
        ax = AxisCompensator(p)
        traj = []
        for k in range(200):
            t = k * p.h
            ax.step(t, math.sin(50.0 * t) + 0.3)
            traj.append(ax.xi)
        states[disc] = np.array(traj)
    assert np.max(np.abs(states["euler"] - states["zoh"])) < 1e-6
    assert np.max(np.abs(states["zoh"])) > 1e-3  # the states really moved


def test_zoh_is_stable_where_euler_diverges():
    c, h = (1.0,), 0.02
    sigma = 1.25 * euler_max_h_sigma(c) / h  # hσ = 2.5 > 2 = bound of (λ + 1)
    with pytest.raises(ValueError, match=r"spectral radius of I \+ hσΓ is 1.5"):
        CompensatorParams(sigma=sigma, c=c, h=h, discretization="euler")
    Phi, G = observer_matrices(c, sigma, h, "euler")
    xi = np.zeros(1)
    for _ in range(50):
        xi = Phi @ xi + G * 1.0
    assert abs(xi[0]) > 1e6  # the raw Euler recursion blows up on a constant e

    ax = AxisCompensator(CompensatorParams(sigma=sigma, c=c, h=h, discretization="zoh"))
    ax.reset()
    ax.step(0.0, 0.0)  # start from ξ = 0, then a constant error of 1
    for k in range(1, 50):
        ax.step(k * h, 1.0)
    assert ax.xi[0] == pytest.approx(1.0, abs=1e-9)


# --------------------------------------------------------------------------- closed loop


def test_rho2_closes_the_loop_on_the_double_integrator_exponentially():
    ctrl = ConsecutiveCompensator(default_params(2))
    ts, errs, ths = run(ctrl, 0.02, 6.0, x0=(0.01, -0.01))
    env = np.max(np.abs(errs), axis=1)

    def window(a, b):
        return env[(ts >= a) & (ts < b)].max()

    e1, e2, e3 = window(1, 2), window(2, 3), window(3, 4)
    assert env.max() <= 0.0101  # never worse than the start
    assert e2 < 0.1 * e1 and e3 < 0.1 * e2  # a decay rate > ln(10) per second
    assert e3 / e2 == pytest.approx(e2 / e1, rel=0.5)  # one exponential, not a stall
    assert np.all(np.abs(ths) <= 0.35)


def test_rho3_converges_with_servo_lag():
    ctrl = ConsecutiveCompensator(default_params(3))
    ts, errs, _ = run(ctrl, 0.02, 6.0, tau=0.03, x0=(0.02, 0.0))
    assert np.max(np.abs(errs[ts > 5.0])) < 1e-5
    assert np.max(np.abs(errs)) <= 0.0201


def test_rho4_converges_with_servo_lag():
    ctrl = ConsecutiveCompensator(default_params(4))
    ts, errs, _ = run(ctrl, 0.02, 6.0, tau=0.03, x0=(0.02, 0.0))
    assert np.max(np.abs(errs[ts > 5.0])) < 1e-5


def test_defaults_track_the_paper_circle():
    """Nominal plant (servo lag 30 ms, 0.5 mm noise): the documented figures."""
    out = {}
    for ff in (False, True):
        ctrl = ConsecutiveCompensator(default_params(2, feedforward=ff))
        ts, errs, ths = run(ctrl, 0.02, 20.0, circle, tau=0.03, noise=0.0005)
        out[ff] = rms_after(ts, errs)
        assert np.all(np.abs(ths) <= 0.35)
    assert 2.5e-3 < out[False] < 4.0e-3  # the law as published: stiffness-limited
    assert out[True] < 0.5e-3  # feed-forward removes the ÿ_m load


def test_circle_error_falls_as_h_falls():
    """Remark 2: the sampling term θ of (18) shrinks with h. With feed-forward the
    continuous loop would track exactly (no servo lag), so what is left is θ: ∝ h."""
    rms = {}
    for h in (0.04, 0.02, 0.01):
        ctrl = ConsecutiveCompensator(default_params(2, h=h, feedforward=True))
        ts, errs, _ = run(ctrl, h, 12.0, circle)
        rms[h] = rms_after(ts, errs)
    assert rms[0.04] > 1.6 * rms[0.02] > 1.6 * 1.6 * rms[0.01]
    # The published law (no feed-forward, Euler) also improves monotonically with h.
    paper = []
    for h in (0.04, 0.02, 0.01):
        ctrl = ConsecutiveCompensator(default_params(2, h=h))
        ts, errs, _ = run(ctrl, h, 12.0, circle, tau=0.03)
        paper.append(rms_after(ts, errs))
    assert paper[0] > paper[1] > paper[2]


# --------------------------------------------------------------------------- law and signs


def test_sign_ball_at_plus_x_tilts_to_push_it_back():
    ax = AxisCompensator(default_params(2))
    theta = ax.step(0.0, 0.01)  # first sample: ξ_1 = e, so u = −κ d_0 e
    assert theta == pytest.approx(12.0 * 0.01)  # direction −1: +θ accelerates to −x
    ax2 = AxisCompensator(default_params(2, direction=1))
    assert ax2.step(0.0, 0.01) == pytest.approx(-12.0 * 0.01)


def test_law_is_lead_filter_of_paper_for_rho2():
    p = default_params(2)
    ax = AxisCompensator(p)
    ax.step(0.0, 0.0)
    ax.step(0.02, 0.004)
    xi, e = ax.xi[0], 0.005
    expected = -p.kappa * (p.d[0] * xi + p.d[1] * p.sigma * p.c[0] * (e - xi))
    assert ax.law(e) == pytest.approx(expected)
    assert ax.step(0.04, e) == pytest.approx(-expected)


def test_feedforward_sign_helps():
    p = default_params(2, feedforward=True)
    ax = AxisCompensator(p)
    theta = ax.step(0.0, 0.0, ydd_m=0.3)
    # To accelerate the ball by +0.3 m/s² the servo must go negative (ẍ = −b̂θ).
    assert theta == pytest.approx(-0.3 / p.b_hat)


@settings(max_examples=60, deadline=None)
@given(
    rho=st.sampled_from([2, 3, 4]),
    disc=st.sampled_from(["euler", "zoh"]),
    limit=st.floats(0.01, 1.0),
    errors=st.lists(st.one_of(st.none(), st.floats(-10.0, 10.0),
                              st.sampled_from([math.nan, math.inf])), min_size=1, max_size=40),
    ff=st.booleans(),
)
def test_output_always_within_limits(rho, disc, limit, errors, ff):
    ax = AxisCompensator(default_params(rho, discretization=disc, u_limit_rad=limit,
                                        feedforward=ff))
    for k, e in enumerate(errors):
        theta = ax.step(k * 0.02, e, ydd_m=3.0 * math.sin(k))
        assert math.isfinite(theta) and abs(theta) <= limit
        if ax.saturated:
            assert abs(theta) == limit


@pytest.mark.parametrize("rho", [2, 3, 4])
def test_saturated_flag_tells_when_the_command_was_clipped(rho):
    ax = AxisCompensator(default_params(rho))
    limit = ax.params.u_limit_rad
    assert abs(ax.step(0.0, 0.001)) < limit and not ax.saturated  # 1 mm: well inside
    ax.reset()
    assert abs(ax.step(0.0, 0.5)) == limit and ax.saturated  # 0.5 m: clipped
    ax.reset()
    assert abs(ax.step(0.0, 0.001)) < limit and not ax.saturated  # and cleared again


# --------------------------------------------------------------------------- lost ball


@pytest.mark.parametrize("rho", [2, 3])
def test_lost_ball_levels_then_reacquires_without_jump(rho):
    p = default_params(rho)
    ctrl = ConsecutiveCompensator(p)
    h = p.h
    ym = (0.0, 0.0)
    k = 0
    for k in range(100):  # settle on a slowly moving ball
        ctrl.step(k * h, (0.01 * math.sin(0.5 * k * h), 0.005), ym, ym)
    held = ctrl.step((k + 1) * h, None, ym, ym)
    t_last = k * h
    assert held != (0.0, 0.0) and not ctrl.lost  # within the timeout: hold
    t = t_last + p.lost_timeout_s + 0.01
    assert ctrl.step(t, None, ym, ym) == (0.0, 0.0)
    assert ctrl.lost
    assert ctrl.step(t + 0.5, None, ym, ym) == (0.0, 0.0)  # stays level
    e = (0.02, -0.01)
    u = ctrl.step(t + 1.0, e, ym, ym)
    assert not ctrl.lost
    for ui, ei in zip(u, e, strict=True):
        assert abs(ui - 0.0) <= p.kappa * abs(p.d[0]) * abs(ei) + 1e-12
    assert u[0] == pytest.approx(p.kappa * p.d[0] * e[0])  # ξ_1 = e, higher states 0


def test_nan_measurement_counts_as_missing():
    ax = AxisCompensator(default_params(2))
    ax.step(0.0, 0.01)
    held = ax.output
    xi = ax.xi
    assert ax.step(0.02, math.nan) == held
    assert ax.xi == xi and all(math.isfinite(v) for v in xi)  # NaN never enters ξ


# --------------------------------------------------------------------------- bumpless, params


@pytest.mark.parametrize("rho", [2, 3, 4])
@pytest.mark.parametrize("ff", [False, True])
def test_bumpless_from_continues_the_previous_output(rho, ff):
    ctrl = ConsecutiveCompensator(default_params(rho, feedforward=ff))
    for k in range(20):
        ctrl.step(k * 0.02, (0.02, -0.01), (0.0, 0.0), (0.1, 0.1))
    u_prev = (0.123, -0.2)
    t, y, ym, ydd = 0.4, (0.015, -0.012), (0.001, 0.002), (0.3, -0.2)
    ctrl.bumpless_from(u_prev, t, y, ym, ydd)
    assert ctrl.step(t, y, ym, ydd) == pytest.approx(u_prev, abs=1e-12)
    # The state picked is the nearest to the natural init: only a small change.
    assert np.all(np.isfinite(ctrl.x.xi))


def test_bumpless_from_clips_to_the_limit():
    ctrl = ConsecutiveCompensator()
    ctrl.bumpless_from((1.0, -1.0), 0.0, (0.0, 0.0), (0.0, 0.0))
    assert ctrl.step(0.0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)) == (0.35, -0.35)


def test_bumpless_from_without_ydd_means_no_reference_acceleration():
    ax = AxisCompensator(default_params(2, feedforward=True))
    ax.bumpless_from(0.1, 0.0, 0.01)
    assert ax.step(0.0, 0.01) == pytest.approx(0.1, abs=1e-12)


def test_bumpless_from_with_a_weak_or_no_observer_gain():
    # ρ = 2: K_1 = −κ(d_0 − d_1σc_1). Small: the state still takes the whole difference.
    weak = AxisCompensator(default_params(2, kappa=1.0, sigma=2.2, d=(1.0, 0.5)))
    weak.bumpless_from(0.1, 0.0, 0.01)
    assert weak.step(0.0, 0.01) == pytest.approx(0.1, abs=1e-12)
    # d_0 = d_1σc_1 exactly: u = K_e e whatever ξ, so ξ keeps the natural init.
    blind = AxisCompensator(default_params(2, kappa=2.0, sigma=2.0, d=(1.0, 0.5)))
    blind.bumpless_from(0.1, 0.0, 0.01)
    assert blind.xi == (0.01,)
    assert blind.step(0.0, 0.01) == pytest.approx(2.0 * 0.01)  # θ = κ d_1σc_1 e


def test_set_params_applies_at_next_step_and_keeps_derivative_estimates():
    ax = AxisCompensator(default_params(3))
    for k in range(30):
        ax.step(k * 0.02, 0.01 * k * 0.02)
    before = ax.estimates(0.006)
    new = default_params(3, sigma=30.0)
    ax.set_params(new)
    assert ax.params.sigma == 40.0  # not yet
    ax._apply_pending(0.6, 0.006, 0.0)  # what the next step does first
    assert ax.params is new
    after = ax.estimates(0.006)
    assert after[0] == pytest.approx(before[0]) and after[1] == pytest.approx(before[1])


@pytest.mark.parametrize("discretization", ["zoh", "euler"])
@pytest.mark.parametrize("ff", [False, True])
def test_changing_rho_reinitialises_bumplessly(discretization, ff):
    ydd = (0.3, -0.2)  # a moving reference: with feed-forward it is part of the output
    ctrl = ConsecutiveCompensator(default_params(2, feedforward=ff))
    for k in range(30):
        last = ctrl.step(k * 0.02, (0.01, 0.004), (0.0, 0.0), ydd)
    ctrl.set_params(default_params(3, discretization=discretization, feedforward=ff))
    u = ctrl.step(0.6, (0.01, 0.004), (0.0, 0.0), ydd)
    assert ctrl.params[0].rho == 3 and len(ctrl.x.xi) == 2
    assert u == pytest.approx(last, abs=1e-12)


def test_a_set_accepted_while_lost_starts_from_a_clean_state():
    ax = AxisCompensator(default_params(2, integral_rate=1.0))  # lost: no ball yet
    new = default_params(3, kappa=10.0, integral_rate=1.0)
    ax.set_params(new)
    assert ax.step(0.0, None) == 0.0  # still no ball: the new set applies, plate level
    assert ax.params is new and ax.xi == (0.0, 0.0) and ax.integral == 0.0
    e = 0.01
    assert ax.step(0.02, e) == pytest.approx(new.kappa * new.d[0] * e)  # ξ_1 = e, q = 0
    assert ax.integral == pytest.approx(new.h * new.kappa * new.d[0] * new.integral_rate * e)


def test_retuning_live_keeps_the_integral_and_the_observer_state():
    """Same ρ and discretization, integral on: q carries over in rad (inside the new,
    tighter limit) and the new gains act on ξ at once — no bumpless re-initialisation."""
    ax = AxisCompensator(default_params(2, integral_rate=1.0))

    def error(k):
        return 0.001 + 0.01 * k * 0.02  # a ramp, so ξ_1 lags e

    for k in range(40):
        ax.step(k * 0.02, error(k))
    q, xi = ax.integral, ax.xi[0]
    assert 0.01 < q < 0.3 and not ax.saturated
    new = default_params(2, integral_rate=1.0, sigma=20.0, kappa=10.0, u_limit_rad=0.3)
    ax.set_params(new)
    e = error(40)
    theta = ax.step(40 * 0.02, e)
    # (12) for ρ = 2 with the new κ, σ on the kept ξ_1, minus the kept q; θ = −u.
    u = -new.kappa * (new.d[0] * xi + new.d[1] * new.sigma * new.c[0] * (e - xi)) - q
    assert theta == pytest.approx(-u, rel=1e-12)
    assert ax.integral == pytest.approx(q + new.h * new.kappa * new.d[0] * e, rel=1e-12)


def test_set_params_names_the_wrong_type():
    with pytest.raises(TypeError, match="expected CompensatorParams, got dict"):
        AxisCompensator().set_params({"sigma": 30.0})


def test_set_params_sets_each_axis():
    px, py = default_params(2), default_params(3)
    ctrl = ConsecutiveCompensator()
    ctrl.set_params(px, py)
    ctrl.step(0.0, (0.01, 0.01), (0.0, 0.0))
    assert ctrl.params == (px, py)


def test_reset_returns_to_the_start_state_with_a_pending_set():
    ax = AxisCompensator(default_params(2, integral_rate=1.0))
    for k in range(30):
        ax.step(k * 0.02, 0.01)
    ax.step(0.6, 0.5)  # clipped
    assert ax.saturated and ax.integral != 0.0
    new = default_params(3, kappa=10.0, integral_rate=1.0)
    ax.set_params(new)
    ax.reset()
    fresh = AxisCompensator(new)
    assert ax.params is new
    assert ax.lost is True and ax.saturated is False
    assert ax.output == 0.0 and ax.integral == 0.0 and ax.xi == fresh.xi
    assert ax.step(0.62, None) == 0.0
    for k, e in enumerate((0.01, 0.012, 0.011)):
        assert ax.step(1.0 + k * 0.02, e) == pytest.approx(fresh.step(1.0 + k * 0.02, e))
    assert ax.integral == pytest.approx(fresh.integral)


def test_set_params_switches_the_shaping_and_names_a_wrong_type():
    ctrl = ConsecutiveCompensator()
    with pytest.raises(TypeError, match="expected CompensatorParams, got dict"):
        ctrl.set_params({"sigma": 30.0})
    ctrl.set_params(default_params(2, approach_accel=0.3))
    assert ctrl.step(0.0, (0.1, -0.05), (0.0, 0.0)) == (0.0, 0.0)  # the path starts at the ball


def test_bumpless_switch_starts_the_approach_path_at_the_ball():
    """With approach_accel on, a live switch starts the path at this sample: the law sees
    e' = e − o·s(τ), ÿ_m' = ÿ_m + o·s̈(τ), o = y − y_m, s the minimum-jerk blend."""
    p = default_params(2, approach_accel=0.3, feedforward=True)
    ctrl = ConsecutiveCompensator(p)
    t0, y, ym, ydd = 1.0, (0.05, -0.03), (0.01, 0.02), (0.2, 0.1)
    ctrl.bumpless_from((0.1, -0.05), t0, y, ym, ydd)
    ref = AxisCompensator(p)  # the x law alone, fed the path written out here
    o = y[0] - ym[0]
    duration = math.sqrt(10.0 / math.sqrt(3.0) * abs(o) / p.approach_accel)
    ref.bumpless_from(0.1, t0, 0.0, ydd[0])
    for k in range(60):  # 1.2 s: past the end of the 0.88 s path
        t = t0 + k * p.h
        tau = (t - t0) / duration
        e, a = o, ydd[0]
        if tau < 1.0:
            e -= o * (1.0 - 10.0 * tau**3 + 15.0 * tau**4 - 6.0 * tau**5)
            a += o * (-60.0 * tau + 180.0 * tau**2 - 120.0 * tau**3) / duration**2
        assert ctrl.step(t, y, ym, ydd)[0] == pytest.approx(ref.step(t, e, a), abs=1e-12)


def test_x_and_y_may_differ():
    ctrl = ConsecutiveCompensator(default_params(2), default_params(3, kappa=6.0))
    u = ctrl.step(0.0, (0.01, 0.01), (0.0, 0.0), (0.0, 0.0))
    assert u[0] == pytest.approx(2 * u[1])
    assert isinstance(ctrl, PlateController)


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"c": (-1.0,)}, r"c polynomial .* = λ - 1 has roots \[1\] not in the open left"),
        ({"rho": 3, "c": (1.0, -0.5), "d": (1.0, 1.0, 1.0)}, r"c polynomial .*roots.*not in"),
        ({"rho": 3, "c": (1.0, 2.0), "d": (1.0, -0.5, 1.0)},
         r"D\(λ\) = λ\^2 - 0.5λ \+ 1 has roots \[0.25\+0.9682j, 0.25-0.9682j\] not in the open"),
        ({"d": (1.0, -0.3)}, r"positive leading coefficient, got d\[1\] = -0.3"),
        ({"d": (1.0,)}, r"d must have 2 entries \(d_0 … d_1 for rho = 2\), got 1"),
        ({"rho": 3}, r"c must have 2 entries"),
        ({"c": (1.0, 2.0)}, r"c must have 1 entries \(c_1 for rho = 2\), got 2"),
        ({"sigma": 0.0}, r"sigma must be > 0 \(1/s\), got 0.0"),
        ({"sigma": -3.0}, r"sigma must be > 0"),
        ({"sigma": math.nan}, r"sigma must be finite, got nan"),
        ({"kappa": math.inf}, r"kappa must be finite, got inf"),
        ({"c": (math.nan,)}, r"c\[0\] must be finite"),
        ({"rho": 5}, r"rho must be 2, 3 or 4, got 5"),
        ({"discretization": "tustin"}, r"discretization must be one of"),
        ({"sigma": 150.0}, r"Euler observer \(10\) is unstable .* largest admissible hσ is 2 "
                           r"\(σ < 100 1/s at h = 0.02 s\)"),
        ({"wrong": 1}, r"unknown compensator parameter\(s\) \['wrong'\]"),
        ({"integral_rate": -0.5}, r"integral_rate must be ≥ 0, got -0.5"),
        ({"integral_rate": 50.0}, r"integral_rate = 50.0 1/s must be < 1/h = 50 1/s"),
    ],
)
def test_validation_rejects_with_reason(fields, message):
    with pytest.raises(ValueError, match=message):
        validate_compensator_params(**fields)


def test_roots_in_a_rejection_are_real_within_a_relative_tolerance():
    # What the rejection reason shows: an imaginary part below 1e-12·max(1, |r|) is
    # rounding (np.roots), one above it is a complex pair.
    assert _format_root(complex(-10.0, 5e-12)) == "-10"
    assert _format_root(complex(0.5, 1.5e-12)) == "0.5+1.5e-12j"


def test_validation_accepts_what_the_node_sends_and_normalises():
    p = validate_compensator_params(rho=3.0, c=[1, 2], d=np.array([1.0, 0.41, 0.004]),
                                    sigma=40, kappa=12, direction=-1.0)
    assert p.rho == 3 and isinstance(p.rho, int)
    assert p.c == (1.0, 2.0) and isinstance(p.d, tuple)
    assert p.direction == -1
    assert p.replace(sigma=35.0).sigma == 35.0
    with pytest.raises(ValueError, match="sigma must be > 0"):
        p.replace(sigma=-1.0)


_anything = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=3), st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(
    st.sampled_from(["rho", "sigma", "kappa", "c", "d", "h", "discretization", "direction",
                     "u_limit_rad", "lost_timeout_s", "feedforward", "b_hat",
                     "integral_rate"]),
    _anything, max_size=6))
def test_validation_only_ever_raises_value_error(fields):
    try:
        p = validate_compensator_params(**fields)
    except ValueError as exc:
        assert str(exc)
        return
    # Whatever was accepted is usable.
    ax = AxisCompensator(p)
    assert abs(ax.step(0.0, 0.01)) <= p.u_limit_rad


# --------------------------------------------------------------------------- integral action
# The integral term is an extension beyond the paper (docs/tuning.md §11).

TILT_2DEG = (math.radians(2.0), math.radians(-2.0))


def _settled_after(ts, errs, band):
    """First time after which |e| stays within band (None if never)."""
    norm = np.hypot(errs[:, 0], errs[:, 1])
    outside = np.nonzero(norm > band)[0]
    if outside.size == 0:
        return float(ts[0])
    return None if outside[-1] + 1 >= ts.size else float(ts[outside[-1] + 1])


def test_integral_action_removes_a_constant_plate_tilt():
    """2° level error on both axes, setpoint at the centre, servo lag and screen noise:
    the published law keeps a standing error of b̂κe = (5/7)g sin 2°; ω_I = 1/s brings
    the ball back within 1 mm inside 5 s and keeps it there."""
    errs = {}
    for rate in (0.0, 1.0):
        ctrl = ConsecutiveCompensator(default_params(2, integral_rate=rate))
        ts, errs[rate], ths = run(ctrl, 0.02, 12.0, tau=0.03, noise=0.0005,
                                  tilt_rad=TILT_2DEG)
        assert np.all(np.abs(ths) <= 0.35)
    late = ts >= 5.0
    standing = 5.0 / 7.0 * 9.81 * math.sin(TILT_2DEG[0]) / (NOMINAL_B_HAT * 12.0)
    assert np.abs(errs[0.0][late]).mean(axis=0) == pytest.approx([standing] * 2, rel=0.05)
    settled = _settled_after(ts, errs[1.0], 1e-3)
    assert settled is not None and settled <= 5.0, settled
    # q converges to the servo offset that cancels the tilt, |q| = (5/7)g sin 2°/b̂ =
    # b̂κ·standing/b̂; its sign follows the tilt's through direction = −1.
    assert ctrl.x.integral == pytest.approx(-standing * 12.0, rel=0.1)
    assert ctrl.y.integral == pytest.approx(standing * 12.0, rel=0.1)


def test_anti_windup_bounds_the_overshoot_after_a_2_s_saturation():
    """The ball is held 5 cm off the setpoint for 2 s (the command is clipped all that
    time), then released: conditional integration keeps q from winding up, so the
    overshoot stays well below what a wound-up integrator (q at the limit) causes."""
    ctrl = ConsecutiveCompensator(default_params(2, integral_rate=1.0))
    for k in range(100):
        ctrl.step(-2.0 + k * 0.02, (0.05, 0.05), (0.0, 0.0), (0.0, 0.0))
        assert ctrl.saturated == (True, True)
    assert ctrl.x.integral == 0.0  # every step would have driven deeper into the limit
    ts, errs, _ = run(ctrl, 0.02, 8.0, tau=0.03, x0=(0.05, 0.05))
    overshoot = -errs[:, 0].min()
    assert overshoot < 0.015, overshoot  # a wound-up q (0.35 rad) gives ≈ 31 mm
    settled = _settled_after(ts, errs, 1e-3)
    assert settled is not None and settled <= 6.0, settled


@pytest.mark.parametrize("rho", [2, 3])
def test_bumpless_switch_with_integral_puts_the_difference_into_q(rho):
    ctrl = ConsecutiveCompensator(default_params(rho, integral_rate=1.0))
    u_prev = (0.2, -0.1)  # e.g. what a PID that had learned a tilt was commanding
    t, y, ym = 0.0, (0.004, -0.002), (0.0, 0.0)
    ctrl.bumpless_from(u_prev, t, y, ym)
    assert ctrl.step(t, y, ym, (0.0, 0.0)) == pytest.approx(u_prev, abs=1e-12)
    # The offset sits in the integral, not in the derivative estimates: the next
    # sample (same ball) does not jump back towards −κ d_0 e.
    assert abs(ctrl.x.integral) > 0.1
    nxt = ctrl.step(t + 0.02, y, ym, (0.0, 0.0))
    assert nxt == pytest.approx(u_prev, abs=0.01)


def test_switching_the_integral_off_live_is_bumpless():
    ctrl = ConsecutiveCompensator(default_params(2, integral_rate=1.0))
    for k in range(200):  # learn a standing offset
        last = ctrl.step(k * 0.02, (0.01, -0.01), (0.0, 0.0), (0.0, 0.0))
    assert abs(ctrl.x.integral) > 0.05
    ctrl.set_params(default_params(2, integral_rate=0.0))
    u = ctrl.step(200 * 0.02, (0.01, -0.01), (0.0, 0.0), (0.0, 0.0))
    assert u == pytest.approx(last, abs=1e-3)
    assert ctrl.x.integral == 0.0


def test_lost_ball_drops_the_integral_and_levels_the_plate():
    p = default_params(2, integral_rate=1.0)
    ctrl = ConsecutiveCompensator(p)
    for k in range(100):
        ctrl.step(k * 0.02, (0.01, 0.01), (0.0, 0.0), (0.0, 0.0))
    assert ctrl.x.integral != 0.0
    t = 100 * 0.02 + p.lost_timeout_s + 0.01
    assert ctrl.step(t, None, (0.0, 0.0), (0.0, 0.0)) == (0.0, 0.0) and ctrl.lost
    e = (0.02, -0.01)
    u = ctrl.step(t + 1.0, e, (0.0, 0.0), (0.0, 0.0))
    assert u[0] == pytest.approx(p.kappa * p.d[0] * e[0])  # ξ_1 = e, q = 0


def test_integral_never_exceeds_the_servo_limit():
    # A constant error while the feed-forward holds the output well away from the
    # limit on the other side: conditional integration never triggers, so only the
    # clamp of q to ±u_limit keeps the integral term itself within what a servo can do.
    ax = AxisCompensator(default_params(2, integral_rate=1.0, feedforward=True))
    ydd_m = -0.6 * ax.params.b_hat  # u_ff = −0.6 rad
    for k in range(3000):
        theta = ax.step(k * 0.02, -0.01, ydd_m)
    assert not ax.saturated
    assert ax.integral == pytest.approx(-ax.params.u_limit_rad)
    assert theta == pytest.approx(-(0.12 + 0.35 - 0.6))  # direction·(P − q + u_ff)
