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


# ------------------------------------------------ the finder on exact, synthetic series

def feed_hold(finder, times, position, reference, commands):
    for t, u in zip(times, commands, strict=True):
        finder.feed(t, position, reference, u)
    return finder


@pytest.mark.parametrize("field, unit", [("band_m", "m"), ("settle_s", "s"), ("average_s", "s")])
def test_a_bad_setting_is_refused_naming_it_and_its_unit(field, unit):
    # The level tool prints this line as it is.
    with pytest.raises(ValueError, match=rf"^{field} must be > 0 \({unit}\), got 0.0$"):
        LevelFinder(**{field: 0.0})


def test_a_result_before_the_hold_says_why():
    with pytest.raises(ValueError, match="not been held at a setpoint long enough"):
        LevelFinder().result()


def test_a_setpoint_off_centre_is_held_in_both_axes():
    """The error is position − reference per axis: a ball at an off-centre setpoint is
    held; a ball at the mirrored point, or with the axes swapped, is not."""
    ref = (0.05, -0.03)
    times = [k * 0.25 for k in range(13)]  # 0 … 3 s
    u = [(0.1, -0.2)] * len(times)
    held = feed_hold(LevelFinder(settle_s=1.0, average_s=1.0), times, ref, ref, u)
    assert held.done and held.error_m == 0.0
    for position in ((-0.05, -0.03), (0.05, 0.03), (-0.03, 0.05)):
        other = feed_hold(LevelFinder(settle_s=1.0, average_s=1.0), times, position, ref, u)
        assert not other.done, position


def test_an_error_along_y_alone_leaves_the_band():
    times = [k * 0.25 for k in range(13)]
    f = feed_hold(LevelFinder(settle_s=1.0, average_s=1.0), times, (0.0, 0.01), (0.0, 0.0),
                  [(0.0, 0.0)] * len(times))
    assert not f.done and f.error_m == pytest.approx(0.01)


def test_a_ball_on_the_band_edge_is_held():
    """"Within band_m" includes the edge (the first sample's smoothed error is its own)."""
    times = [k * 0.25 for k in range(13)]
    f = feed_hold(LevelFinder(band_m=0.001, settle_s=1.0, average_s=1.0), times,
                  (0.001, 0.0), (0.0, 0.0), [(0.0, 0.0)] * len(times))
    assert f.error_m == 0.001 and f.done


def test_settling_counts_from_when_the_hold_began_and_ends_on_the_dot():
    """A hold that begins at t = 10 s, settle 1 s: commands count from t = 11 s
    exactly, so 3 s of samples every 0.25 s give 9 averaged samples, 2 s apart."""
    f = LevelFinder(settle_s=1.0, average_s=1.0)
    times = [10.0 + k * 0.25 for k in range(13)]             # 10 … 13 s
    feed_hold(f, times, (0.0, 0.0), (0.0, 0.0), [(float(k), 0.0) for k in range(13)])
    r = f.result()
    assert r.samples == 9 and r.angles_rad[0] == sum(range(4, 13)) / 9
    assert f.averaged_s == 2.0


def test_a_clock_that_goes_back_starts_the_smoothing_again():
    """A restarted rig's clock starts again near 0: its first sample is a new series,
    not a step 10 s into the past."""
    f = LevelFinder(band_m=0.001)
    f.feed(10.0, (0.05, 0.0), (0.0, 0.0), (0.0, 0.0))
    f.feed(0.0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert f.error_m == 0.0


def test_a_repeated_stamp_takes_the_newest_sample():
    f = LevelFinder(band_m=0.001)
    f.feed(1.0, (0.05, 0.0), (0.0, 0.0), (0.0, 0.0))
    f.feed(1.0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))   # no time has passed: no smoothing
    assert f.error_m == 0.0


def test_the_result_is_the_mean_and_sample_spread_per_axis():
    import statistics

    f = LevelFinder(settle_s=0.25, average_s=1.0)
    xs = [0.1, 0.3, 0.2, 0.6, 0.1, 0.5, 0.4]
    ys = [-0.2, -0.2, -0.1, -0.2, -0.2, -0.2, -0.2]
    times = [k * 0.25 for k in range(len(xs) + 1)]
    feed_hold(f, times, (0.0, 0.0), (0.0, 0.0), [(0.0, 0.0), *zip(xs, ys, strict=True)])
    r = f.result()
    assert r.samples == len(xs)
    assert r.angles_rad == pytest.approx((statistics.mean(xs), statistics.mean(ys)))
    assert r.std_rad == pytest.approx((statistics.stdev(xs), statistics.stdev(ys)))
