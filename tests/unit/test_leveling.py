"""Level calibration (ballplate_driver.leveling) on the ROS-free loop with a tilted plate."""

from __future__ import annotations

import math

import pytest

from ballplate_control.compensator import ConsecutiveCompensator, default_params
from ballplate_driver.leveling import LevelFinder, trims_for_level
from ballplate_driver.servo_map import ServoMap
from ballplate_sim.plant import PlantParams
from ballplate_sim.rig import SimulatedRig

H = 0.02


def hold_setpoint(level_error_rad, offset_rad=(0.0, 0.0), integral_rate=1.0,
                  seconds=20.0, finder=None):
    """The ball held at (0, 0) on a tilted plate; ``offset_rad`` is added to every
    command (what a trim does). Returns the law's mean command over the last 5 s and
    the finder."""
    p = default_params(2, integral_rate=integral_rate)
    ctrl = ConsecutiveCompensator(p, p)
    rig = SimulatedRig(PlantParams(), seed=4, level_error_rad=level_error_rad)
    rig.reset((0.0, 0.0))
    sample = rig.measure_now()
    u = (0.0, 0.0)
    last = []
    steps = round(seconds / H)
    for k in range(steps):
        t = k * H
        if sample.contact:
            u = ctrl.step(t, sample.position_m, (0.0, 0.0))
            if finder is not None:
                finder.feed(t, sample.position_m, (0.0, 0.0), u)
        if k >= steps - round(5.0 / H):
            last.append(u)
        applied = (u[0] + offset_rad[0], u[1] + offset_rad[1])
        sample = rig.advance(applied, H)
    return tuple(sum(c[i] for c in last) / len(last) for i in (0, 1)), finder


def test_the_level_found_cancels_the_tilt():
    tilt = (math.radians(1.5), math.radians(-1.0))
    _, finder = hold_setpoint(tilt, finder=LevelFinder())
    assert finder.done
    level = finder.result().angles_rad
    # With the level moved into the trim, the integrator has nothing left to learn.
    u_after, _ = hold_setpoint(tilt, offset_rad=level, seconds=15.0)
    u_before, _ = hold_setpoint(tilt, seconds=15.0)
    for axis in (0, 1):
        assert abs(level[axis]) > 0.05                       # 1–1.5° of plate: several ° of servo
        assert abs(u_after[axis]) < 0.15 * abs(u_before[axis]), (u_after, u_before)


def test_a_law_without_integral_has_no_standing_error_once_levelled():
    tilt = (math.radians(2.0), 0.0)
    _, finder = hold_setpoint(tilt, finder=LevelFinder())
    level = finder.result().angles_rad
    rig_err = []
    for offset in ((0.0, 0.0), level):
        p = default_params(2)  # the paper's law: no integral
        ctrl = ConsecutiveCompensator(p, p)
        rig = SimulatedRig(PlantParams(), seed=4, level_error_rad=tilt)
        rig.reset((0.0, 0.0))
        s = rig.measure_now()
        u = (0.0, 0.0)
        for k in range(round(10.0 / H)):
            if s.contact:
                u = ctrl.step(k * H, s.position_m, (0.0, 0.0))
            s = rig.advance((u[0] + offset[0], u[1] + offset[1]), H)
        rig_err.append(abs(s.true_position_m[0]))
    assert rig_err[0] > 0.01          # 14 mm of standing error (docs/tuning.md §11)
    assert rig_err[1] < 0.1 * rig_err[0], rig_err


def test_finder_waits_for_a_held_ball_and_restarts_when_it_leaves():
    f = LevelFinder(band_m=0.001, settle_s=1.0, average_s=1.0)
    for k in range(150):  # 3 s held: 1 s to settle, then 1 s averaged
        f.feed(k * H, (0.0, 0.0), (0.0, 0.0), (0.1, -0.2))
    assert f.done and f.result().angles_rad == pytest.approx((0.1, -0.2))
    f.feed(3.0, (0.05, 0.0), (0.0, 0.0), (0.1, -0.2))  # pushed away
    assert not f.done
    g = LevelFinder(settle_s=1.0, average_s=1.0)
    for k in range(150):  # a moving reference is not a setpoint hold
        g.feed(k * H, (k * 1e-3, 0.0), (k * 1e-3, 0.0), (0.0, 0.0))
    assert not g.done
    with pytest.raises(ValueError):
        g.result()


def test_trims_move_the_level_angle_into_the_pulse():
    servo = ServoMap(trim_us=(10.0, -5.0), direction=(1, -1))
    level = (0.1, 0.05)
    trims = trims_for_level(servo, level)
    moved = ServoMap(trim_us=trims, direction=(1, -1))
    # The pulse the old map sent for the level angle is the new map's level pulse.
    assert moved.to_pulses((0.0, 0.0), None, H) == servo.to_pulses(level, None, H)
