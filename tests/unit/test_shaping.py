"""The measurement's path to every law: outlier gate and approach (ballplate_control.shaping)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ballplate_control.algorithms import ALGORITHMS
from ballplate_control.baselines import LQRParams, PIDParams
from ballplate_control.compensator import default_params
from ballplate_control.shaping import MAX_REJECTED, Approach, MeasurementGate
from ballplate_sim.uncertainty import nominal_variant
from ballplate_studies.robustness import ControllerSet, run_batch

H = 0.02
LAWS = {"consecutive": default_params(2), "pid": PIDParams(), "lqr": LQRParams()}


def controller(algo: str, **fields):
    p = LAWS[algo].replace(**fields)
    return ALGORITHMS[algo][1](p, p)


def test_gate_drops_a_spike_and_keeps_the_track():
    gate = MeasurementGate(0.008, H)
    ys = [0.001 * k for k in range(20)]  # 0.05 m/s
    assert all(gate.accept(y) for y in ys)
    assert not gate.accept(ys[-1] + 0.05 * H + 0.02)  # a 20 mm jump for one sample
    assert gate.accept(ys[-1] + 2 * 0.05 * H)          # the next reading is on the track
    assert gate.total_rejected == 1


def test_gate_follows_a_ball_that_really_moved_after_max_rejected():
    gate = MeasurementGate(0.008, H)
    for _ in range(10):
        assert gate.accept(0.0)
    verdicts = [gate.accept(0.05) for _ in range(MAX_REJECTED + 3)]
    assert verdicts == [False] * MAX_REJECTED + [True] * 3


def test_gate_reset_forgets_the_track():
    gate = MeasurementGate(0.008, H)
    for _ in range(10):
        assert gate.accept(0.0)
    assert not gate.accept(0.05) and gate.rejected == 1
    gate.reset()
    assert gate.rejected == 0
    assert gate.accept(0.05)        # believed at once: a new track starts here
    assert gate.accept(0.051)
    assert not gate.accept(0.0)     # now the old position is the outlier
    assert gate.total_rejected == 2


def test_gate_off_passes_everything():
    gate = MeasurementGate(0.0, H)
    assert all(gate.accept(y) for y in (0.0, 1.0, -1.0, 0.0))


def test_approach_path_peaks_at_the_set_acceleration_and_ends_at_the_error():
    app = Approach(0.3)
    app.start(1.0, 0.1)
    duration = math.sqrt(10 / math.sqrt(3) * 0.1 / 0.3)
    ts = 1.0 + np.linspace(0.0, duration, 2001)
    shaped = [app.shape(t, 0.1, 0.0) for t in ts[:-1]]
    e_seen = np.array([e for e, _ in shaped])
    accel = np.array([a for _, a in shaped])
    assert e_seen[0] == 0.0  # the path starts at the ball
    assert np.all(np.diff(e_seen) >= 0.0)
    assert np.max(np.abs(accel)) == pytest.approx(0.3, rel=1e-4)
    assert app.shape(ts[-1], 0.1, 0.0) == (0.1, 0.0)  # done: the law sees e itself


@pytest.mark.parametrize("algo", sorted(LAWS))
def test_a_spike_kicks_the_servo_only_without_the_gate(algo):
    def kick(gate_m: float) -> float:
        c = controller(algo, outlier_gate_m=gate_m)
        for k in range(100):
            u = c.step(k * H, (0.0, 0.0), (0.0, 0.0))
        spiked = c.step(100 * H, (0.02, 0.0), (0.0, 0.0))
        return abs(spiked[0] - u[0])

    assert kick(0.0) > 0.05      # a 20 mm spike moves the servo by several degrees
    assert kick(0.008) == 0.0    # gated: the command is held


@pytest.mark.parametrize("algo", sorted(LAWS))
def test_acquisition_far_off_starts_without_a_kick_only_with_the_approach(algo):
    def first_command(accel: float) -> float:
        c = controller(algo, approach_accel=accel)
        return abs(c.step(0.0, (0.1, 0.0), (0.0, 0.0))[0])

    assert first_command(0.0) > 0.3    # 10 cm of error at once: (nearly) saturated
    assert first_command(0.3) == 0.0   # the law's target starts at the ball


def test_approach_restarts_when_the_ball_is_reacquired():
    c = controller("consecutive", approach_accel=0.3)
    c.step(0.0, (0.1, 0.0), (0.0, 0.0))
    for k in range(1, 20):  # no contact for longer than the lost timeout
        c.step(k * H, None, (0.0, 0.0))
    assert c.lost
    assert c.step(20 * H, (-0.08, 0.0), (0.0, 0.0)) == (0.0, 0.0)


def test_the_gate_holds_a_light_ball_whose_screen_spikes():
    # A ball half the nominal mass presses the screen below its low-pressure threshold:
    # readings jump by 10–30 mm (ballplate_sim.touchscreen). Same law, gate off and on.
    light = nominal_variant(seed=3, noise_std_m=0.0005)
    light = light.__class__(**{**light.__dict__,
                               "plant": light.plant.scaled(ball_mass=0.5)})
    p = default_params(2, feedforward=True)
    worst = {}
    for gate in (0.0, 0.008):
        q = p.replace(outlier_gate_m=gate)
        res = run_batch(ControllerSet("x", "consecutive", q, q), [light], 20.0)
        worst[gate] = float(res.max_mm[0])
    assert worst[0.008] < 0.5 * worst[0.0], worst
