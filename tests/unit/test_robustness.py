"""The robustness loop over Ξ and the bench table built on it (reduced sizes)."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ballplate_control.baselines import PIDParams
from ballplate_control.compensator import default_params
from ballplate_control.trajectories import ReferenceConfig
from ballplate_sim.uncertainty import nominal_variant, sample_xi
from ballplate_studies.robustness import DELTA_M, ControllerSet, run_batch, run_sets, summarise

ROOT = Path(__file__).resolve().parents[2]
GOOD = default_params(2, feedforward=True, integral_rate=1.0)
GOOD_SET = ControllerSet("good", "consecutive", GOOD, GOOD)


def test_a_working_set_is_stable_on_the_nominal_rig_and_a_sign_error_is_not():
    nominal = [nominal_variant(seed=3, initial_position_m=(0.03, -0.02))]
    good = summarise(run_batch(GOOD_SET, nominal, 8.0))
    assert good["stable_share"] == 1.0 and good["rms_worst_mm"] < 2.0
    wrong = GOOD.replace(direction=1)  # pushes the ball away: it must fall off
    bad = run_batch(ControllerSet("bad", "consecutive", wrong, wrong), nominal, 8.0)
    assert not bad.stable[0] and not bad.on_plate[0] and math.isinf(bad.rms_mm[0])


def test_a_ball_held_on_the_plate_far_from_its_reference_is_not_stable():
    # A 3° level error with no integral action: the ball rests ~23 mm off its setpoint.
    # It never falls, but a loop that far from its reference has not done its job.
    tilted = [replace(nominal_variant(seed=2), level_error_rad=(math.radians(3.0), 0.0))]
    p0 = GOOD.replace(integral_rate=0.0)
    res = run_batch(ControllerSet("p", "consecutive", p0, p0), tilted, 6.0,
                    reference=ReferenceConfig(trajectory="setpoint"))
    assert res.on_plate[0] and res.max_mm[0] > 1e3 * DELTA_M
    assert not res.stable[0] and summarise(res)["stable_share"] == 0.0


def test_rows_of_the_loop_do_not_depend_on_the_batch_size():
    xi = sample_xi(5, 4)
    small, large = run_batch(GOOD_SET, xi[:2], 6.0), run_batch(GOOD_SET, xi, 6.0)
    np.testing.assert_array_equal(small.rms_mm, large.rms_mm[:2])
    np.testing.assert_array_equal(small.jitter_mrad, large.jitter_mrad[:2])


def test_extra_delay_and_dropouts_reach_the_loop():
    base = nominal_variant(seed=3)
    variants = [base, replace(base, extra_delay_samples=2), replace(base, dropout_rate=0.05)]
    res = run_batch(GOOD_SET, variants, 8.0)
    # Two samples of delay cost phase: the circle error grows; dropouts hold commands
    # (same plant, same noise stream: any difference comes from the loop).
    assert res.rms_mm[1] > res.rms_mm[0]
    assert res.jitter_mrad[2] != res.jitter_mrad[0]


def test_the_integral_set_removes_a_2_degree_tilt_on_the_full_rig():
    tilt = math.radians(2.0)
    rig = [replace(nominal_variant(seed=2, noise_std_m=0.0005), level_error_rad=(tilt, -tilt))]
    setpoint = ReferenceConfig(trajectory="setpoint")
    with_i = run_batch(GOOD_SET, rig, 8.0, reference=setpoint, trace=True)
    assert with_i.settled_after(0.001)[0] <= 5.0
    p0 = GOOD.replace(integral_rate=0.0)
    without = run_batch(ControllerSet("p", "consecutive", p0, p0), rig, 8.0,
                        reference=setpoint, trace=True)
    assert math.isinf(without.settled_after(0.001)[0])


def test_bench_writes_the_table_and_one_entry_per_figure(tmp_path, capsys):
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import bench_robustness
    finally:
        sys.path.pop(0)
    assert bench_robustness.main(["--plants", "3", "--duration", "6",
                                  "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    start = lines.index(next(line for line in lines if line.startswith("| gain set |")))
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append(line.split("|")[1:-1])
    assert [r[0].strip() for r in rows] == [c.name for c in bench_robustness.controller_sets()]
    for cells in rows:
        assert len(cells) == 7 and cells[1].strip().endswith("%")
    data = json.loads((tmp_path / "results.json").read_text())
    for key in ("nominal_circle_rms_mm", "nominal_jitter_mrad", "tilt_2deg_setpoint_settle_s",
                "xi_stable_share_consecutive", "xi_worst_rms_consecutive_over_pid"):
        assert set(data[key]) == {"value", "unit", "goal", "met"}, key
        assert isinstance(data[key]["met"], bool)
    assert data["tilt_2deg_setpoint_settle_s"]["met"] is True
    assert len(list(tmp_path.glob("robustness_*.png"))) == len(rows)


@pytest.mark.parametrize("duration", [5.0, 2.0])
def test_a_run_must_outlast_the_transient(duration):
    with pytest.raises(ValueError, match="must exceed the transient"):
        run_batch(GOOD_SET, [nominal_variant()], duration)


def _result(rms, max_mm=None, stable=None, jitter=None, sat=None, trace=None, wall_s=2.0):
    from ballplate_studies.robustness import BatchResult

    rms = np.asarray(rms, dtype=float)
    on = np.isfinite(rms)
    return BatchResult(
        name="x", variants=tuple(sample_xi(1, rms.size)),
        stable=on if stable is None else np.asarray(stable),
        rms_mm=rms, max_mm=rms * 2 if max_mm is None else np.asarray(max_mm, dtype=float),
        jitter_mrad=np.arange(rms.size, dtype=float) if jitter is None else np.asarray(jitter),
        saturation_share=np.zeros(rms.size) if sat is None else np.asarray(sat),
        on_plate=on, plant_seconds=40.0, wall_s=wall_s, error_trace=trace)


def test_the_table_row_of_a_batch_takes_upper_quantiles_and_counts_lost_balls_as_worst():
    res = _result([1.0, 2.0, 3.0, 4.0, np.inf], stable=[True, True, True, False, False],
                  jitter=[5.0, 1.0, 2.0, 4.0, 3.0], sat=[0.0, 0.5, 0.0, 0.0, 1.0])
    row = summarise(res)
    assert row["plants"] == 5.0 and row["stable_share"] == pytest.approx(0.6)
    # method="higher": a quantile is a plant's own figure, the worse of two at a tie.
    assert row["rms_median_mm"] == 3.0 and row["rms_p90_mm"] == math.inf
    assert row["rms_worst_mm"] == math.inf and row["max_worst_mm"] == math.inf
    assert row["jitter_median_mrad"] == 3.0 and row["saturation_share"] == pytest.approx(0.3)
    assert row["plant_s_per_wall_s"] == 20.0
    assert summarise(_result([1.0], wall_s=0.0))["plant_s_per_wall_s"] == 0.0
    assert summarise(_result([1.0, 2.0, 3.0, 4.0]))["rms_median_mm"] == 3.0


def test_the_worst_plants_come_lost_balls_first_then_by_rms():
    from ballplate_studies.robustness import worst

    res = _result([2.0, np.inf, 7.0, 1.0, 5.0])
    picked = worst(res, count=3)
    assert [v.index for v, _, _ in picked] == [1, 2, 4]
    assert [(rms, mx) for _, rms, mx in picked] == [(math.inf, math.inf), (7.0, 14.0),
                                                     (5.0, 10.0)]
    assert len(worst(res)) == 5
    # Plants that tie keep their order in the sample, however many there are, so a
    # report names the same plants on every run.
    ties = _result([5.0, 2.0] * 60)
    assert [v.index for v, _, _ in worst(ties, count=60)] == list(range(0, 120, 2))


def test_settling_is_the_sample_after_the_last_one_outside_the_band():
    trace = np.array([[5, 5, 0, 0, 0], [0, 0, 0, 0, 0], [0, 5, 0, 0, 5], [5, 0, 5, 0, 0]])
    res = _result([1.0] * 4, trace=trace * 1e-3)
    np.testing.assert_array_equal(res.settled_after(1e-3), [0.04, 0.0, math.inf, 0.06])
    np.testing.assert_array_equal(res.settled_after(5e-3), [0.0] * 4)  # on the band is in
    with pytest.raises(ValueError, match="trace=True"):
        _result([1.0]).settled_after(1e-3)


def test_a_batch_needs_plants_and_reports_what_it_ran():
    with pytest.raises(ValueError, match="no plants"):
        run_batch(GOOD_SET, [], 6.0)
    xi = sample_xi(6, 2)
    res = run_batch(GOOD_SET, xi, 6.0, trace=True)
    assert res.plant_seconds == pytest.approx(2 * 6.0) and res.wall_s > 0
    assert res.error_trace.shape == (2, 301) and res.h == 0.02 and res.variants == tuple(xi)
    assert res.name == "good"


def test_each_sample_of_extra_delay_costs_more_tracking_error():
    # 0.2 mm of screen noise: at the default 0.5 mm, one sample of delay moves the RMS
    # by less than the noise realisation does.
    base = nominal_variant(seed=3, noise_std_m=0.0002)
    res = run_batch(GOOD_SET, [replace(base, extra_delay_samples=d) for d in (0, 1, 2)], 8.0)
    assert res.rms_mm[0] < res.rms_mm[1] < res.rms_mm[2]


def test_a_ball_that_falls_has_an_infinite_error_from_then_on():
    wrong = GOOD.replace(direction=1)
    res = run_batch(ControllerSet("bad", "consecutive", wrong, wrong),
                    [nominal_variant(seed=3, initial_position_m=(0.03, -0.02))], 8.0,
                    trace=True)
    fell = np.flatnonzero(np.isinf(res.error_trace[0]))
    assert fell.size and np.all(np.isinf(res.error_trace[0, fell[0]:]))
    assert np.all(np.isfinite(res.error_trace[0, :fell[0]]))
    assert math.isinf(res.max_mm[0]) and math.isinf(res.rms_mm[0])


def test_sets_run_together_give_what_each_gives_alone():
    # One batch of 2 × 4 rows: each set's figures are its own run's, bit for bit,
    # and the sets differ (a set driving the other's rows would fail this).
    xi = sample_xi(5, 4)
    pid = ControllerSet("pid", "pid", PIDParams(feedforward=True), PIDParams(feedforward=True))
    together = run_sets([GOOD_SET, pid], xi, 6.0)
    for res, cset in zip(together, (GOOD_SET, pid), strict=True):
        alone = run_batch(cset, xi, 6.0)
        assert res.name == cset.name
        for field in ("rms_mm", "max_mm", "jitter_mrad", "saturation_share", "stable"):
            assert getattr(res, field).tobytes() == getattr(alone, field).tobytes(), field
    assert together[0].rms_mm.tobytes() != together[1].rms_mm.tobytes()
    with pytest.raises(ValueError, match="no gain sets"):
        run_sets([], xi, 6.0)


def test_the_adapted_gains_range_is_reported_per_plant():
    """κ̂/κ's least and largest value over the run, per plant: 1 for a law that does not
    adapt (the PID beside it too), within the adaptation's range otherwise, and the
    same whether the set runs alone or beside others."""
    plants = sample_xi(11, 4)
    adaptive = GOOD.replace(adaptation="kappa", adapt_rate=5e4, adapt_dead_zone_m=0.001,
                            adapt_kappa_range=(0.7, 1.8))
    pid = PIDParams(kp=8.0, ki=2.0, kd=2.5)
    res_fixed, res_adapt, res_pid = run_sets(
        [GOOD_SET, ControllerSet("adapting", "consecutive", adaptive, adaptive),
         ControllerSet("pid", "pid", pid, pid)], plants, 8.0)
    assert np.array_equal(res_fixed.kappa_ratio_range, np.ones((4, 2)))
    assert np.array_equal(res_pid.kappa_ratio_range, np.ones((4, 2)))
    lo, hi = res_adapt.kappa_ratio_range.T
    assert np.all(lo >= 0.7) and np.all(hi <= 1.8) and np.all(hi > 1.0)
    alone = run_batch(ControllerSet("adapting", "consecutive", adaptive, adaptive), plants, 8.0)
    assert np.array_equal(alone.kappa_ratio_range, res_adapt.kappa_ratio_range)
