"""4-wire touch screen model: calibration, noise, quantisation, pressure, spikes."""

import math

import numpy as np
import pytest

from ballplate_sim.touchscreen import AffineCalibration, TouchScreen, TouchScreenParams

N = 40_000


def _positions(screen, x, y, **kw):
    xc, yc, zc = screen.read(x, y, **kw)
    px, py = screen.counts_to_position(xc, yc)
    return px, py, zc


def test_calibration_maps_counts_to_metres_and_back():
    p = TouchScreenParams()
    cal = p.calibration
    x = np.array([-0.15, 0.0, 0.07])
    y = np.array([0.11, 0.0, -0.05])
    xc, yc = cal.to_counts(x, y)
    np.testing.assert_allclose(xc, 512 + 2750 * x)
    np.testing.assert_allclose(yc, 512 + 3600 * y)
    bx, by = cal.to_position(xc, yc)
    np.testing.assert_allclose(bx, x, atol=1e-15)
    np.testing.assert_allclose(by, y, atol=1e-15)
    # A general (rotated, skewed) map, as a least-squares fit would give, inverts too.
    skew = AffineCalibration(((3.6e-4, 2e-5, -0.18), (-1e-5, 2.8e-4, -0.14)))
    np.testing.assert_allclose(skew.to_position(*skew.to_counts(x, y)), [x, y], atol=1e-15)
    with pytest.raises(ValueError, match="singular"):
        AffineCalibration(((1.0, 2.0, 0.0), (2.0, 4.0, 0.0)))


def test_noise_std_matches_parameter():
    sigma = 0.002
    screen = TouchScreen(TouchScreenParams(noise_std_m=sigma), seed=3)
    px, py, _ = _positions(screen, np.full(N, 0.0213), np.full(N, -0.0417))
    step_x, step_y = screen.params.position_step_m
    # Rounding to the ADC lattice adds Δ²/12 (Sheppard) on top of σ².
    assert np.std(px) == pytest.approx(math.sqrt(sigma**2 + step_x**2 / 12), rel=0.03)
    assert np.std(py) == pytest.approx(math.sqrt(sigma**2 + step_y**2 / 12), rel=0.03)
    assert np.mean(px) == pytest.approx(0.0213, abs=4 * sigma / math.sqrt(N))
    assert np.mean(py) == pytest.approx(-0.0417, abs=4 * sigma / math.sqrt(N))
    assert abs(np.corrcoef(px, py)[0, 1]) < 0.03  # axes independent


def test_reported_positions_lie_on_the_adc_lattice():
    screen = TouchScreen(TouchScreenParams(noise_std_m=0.0), seed=0)
    x = np.linspace(-0.15, 0.15, 2001)
    y = np.linspace(-0.11, 0.11, 2001)
    px, py, _ = _positions(screen, x, y)
    gx, gy = screen.params.counts_per_m
    ox, oy = screen.params.counts_offset
    np.testing.assert_allclose(px * gx + ox, np.rint(px * gx + ox), atol=1e-9)
    np.testing.assert_allclose(py * gy + oy, np.rint(py * gy + oy), atol=1e-9)
    # noise-free readings are the nearest lattice point, and the lattice step is 1/gain
    assert np.max(np.abs(px - x)) <= 0.5 / gx + 1e-12
    assert np.max(np.abs(py - y)) <= 0.5 / gy + 1e-12
    assert np.min(np.diff(np.unique(px))) == pytest.approx(1 / gx, rel=1e-9)
    assert np.min(np.diff(np.unique(py))) == pytest.approx(1 / gy, rel=1e-9)


def test_counts_stay_in_adc_range():
    screen = TouchScreen(TouchScreenParams(noise_std_m=0.05), seed=1)
    xc, yc, zc = screen.read(np.full(N, 0.152), np.full(N, -0.114), normal_force_n=10.0)
    for c in (xc, yc, zc):
        assert c.dtype == np.int64
        assert c.min() >= 0 and c.max() <= 1023
    assert xc.max() == 1023 and yc.min() == 0  # clipping actually happened


