"""Ball-and-plate plant: physics (30a)–(30d), servo limits, RK4, contact, batching."""

import math

import numpy as np
import pytest

from ballplate_sim.plant import (
    STATE_SIZE,
    Plant,
    PlantParams,
    derivatives,
    nominal_linear_gain,
)

G0 = 9.80665
FULL = PlantParams()
LINEAR = PlantParams(fidelity="linear")


def _state(x=0.0, y=0.0, vx=0.0, vy=0.0, tx=0.0, ty=0.0, wx=0.0, wy=0.0):
    return np.array([x, y, vx, vy, tx, ty, wx, wy])


# ------------------------------------------------------------------ at rest, tilt
def test_level_plate_keeps_centred_ball_at_rest_full():
    plant = Plant(FULL)
    plant.reset(ball_position=(0.0, 0.0))
    for _ in range(50):
        plant.step((0.0, 0.0), 0.02)
    assert plant.time_s == pytest.approx(1.0)
    np.testing.assert_array_equal(plant.ball_position, [[0.0, 0.0]])
    np.testing.assert_array_equal(plant.ball_velocity, [[0.0, 0.0]])
    np.testing.assert_array_equal(plant.plate_angle, [[0.0, 0.0]])


def test_level_plate_keeps_off_centre_ball_at_rest_linear():
    plant = Plant(LINEAR)
    plant.reset(ball_position=(0.05, -0.03))
    plant.step((0.0, 0.0), 2.0)
    np.testing.assert_array_equal(plant.ball_position, [[0.05, -0.03]])
    np.testing.assert_array_equal(plant.ball_velocity, [[0.0, 0.0]])


def test_level_plate_holds_off_centre_ball_nearly_at_rest_full():
    # The servo is stiff but not rigid: the ball's weight (30c) tips the plate a
    # little, so a resting off-centre ball creeps, but by well under a millimetre.
    plant = Plant(FULL)
    plant.reset(ball_position=(0.05, -0.03))
    plant.step((0.0, 0.0), 0.5)
    drift = np.linalg.norm(plant.ball_position - [0.05, -0.03])
    assert 0.0 < drift < 1e-3


def test_off_centre_ball_weight_makes_servo_droop_by_its_stiffness():
    # (30c) gravity load m g x cos α, reflected by the linkage, against the servo's
    # saturating drive τ_s·tanh(K e): the arm settles at e = atanh(G m g x / τ_s) / K.
    p = FULL
    x = 0.1
    plant = Plant(p)
    plant.reset(ball_position=(x, 0.0))
    plant.step((0.0, 0.0), 0.15)
    wn, js, tau = p.servo_bandwidth_rad_s, p.servo_inertia_kg_m2, p.servo_stall_torque_n_m
    K = wn**2 * js / tau
    expected = -math.atanh(p.linkage_gain * p.ball_mass_kg * G0 * x / tau) / K
    theta = plant.servo_angle[0, 0]
    assert theta < 0  # the plate dips on the ball's side
    assert theta == pytest.approx(expected, rel=0.02)


@pytest.mark.parametrize(("ball", "k"), [("solid", 5 / 7), ("hollow", 3 / 5)])
def test_constant_tilt_accelerates_ball_by_rolling_gain(ball, k):
    p = PlantParams(ball=ball)
    tx, ty = 0.3, -0.2
    sin_a = p.linkage_gain * math.sin(tx)
    sin_b = p.linkage_gain * math.sin(ty)
    d = derivatives(_state(x=0.04, y=-0.07, tx=tx, ty=ty), (tx, ty), p)
    assert d[2] == pytest.approx(-k * G0 * sin_a, rel=1e-6, abs=1e-12)
    assert d[3] == pytest.approx(-k * G0 * sin_b, rel=1e-6, abs=1e-12)
    # ...and the plant reports that tilt: sin α = (r_arm/L) sin θx.
    plant = Plant(p)
    plant.reset(servo_angle=(tx, ty))
    a = plant.plate_angle[0]
    np.testing.assert_allclose(np.sin(a), np.sin(plant.servo_angle[0]) * p.linkage_gain,
                               rtol=1e-12)


def test_hollow_ball_rolls_slower_than_solid():
    s = derivatives(_state(tx=0.2), (0.2, 0.0), PlantParams(ball="solid"))
    h = derivatives(_state(tx=0.2), (0.2, 0.0), PlantParams(ball="hollow"))
    assert h[2] / s[2] == pytest.approx((3 / 5) / (5 / 7), rel=1e-12)


