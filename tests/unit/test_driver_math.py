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



def test_servo_map_reads_back_each_servo_angle_on_its_own():
    m = ServoMap(trim_us=(10.0, -20.0), direction=(1, -1), pulse_us_per_rad=(600.0, 600.0),
                 angle_limit_rad=0.5)
    pulses = m.to_pulses((0.25, -0.1), None, 0.02)
    assert pulses == (1660, 1540)
    assert m.to_angles(pulses) == pytest.approx((0.25, -0.1))


def test_servo_map_level_pulse_and_slew_rate_for_the_device_config():
    m = ServoMap(trim_us=(10.4, -20.0))
    assert (m.level_pulse_us(0), m.level_pulse_us(1)) == (1510, 1480)
    assert ServoMap().slew_us_per_s(0) == 8276  # 13 rad/s · 2000/π µs/rad
    # However slow the slew limit, the device is asked for at least 1 µs/s.
    slow = ServoMap(slew_rad_s=1e-3)
    assert slow.slew_us_per_s(0) == 1
    assert slow.to_pulses((0.5, -0.5), (1500, 1500), 1.0) == (1501, 1499)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"center_pulse_us": (1500.0,)}, r"center_pulse_us must have 2 entries"),
    ({"trim_us": (0.0, math.nan)}, r"trim_us\[1\] must be finite"),
    ({"direction": (1, 0)}, r"direction\[1\] must be -1 or \+1"),
    ({"direction": (1, 1, 1)}, r"direction must have 2 entries, got \[1, 1, 1\]"),
    ({"pulse_us_per_rad": (600.0, 0.0)}, r"pulse_us_per_rad\[1\] must be > 0"),
    ({"angle_limit_rad": 0.0}, r"angle_limit_rad must be > 0"),
    ({"slew_rad_s": -1.0}, r"slew_rad_s must be > 0"),
    ({"center_pulse_us": (2200.0, 1500.0)}, r"servo x: .* 1700\.\.2700 µs"),
])
def test_servo_map_rejections_name_the_offending_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ServoMap(**kwargs)


def test_servo_map_command_rejection_names_the_servo():
    with pytest.raises(ValueError, match="servo y angle is nan"):
        ServoMap().to_pulses((0.0, math.nan), None, 0.02)


def test_servo_map_limits_may_reach_500_and_2500_us_but_not_beyond_or_collapse():
    full = ServoMap(pulse_us_per_rad=(2000.0, 2000.0), angle_limit_rad=0.5)
    assert (full.limits_us(0), full.limits_us(1)) == ((500, 2500), (500, 2500))
    with pytest.raises(ValueError, match=r"501\.\.2501"):
        ServoMap(center_pulse_us=(1501.0, 1500.0), pulse_us_per_rad=(2000.0, 2000.0),
                 angle_limit_rad=0.5)
    # A limit so small that it leaves a single pulse width is no range to steer in.
    with pytest.raises(ValueError, match=r"1500\.\.1500"):
        ServoMap(angle_limit_rad=1e-4)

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


def test_affine_fit_gives_each_points_residual_and_their_rms():
    true = AffineCalibration(((3.6e-4, 0.0, -0.18), (0.0, 2.8e-4, -0.14)))
    pos = np.array([(-0.1, -0.08), (0.1, -0.08), (0.1, 0.08), (-0.1, 0.08), (0.0, 0.0)])
    xc, yc = true.to_counts(pos[:, 0], pos[:, 1])
    counts = np.column_stack([xc, yc])
    counts[4] += (10.0, 0.0)  # the centre point read 10 counts off in x
    fit = fit_affine(counts.tolist(), pos.tolist())
    assert len(fit.residuals_m) == 5 and all(type(r) is float for r in fit.residuals_m)
    assert fit.residual_rms_m == pytest.approx(np.sqrt(np.mean(np.square(fit.residuals_m))))
    assert max(fit.residuals_m) == fit.residuals_m[4]  # the bad point stands out


@pytest.mark.parametrize("counts, positions", [
    (np.zeros((4, 3)), np.zeros((4, 3))),          # three columns, matching
    (np.zeros(8), np.zeros(8)),                     # flat
    (np.zeros((4, 2)), np.zeros((5, 2))),           # one position too many
    (np.zeros((4, 2)), np.zeros((4, 3))),
])
def test_affine_fit_refuses_arrays_that_are_not_matching_point_lists(counts, positions):
    with pytest.raises(ValueError, match=r"need matching \(N, 2\) arrays of counts and "
                                         r"positions, got \("):
        fit_affine(counts, positions)


def test_the_calibration_file_is_the_drivers_parameters_and_reads_back(tmp_path):
    from ballplate_common.calibration import read_parameters_file, write_parameters_file
    from ballplate_common.params import ParamSpec, values_from_file

    true = AffineCalibration(((3.6e-4, 2e-5, -0.18), (-1e-5, 2.8e-4, -0.14)))
    pos = np.array([(-0.1, -0.08), (0.1, -0.08), (0.1, 0.08), (-0.1, 0.08), (0.0, 0.0)])
    xc, yc = true.to_counts(pos[:, 0], pos[:, 1])
    off_by_half_a_count = np.array([[0.5, 0], [0, 0], [0, 0], [0, 0], [0, 0]])
    fit = fit_affine(np.column_stack([xc, yc]) + off_by_half_a_count, pos)
    path = tmp_path / "calibration.yaml"
    write_parameters_file(path, fit, comment="rig 2, new screen")
    text = path.read_text()
    assert text.splitlines()[0].startswith("# Touch-screen calibration")
    assert f"residual RMS {fit.residual_rms_m * 1e3:.3f} mm over 5 points" in text
    assert "# rig 2, new screen" in text
    # The driver reads it as a parameters file: a double array of the six entries.
    spec = ParamSpec("calibration.matrix", [0.0] * 6, "M, row-major")
    flat = values_from_file([spec], path, "driver")["calibration.matrix"]
    assert flat == [v for row in fit.calibration.matrix for v in row]
    assert read_parameters_file(path) == fit.calibration
    other = tmp_path / "other.yaml"
    write_parameters_file(other, fit, node_name="rig2_driver")
    assert [x for x in other.read_text().splitlines() if x.startswith("#")] == \
        text.splitlines()[:2]  # no comment given, none written
    assert read_parameters_file(other, "rig2_driver") == fit.calibration
    with pytest.raises(ValueError, match=r"other\.yaml: no section for node 'driver'"):
        read_parameters_file(other)


