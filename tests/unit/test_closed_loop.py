"""The ROS-free lockstep loop (``closed_loop.simulate``): the series it gives are the
ones a recorder of the lockstep graph would see, and its figures are those of the
robustness loop for the same plant and seed."""

from __future__ import annotations

import numpy as np
import pytest

from ballplate_control.algorithms import ALGORITHMS
from ballplate_control.trajectories import ReferenceConfig, ReferenceGenerator
from ballplate_sim.plant import PlantParams
from ballplate_sim.touchscreen import TouchScreenParams
from ballplate_sim.uncertainty import RigVariant
from ballplate_studies import metrics
from ballplate_studies.closed_loop import LoopSetup, simulate
from ballplate_studies.robustness import ControllerSet, run_batch

CIRCLE = ReferenceConfig(trajectory="circle", h=0.02)


def _setup(algorithm="consecutive", **kw) -> LoopSetup:
    params = ALGORITHMS[algorithm][0]()
    return LoopSetup(CIRCLE, algorithm, params, params, **kw)


@pytest.mark.parametrize("algorithm", ["consecutive", "pid"])
def test_the_loop_gives_the_figures_of_the_robustness_loop_for_the_same_plant(algorithm):
    """Two loops follow the one lockstep protocol; for one plant of Ξ with nothing
    drawn (no delay, no dropout, a level plate) and the same screen seed, the ball
    does the same thing in both, so the true-error figures agree to rounding."""
    start = (0.01, -0.02)
    plant = PlantParams(ball_mass_kg=0.15)
    setup = _setup(algorithm, seed=3, initial_position=start, plant=plant)
    m = metrics.compute(simulate(setup, 8.0), transient_s=5.0)
    variant = RigVariant(0, plant, TouchScreenParams(), (0.0, 0.0), 0.0, 0, 0.0, start, 3, 0)
    r = run_batch(ControllerSet("one", algorithm, setup.params_x, setup.params_y),
                  [variant], 8.0, CIRCLE)
    assert m.true_rms_error_mm == pytest.approx(float(r.rms_mm[0]), rel=1e-9)
    assert m.true_max_error_mm == pytest.approx(float(r.max_mm[0]), rel=1e-9)
    assert m.saturation_share == pytest.approx(float(r.saturation_share[0]), abs=1e-12)


@pytest.mark.parametrize("algorithm", ["consecutive", "pid", "lqr"])
def test_on_a_tilted_rough_plate_with_two_different_axes_the_loops_agree(algorithm):
    """The same, on a rig with a level error and rolling resistance, each axis with
    gains of its own and the feed-forward on: the loop must hand each axis its own
    parameters, the plant its imperfections and the controller ÿ_m, as the
    robustness loop does (a loop that dropped any of them would track differently;
    the last assertion shows each one matters here)."""
    from dataclasses import replace

    start, level, rough = (0.01, -0.02), (0.012, -0.017), 0.003
    base = replace(ALGORITHMS[algorithm][0](), feedforward=True)
    gain = {"consecutive": "kappa", "pid": "kp", "lqr": "q_pos"}[algorithm]
    px, py = base, replace(base, **{gain: 0.7 * getattr(base, gain)})
    plant = PlantParams(ball_mass_kg=0.15)
    setup = LoopSetup(CIRCLE, algorithm, px, py, plant=plant, seed=3, initial_position=start,
                      level_error_rad=level, rolling_resistance=rough)
    m = metrics.compute(simulate(setup, 8.0), transient_s=5.0)
    variant = RigVariant(0, plant, TouchScreenParams(), level, rough, 0, 0.0, start, 3, 0)
    r = run_batch(ControllerSet("one", algorithm, px, py), [variant], 8.0, CIRCLE)
    assert m.true_rms_error_mm == pytest.approx(float(r.rms_mm[0]), rel=1e-9)
    assert m.true_max_error_mm == pytest.approx(float(r.max_mm[0]), rel=1e-9)
    for changed in (replace(setup, params_y=px), replace(setup, params_x=py),
                    replace(setup, level_error_rad=(0.0, 0.0)),
                    replace(setup, rolling_resistance=0.0),
                    replace(setup, params_x=replace(px, feedforward=False),
                            params_y=replace(py, feedforward=False))):
        other = metrics.compute(simulate(changed, 8.0), transient_s=5.0)
        assert other.true_rms_error_mm != pytest.approx(m.true_rms_error_mm, rel=1e-6)