def test_positive_servo_angle_sends_ball_towards_negative_axis():
    for p in (FULL, LINEAR):
        plant = Plant(p)
        plant.step((0.2, 0.2), 0.5)
        assert np.all(plant.ball_position < 0)
        assert np.all(plant.plate_angle > 0)


# ------------------------------------------------------------------ coupling
def _plate_rates(p, tx, ty, wx, wy):
    G = p.linkage_gain
    ad = G * math.cos(tx) * wx / math.sqrt(1 - (G * math.sin(tx)) ** 2)
    bd = G * math.cos(ty) * wy / math.sqrt(1 - (G * math.sin(ty)) ** 2)
    return ad, bd


def test_coupling_terms_vanish_when_one_axis_is_still():
    p = FULL
    k = p.rolling_gain
    x, y, tx, ty, wy = 0.08, -0.05, 0.1, 0.3, 4.0
    _, bd = _plate_rates(p, tx, ty, 0.0, wy)
    d = derivatives(_state(x=x, y=y, tx=tx, ty=ty, wy=wy), (tx, ty), p)
    sin_a, sin_b = p.linkage_gain * math.sin(tx), p.linkage_gain * math.sin(ty)
    # α̇ = 0: ẍ has neither x α̇² nor y α̇ β̇; ÿ keeps its own centripetal y β̇².
    assert d[2] == pytest.approx(-k * G0 * sin_a, rel=1e-12)
    assert d[3] == pytest.approx(k * (y * bd**2 - G0 * sin_b), rel=1e-12)
    assert y * bd**2 != 0


def test_coupling_terms_follow_30a_30b_when_both_axes_move():
    p = FULL
    k = p.rolling_gain
    x, y, tx, ty, wx, wy = 0.08, -0.05, 0.1, 0.3, -3.0, 4.0
    ad, bd = _plate_rates(p, tx, ty, wx, wy)
    d = derivatives(_state(x=x, y=y, vx=0.2, vy=-0.1, tx=tx, ty=ty, wx=wx, wy=wy),
                    (tx, ty), p)
    sin_a, sin_b = p.linkage_gain * math.sin(tx), p.linkage_gain * math.sin(ty)
    assert d[2] == pytest.approx(k * (x * ad**2 + y * ad * bd - G0 * sin_a), rel=1e-12)
    assert d[3] == pytest.approx(k * (y * bd**2 + x * ad * bd - G0 * sin_b), rel=1e-12)


def test_linear_model_has_no_coupling_and_uses_nominal_gain():
    b = nominal_linear_gain(LINEAR)
    assert b == pytest.approx(5 / 7 * G0 * 0.02 / 0.10)
    d = derivatives(_state(x=0.08, y=-0.05, tx=0.1, ty=0.3, wx=-3.0, wy=4.0), (0.1, 0.3),
                    LINEAR)
    assert d[2] == pytest.approx(-b * 0.1, rel=1e-12)
    assert d[3] == pytest.approx(-b * 0.3, rel=1e-12)
    # Near level the full model agrees with the linear gain.
    d = derivatives(_state(tx=0.01), (0.01, 0.0), FULL)
    assert d[2] == pytest.approx(-b * 0.01, rel=1e-3)


# ------------------------------------------------------------------ servo
def test_servo_speed_is_limited_by_its_rating():
    p = FULL
    plant = Plant(p)
    plant.reset(servo_angle=(-math.pi / 4, 0.0))
    t, th, w = [], [], []
    for _ in range(300):
        plant.step((math.pi / 4, 0.0), 0.0005)
        t.append(plant.time_s)
        th.append(plant.servo_angle[0, 0])
        w.append(plant.state[0, 6])
    t, th = np.array(t), np.array(th)
    no_load = (math.pi / 3) / p.servo_speed_s_per_60deg
    assert max(w) == pytest.approx(no_load, rel=0.01)
    # 60° of cruise (−30°…+30°) takes about the rated 0.08 s.
    cruise = t[np.argmax(th > math.pi / 6)] - t[np.argmax(th > -math.pi / 6)]
    assert 0.08 <= cruise <= 0.09


