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
