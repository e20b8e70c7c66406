"""The rig identification (ballplate_studies.identify): a simulated experiment on
rigs of Ξ, fitted with the project's own plant, gives back the rig it ran on."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import yaml

from ballplate_common.params import values_from_file
from ballplate_control.compensator import default_params
from ballplate_sim import plant_node
from ballplate_sim.plant import PlantParams, nominal_linear_gain
from ballplate_sim.touchscreen import TouchScreenParams
from ballplate_sim.uncertainty import nominal_variant, sample_xi
from ballplate_studies import identify
from ballplate_studies.metrics import RunSeries
from ballplate_studies.robustness import ControllerSet, record_run, run_batch

# One worker runs this module (make test: --dist loadgroup), so the fitted rig of the
# module's fixture is simulated and fitted once, not once per worker.
pytestmark = pytest.mark.xdist_group("identify")

H = 0.02
HOLD = default_params(2, feedforward=True, integral_rate=1.0)
HOLD_SET = ControllerSet("hold", "consecutive", HOLD, HOLD)
POINTS = identify.experiment_reference(H)


def experiment(variant, duration_s: float = 30.0, seed: int = 3) -> RunSeries:
    return identify.simulate_experiment(HOLD_SET, variant, duration_s, seed=seed, h=H)


def stated(variant) -> PlantParams:
    """What a lab states of its rig: its ball, weighed."""
    return PlantParams(ball=variant.plant.ball, ball_mass_kg=variant.plant.ball_mass_kg)


def b_of(variant) -> float:
    return nominal_linear_gain(variant.plant)


@pytest.fixture(scope="module")
def fitted():
    """A rig of Ξ and its fit: plant 1 of seed 4242, a hollow ball, 4 % dropouts (the
    bench, bench/bench_identify.py, runs many more)."""
    # The experiment starts with the ball held at the first point, as the tool does.
    rigs = [replace(v, initial_position_m=POINTS.waypoints[:2])
            for v in sample_xi(4242, 1, start=1)]
    out = []
    for v in rigs:
        series = experiment(v)
        # The experiment kept the ball on the plate (else nothing here means much).
        assert np.all(np.abs(series.y_true) < np.array(v.plant.plate_half_size_m))
        out.append((v, series, identify.fit_rig(series, stated(v))))
    return out


def test_the_fit_gives_back_b_the_level_error_and_the_screen_of_rigs_of_xi(fitted):
    for v, _series, fit in fitted:
        for axis in fit.axes:
            # Within 8 %, and within twice its 95 % half-interval (≈ 4 σ; the
            # interval's own coverage is the bench's, bench/bench_identify.py, over
            # many rigs and noise draws, and so is the goal's 5 %).
            b = axis.b_m_s2_per_rad
            assert abs(b.value - b_of(v)) < min(2 * b.half_width, 0.08 * b_of(v)), \
                (v.describe(), b)
            level = axis.estimates["level_error_rad"]
            assert abs(level.value - v.level_error_rad[axis.axis]) < math.radians(0.2)
            crr = axis.estimates["rolling_resistance"]
            assert abs(crr.value - v.rolling_resistance) < 0.001, (v.describe(), crr)
        for axis in (0, 1):
            assert abs(fit.noise_std_m[axis] / v.screen.noise_std_m - 1) < 0.2
            assert fit.quantisation_m[axis] == pytest.approx(1 / v.screen.counts_per_m[axis],
                                                             rel=1e-9)
        assert abs(fit.dropout_rate - v.dropout_rate) < 0.01 + 0.3 * v.dropout_rate


def test_the_dead_time_plus_servo_lag_comes_within_15_ms_of_the_rigs_own(fitted):
    """The lag is what the data pin down when dead time and servo lag trade off; on
    this rig it comes within 15 ms, three quarters of a sample (the bench reports its
    spread and how often its interval holds the truth, over many rigs)."""
    for v, _series, fit in fitted:
        p = v.plant
        truth = (v.extra_delay_samples * H
                 + 2 * p.servo_effective_damping_ratio / p.servo_bandwidth_rad_s)
        for axis in fit.axes:
            assert abs(axis.lag_s.value - truth) < 0.015, (v.describe(), axis.lag_s, truth)
            assert math.isfinite(axis.lag_s.half_width)


def test_a_run_that_does_not_excite_the_servos_says_so_and_keeps_the_base_values():
    """Constant commands: nothing in the readings depends on the servo's dynamics or
    the dead time, and the fit must not pretend otherwise."""
    v = nominal_variant(seed=5, initial_position_m=(0.0, 0.0))
    n = 300
    t = np.arange(n) * H
    ball = 0.01 + 0.02 * t  # rolling at 20 mm/s on a level plate, servos still
    y = np.column_stack([ball, -ball]) + np.random.default_rng(1).normal(0, 5e-4, (n, 2))
    series = RunSeries(t, y, t, np.zeros((n, 2)), t, np.zeros((n, 2)), H, t[-1], 0.35)
    fit = identify.fit_rig(series, ball="solid", segment_s=1.0)  # 6 s: 1 s segments
    for axis in fit.axes:
        for name in ("servo_bandwidth", "servo_speed", "dead_time_samples"):
            assert axis.estimates[name].poorly_determined, (name, axis.estimates[name])
    assert any("servo_bandwidth of axis x" in note for note in fit.notes)
    plant = identify.rig_parameters(fit, v.plant)["plant"]
    assert plant["servo_bandwidth_rad_s"] == pytest.approx(v.plant.servo_bandwidth_rad_s)
    assert plant["servo_speed_s_per_60deg"] == pytest.approx(v.plant.servo_speed_s_per_60deg)


def test_the_rig_file_is_what_the_plant_node_and_the_controller_accept(fitted, tmp_path):
    v, _series, fit = fitted[0]
    path = tmp_path / "rig.yaml"
    path.write_text(identify.rig_file_text(fit, "a test", stated(v)))
    plant = values_from_file(plant_node.SPECS, [path], "plant")  # checks every value
    params = PlantParams(**{k: plant[k] for k in ("ball", "ball_mass_kg", "servo_arm_m",
                                                  "servo_bandwidth_rad_s",
                                                  "servo_speed_s_per_60deg")})
    assert params.ball == v.plant.ball
    # The file's linkage gives the fitted b for the stated ball.
    assert abs(nominal_linear_gain(params) / b_of(v) - 1) < 0.05
    for axis in (0, 1):
        assert abs(plant["level_error_rad"][axis] - v.level_error_rad[axis]) < math.radians(0.2)
    data = yaml.safe_load(path.read_text())
    b_hat = data["/**/controller"]["ros__parameters"]["b_hat"]
    assert abs(b_hat / b_of(v) - 1) < 0.05
    record = data["/**/identification"]["ros__parameters"]
    assert record["dead_time_samples"] == identify.dead_time_samples(fit)


def test_a_wrong_ball_type_shows_as_a_different_linkage_gain_not_a_different_b():
    """b = k g G is what the data fix: the stated ball moves G, not b (within 2 %: the
    ball's inertia also loads the servos a little). A short run of the nominal rig."""
    v = replace(nominal_variant(seed=2), initial_position_m=POINTS.waypoints[:2])
    series = experiment(v, duration_s=10.0)
    right = identify.fit_axis(series, 1, stated(v), segment_s=1.0)
    wrong = identify.fit_axis(series, 1, stated(v), ball="hollow", segment_s=1.0)
    assert wrong.b_m_s2_per_rad.value == pytest.approx(right.b_m_s2_per_rad.value, rel=0.02)
    ratio = wrong.estimates["linkage_gain"].value / right.estimates["linkage_gain"].value
    assert ratio == pytest.approx((5 / 7) / (3 / 5), rel=0.02)


def test_prbs_is_two_levels_held_at_most_its_hold_and_the_axes_differ():
    e = identify.prbs(7, 20.0, H, 0.05, max_hold_samples=4)
    assert e.shape == (1001, 2)
    assert set(np.unique(e)) == {-0.05, 0.05}
    for axis in (0, 1):
        switches = np.flatnonzero(np.diff(e[:, axis]))
        runs = np.diff(np.concatenate([[-1], switches, [e.shape[0] - 1]]))
        assert runs.max() <= 4 and runs.min() >= 1
    assert np.mean(e[:, 0] == e[:, 1]) < 0.7
    assert np.array_equal(e, identify.prbs(7, 20.0, H, 0.05, max_hold_samples=4))
    with pytest.raises(ValueError):
        identify.prbs(7, 20.0, H, -0.1)


def test_the_screen_step_is_found_on_a_lattice_and_not_off_one():
    rng = np.random.default_rng(2)
    counts = np.rint(512 + 2750 * rng.normal(0, 0.01, 2000))
    assert identify.quantisation_step((counts - 512) / 2750) == pytest.approx(1 / 2750)
    # A calibration that mixes the axes puts the readings on no lattice of one axis.
    other = np.rint(512 + 3600 * rng.normal(0, 0.01, 2000))
    mixed = (counts - 512) / 2750 + 0.013 * (other - 512) / 3600
    assert identify.quantisation_step(mixed) is None


def test_the_noise_comes_from_the_readings_less_their_rounding_to_the_step():
    """0.5 mm of noise read through a 1 mm step: the readings scatter by 0.58 mm,
    of which the noise is 0.5 (a fit that kept the rounding would say 15 % more)."""
    rng = np.random.default_rng(4)
    n, q = 3000, 1e-3
    t = np.arange(n) * H
    true = 0.03 * np.sin(0.7 * t) + 0.01 * np.sin(2.3 * t)
    y = np.rint((true + rng.normal(0, 5e-4, n)) / q) * q
    y[rng.random(n) < 0.03] = np.nan  # dropouts: no difference across them
    series = RunSeries(t[np.isfinite(y)], np.column_stack([y, y])[np.isfinite(y)], t,
                       np.zeros((n, 2)), t, np.zeros((n, 2)), H, t[-1], 0.35)
    data = identify._axis_data(series, 0, 3.0)
    step = identify.quantisation_step(series.y[:, 0])
    assert step == pytest.approx(q)
    assert identify.reading_noise_std(data.y, step) == pytest.approx(5e-4, rel=0.05)


def test_the_noise_leaves_out_every_third_difference_a_spike_enters():
    """1.2 mm of noise, and in 6 % of the readings a spike of 10-30 mm, as a light
    ball's low pressure gives: each spike enters four third differences, two of them
    only times its own size, and those must go too (kept, the noise came out 23 %
    high; with the robust σ taken once, spikes inflating it, 8 %)."""
    rng = np.random.default_rng(9)
    n = 3000
    t = np.arange(n) * H
    y = 0.03 * np.sin(0.7 * t) + rng.normal(0, 1.2e-3, n)
    spiked = rng.random(n) < 0.06
    y[spiked] += rng.choice([-1.0, 1.0], spiked.sum()) * rng.uniform(0.01, 0.03, spiked.sum())
    assert identify.reading_noise_std(y, None) == pytest.approx(1.2e-3, rel=0.04)
    assert identify.reading_noise_std(np.full(n, 0.01), None) == 0.0  # a still, exact ball


def test_the_noise_of_white_readings_is_their_std_from_ten_third_differences_on():
    """A third difference of white readings has variance 20σ² (1 + 9 + 9 + 1): on
    200,000 readings of 1 mm the estimate is within 1 %. Ten third differences (13
    readings) are the least it takes; nine give None."""
    rng = np.random.default_rng(4)
    y = rng.normal(0, 1e-3, 200_000)
    assert identify.third_difference_std(y) == pytest.approx(1e-3, rel=0.01)
    assert identify.third_difference_std(y[:13]) is not None
    assert identify.third_difference_std(y[:12]) is None
    with_gaps = y[:40].copy()
    with_gaps[2::3] = np.nan  # every third difference touches a gap
    assert identify.third_difference_std(with_gaps) is None


def test_heavy_spikes_take_three_passes_of_the_robust_sigma():
    """15 % of the readings spiked by 10-30 mm, 1 % missing: the robust σ, inflated
    by the spikes, is taken again from what is left until they are all out. Within
    10 % of the 1.2 mm; on the same readings without the dropouts, one pass fewer
    put it 30 % high, and one pass alone 240 %."""
    rng = np.random.default_rng(2)
    n = 3000
    y = 0.03 * np.sin(0.7 * np.arange(n) * H) + rng.normal(0, 1.2e-3, n)
    spiked = rng.random(n) < 0.15
    y[spiked] += rng.choice([-1.0, 1.0], spiked.sum()) * rng.uniform(0.01, 0.03, spiked.sum())
    y[rng.random(n) < 0.01] = np.nan  # dropouts: no reading
    assert identify.reading_noise_std(y, None) == pytest.approx(1.2e-3, rel=0.10)


def test_a_ball_at_rest_that_flips_a_screen_step_has_that_for_its_noise():
    """A still ball read one step up in 5 % of the samples: most third differences
    are 0, so their robust σ is 0, and the flips are the reading's noise, not
    spikes: its std, q·√(0.05·0.95)."""
    rng = np.random.default_rng(6)
    q = 0.86e-3
    y = 0.01 + q * (rng.random(5000) < 0.05)
    assert identify.third_difference_std(y) == pytest.approx(q * math.sqrt(0.05 * 0.95),
                                                             rel=0.1)


def test_the_hidden_rigs_are_the_draws_the_set_holds_in_the_order_drawn():
    """``held_hidden_rigs``: the emulator's rigs of the seeds a generator draws, in
    order, less those on which 20 s of the experiment from the plate's centre take
    the ball beyond 80 % of the plate; here three of the first five are left out."""
    from ballplate_sim.emulator import hidden_rig

    def holds(rig) -> bool:
        series = identify.simulate_experiment(
            HOLD_SET, replace(rig, initial_position_m=(0.0, 0.0)), 20.0)
        return bool(np.all(np.abs(series.y_true)
                           < 0.8 * np.array(rig.plant.plate_half_size_m)))

    found = identify.held_hidden_rigs(HOLD_SET, 2, 2)
    rng = np.random.default_rng(2)
    draws = [int(rng.integers(1, 2**31 - 1)) for _ in range(5)]
    held = [seed for seed in draws if holds(hidden_rig(seed))]
    assert [seed for seed, _ in found] == held
    assert all(rig == hidden_rig(seed) for seed, rig in found)


def test_dropouts_are_counted_per_sample_outside_one():
    k = np.arange(1000)
    gone = np.zeros(1000, dtype=bool)
    for start in range(10, 1000, 100):  # ten dropouts of 3 samples each
        gone[start:start + 3] = True
    t = k[~gone] * H
    n = t.size
    series = RunSeries(t, np.zeros((n, 2)), t, np.zeros((n, 2)), t, np.zeros((n, 2)), H,
                       t[-1], 0.35)
    assert identify.dropout_rate(series) == pytest.approx(10 / 970)


def test_record_run_without_excitation_is_the_robustness_loop():
    """The experiment hooks change nothing else in the loop: with no excitation the
    true ball follows exactly the path run_batch's errors come from."""
    v = replace(sample_xi(4242, 1)[0], dropout_rate=0.02)
    series = record_run(HOLD_SET, v, 8.0, lambda t: np.zeros(2), POINTS, H)
    res = run_batch(HOLD_SET, [v], 8.0, reference=POINTS, trace=True)
    from ballplate_control.trajectories import ReferenceGenerator

    gen = ReferenceGenerator(POINTS, time_origin=0.0)
    ym = np.array([gen.sample(t).position for t in series.t_true])
    err = np.hypot(*(series.y_true - ym).T)
    assert np.array_equal(err, res.error_trace[0])
    # A measurement and a command at every sample the screen answered, not otherwise.
    assert np.array_equal(series.t_meas, series.t_cmd)
    assert series.t_meas.size < series.t_true.size


def test_two_axes_that_each_leave_the_dead_time_open_pin_it_down_together():
    """The dead time is the link's, the same on both axes: pooled, 2.5 ± 0.3 and
    2.2 ± 0.3 samples are 2.35 ± 0.21, determined, and two whole samples."""
    def fit_of(*dead_times: tuple[float, float]) -> identify.RigFit:
        lag = identify.Estimate(0.05, 0.001, False)
        axes = tuple(identify.AxisFit(k, {"dead_time_samples": identify.Estimate(v, h, True)},
                                      lag, lag, 0.001, 10, 1000)
                     for k, (v, h) in enumerate(dead_times))
        return identify.RigFit("solid", axes, (0.001, 0.001), (None, None), 0.0)

    fit = fit_of((2.5, 0.3), (2.2, 0.3))
    pooled = identify.pooled_dead_time(fit)
    assert pooled.value == pytest.approx(2.35)
    assert pooled.half_width == pytest.approx(0.3 / 2**0.5)
    assert not pooled.poorly_determined and identify.dead_time_samples(fit) == 2
    # Even pooled undetermined: the base rig's 0.
    assert identify.dead_time_samples(fit_of((2.5, 5.0), (0.5, 5.0))) == 0
    # Determined and under half a sample: none.
    assert identify.dead_time_samples(fit_of((0.3, 0.1), (0.2, 0.1))) == 0
    # Fitted to servo/state, reached 3 samples after the stamps: 2 whole samples,
    # measured, whatever fraction the fit traded against the servo's lag.
    for dead_times in (((2.8, 0.2), (2.7, 0.2)), ((2.5, 5.0), (0.5, 5.0))):
        fit = fit_of(*dead_times)
        stated = replace(fit, axes=tuple(replace(a, state_lag_samples=3) for a in fit.axes))
        assert identify.dead_time_samples(stated) == 2


def test_parameter_sets_simulated_together_each_get_their_answer_alone(fitted):
    """The fit's Jacobian runs its stepped parameter sets in one batched plant: each
    set's answer is, bit for bit, what it gets alone (every row of the batch is
    integrated by itself), and sets of different dead times are refused (it sets the
    steps' durations, which the batch shares)."""
    variant, series, _ = fitted[0]
    data = identify._axis_data(series, 0, identify.SEGMENT_S)
    n_seg = data.starts.size
    rng = np.random.default_rng(5)
    sets = np.array([[1.0, 1.0, 1.0, 0.0, 0.0, 1.3], [1.2, 0.8, 1.5, 0.01, 0.002, 1.3],
                     [0.9, 1.1, 0.7, -0.02, 0.0, 1.3]])
    x0, v0 = rng.normal(0, 0.02, (3, n_seg)), rng.normal(0, 0.1, (3, n_seg))
    base = stated(variant)
    together = identify._simulate(data, 0, base, base.ball, H, sets, x0, v0)
    for m in range(3):
        alone = identify._simulate(data, 0, base, base.ball, H, sets[m:m + 1], x0[m:m + 1],
                                   v0[m:m + 1])[0]
        assert np.array_equal(together[m], alone), m
    # The sets differ, and so do their answers (the test compares something).
    assert not np.array_equal(together[0], together[1])
    sets[1, -1] = 1.4
    with pytest.raises(ValueError, match="share the dead time"):
        identify._simulate(data, 0, base, base.ball, H, sets, x0, v0)


def test_the_jacobian_is_each_parameter_stepped_alone(fitted):
    """Forward differences in two batched simulations: every column is, bit for bit,
    the residuals' change with that one parameter stepped alone (a segment's start
    moves only its own segment)."""
    variant, series, _ = fitted[0]
    data = identify._axis_data(series, 1, identify.SEGMENT_S)
    n_seg, n_glob = data.starts.size, len(identify.GLOBALS)
    base = stated(variant)
    seen = np.isfinite(np.stack([data.y[a:a + data.length] for a in data.starts]))
    seen[0, :3] = False  # readings the screen did not give move no residual

    def simulate(sets):
        return identify._simulate(data, 1, base, base.ball, H, sets[:, :n_glob],
                                  sets[:, n_glob:n_glob + n_seg], sets[:, n_glob + n_seg:])

    rng = np.random.default_rng(8)
    p = np.concatenate([[1.1, 0.9, 1.2, 0.005, 0.001, 0.6], rng.normal(0, 0.02, n_seg),
                        rng.normal(0, 0.05, n_seg)])
    steps = np.concatenate([[1e-6] * 5, [0.02], np.full(n_seg, 1e-6), np.full(n_seg, 1e-5)])
    jac = identify._jacobian(simulate, p, steps, n_seg, seen, 2e-4)
    at_p = simulate(p[None])[0]
    for i in range(p.size):
        q = p.copy()
        q[i] += steps[i]
        column = np.where(seen, simulate(q[None])[0] - at_p, 0.0) / (steps[i] * 2e-4)
        assert np.array_equal(jac[:, i], column.ravel()), i
    assert np.count_nonzero(jac[:, n_glob]) <= data.length  # the first start: its segment
    assert np.all(jac[:3, :] == 0) and np.any(jac[:, n_glob - 1] != 0)


def _one_segment(u: np.ndarray, start: int = 60, length: int = 40):
    """One axis of a made-up run: commands ``u`` on the grid, one segment."""
    return identify._AxisData(u, np.zeros(u.size), np.array([start]), length)


def _positions(data, dead_time: float) -> np.ndarray:
    """The simulated ball's x at each sample of the segment, from rest at the centre
    of a level, smooth plate (where no command leaves it at exactly 0)."""
    g = np.array([[1.0, 1.0, 1.0, 0.0, 0.0, dead_time]])
    return identify._simulate(data, 0, PlantParams(), "solid", H, g, np.zeros((1, 1)),
                              np.zeros((1, 1)))[0, 0]


@pytest.mark.parametrize("dead_time", [0.0, 0.5, 1.0, 1.5, 2.25])
def test_a_command_first_reaches_the_reading_its_dead_time_later(dead_time):
    """The command of sample k drives over [t_k, t_{k+1}) once the dead time τ has
    passed: the first reading it moves is that of sample k + ⌊τ⌋ + 1 (for a
    fractional τ it drives the end of that interval), none before."""
    k0, start = 75, 60
    u = np.zeros(200)
    u[k0:] = 0.05
    moved = np.flatnonzero(_positions(_one_segment(u, start), dead_time))
    assert moved.size and start + moved[0] == k0 + math.floor(dead_time) + 1


def test_the_servos_start_settled_at_the_oldest_command_a_dead_time_can_reach():
    """Each segment's servos start at rest on the command of WARMUP_SAMPLES +
    MAX_WHOLE_DELAY + 1 samples before its first reading, the oldest any dead time
    of BOUNDS can still apply there. At a whole dead time nothing else before the
    warm-up is read: a command there that differs changes nothing, even one a
    deadband away from what follows (a zero-length step on it would move the
    deadband's reference, and the servo would then hold one pulse step short)."""
    start = 60
    oldest = start - identify.WARMUP_SAMPLES - identify.MAX_WHOLE_DELAY - 1
    for index, moves in ((oldest, True), (oldest - 1, False), (oldest + 1, False)):
        u = np.zeros(200)
        u[index] = 0.05  # read at τ = 0.5 only by the start, if at all
        assert np.any(_positions(_one_segment(u, start), 0.5) != 0) == moves, index
    first = start - identify.WARMUP_SAMPLES
    for dead_time in (0.0, 1.0):
        read_first = first - int(dead_time)  # the earliest command the warm-up reads
        u = np.zeros(200)
        u[read_first:] = 0.05 + 1.0 / PlantParams().pulse_us_per_rad  # 1 µs above 0.05
        before = u.copy()
        before[read_first - 1] = 0.05
        assert np.array_equal(_positions(_one_segment(u, start), dead_time),
                              _positions(_one_segment(before, start), dead_time)), dead_time


def test_a_segments_start_is_the_balls_state_at_the_start_of_its_warm_up():
    """(x0, v0) are where the ball is and how fast it rolls WARMUP_SAMPLES before the
    segment's first reading: with no command on a level plate it rolls on, so that
    reading is x0 + v0·WARMUP_SAMPLES·h (to the creep of the servos under it)."""
    u = np.zeros(200)
    g = np.array([[1.0, 1.0, 1.0, 0.0, 0.0, 0.5]])
    x = identify._simulate(_one_segment(u), 0, PlantParams(), "solid", H, g,
                           np.full((1, 1), 0.01), np.full((1, 1), 0.1))[0, 0]
    assert x[0] == pytest.approx(0.01 + 0.1 * identify.WARMUP_SAMPLES * H, rel=1e-3)
    assert x[1] - x[0] == pytest.approx(0.1 * H, rel=1e-2)


def _state_of(series: RunSeries, u_state: np.ndarray, lag: int) -> RunSeries:
    """``series`` with a servo/state of ``u_state``, each ``lag`` samples after the
    command of its row, rounded to the µs as a driver reports a pulse (637 µs/rad)."""
    return replace(series, t_state=series.t_cmd + lag * H,
                   u_state=np.round(u_state * 637.0) / 637.0)


@pytest.mark.parametrize("lag", [1, 3, identify.MAX_WHOLE_DELAY + 1])
def test_a_state_that_reports_the_commands_gives_their_lag_and_a_servos_arm_none(lag):
    """The driver's state is the pulses in force: the commands themselves, a fixed
    lag on. A servo's arm (the simulator's) follows them smoothly and is none."""
    n = 400
    t = np.arange(n) * H
    # The excitation's two levels and what a controller adds to them every sample.
    rng = np.random.default_rng(11)
    u = rng.choice([-0.1, 0.1], (n, 2)) + rng.normal(0.0, 0.02, (n, 2))
    series = RunSeries(t, np.zeros((n, 2)), t, np.zeros((n, 2)), t, u, H, t[-1], 0.35)
    assert identify.applied_lag_samples(series) is None  # no state recorded
    assert identify.applied_lag_samples(_state_of(series, u, lag)) == lag
    arm = np.zeros_like(u)
    for k in range(1, n):  # a servo's first-order lag of 15 ms
        arm[k] = arm[k - 1] + (u[k - 1] - arm[k - 1]) * (1 - math.exp(-H / 0.015))
    assert identify.applied_lag_samples(_state_of(series, arm, 1)) is None
    # Nor is an arm settled on each command, but its y sagging 5 mrad under the ball.
    sagging = u + np.array([0.0, 0.005])
    assert identify.applied_lag_samples(_state_of(series, sagging, lag)) is None
    # More than half of the samples agree at that lag, or it says nothing.
    for share, found in ((0.45, None), (0.5, None), (0.55, lag)):
        other = np.where(np.arange(n)[:, None] < share * n, u, u + 0.05)
        assert identify.applied_lag_samples(_state_of(series, other, lag)) == found
    assert identify.applied_lag_samples(_state_of(series, u, 0)) is None  # before sent
    # Later than the longest dead time the fit takes (L - 1 <= MAX_WHOLE_DELAY): none.
    too_late = identify.MAX_WHOLE_DELAY + 2
    assert identify.applied_lag_samples(_state_of(series, u, too_late)) is None
    # Stamped on the wall clock, as a driver's bag is.
    wall = 1.8e9 + t
    on_the_wall = replace(series, t_meas=wall, t_ref=wall, t_cmd=wall)
    assert identify.applied_lag_samples(_state_of(on_the_wall, u, lag)) == lag
    # Ten commands and ten states are the least it takes.
    for k, found in ((10, lag), (9, None)):
        first = replace(series, t_meas=t[:k], y=series.y[:k], t_cmd=t[:k], u=u[:k])
        assert identify.applied_lag_samples(_state_of(first, u[:k], lag)) == found


def test_where_the_state_reports_the_commands_in_force_the_fit_takes_those(fitted):
    """A driver's bag: 15 % of the commands sent did not reach the servos as sent (on
    a busy host they come late; the driver clips and slew-limits them), and servo/state
    holds what did, a sample after the rig's dead time. Fitted to the commands sent,
    b is 11 % low; fitted to the state, the fit is the clean run's, the dead time
    counted from the commands' stamps."""
    v, series, clean = fitted[0]
    rng = np.random.default_rng(7)
    moved = rng.random(series.t_cmd.size) < 0.15
    sent = series.u + np.where(moved[:, None], rng.choice([-0.1, 0.1], series.u.shape), 0.0)
    lag = v.extra_delay_samples + 1
    bag = _state_of(replace(series, u=sent), series.u, lag)
    axis = identify.fit_axis(bag, 0, stated(v),
                             reading_lead_s=TouchScreenParams().x_to_y_read_offset_s)
    assert axis.state_lag_samples == lag
    want = clean.axes[0]
    assert axis.b_m_s2_per_rad.value == pytest.approx(want.b_m_s2_per_rad.value, rel=0.02)
    level, level_clean = (a.estimates["level_error_rad"].value for a in (axis, want))
    assert abs(level - level_clean) < math.radians(0.03)
    dead, dead_clean = (a.estimates["dead_time_samples"] for a in (axis, want))
    assert abs(dead.value - dead_clean.value) < 0.1, (dead, dead_clean)
