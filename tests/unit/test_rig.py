"""Simulated rig: plant + screen sampled at the firmware's instants."""

import numpy as np
import pytest

from ballplate_sim.plant import PlantParams, nominal_linear_gain
from ballplate_sim.rig import Sample, SimulatedRig
from ballplate_sim.touchscreen import TouchScreenParams

H = 0.02


def test_x_is_read_offset_before_y_on_a_moving_ball():
    # Linear plant, level plate: the ball coasts at exactly constant velocity.
    offset, v = 0.005, 0.4
    screen = TouchScreenParams(noise_std_m=0.0, x_to_y_read_offset_s=offset)
    n = 40
    rig = SimulatedRig(PlantParams(fidelity="linear"), screen, seed=0, batch=n)
    start = np.column_stack((np.linspace(-0.13, -0.12, n), np.linspace(-0.09, -0.08, n)))
    rig.reset(ball_position=start, ball_velocity=(v, 0.75 * v))
    lag_x, lag_y = [], []
    for _ in range(25):
        s = rig.advance((0.0, 0.0), H)
        assert np.all(s.contact)
        lag_x.append(s.true_position_m[:, 0] - s.position_m[:, 0])
        lag_y.append(s.true_position_m[:, 1] - s.position_m[:, 1])
    assert np.mean(lag_x) == pytest.approx(v * offset, rel=0.05)
    assert abs(np.mean(lag_y)) < 0.05 * v * offset


def test_samples_are_stamped_at_period_ends_and_report_the_true_ball():
    rig = SimulatedRig(PlantParams(), TouchScreenParams(noise_std_m=0.0), seed=0)
    rig.reset(ball_position=(0.03, -0.04))
    first = rig.measure_now()
    assert first.time_s == 0.0
    assert first.true_position_m == (0.03, -0.04)
    step = TouchScreenParams().position_step_m
    assert abs(first.position_m[0] - 0.03) <= step[0] / 2 + 1e-12
    assert abs(first.position_m[1] + 0.04) <= step[1] / 2 + 1e-12
    for k in range(1, 6):
        s = rig.advance((0.1, -0.1), H)
        assert s.time_s == pytest.approx(k * H, abs=1e-12)
        assert s.true_position_m == tuple(rig.plant.ball_position[0])
        assert s.servo_angle_rad == tuple(rig.plant.servo_angle[0])
        assert s.contact
        assert isinstance(s.counts[2], int)


def test_ball_leaving_the_plate_is_reported_lost_until_reset():
    rig = SimulatedRig(PlantParams(), seed=0)
    rig.reset(ball_position=(0.10, 0.0), ball_velocity=(0.8, 0.0))
    seen = [rig.advance((0.0, 0.0), H).contact for _ in range(30)]
    assert seen[0] and not seen[-1]
    lost_at = seen.index(False)
    assert not any(seen[lost_at:])
    assert rig.advance((0.0, 0.0), H).counts[2] == 0
    rig.reset()
    assert rig.measure_now().contact


def test_same_seed_gives_bit_identical_samples_different_seed_differs():
    def stream(seed):
        rig = SimulatedRig(PlantParams(), TouchScreenParams(), seed=seed)
        rig.reset(ball_position=(0.05, 0.05), ball_velocity=(-0.1, 0.0))
        samples = [rig.measure_now()]
        samples += [rig.advance((0.05 * np.sin(k / 5), 0.02), H) for k in range(25)]
        return samples

    a, b, c = stream(7), stream(7), stream(8)
    assert all(isinstance(s, Sample) for s in a)
    assert a == b
    assert [s.true_position_m for s in a] == [s.true_position_m for s in c]
    assert [s.counts for s in a] != [s.counts for s in c]


def test_reset_with_seed_replays_the_stream():
    rig = SimulatedRig(PlantParams(), seed=3)
    first = [rig.advance((0.0, 0.1), H) for _ in range(5)]
    rig.reset(seed=3)
    assert [rig.advance((0.0, 0.1), H) for _ in range(5)] == first


def test_period_shorter_than_read_offset_is_rejected():
    rig = SimulatedRig(PlantParams(), TouchScreenParams(x_to_y_read_offset_s=0.004))
    with pytest.raises(ValueError, match="x_to_y_read_offset_s"):
        rig.advance((0.0, 0.0), 0.002)


def test_pd_loop_through_the_rig_centres_the_ball():
    # Direction −1 as documented: θ = +(kp e + kd ė)/b, so a positive error tilts
    # the plate up on the +x side and the ball rolls back.
    params = PlantParams()
    b = nominal_linear_gain(params)
    rig = SimulatedRig(params, TouchScreenParams(), seed=0)
    rig.reset(ball_position=(0.08, -0.06))
    s = rig.measure_now()
    prev = np.array(s.position_m)
    kp, kd = 4.0, 3.0
    for _ in range(150):
        pos = np.array(s.position_m)
        vel = (pos - prev) / H
        prev = pos
        s = rig.advance(np.clip((kp * pos + kd * vel) / b, -0.7, 0.7), H)
        assert s.contact
    assert np.linalg.norm(s.true_position_m) < 0.005


def test_hold_and_reads_are_advance_in_pieces():
    """The emulator's piecewise path gives what advance() gives for the same holds."""
    a, b = SimulatedRig(seed=3), SimulatedRig(seed=3)
    for rig in (a, b):
        rig.reset((0.05, -0.02), (0.1, 0.0))
    d = a.read_offset_s
    for k in range(5):
        cmd = (0.02 * k, -0.01 * k)
        sa = a.advance(cmd, 0.02)
        b.hold(cmd, 0.02 - d)
        x_read = b.read_x()
        b.hold(cmd, d)
        sb = b.read_y(x_read)
        assert sa.counts == sb.counts
        assert sa.time_s == pytest.approx(sb.time_s)
        assert sa.true_position_m == pytest.approx(sb.true_position_m, abs=1e-12)


def _batch_samples(rig, steps=20):
    rig.reset(ball_position=np.tile((0.04, -0.03), (rig.batch, 1)))
    out = [rig.measure_now()]
    out += [rig.advance((0.03, -0.02), H) for _ in range(steps)]
    return out


def test_a_batch_row_does_not_depend_on_the_batch_size():
    """Row k of a batch reads the same counts whether N = 3 or N = 7, and a row with
    an explicit seed reads exactly what a one-plant rig with that seed reads."""
    screens = [TouchScreenParams(noise_std_m=s) for s in (0.0005, 0.001, 0.002, 0.0015,
                                                             0.0005, 0.001, 0.002)]
    small = _batch_samples(SimulatedRig(PlantParams(), screens[:3], seed=5, batch=3))
    large = _batch_samples(SimulatedRig(PlantParams(), screens, seed=5, batch=7))
    for a, b in zip(small, large, strict=True):
        np.testing.assert_array_equal(a.counts, b.counts[:3])
        np.testing.assert_array_equal(a.position_m, b.position_m[:3])
    rows = {k: [s.counts[k].tolist() for s in large] for k in range(7)}
    assert len({str(v) for v in rows.values()}) == 7  # every row its own stream

    seeded = _batch_samples(SimulatedRig(PlantParams(), screens[:3], seed=[11, 12, 13],
                                         batch=3))
    for k, seed in enumerate((11, 12, 13)):
        one = SimulatedRig(PlantParams(), screens[k], seed=seed)
        one.reset(ball_position=(0.04, -0.03))
        singles = [one.measure_now()] + [one.advance((0.03, -0.02), H) for _ in range(20)]
        assert [list(s.counts) for s in singles] == [s.counts[k].tolist() for s in seeded]
