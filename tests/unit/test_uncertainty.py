"""The uncertainty set Ξ: seeded, per-plant independent, within the documented ranges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ballplate_sim.plant import PlantParams
from ballplate_sim.touchscreen import TouchScreenParams
from ballplate_sim.uncertainty import XI_RANGES, sample_xi


def test_a_plant_depends_on_its_seed_and_index_only():
    few, many = sample_xi(3, 5), sample_xi(3, 40)
    assert few == many[:5]  # rows are independent of N
    assert sample_xi(3, 5, start=20) == many[20:25]
    assert sample_xi(3, 40) == many  # and reproducible
    other = sample_xi(4, 40)
    assert {v.plant for v in other}.isdisjoint({v.plant for v in many})


def test_draws_cover_the_documented_ranges_and_stay_inside():
    base, screen = PlantParams(), TouchScreenParams()
    xi = sample_xi(11, 400)

    def span(values):
        return min(values), max(values)

    mass = span([v.plant.ball_mass_kg / base.ball_mass_kg for v in xi])
    link = span([v.plant.linkage_gain / base.linkage_gain for v in xi])
    bw = span([v.plant.servo_bandwidth_rad_s / base.servo_bandwidth_rad_s for v in xi])
    slew = span([base.servo_speed_s_per_60deg / v.plant.servo_speed_s_per_60deg for v in xi])
    tilt = span([math.degrees(a) for v in xi for a in v.level_error_rad])
    noise = span([v.screen.noise_std_m * 1e3 for v in xi])
    quant = span([1e3 / min(v.screen.counts_per_m) for v in xi])
    for (lo, hi), key in ((mass, "ball_mass"), (link, "linkage_gain"), (bw, "servo_bandwidth"),
                          (slew, "servo_speed"), (tilt, "level_error_deg"), (noise, "noise_mm")):
        r_lo, r_hi = XI_RANGES[key]
        assert r_lo - 1e-9 <= lo and hi <= r_hi + 1e-9, key
        # 400 draws reach within 10 % of the range at each end (log-uniform included)
        assert lo < r_lo + 0.1 * (r_hi - r_lo) and hi > r_hi - 0.1 * (r_hi - r_lo), key
    assert quant[1] <= 1.0 + 1e-9 and quant[0] == pytest.approx(1e3 / min(screen.counts_per_m),
                                                               abs=0.05)
    assert {v.plant.ball for v in xi} == {"solid", "hollow"}
    assert {v.extra_delay_samples for v in xi} == {0, 1, 2}
    assert max(v.dropout_rate for v in xi) <= 0.05
    assert max(v.rolling_resistance for v in xi) <= 0.004
    start = np.array([v.initial_position_m for v in xi])
    half = np.array(base.plate_half_size_m)
    assert np.all(np.abs(start) <= 0.7 * half + 1e-12)
    assert np.all(np.abs(start).max(axis=0) > 0.6 * half)  # really anywhere, not the centre


def test_the_draws_follow_their_distributions_not_only_their_ranges():
    base, screen = PlantParams(), TouchScreenParams()
    xi = sample_xi(12, 600)
    # ½ hollow; log-uniform factors have their median at 1 (a uniform draw over
    # 0.5 … 2 would put it at 1.25); the uniform ones at the middle of their range.
    assert 0.42 < np.mean([v.plant.ball == "hollow" for v in xi]) < 0.58
    for factor in ([v.plant.ball_mass_kg / base.ball_mass_kg for v in xi],
                   [v.plant.servo_bandwidth_rad_s / base.servo_bandwidth_rad_s for v in xi]):
        assert 0.88 < np.median(factor) < 1.13
    assert np.median([v.plant.linkage_gain / base.linkage_gain for v in xi]) \
        == pytest.approx(1.0, abs=0.05)
    assert np.median([v.screen.noise_std_m for v in xi]) == pytest.approx(1.25e-3, abs=1e-4)
    delays = np.bincount([v.extra_delay_samples for v in xi], minlength=3)
    assert delays.min() > 150  # 0, 1 and 2 samples about a third each
    assert min(v.dropout_rate for v in xi) < 0.0005 and min(
        v.rolling_resistance for v in xi) < 0.00004  # the ranges start at 0
    # A coarser screen keeps its aspect: both axes lose counts alike.
    ratios = [np.divide(v.screen.counts_per_m, screen.counts_per_m) for v in xi]
    assert all(r[0] == pytest.approx(r[1]) and r[0] <= 1.0 + 1e-12 for r in ratios)
    # The start is a fraction of each axis' own half size (the plate is not square).
    start = np.array([v.initial_position_m for v in xi])
    assert np.abs(start[:, 0]).max() > 0.7 * base.plate_half_size_m[1]


def test_each_plant_has_its_own_noise_and_dropout_streams():
    xi = sample_xi(13, 50)
    seeds = [(v.screen_seed, v.dropout_seed) for v in xi]
    assert len(set(seeds)) == 50 and all(s != d for s, d in seeds)
    assert all(0 <= s < 2**31 - 1 and 0 <= d < 2**31 - 1 for s, d in seeds)
    assert [v.index for v in xi] == list(range(50))


def test_a_plants_description_is_its_drawn_factors():
    base = PlantParams()
    v = sample_xi(14, 1)[0]
    text = v.describe()
    assert f"mass × {round(v.plant.ball_mass_kg / base.ball_mass_kg, 3)}" in text
    assert f"extra delay (samples) {v.extra_delay_samples}" in text
    assert f"ball {v.plant.ball}" in text
    x_deg, y_deg = (math.degrees(a) for a in v.level_error_rad)
    assert f"level error x, y (°) {x_deg:+.2f}, {y_deg:+.2f}" in text
    sx, sy = (round(p * 1e3) for p in v.initial_position_m)
    assert f"start (mm) {sx:+d}, {sy:+d}" in text


def test_the_nominal_variant_is_the_rig_as_designed():
    from ballplate_sim.uncertainty import nominal_variant

    v = nominal_variant(seed=5, initial_position_m=(0.01, -0.02), noise_std_m=0.0007)
    assert v.plant == PlantParams() and v.screen == TouchScreenParams(noise_std_m=0.0007)
    assert (v.level_error_rad, v.extra_delay_samples, v.dropout_rate, v.rolling_resistance) \
        == ((0.0, 0.0), 0, 0.0, 0.0)
    assert (v.screen_seed, v.dropout_seed, v.initial_position_m) == (5, 5, (0.01, -0.02))
    assert nominal_variant().screen == TouchScreenParams()


def test_a_sample_refuses_a_negative_size_or_start_and_may_be_empty():
    assert sample_xi(1, 0) == []
    for n, start in ((-1, 0), (2, -1)):
        with pytest.raises(ValueError, match="must be ≥ 0"):
            sample_xi(1, n, start=start)
