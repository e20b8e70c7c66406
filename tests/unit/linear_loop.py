"""The nominal linear plant in closed loop, for the controller unit tests.

Written independently of the controller modules on purpose: it is what they are
tested against.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from ballplate_control.law import NOMINAL_B_HAT


def plant_matrices(h: float, b: float = NOMINAL_B_HAT, tau: float = 0.0):
    """Exact ZOH model of one linearised axis, x = [pos, vel(, servo angle)], input θ.

    ẍ = −b·θ_s (30a) linearised; θ̇_s = (θ − θ_s)/τ when τ > 0. Written independently
    of the controller modules on purpose.
    """
    if tau > 0:
        Ac = np.array([[0, 1, 0], [0, 0, -b], [0, 0, -1 / tau]], dtype=float)
        Bc = np.array([0, 0, 1 / tau], dtype=float)
    else:
        Ac = np.array([[0, 1], [0, 0]], dtype=float)
        Bc = np.array([0, -b], dtype=float)
    n = len(Bc)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = Ac * h
    M[:n, n] = Bc * h
    X = scipy.linalg.expm(M)
    return X[:n, :n], X[:n, n]


def circle(t: float):
    """Paper (31) in the plate frame: radius 0.06 m, 1 rad/s, y leads x by π/2."""
    ym = (0.06 * math.sin(t), 0.06 * math.sin(t + math.pi / 2))
    return ym, (-ym[0], -ym[1])


def still(t: float):
    return (0.0, 0.0), (0.0, 0.0)


def run(ctrl, h, T, ref=still, tau=0.0, noise=0.0, x0=(0.0, 0.0), seed=1, b=NOMINAL_B_HAT,
        tilt_rad=(0.0, 0.0)):
    """Closed loop with the linear plant; returns (t, true error (N, 2), θ (N, 2)).

    ``tilt_rad``: a plate level error per axis, a constant ẍ = −(5/7) g sin(tilt) that
    enters like the servo angle does (same sign convention as (30a)).
    """
    A, B = plant_matrices(h, b, tau)
    # The tilt is the same as a constant servo angle offset of sin(tilt)·(5/7)g/b.
    offset = [math.sin(a) * (5.0 / 7.0) * 9.81 / b for a in tilt_rad]
    X = np.zeros((2, len(B)))
    X[:, 0] = x0
    rng = np.random.default_rng(seed)
    n = round(T / h)
    ts, errs, ths = np.arange(n) * h, np.empty((n, 2)), np.empty((n, 2))
    for k in range(n):
        t = ts[k]
        ym, ydd = ref(t)
        nz = rng.normal(0.0, noise, 2) if noise else (0.0, 0.0)
        th = ctrl.step(t, (X[0, 0] + nz[0], X[1, 0] + nz[1]), ym, ydd)
        errs[k] = (X[0, 0] - ym[0], X[1, 0] - ym[1])
        ths[k] = th
        X = X @ A.T + np.outer(np.add(th, offset), B)
    return ts, errs, ths


def rms_after(ts, errs, t0=5.0):
    e = errs[ts >= t0]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