def test_pressure_follows_ball_weight_and_detects_contact():
    p = TouchScreenParams()
    screen = TouchScreen(p, seed=2)
    _, _, z = _positions(screen, np.zeros(N), np.zeros(N), normal_force_n=1.0)
    assert np.mean(z) == pytest.approx(p.z_counts_per_newton, rel=0.01)
    assert np.std(z) == pytest.approx(p.z_noise_std_counts, rel=0.05)
    assert np.all(screen.in_contact(z))
    _, _, z_light = _positions(screen, np.zeros(N), np.zeros(N), normal_force_n=0.25)
    assert np.mean(z_light) == pytest.approx(0.25 * p.z_counts_per_newton, rel=0.02)


def test_no_contact_reads_zero_pressure_and_is_rejected():
    screen = TouchScreen(TouchScreenParams(), seed=4)
    xc, yc, zc = screen.read([0.0, 0.0, 0.16, 0.0], [0.0, 0.0, 0.0, -0.12],
                             contact=[True, False, True, True])
    np.testing.assert_array_equal(zc[1:], 0)  # ball gone, or outside the active area
    np.testing.assert_array_equal(xc[1:], 0)
    np.testing.assert_array_equal(yc[1:], 0)
    np.testing.assert_array_equal(screen.in_contact(zc), [True, False, False, False])


def test_spikes_appear_only_under_low_pressure_at_the_set_rate():
    p = TouchScreenParams(z_noise_std_counts=0.0, noise_std_m=0.0005)
    screen = TouchScreen(p, seed=5)
    outlier = 10 * p.noise_std_m
    firm_x, firm_y, _ = _positions(screen, np.zeros(N), np.zeros(N))  # nominal ball
    assert np.max(np.abs(firm_x)) < outlier and np.max(np.abs(firm_y)) < outlier
    light = 0.3  # N: 120 counts, above contact (60) but below low pressure (200)
    px, py, z = _positions(screen, np.zeros(N), np.zeros(N), normal_force_n=light)
    assert np.all(screen.in_contact(z))
    for axis in (px, py):
        spiky = np.abs(axis) > outlier
        assert np.mean(spiky) == pytest.approx(p.spike_probability, abs=0.015)
        size = np.abs(axis[spiky])
        # magnitude × U(0.5, 1.5): spread over the whole band
        assert 0.5 * p.spike_magnitude_m - outlier <= size.min() < 0.55 * p.spike_magnitude_m
        assert 1.5 * p.spike_magnitude_m + outlier >= size.max() > 1.45 * p.spike_magnitude_m


def test_same_seed_same_readings_different_seed_different():
    def stream(seed):
        screen = TouchScreen(TouchScreenParams(), seed=seed)
        return [screen.read(0.01 * k, -0.01 * k, normal_force_n=0.4 + 0.1 * k)
                for k in range(10)]

    a, b, c = stream(11), stream(11), stream(12)
    for ra, rb in zip(a, b, strict=True):
        for ca, cb in zip(ra, rb, strict=True):
            np.testing.assert_array_equal(ca, cb)
    assert any(not np.array_equal(ra[0], rc[0]) for ra, rc in zip(a, c, strict=True))


@pytest.mark.parametrize(("change", "field"), [
    ({"adc_bits": 0}, "adc_bits"),
    ({"noise_std_m": -1.0}, "noise_std_m"),
    ({"spike_probability": 1.5}, "spike_probability"),
    ({"counts_per_m": (4000.0, 3600.0)}, "counts_per_m"),  # active area overflows 10 bits
    ({"contact_threshold_counts": 2000}, "contact_threshold_counts"),
    ({"active_half_size_m": (0.1, -0.1)}, "active_half_size_m"),
])
def test_bad_screen_params_are_rejected_with_the_field_named(change, field):
    with pytest.raises(ValueError, match=field):
        TouchScreenParams(**change)


def test_one_reading_of_floats_matches_the_same_reading_as_an_array():
    # A single reading runs on Python floats, an array reading on numpy: same seed,
    # same counts, including spikes (light ball), off-area and no-contact readings.
    p = TouchScreenParams(spike_probability=0.5)
    rng = np.random.default_rng(6)
    one, many = TouchScreen(p, seed=9), TouchScreen(p, seed=9)
    for _ in range(300):
        x, y = rng.uniform(-0.17, 0.17), rng.uniform(-0.13, 0.13)
        contact, force = bool(rng.random() < 0.9), rng.uniform(0.1, 1.2)
        scalar = one.read(x, y, contact, force)
        array = many.read([x], [y], [contact], [force])
        for s, a in zip(scalar, array, strict=True):
            assert s.shape == () and s.dtype == a.dtype == np.int64
            assert s == a[0]