def test_heavier_plate_slows_servo_by_reflected_inertia():
    # Servo acceleration at a saturated step: τ_s tanh(K e) / (J_s + G² I_plate).
    light = PlantParams(plate_inertia_kg_m2=(1e-3, 1e-3))
    heavy = PlantParams(plate_inertia_kg_m2=(1e-2, 1e-3))
    acc = [derivatives(_state(), (0.5, 0.0), p)[6] for p in (light, heavy)]
    G2 = light.linkage_gain**2
    js, ib = light.servo_inertia_kg_m2, light.ball_inertia_kg_m2
    assert acc[0] / acc[1] == pytest.approx((js + G2 * (1e-2 + ib)) / (js + G2 * (1e-3 + ib)),
                                            rel=1e-9)
    assert acc[0] <= light.servo_stall_torque_n_m / (js + G2 * 1e-3)


def test_command_is_limited_quantised_and_deadbanded():
    p = FULL
    us = p.pulse_us_per_rad
    plant = Plant(p)
    plant.step((2.0, -2.0), 0.001)
    np.testing.assert_allclose(plant.servo_target, [[math.pi / 4, -math.pi / 4]])
    plant.step((0.01, 0.0), 0.001)
    first = plant.servo_target[0, 0]
    assert first * us == pytest.approx(round(0.01 * us), abs=1e-9)  # whole microseconds
    plant.step((first + 1.2 / us, 0.0), 0.001)  # 1 µs: inside the 2 µs deadband
    assert plant.servo_target[0, 0] == first
    plant.step((first + 2.2 / us, 0.0), 0.001)  # 2 µs: passes
    assert plant.servo_target[0, 0] * us == pytest.approx(first * us + 2, abs=1e-9)


