"""The compensator's adaptation of κ (Remark 2, docs/tuning.md §16): off it is the
paper's law bit for bit; on, κ̂ follows its update, stays in its range, does not grow
while the servo is clipped or inside the dead zone, leaks back to κ, and switching it
on or off live is bumpless."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from ballplate_control.compensator import AxisCompensator, default_params

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_robustness  # the bench's own reading of config/

H = 0.02


def shipped_like(**changes):
    """A ρ = 4 set with the feed-forward and the integral, as the shipped one."""
    return default_params(4, feedforward=True, integral_rate=1.4, **changes)


def errors(seed: int, n: int, scale: float = 0.01) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * H
    return scale * np.sin(1.3 * t) + rng.normal(0.0, 0.001, n)


def run(params, es, ydd=0.0):
    ax = AxisCompensator(params)
    out, gains = [], []
    for k, e in enumerate(es):
        out.append(ax.step(k * H, float(e), ydd))
        gains.append(ax.kappa_hat)
    return np.array(out), np.array(gains), ax


def z_of(ax: AxisCompensator, e: float) -> float:
    """D(p)ê at this sample, from the law at the nominal κ: (12) is u = −κ z."""
    return ax.law(e) / -ax.params.kappa


def test_off_is_the_papers_law_bit_for_bit_whatever_the_adaptation_fields_say():
    es = errors(1, 500)
    plain, _, _ = run(shipped_like(), es, 0.3)
    other, gains, _ = run(shipped_like(adapt_rate=1e6, adapt_dead_zone_m=0.0,
                                       adapt_leakage=3.0, adapt_kappa_range=(0.1, 9.0)), es, 0.3)
    assert plain.tobytes() == other.tobytes()
    assert set(gains) == {shipped_like().kappa}
    # On with nothing to adapt (no growth, no leakage) it is the same bits as well.
    idle, gains, _ = run(shipped_like(adaptation="kappa", adapt_rate=0.0, adapt_leakage=0.0),
                         es, 0.3)
    assert plain.tobytes() == idle.tobytes() and set(gains) == {shipped_like().kappa}


def test_one_sample_of_growth_and_leakage_is_the_documented_update():
    p = shipped_like(adaptation="kappa", adapt_rate=2e4, adapt_dead_zone_m=0.002,
                     adapt_leakage=0.5, u_limit_rad=1.5)
    ax = AxisCompensator(p)
    es = errors(8, 120, scale=0.02)
    grew = 0
    for k, e in enumerate(es):
        before, z = ax.kappa_hat, z_of(ax, float(e))
        ax.step(k * H, float(e))
        if k == 0:
            continue  # the acquisition sets ξ first
        assert not ax.saturated, k
        dz = math.copysign(max(abs(z) - p.adapt_dead_zone_m, 0.0), z)
        want = before + H * (p.adapt_rate * p.kappa * dz * dz - p.adapt_leakage
                             * (before - p.kappa))
        lo, hi = p.adapt_kappa_range
        want = min(max(want, lo * p.kappa), hi * p.kappa)
        assert ax.kappa_hat == pytest.approx(want, rel=1e-12), k
        grew += dz != 0.0
    assert 10 < grew < len(es) - 10  # both sides of the dead zone were met


def test_the_output_is_the_fixed_law_scaled_by_the_adapted_gain():
    """No integral and no feed-forward: θ = direction·(−κ̂ z), so θ/θ_fixed = κ̂/κ."""
    p = default_params(4, adaptation="kappa", adapt_rate=5e4, adapt_dead_zone_m=0.0,
                       u_limit_rad=1.5)
    fixed = AxisCompensator(p.replace(adaptation="none"))
    ax = AxisCompensator(p)
    for k, e in enumerate(errors(2, 200)):
        gain = ax.kappa_hat / p.kappa
        u, u_fixed = ax.step(k * H, float(e)), fixed.step(k * H, float(e))
        assert u == pytest.approx(gain * u_fixed, rel=1e-9, abs=1e-15)
    assert ax.kappa_hat > 1.05 * p.kappa


def test_kappa_stays_in_its_range_and_a_large_error_drives_it_to_the_top():
    p = shipped_like(adaptation="kappa", adapt_rate=1e6, adapt_dead_zone_m=0.0,
                     adapt_kappa_range=(0.6, 1.7), u_limit_rad=1.5)
    _, gains, _ = run(p, errors(3, 400, scale=0.05))
    assert gains.max() == 1.7 * p.kappa
    assert gains.min() >= 0.6 * p.kappa


def test_inside_the_dead_zone_kappa_only_leaks_back():
    p = shipped_like(adaptation="kappa", adapt_rate=1e6, adapt_dead_zone_m=0.002,
                     adapt_leakage=1.0, u_limit_rad=1.5)
    ax = AxisCompensator(p)
    for k in range(30):  # grow it first
        ax.step(k * H, 0.01)
        assert not ax.saturated
    grown = ax.kappa_hat
    assert grown > 1.2 * p.kappa
    ax2 = AxisCompensator(p)  # an error whose z stays inside ±z_0 never grows κ̂
    for k in range(300):
        ax2.step(k * H, 1e-5 * math.sin(k))
        assert abs(z_of(ax2, 1e-5)) < p.adapt_dead_zone_m
    assert ax2.kappa_hat == p.kappa
    # Leakage alone: κ̂ − κ shrinks by (1 − h σ_l) a sample with z inside the zone.
    gap = grown - p.kappa
    for k in range(30, 80):
        ax.step(k * H, 0.0)
    assert 0.0 < ax.kappa_hat - p.kappa < gap * 0.99**40


def test_kappa_does_not_grow_while_the_servo_is_clipped():
    p = shipped_like(adaptation="kappa", adapt_rate=1e6, adapt_dead_zone_m=0.0,
                     adapt_leakage=0.0, u_limit_rad=0.01)
    ax = AxisCompensator(p)
    for k in range(50):
        ax.step(k * H, 0.08)
        assert ax.saturated
    assert ax.kappa_hat == p.kappa


def test_switching_it_on_and_off_live_is_bumpless():
    p = shipped_like(adaptation="kappa", adapt_rate=2e5, adapt_dead_zone_m=0.0,
                     u_limit_rad=1.5)
    off = p.replace(adaptation="none")
    es = errors(4, 300)
    ax, ref = AxisCompensator(off), AxisCompensator(off)
    for k in range(100):
        ax.step(k * H, float(es[k]))
        ref.step(k * H, float(es[k]))
    ax.set_params(p)  # on: κ̂ starts at κ, the same output as the fixed law
    assert ax.step(100 * H, float(es[100])) == ref.step(100 * H, float(es[100]))
    for k in range(101, 200):
        last = ax.step(k * H, float(es[k]))
    assert abs(ax.kappa_hat / p.kappa - 1.0) > 0.05
    ax.set_params(off)  # off with κ̂ ≠ κ: the next sample continues from the last command
    assert ax.step(200 * H, float(es[199])) == pytest.approx(last, abs=1e-12)
    assert ax.kappa_hat == p.kappa


def test_a_new_set_keeps_the_adapted_ratio_and_reset_starts_at_kappa():
    p = shipped_like(adaptation="kappa", adapt_rate=2e5, adapt_dead_zone_m=0.0)
    _, _, ax = run(p, errors(5, 150))
    ratio = ax.kappa_hat / p.kappa
    assert ratio > 1.05
    q = p.replace(kappa=2 * p.kappa)
    ax.set_params(q)
    ax.step(150 * H, 0.0)  # the set applies at this step; this step's update is a leak
    assert ax.kappa_hat == pytest.approx(ratio * q.kappa * (1 - H * q.adapt_leakage)
                                         + H * q.adapt_leakage * q.kappa, rel=1e-9)
    ax.reset()
    assert ax.kappa_hat == q.kappa


@pytest.mark.parametrize("changes, match", [
    ({"adaptation": "mrac"}, "adaptation must be one of"),
    ({"adapt_kappa_range": (1.1, 2.0)}, "r_min ≤ 1 ≤ r_max"),
    ({"adapt_kappa_range": (0.5, 0.9)}, "r_min ≤ 1 ≤ r_max"),
    ({"adapt_kappa_range": (0.0, 2.0)}, "r_min ≤ 1 ≤ r_max"),
    ({"adapt_kappa_range": (0.5,)}, "adapt_kappa_range must have 2"),
    ({"adapt_rate": -1.0}, "adapt_rate"),
    ({"adapt_dead_zone_m": -1e-3}, "adapt_dead_zone_m"),
    ({"adapt_leakage": 50.0}, "adapt_leakage"),
    ({"adapt_leakage": math.nan}, "adapt_leakage"),
    ({"kappa": 1e300, "adapt_kappa_range": (0.5, 1e10)}, "non-finite"),
])
def test_bad_adaptation_settings_are_refused_even_with_it_off(changes, match):
    with pytest.raises(ValueError, match=match):
        default_params(4, **changes)


def test_measurement_noise_alone_moves_the_default_adaptation_little():
    """Ten minutes of 2 mm white noise on e (a ball held still under a noisy screen):
    the shipped set with the default adaptation settings keeps κ̂ within 10 % of κ."""
    shipped, _ = bench_robustness.configured_pair("consecutive")
    p = shipped.replace(adaptation="kappa")
    ax = AxisCompensator(p)
    rng = np.random.default_rng(7)
    top = p.kappa
    for k, e in enumerate(rng.normal(0.0, 0.002, 30_000)):
        ax.step(k * H, float(e))
        top = max(top, ax.kappa_hat)
    assert top < 1.10 * p.kappa, top / p.kappa


def test_a_live_switch_to_an_adapted_compensator_continues_from_the_last_command():
    """bumpless_from (the node's switch of algorithm) solves for ξ with κ̂, not κ."""
    p = shipped_like(adaptation="kappa", adapt_rate=2e5, adapt_dead_zone_m=0.0,
                     u_limit_rad=1.5)
    _, _, ax = run(p, errors(6, 150))
    assert ax.kappa_hat / p.kappa > 1.05
    ax.bumpless_from(0.05, 150 * H, 0.004, 0.0)
    assert ax.step(150 * H, 0.004) == pytest.approx(0.05, abs=1e-12)
