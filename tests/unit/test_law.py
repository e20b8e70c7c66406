"""What every law shares (ballplate_control.law): the checks of the parameter fields
every law has, and the two-axis interface the controller node switches between live."""

from __future__ import annotations

import math

import linear_loop
import numpy as np
import pytest
from linear_loop import circle

from ballplate_control.algorithms import ALGORITHMS
from ballplate_control.baselines import LQRController, LQRParams, PIDController, PIDParams
from ballplate_control.compensator import ConsecutiveCompensator, default_params
from ballplate_control.law import NOMINAL_B_HAT, LawParams, PlateController

#: Every registered law's parameter dataclass, and the shared fields on their own.
BUILDERS = {"shared": LawParams, **{law: params for law, (params, _) in ALGORITHMS.items()}}


# --------------------------------------------------------------------------- shared fields


@pytest.mark.parametrize("law", sorted(BUILDERS))
@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"h": 0.0}, r"h must be > 0 \(s\), got 0\.0"),
        ({"h": -0.02}, r"h must be > 0 \(s\), got -0\.02"),
        ({"h": math.nan}, r"h must be finite, got nan"),
        ({"direction": 0}, r"direction must be -1 or \+1, got 0"),
        ({"direction": 2}, r"direction must be -1 or \+1, got 2"),
        ({"u_limit_rad": -0.1}, r"u_limit_rad must be > 0 \(rad\), got -0\.1"),
        ({"lost_timeout_s": 0.0}, r"lost_timeout_s must be > 0 \(s\), got 0\.0"),
        ({"feedforward": "yes"}, r"feedforward must be a bool, got 'yes'"),
        ({"feedforward": 1}, r"feedforward must be a bool, got 1"),
        ({"b_hat": "1.4"}, r"b_hat must be a number, got str '1\.4'"),
        ({"b_hat": 0.0}, r"b_hat must be > 0 \(m/s² per rad\), got 0\.0"),
        ({"outlier_gate_m": -0.1}, r"outlier_gate_m must be ≥ 0, got -0\.1"),
        ({"approach_accel": -0.1}, r"approach_accel must be ≥ 0, got -0\.1"),
    ],
)
def test_every_law_rejects_a_bad_shared_field_with_the_same_reason(law, fields, message):
    with pytest.raises(ValueError, match=rf"^{message}$"):
        BUILDERS[law](**fields)


@pytest.mark.parametrize("law", sorted(BUILDERS))
def test_every_law_keeps_the_shared_fields_normalised(law):
    # What the node's parameter layer may hand over: ±1.0 for an integer, numpy scalars.
    p = BUILDERS[law](direction=1.0, h=np.float64(0.01), feedforward=np.bool_(True),
                      outlier_gate_m=0, approach_accel=np.float32(0.5))
    assert p.direction == 1 and type(p.direction) is int
    assert type(p.h) is float and p.h == 0.01
    assert p.feedforward is True
    assert type(p.outlier_gate_m) is float and type(p.approach_accel) is float
    assert (p.u_limit_rad, p.lost_timeout_s, p.b_hat) == (0.35, 0.2, NOMINAL_B_HAT)


# --------------------------------------------------------------------------- both axes

#: Per law: a set in force, a different one to switch to, and how far the output may
#: move one sample after a bumpless start on the new set (same ball).
PENDING = {  # every law in ALGORITHMS needs its entry
    "consecutive": (default_params(2), default_params(3, kappa=8.0), 0.02),
    "pid": (PIDParams(), PIDParams(kp=20.0), 0.05),
    "lqr": (LQRParams(), LQRParams(q_pos=300.0), 0.05),
}


@pytest.mark.parametrize("law", sorted(ALGORITHMS))
def test_bumpless_from_applies_a_pending_set_first(law):
    old, new, drift = PENDING[law]
    ctrl = ALGORITHMS[law][1](old)
    for k in range(10):
        ctrl.step(0.02 * k, (0.01, -0.01), (0.0, 0.0))
    ctrl.set_params(new)
    u_prev, y = (0.1, -0.1), (0.012, -0.012)
    ctrl.bumpless_from(u_prev, 0.2, y, (0.0, 0.0))
    assert ctrl.params[0] is new and ctrl.params[1] is new
    assert ctrl.step(0.2, y, (0.0, 0.0)) == pytest.approx(u_prev, abs=1e-12)
    assert ctrl.step(0.22, y, (0.0, 0.0)) == pytest.approx(u_prev, abs=drift)  # and it runs on


@pytest.mark.parametrize("law", sorted(ALGORITHMS))
def test_a_dropout_right_after_a_switch_holds_for_the_timeout_then_levels(law):
    ctrl = ALGORITHMS[law][1]()
    ctrl.step(0.0, (0.5, -0.5), (0.0, 0.0))
    assert ctrl.saturated == (True, True)
    u_prev = (0.1, -0.05)
    ctrl.bumpless_from(u_prev, 0.0, (0.01, 0.0), (0.0, 0.0))
    assert ctrl.lost is False
    assert ctrl.x.output == 0.1
    assert ctrl.step(0.2, None, (0.0, 0.0)) == u_prev  # exactly lost_timeout_s: still held
    assert ctrl.step(0.21, None, (0.0, 0.0)) == (0.0, 0.0)
    assert ctrl.lost is True and ctrl.saturated == (False, False)


def test_switching_between_all_three_is_bumpless():
    """The node's live switch: compensator → PID → LQR → compensator, mid-circle."""
    ctrls = [ConsecutiveCompensator(), PIDController(), LQRController()]
    active = 0
    A, B = linear_loop.plant_matrices(0.02, NOMINAL_B_HAT, 0.03)  # 30 ms servo lag
    X = np.zeros((2, 3))
    last = (0.0, 0.0)
    for k in range(600):
        t = 0.02 * k
        ym, ydd = circle(t)
        y = (X[0, 0], X[1, 0])
        if k in (200, 350, 500):
            nxt = (active + 1) % 3
            ctrls[nxt].bumpless_from(last, t, y, ym, ydd)
            active = nxt
            u = ctrls[active].step(t, y, ym, ydd)
            assert u == pytest.approx(last, abs=1e-12)
        else:
            u = ctrls[active].step(t, y, ym, ydd)
        last = u
        X = X @ A.T + np.outer(u, B)
    assert math.hypot(X[0, 0] - ym[0], X[1, 0] - ym[1]) < 0.01


@pytest.mark.parametrize("law", sorted(ALGORITHMS))
def test_every_controller_satisfies_the_protocol(law):
    assert isinstance(ALGORITHMS[law][1](), PlateController)