def test_the_calibration_file_is_found_under_a_namespaced_section(tmp_path):
    from ballplate_common.calibration import read_parameters_file

    path = tmp_path / "c.yaml"
    path.write_text("/rig2/driver:\n  ros__parameters:\n"
                    "    calibration.matrix: [0.001, 0.0, -0.5, 0.0, 0.002, -1.0]\n")
    cal = read_parameters_file(path)
    assert cal.matrix == ((0.001, 0.0, -0.5), (0.0, 0.002, -1.0))
    empty = tmp_path / "e.yaml"
    empty.write_text("")
    with pytest.raises(ValueError, match="no section for node 'driver'"):
        read_parameters_file(empty)


@pytest.mark.parametrize("epoch_ns", [0, 1_766_000_000_000_000_000])  # and time.time_ns()
def test_device_clock_slews_instead_of_stepping_once_settled(epoch_ns):
    # A steady 1 ms delay; at sample 100 one sample arrives 0.8 ms faster (a new
    # minimum), and 50 samples later it leaves the window again.  The mapped sample
    # times must not jump: each mapped period stays within 1000 ppm of the device's,
    # also at the wall-clock epoch the driver's host times count from (where a float
    # offset would resolve only 256 ns).
    clock = DeviceClock(window=50, settle=20, max_slew_ppm=1000.0)
    h_us = 20_000
    mapped = []
    for k in range(300):
        delay_ns = 200_000 if k == 100 else 1_000_000
        mapped.append(clock.to_host_ns(k * h_us, epoch_ns + k * h_us * 1000 + delay_ns))
    periods = np.diff(mapped)
    assert np.all(np.abs(periods - h_us * 1000) <= 20_000), periods.min()
    error = np.array(mapped) - epoch_ns - np.arange(300) * h_us * 1000  # mapped − true
    assert error[99] == 1_000_000
    assert error[100 + 40] == 200_000    # down to the new minimum at 20 µs per sample
    assert error[150 + 40] == 1_000_000  # and back up once it has left the window


def test_device_clock_unwraps_every_wrap_and_only_past_half_a_wrap():
    clock = DeviceClock()
    assert clock.device_ns(WRAP_US - 10) == (WRAP_US - 10) * 1000
    assert clock.device_ns(5) == (WRAP_US + 5) * 1000
    assert clock.device_ns(WRAP_US // 2) == (WRAP_US + WRAP_US // 2) * 1000
    assert clock.device_ns(WRAP_US - 10) == (2 * WRAP_US - 10) * 1000
    assert clock.device_ns(3) == (2 * WRAP_US + 3) * 1000  # the second wrap
    # A reading up to half a wrap behind the last one is behind it, not a wrap later
    # (exactly half a wrap is the tie, read as behind).
    for back_us in (int(0.4 * WRAP_US), WRAP_US // 2):
        clock = DeviceClock()
        clock.device_ns(WRAP_US - 1)
        assert clock.device_ns(WRAP_US - 1 - back_us) == (WRAP_US - 1 - back_us) * 1000


def test_device_clock_defaults_settle_50_samples_window_500_slew_1000_ppm():
    # Every sample 1 ms late, except new minima at samples 49 (0.5 ms) and 50
    # (0.2 ms).  At 1000 ppm of 20 ms the offset slews by 20 µs per sample.
    clock = DeviceClock()
    h_us = 20_000
    delays_ns = {49: 500_000, 50: 200_000}
    error = []
    for k in range(600):
        true_ns = k * h_us * 1000
        error.append(clock.to_host_ns(k * h_us, true_ns + delays_ns.get(k, 1_000_000))
                     - true_ns)
    assert error[48:53] == [1_000_000, 500_000, 480_000, 460_000, 440_000]
    assert error[549] == 200_000  # sample 50 is still among the last 500 …
    assert error[550] == 220_000  # … and then it is not


def test_device_clock_without_settling_slews_from_the_second_sample():
    clock = DeviceClock(settle=0)
    assert clock.to_host_ns(0, 1_000_000) == 1_000_000
    assert clock.to_host_ns(20_000, 20_200_000) == 20_980_000


def test_device_clock_moves_the_offset_only_as_device_time_passes():
    # At 10⁶ ppm the offset in use may move 1 ns per ns of device time: the same
    # device instant seen again, or an older one, must map without any slew.
    clock = DeviceClock(settle=1, max_slew_ppm=1e6)
    assert clock.to_host_ns(1000, 3_000_000) == 3_000_000
    assert clock.to_host_ns(1000, 1_500_000) == 3_000_000
    assert clock.to_host_ns(999, 1_500_000) == 2_999_000
    assert clock.to_host_ns(1001, 3_001_000) == 2_999_000  # 2 µs passed: 2 µs of slew