def test_the_series_are_on_the_sample_grid_from_zero_to_the_duration():
    s = simulate(_setup(h_ns=10_000_000), 2.0)
    assert s.h == pytest.approx(0.01) and s.duration_s == pytest.approx(2.0)
    assert s.t_ref.shape == (201,) and s.t_ref[-1] == pytest.approx(2.0)
    assert np.allclose(np.diff(s.t_ref), 0.01)
    assert s.y_m.shape == (201, 2) and s.y_true.shape == (201, 2)
    assert np.array_equal(s.t_true, s.t_ref)
    assert s.u_limit_rad == ALGORITHMS["consecutive"][0]().u_limit_rad
    # The reference is the circle's own, sampled at t_k.
    assert np.hypot(*s.y_m[0]) == pytest.approx(CIRCLE.radius, rel=1e-6)


def test_the_ball_starts_where_it_was_put_and_the_seed_picks_the_noise():
    a = simulate(_setup(seed=1, initial_position=(0.03, 0.02)), 1.0)
    b = simulate(_setup(seed=1, initial_position=(0.03, 0.02)), 1.0)
    c = simulate(_setup(seed=2, initial_position=(0.03, 0.02)), 1.0)
    assert tuple(a.y_true[0]) == pytest.approx((0.03, 0.02))
    assert np.array_equal(a.y, b.y) and np.array_equal(a.u, b.u)
    assert not np.array_equal(a.y, c.y)
    assert np.abs(a.y[0] - (0.03, 0.02)).max() < 0.003  # a reading, not the reference


def test_without_contact_there_is_no_measurement_and_no_new_command():
    """A contact threshold at the ball's own pressure reading: about half the readings
    fall below it, and those samples give neither a measurement nor a command, as the
    graph's screen would report no contact and the controller stay silent."""
    z_of_ball = round(TouchScreenParams().z_counts_per_newton * PlantParams().ball_mass_kg
                      * 9.80665)
    halfway = TouchScreenParams(contact_threshold_counts=z_of_ball,
                                low_pressure_threshold_counts=z_of_ball)
    s = simulate(_setup(screen=halfway), 2.0)
    assert 0.2 * len(s.t_ref) < len(s.t_meas) < 0.8 * len(s.t_ref)
    assert np.array_equal(s.t_cmd, s.t_meas)
    assert set(np.round(s.t_meas, 9)) <= set(np.round(s.t_ref, 9))
    assert s.u.shape == (len(s.t_meas), 2) and s.y.shape == (len(s.t_meas), 2)


def test_the_commands_are_the_controllers_answers_to_the_readings():
    """Replaying the recorded readings into a fresh controller gives the recorded
    commands: the loop hands the law exactly the reading and reference of t_k."""
    setup = _setup(seed=5)
    s = simulate(setup, 1.0)
    law = ALGORITHMS["consecutive"][1](setup.params_x, setup.params_y)
    ref = ReferenceGenerator(CIRCLE, time_origin=0.0)
    for t, y, u in zip(s.t_meas, s.y, s.u, strict=True):
        r = ref.sample(float(t))
        assert law.step(float(t), tuple(y), r.position, r.acceleration) == pytest.approx(
            tuple(u), abs=0.0)


def test_with_no_reading_the_servos_hold_the_level_start():
    """A screen that never reports contact (its threshold above any pressure): no
    measurement, so no command; the servos hold the level start throughout, and the
    ball does what it does on the rig held at (0, 0) (it creeps: the servos give a
    little under its off-centre weight)."""
    from ballplate_sim.rig import SimulatedRig

    screen = TouchScreenParams(contact_threshold_counts=1023,
                               low_pressure_threshold_counts=1023)
    s = simulate(_setup(screen=screen, initial_position=(0.03, -0.02)), 2.0)
    assert s.t_meas.size == 0 and s.t_cmd.size == 0 and s.u.shape == (0, 2)
    rig = SimulatedRig(PlantParams(), screen, seed=1)
    rig.reset((0.03, -0.02))
    held = [rig.measure_now().true_position_m]
    held += [rig.advance((0.0, 0.0), 0.02).true_position_m for _ in range(100)]
    assert np.array_equal(s.y_true, np.array(held))
    assert not np.array_equal(s.y_true[-1], s.y_true[0])  # the creep: the test sees motion
