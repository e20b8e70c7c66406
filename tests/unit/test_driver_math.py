"""Pure parts of the driver: servo mapping, device clock, calibration fit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ballplate_common.calibration import AffineCalibration, fit_affine
from ballplate_driver.clock_map import WRAP_US, DeviceClock
from ballplate_driver.servo_map import ServoMap


def test_servo_map_applies_trim_direction_limits_and_slew():
    m = ServoMap(trim_us=(10.0, -20.0), direction=(1, -1), pulse_us_per_rad=(600.0, 600.0),
                 angle_limit_rad=0.5, slew_rad_s=10.0)
    assert m.to_pulses((0.0, 0.0), None, 0.02) == (1510, 1480)
    assert m.to_pulses((0.1, 0.1), None, 0.02) == (1570, 1420)
    assert m.to_pulses((2.0, 2.0), None, 0.02) == (1810, 1180)  # clipped at ±0.5 rad
    # 10 rad/s · 600 µs/rad · 0.02 s = 120 µs per step at most.
    assert m.to_pulses((0.5, 0.0), (1510, 1480), 0.02) == (1630, 1480)
    assert m.to_angles((1570, 1420)) == pytest.approx((0.1, 0.1))
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError):
            m.to_pulses((0.0, bad), None, 0.02)


def test_servo_map_rejects_limits_a_servo_cannot_take():
    with pytest.raises(ValueError, match=r"500\.\.2500"):
        ServoMap(angle_limit_rad=2.0)


def test_device_clock_takes_the_least_delayed_sample_and_unwraps():
    clock = DeviceClock(window=50)
    rng = np.random.default_rng(0)
    offset_ns = 7_000_000_000
    start_us = WRAP_US - 500_000  # wraps 0.5 s in
    errors = []
    for k in range(300):
        t_us = (start_us + k * 20_000) % WRAP_US
        true_ns = (start_us + k * 20_000) * 1000 + offset_ns
        delay = int(1e6 * (0.3 + rng.exponential(1.0)))  # ≥ 0.3 ms, typically ~1 ms
        errors.append(clock.to_host_ns(t_us, true_ns + delay) - true_ns)
    late = np.array(errors[20:])
    assert np.all(late >= 0.3e6 - 1) and np.all(late < 0.5e6)  # the minimum delay, ±0.2 ms


def test_affine_fit_recovers_a_known_map_and_reports_the_residual():
    true = AffineCalibration(((3.6e-4, 2e-5, -0.18), (-1e-5, 2.8e-4, -0.14)))
    pos = np.array([(-0.1, -0.08), (0.1, -0.08), (0.1, 0.08), (-0.1, 0.08), (0.0, 0.0)])
    xc, yc = true.to_counts(pos[:, 0], pos[:, 1])
    fit = fit_affine(np.column_stack([xc, yc]), pos)
    assert np.allclose(fit.calibration.matrix, true.matrix, atol=1e-9)
    assert fit.residual_rms_m < 1e-9
    noisy = np.column_stack([xc, yc]) + np.array([[2, 0], [0, 0], [0, 0], [0, 0], [0, 0]])
    assert fit_affine(noisy, pos).residual_rms_m > 1e-4
    with pytest.raises(ValueError, match="at least 4"):
        fit_affine(np.column_stack([xc, yc])[:3], pos[:3])
    with pytest.raises(ValueError, match="collinear"):
        fit_affine([(1, 1), (2, 2), (3, 3), (4, 4)], [(0, 0), (1, 1), (2, 2), (3, 3)])


def test_device_clock_slews_instead_of_stepping_once_settled():
    # A steady 1 ms delay; at sample 100 one sample arrives 0.8 ms faster (a new
    # minimum), and 50 samples later it leaves the window again.  The mapped sample
    # times must not jump: each mapped period stays within 1000 ppm of the device's.
    clock = DeviceClock(window=50, settle=20, max_slew_ppm=1000.0)
    h_us = 20_000
    mapped = []
    for k in range(300):
        delay_ns = 200_000 if k == 100 else 1_000_000
        mapped.append(clock.to_host_ns(k * h_us, k * h_us * 1000 + delay_ns))
    periods = np.diff(mapped)
    assert np.all(np.abs(periods - h_us * 1000) <= 20_000 + 1), periods.min()
    error = np.array(mapped) - np.arange(300) * h_us * 1000  # mapped − true instant
    assert error[99] == 1_000_000
    assert error[100 + 40] == 200_000    # down to the new minimum at 20 µs per sample
    assert error[150 + 40] == 1_000_000  # and back up once it has left the window