# ------------------------------------------------------------------ integration
@pytest.mark.parametrize("params", [FULL, LINEAR], ids=["full", "linear"])
def test_rk4_converges_at_fourth_order(params):
    def final_state(substep):
        plant = Plant(PlantParams(fidelity=params.fidelity, substep_s=substep))
        plant.reset(ball_position=(0.03, -0.02), ball_velocity=(0.05, 0.1))
        plant.step((0.2, -0.15), 0.1)  # servo transient + ball: smooth (tanh, no clip)
        return plant.state[0]  # whole state: the ball's own error is near roundoff (linear)

    ref = final_state(0.0005 / 8)
    errors = [np.abs(final_state(h) - ref).max() for h in (0.002, 0.001, 0.0005)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(12 < r < 22 for r in ratios), (errors, ratios)


def _textbook_rk4(params, state, target, contact, duration):
    """Classical RK4 on derivatives() with whole (N, 8) states, one substep at a time."""
    n_sub = math.ceil(duration / params.substep_s - 1e-9)
    h = duration / n_sub
    half = np.array(params.plate_half_size_m)
    for _ in range(n_sub):
        k1 = derivatives(state, target, params, contact)
        k2 = derivatives(state + 0.5 * h * k1, target, params, contact)
        k3 = derivatives(state + 0.5 * h * k2, target, params, contact)
        k4 = derivatives(state + h * k3, target, params, contact)
        state = state + h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
        contact = contact & np.all(np.abs(state[:, :2]) <= half, axis=1)
    return state, contact


@pytest.mark.parametrize("params", [FULL, LINEAR], ids=["full", "linear"])
def test_step_is_textbook_rk4_on_derivatives_bit_for_bit(params):
    # Plant.step writes RK4 out per component (floats for one rig, arrays for a batch);
    # it must be the textbook scheme on the pure derivatives(), a falling ball included.
    positions = [(0.0, 0.0), (0.148, -0.05), (-0.02, 0.1)]
    velocities = [(0.05, -0.1), (0.4, 0.0), (0.0, -0.3)]
    commands = np.random.default_rng(3).uniform(-0.3, 0.3, (5, 3, 2))
    batch = Plant(params, batch=3)
    batch.reset(ball_position=positions, ball_velocity=velocities)
    ref, contact = batch.state, batch.contact
    for cmd in commands:
        batch.step(cmd, 0.02)  # servo_target: the command after limits, pulse, deadband
        ref, contact = _textbook_rk4(params, ref, batch.servo_target, contact, 0.02)
    np.testing.assert_array_equal(batch.state, ref)
    np.testing.assert_array_equal(batch.contact, contact)
    assert list(contact) == [True, False, True]
    for k in range(3):
        single = _drive(Plant(params), positions[k], velocities[k], commands[:, k])
        np.testing.assert_array_equal(single.state[0], ref[k])


def test_step_hits_any_duration_exactly_with_held_command():
    plant = Plant(FULL)
    plant.step((0.1, 0.1), 0.0137)
    plant.step((0.1, 0.1), 0.0)
    assert plant.time_s == pytest.approx(0.0137, abs=1e-15)
    one = Plant(FULL)
    one.step((0.1, 0.1), 0.004)
    two = Plant(FULL)
    for _ in range(4):
        two.step((0.1, 0.1), 0.001)
    np.testing.assert_allclose(one.state, two.state, rtol=0, atol=1e-15)


# ------------------------------------------------------------------ contact
def test_ball_rolled_off_the_edge_loses_contact_until_reset():
    plant = Plant(FULL)
    plant.reset(ball_position=(0.14, 0.0), ball_velocity=(0.5, 0.0))
    plant.step((0.0, 0.0), 0.1)
    assert not plant.contact[0]
    x_lost = plant.ball_position[0, 0]
    assert 0.152 < x_lost < 0.152 + 0.5 * 0.001 + 1e-6  # frozen just past the edge
    plant.step((0.5, 0.0), 1.0)  # tilting back does not bring it back
    assert not plant.contact[0]
    assert plant.ball_position[0, 0] == x_lost
    assert np.all(np.isfinite(plant.state))
    plant.reset(ball_position=(0.0, 0.0))
    assert plant.contact[0]


def test_only_the_plant_whose_ball_leaves_loses_contact():
    plant = Plant(FULL, batch=3)
    plant.reset(ball_position=[(0.0, 0.0), (0.0, 0.10), (0.0, -0.10)],
                ball_velocity=[(0.0, 0.0), (0.0, 0.5), (0.0, 0.1)])
    plant.step((0.0, 0.0), 0.1)
    np.testing.assert_array_equal(plant.contact, [True, False, True])


# ------------------------------------------------------------------ batch, params
def _drive(plant, positions, velocities, commands):
    plant.reset(ball_position=positions, ball_velocity=velocities)
    for cmd in commands:
        plant.step(cmd, 0.02)
    return plant


def test_batch_row_matches_single_plant_bit_for_bit():
    rng = np.random.default_rng(1)
    n = 64
    pos = rng.uniform(-0.1, 0.1, (n, 2))
    vel = rng.uniform(-0.3, 0.3, (n, 2))
    commands = rng.uniform(-0.5, 0.5, (10, n, 2))
    plant = _drive(Plant(FULL, batch=n), pos, vel, commands)
    batch = plant.state
    assert batch.shape == (n, STATE_SIZE)
    lost = np.flatnonzero(~plant.contact)
    assert 0 < lost.size < n  # some balls fell off, some did not
    for k in (0, 17, 63, lost[0]):
        single = _drive(Plant(FULL), pos[k], vel[k], commands[:, k])
        np.testing.assert_array_equal(single.state[0], batch[k])
        assert single.contact[0] == plant.contact[k]


def test_per_plant_params_match_single_plants_bit_for_bit():
    base = PlantParams()
    variants = [base.scaled(ball_mass=m, linkage_gain=g, servo_speed=s, servo_bandwidth=b)
                for m, g, s, b in [(0.5, 0.7, 0.5, 1.5), (2.0, 1.3, 1.5, 0.5), (1, 1, 1, 1)]]
    variants.append(base.scaled(ball="hollow"))
    commands = np.tile([0.3, -0.2], (15, 1))
    batch = _drive(Plant(variants), (0.05, 0.02), (0.0, 0.0), commands).state
    for k, p in enumerate(variants):
        single = _drive(Plant(p), (0.05, 0.02), (0.0, 0.0), commands).state
        np.testing.assert_array_equal(single[0], batch[k])
    assert len({tuple(row) for row in batch}) == len(variants)  # the variants differ


@pytest.mark.parametrize(("change", "field"), [
    ({"ball_mass_kg": -0.1}, "ball_mass_kg"),
    ({"ball": "cube"}, "ball"),
    ({"fidelity": "exact"}, "fidelity"),
    ({"servo_arm_m": 0.2}, "servo_arm_m"),
    ({"plate_half_size_m": (0.1,)}, "plate_half_size_m"),
    ({"substep_s": 0.008}, "substep_s"),
    ({"servo_speed_s_per_60deg": float("nan")}, "servo_speed_s_per_60deg"),
    ({"servo_angle_limit_rad": 2.0}, "servo_angle_limit_rad"),
])
def test_bad_params_are_rejected_with_the_field_named(change, field):
    with pytest.raises(ValueError, match=field):
        PlantParams(**change)


def test_bad_inputs_are_rejected():
    plant = Plant(FULL, batch=2)
    with pytest.raises(ValueError, match="finite"):
        plant.step((float("nan"), 0.0), 0.02)
    with pytest.raises(ValueError, match="shape"):
        plant.step(np.zeros((3, 2)), 0.02)
    with pytest.raises(ValueError, match="duration"):
        plant.step((0.0, 0.0), -1.0)
    with pytest.raises(ValueError, match="fidelity"):
        Plant([FULL, LINEAR])


# ----------------------------------------------------- imperfections of a built rig


@pytest.mark.parametrize("fidelity", ["full", "linear"])
def test_level_error_rolls_a_ball_off_with_the_servos_centred(fidelity):
    p = PlantParams(fidelity=fidelity)
    a0, b0 = math.radians(2.0), math.radians(-1.0)
    plant = Plant(p, level_error_rad=(a0, b0))
    plant.reset()
    plant.step((0.0, 0.0), 0.2)
    k = p.rolling_gain
    # x = −½ k g sin α₀ t² (the servos droop a little under the moving ball: 2 %)
    expected = -0.5 * k * p.gravity_m_s2 * np.array([math.sin(a0), math.sin(b0)]) * 0.2**2
    np.testing.assert_allclose(plant.ball_position[0], expected, rtol=0.02)
    np.testing.assert_allclose(plant.plate_angle[0], (a0, b0), atol=2e-3)
    # A perfect rig keeps the centred ball still.
    level = Plant(p)
    level.step((0.0, 0.0), 0.2)
    assert np.all(level.ball_position == 0.0)


def test_rolling_resistance_decelerates_a_coasting_ball():
    p = PlantParams(fidelity="linear")
    crr = 0.004
    plant = Plant(p, rolling_resistance=crr)
    plant.reset(ball_velocity=(0.2, -0.1))
    plant.step((0.0, 0.0), 0.5)
    dv = p.rolling_gain * crr * p.gravity_m_s2 * 0.5  # |v| ≫ 5 mm/s: tanh ≈ ±1
    np.testing.assert_allclose(plant.ball_velocity[0], (0.2 - dv, -0.1 + dv), rtol=1e-6)
    assert np.all(Plant(p, rolling_resistance=0.0).ball_velocity == 0.0)
    # Full fidelity: the ball's weight also makes the servos droop as it rolls, the
    # same with and without resistance; the difference is the resistance alone.
    full = PlantParams()
    ends = []
    for c in (crr, 0.0):
        plant = Plant(full, rolling_resistance=c)
        plant.reset(ball_velocity=(0.2, -0.1))
        plant.step((0.0, 0.0), 0.5)
        ends.append(plant.ball_velocity[0])
    dv = full.rolling_gain * crr * full.gravity_m_s2 * 0.5
    np.testing.assert_allclose(ends[0] - ends[1], (-dv, dv), rtol=0.02)


def test_imperfect_rows_match_single_imperfect_plants_bit_for_bit():
    base = PlantParams()
    variants = [base.scaled(ball_mass=0.5), base.scaled(linkage_gain=1.3), base]
    tilts = np.array([[0.03, -0.01], [0.0, 0.0], [-0.02, 0.035]])
    crr = np.array([0.002, 0.0, 0.004])
    commands = np.tile([0.1, -0.05], (15, 1))
    plant = Plant(variants, level_error_rad=tilts, rolling_resistance=crr)
    batch = _drive(plant, (0.05, 0.02), (0.1, 0.0), commands).state
    for k, p in enumerate(variants):
        one = Plant(p, level_error_rad=tilts[k], rolling_resistance=crr[k])
        single = _drive(one, (0.05, 0.02), (0.1, 0.0), commands).state
        np.testing.assert_array_equal(single[0], batch[k])


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"level_error_rad": (0.5, 0.0)}, "level_error_rad must be within"),
    ({"level_error_rad": (0.0, 0.0, 0.0)}, "level_error_rad must have shape"),
    ({"rolling_resistance": -0.01}, r"rolling_resistance must be in \[0, 0.1\]"),
])
def test_bad_imperfections_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Plant(PlantParams(), **kwargs)
