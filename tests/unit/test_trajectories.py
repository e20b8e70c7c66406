"""Reference trajectories and the reference model (2): pure Python, no ROS."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate_control.trajectories import (
    TRAJECTORIES,
    MinimumJerk,
    ReferenceConfig,
    ReferenceGenerator,
    SecondOrderModel,
    step_overshoot,
)


def _sweep(traj, duration: float, dt: float = 1e-3):
    return [traj.at(k * dt) for k in range(int(duration / dt) + 1)]


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_every_trajectory_is_continuous_in_position_and_velocity(name):
    traj = ReferenceConfig(trajectory=name).build()
    dt = 1e-4
    ks = _sweep(traj, 20.0, dt)
    vmax = max(traj.peak_speed, 1e-9)
    # Largest acceleration on any path here is v²/ρ_c on the square's arcs.
    amax = 0.06**2 / 0.015 * 1.01 + 0.06 * 8
    for a, b in itertools.pairwise(ks):
        # Position: a step never exceeds what the peak speed allows.
        assert math.dist(a.position, b.position) <= vmax * dt * 1.0001 + 1e-12
        # Velocity: a step never exceeds what a bounded acceleration allows.
        assert math.dist(a.velocity, b.velocity) <= amax * dt + 1e-12
        # The reported velocity is the derivative of the position.
        mid = tuple((pb - pa) / dt for pa, pb in zip(a.position, b.position, strict=True))
        avg = tuple((va + vb) / 2 for va, vb in zip(a.velocity, b.velocity, strict=True))
        assert math.dist(mid, avg) <= amax * dt


def test_circle_is_eq31():
    traj = ReferenceConfig(trajectory="circle", center=(0.01, -0.02)).build()
    for t in (0.0, 0.7, 3.1, 12.5):
        k = traj.at(t)
        assert k.position[0] == pytest.approx(0.01 + 0.06 * math.sin(t), abs=1e-15)
        assert k.position[1] == pytest.approx(-0.02 + 0.06 * math.sin(t + math.pi / 2), abs=1e-15)


def test_square_has_its_corners_rounded_and_closes():
    cfg = ReferenceConfig(trajectory="square", square_half_side=0.05, square_corner_radius=0.01)
    traj = cfg.build()
    perimeter = 4 * (2 * (0.05 - 0.01) + 0.5 * math.pi * 0.01)
    start, lap = traj.at(0.0), traj.at(perimeter / cfg.speed)
    assert math.dist(start.position, lap.position) < 1e-12
    # No point is farther from the centre than the rounded corner allows.
    far = max(math.hypot(*k.position) for k in _sweep(traj, perimeter / cfg.speed, 1e-3))
    assert far == pytest.approx(math.hypot(0.04, 0.04) + 0.01, rel=1e-6)
    assert all(
        math.hypot(*k.velocity) == pytest.approx(cfg.speed) for k in _sweep(traj, 5.0, 0.01)
    )


def test_minimum_jerk_segments_start_and_end_at_rest():
    pts = ((0.0, 0.0), (0.05, 0.0), (0.05, 0.04), (-0.03, 0.02))
    traj = MinimumJerk(pts, speed=0.05)
    starts = traj._starts
    for i, t in enumerate(starts):
        k = traj.at(t)
        assert math.dist(k.position, pts[i]) < 1e-12
        assert math.hypot(*k.velocity) < 1e-12
        assert math.hypot(*k.acceleration) < 1e-12
    # Peak speed of every segment is the configured speed (1.875 × mean).
    peak = max(math.hypot(*k.velocity) for k in _sweep(traj, traj.duration, 1e-3))
    assert peak == pytest.approx(0.05, rel=1e-4)
    assert traj.at(traj.duration + 5.0).position == pts[-1]


def test_reference_model_has_unit_dc_gain_and_the_analytic_overshoot():
    for zeta in (0.3, 0.5, 0.7):
        m = SecondOrderModel(omega=5.0, zeta=zeta)
        m.reset((0.0, 0.0))
        peak, t, dt = 0.0, 0.0, 0.01
        while t < 20.0:
            m.advance(lambda _t: (0.04, -0.02), t, t + dt)
            t += dt
            peak = max(peak, m.position[0])
        assert m.position[0] == pytest.approx(0.04, abs=1e-9)  # unit DC gain
        assert m.position[1] == pytest.approx(-0.02, abs=1e-9)
        assert peak / 0.04 - 1.0 == pytest.approx(step_overshoot(zeta), abs=2e-4)


@pytest.mark.parametrize(
    ("changes", "words"),
    [
        ({"trajectory": "bogus"}, "unknown"),
        ({"radius": 0.5}, "leaves the plate"),
        ({"waypoints": (0.0, 0.0, 0.3, 0.0)}, "leaves the plate"),
        ({"waypoints": (0.0, 0.0, 0.1)}, "flat list"),
        ({"h": 0.0}, "h must be > 0, got 0.0"),
        ({"h": float("nan")}, "h must be finite"),
        ({"radius": "0.05"}, "radius must be a number"),
        ({"radius": True}, "radius must be a number"),
        ({"model_omega": -1.0}, "model_omega"),
        ({"model_zeta": 0.0}, "model_zeta"),
        ({"model": "third_order"}, "unknown"),
        ({"square_corner_radius": 0.1}, "must not exceed"),
        ({"center": (0.0,)}, "2 entries"),
    ],
)
def test_invalid_configuration_is_rejected_with_its_reason(changes, words):
    with pytest.raises(ValueError, match=words):
        ReferenceConfig(**changes)


def _run(gen: ReferenceGenerator, t0: float, t1: float, h: float):
    out, t = [], t0
    while t <= t1 + 1e-12:
        out.append(gen.sample(t))
        t += h
    return out, t


@pytest.mark.parametrize("model", ["none", "second_order"])
@pytest.mark.parametrize("target", ["setpoint", "figure8", "square", "min_jerk"])
def test_switching_trajectory_is_bumpless(model, target):
    h = 0.02
    gen = ReferenceGenerator(ReferenceConfig(model=model), time_origin=0.0)
    before, t = _run(gen, 0.0, 2.3, h)
    new = ReferenceConfig(trajectory=target, model=model, setpoint=(0.03, -0.04))
    gen.configure(new, t)
    after, _ = _run(gen, t, t + 20.0, h)
    pts = [k.position for k in before + after]
    peak = max(new.build().peak_speed, ReferenceConfig().build().peak_speed)
    steps = [math.dist(a, b) for a, b in itertools.pairwise(pts)]
    assert max(steps) <= 1.5 * peak * h
    # The blend ends: the output is the new trajectory itself, or, through the
    # second-order model, settles on it once the path comes to rest.
    final = new.build().at(20.0)
    if model == "none":
        assert math.dist(after[-1].position, final.position) < 1e-9
    elif target in ("setpoint", "min_jerk"):
        assert math.dist(after[-1].position, final.position) < 1e-6


def _on_plate(position, extent) -> bool:
    return abs(position[0]) <= extent[0] + 1e-12 and abs(position[1]) <= extent[1] + 1e-12


@pytest.mark.parametrize(("old", "new"), list(itertools.permutations(TRAJECTORIES, 2)))
def test_every_switch_stays_on_the_plate(old, new):
    """The shipped paths, every ordered pair, 50 switch moments: the blended
    reference never leaves the plate (a gap-removal blend reached 1.5× the limit)."""
    h = 0.02
    extent = ReferenceConfig().plate_half_extent
    for i in range(50):
        t_switch = round(0.37 * i / h) * h  # spread over 18 s of the old path
        gen = ReferenceGenerator(ReferenceConfig(trajectory=old), time_origin=0.0)
        gen.sample(0.0)
        gen.sample(t_switch)
        blend_s = gen.configure(ReferenceConfig(trajectory=new), t_switch)
        assert blend_s >= ReferenceGenerator.MIN_BLEND_S
        t = t_switch
        while t <= t_switch + blend_s + h:
            k = gen.sample(t)
            assert _on_plate(k.position, extent), (old, new, t_switch, t, k.position)
            t += h


@pytest.mark.parametrize("new", ["circle", "square", "figure8"])
def test_switches_through_the_reference_model_stay_on_the_plate(new):
    h = 0.02
    extent = ReferenceConfig().plate_half_extent
    for t_switch in (1.0, 2.3, 4.1):
        gen = ReferenceGenerator(ReferenceConfig(trajectory="square", model="second_order"),
                                 time_origin=0.0)
        out, t = _run(gen, 0.0, t_switch, h)
        blend_s = gen.configure(ReferenceConfig(trajectory=new, model="second_order"), t)
        after, _ = _run(gen, t, t + blend_s + 1.0, h)
        assert all(_on_plate(k.position, extent) for k in out + after)


def test_a_switch_keeps_velocity_and_acceleration_continuous():
    h = 0.001
    gen = ReferenceGenerator(ReferenceConfig(trajectory="circle"), time_origin=0.0)
    before, t = _run(gen, 0.0, 1.7, h)
    gen.configure(ReferenceConfig(trajectory="square"), t)
    after, _ = _run(gen, t, t + 0.01, h)
    assert math.dist(before[-1].velocity, after[0].velocity) < 1e-3
    assert math.dist(before[-1].acceleration, after[0].acceleration) < 1e-2


@settings(max_examples=60, deadline=None)
@given(
    radius=st.floats(-1.0, 1.0),
    cx=st.floats(-0.2, 0.2),
    h=st.floats(-1.0, 1.0),
    zeta=st.floats(-2.0, 2.0),
)
def test_validation_only_ever_raises_value_error(radius, cx, h, zeta):
    try:
        cfg = ReferenceConfig(radius=radius, center=(cx, 0.0), h=h, model_zeta=zeta)
    except ValueError:
        return
    (x0, y0), (x1, y1) = cfg.build().extent()
    assert -0.15 <= x0 and x1 <= 0.15 and -0.115 <= y0 and y1 <= 0.115
    assert cfg.h > 0 and cfg.model_zeta > 0
