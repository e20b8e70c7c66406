"""Every law stepped on N plants at once, as arrays (pure Python, no rclpy).

The studies run one gain set on a batch of plants (``ballplate_studies.robustness``).
:class:`BatchController` is the arrays form of
:class:`ballplate_control.law.AxisPairController`: per axis the outlier gate, the
approach path and the law, each row one plant's controller. It holds no equation of
its own: the gate and the path are ``ballplate_control.shaping``'s functions, the laws
``ballplate_control.compensator``'s and ``ballplate_control.baselines``'s, the lost-ball
rule ``ballplate_control.law.hold_output``, the same functions the one-axis classes run
on floats (``ballplate_common.components``). What is here is only which rows take which
path at a sample, so row i of a batch gives the bits of the one-plant controller fed
row i's samples (a test checks it on every parameter set config/ holds).

At a sample each row is one of:

- not called (no measurement reached the controller: a contact dropout in lockstep):
  nothing changes, as when the one-plant controller is not stepped;
- called without a usable reading (non-finite, or dropped by the outlier gate): the
  law holds its command (``hold_output``);
- called with a reading: the law's measured sample.

Live parameter changes and bumpless switches are the node's (the one-axis classes);
a batch runs one parameter set from its start state.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ballplate_common.components import ARRAY_OPS as OPS
from ballplate_control import baselines, compensator
from ballplate_control.law import LawParams, hold_output
from ballplate_control.shaping import approach_shape, approach_start, gate_update

__all__ = ["BATCH_AXES", "BatchController"]


def _pick(rows: np.ndarray, if_true: Any, if_false: Any) -> Any:
    return np.where(rows, if_true, if_false)


class _BatchAxis:
    """What every law's axis keeps per row: last command, saturation, lost-ball state."""

    def __init__(self, params: LawParams, n: int) -> None:
        self.params = params
        self.theta = np.zeros(n)
        self.saturated = np.zeros(n, dtype=bool)
        self.lost = np.ones(n, dtype=bool)
        self.t_last = np.full(n, -np.inf)

    def step(self, t: float, called: np.ndarray, use: np.ndarray, e: np.ndarray,
             ydd_m: np.ndarray) -> np.ndarray:
        """One sample; ``e`` and ``ydd_m`` matter only on the ``use`` rows."""
        held = called & ~use
        lost_h, theta_h, sat_h, went_lost = hold_output(
            OPS, self.lost, self.t_last, t, self.params.lost_timeout_s, self.theta,
            self.saturated)
        theta_m, sat_m = self._advance(use, held, went_lost, theta_h,
                                       np.where(use, e, 0.0), ydd_m)
        self.theta = _pick(use, theta_m, _pick(held, theta_h, self.theta))
        self.saturated = _pick(use, sat_m, _pick(held, sat_h, self.saturated))
        self.lost = _pick(use, False, _pick(held, lost_h, self.lost))
        self.t_last = _pick(use, t, self.t_last)
        return self.theta

    def _advance(self, use: np.ndarray, held: np.ndarray, went_lost: np.ndarray,
                 theta_held: np.ndarray, e: np.ndarray,
                 ydd_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The law's own state at this sample (``theta_held``: the held rows' command);
        returns the measured rows' (θ, saturated)."""
        raise NotImplementedError


class _CompensatorAxis(_BatchAxis):
    def __init__(self, params: compensator.CompensatorParams, n: int) -> None:
        super().__init__(params, n)
        self.co = compensator.CompensatorCoefficients(params)
        self.xi = tuple(np.zeros(n) for _ in range(self.co.n))
        self.q = np.zeros(n)
        self.kappa_hat = np.full(n, self.co.kappa)

    def _advance(self, use, held, went_lost, theta_held, e, ydd_m):
        xi = compensator.acquire(OPS, self.lost, self.xi, e)
        theta, saturated, xi, q, kappa_hat = compensator.sample(
            self.co, OPS, xi, self.q, self.kappa_hat, e, ydd_m)
        self.xi = tuple(_pick(use, new, old) for new, old in zip(xi, self.xi, strict=True))
        self.kappa_hat = _pick(use, kappa_hat, self.kappa_hat)
        # A ball lost at this sample levels the plate: nothing of the old tilt is held.
        self.q = _pick(use, q, _pick(held & went_lost, 0.0, self.q))
        return theta, saturated


class _PIDAxis(_BatchAxis):
    def __init__(self, params: baselines.PIDParams, n: int) -> None:
        super().__init__(params, n)
        self.co = baselines.PIDCoefficients(params)
        self.i, self.df, self.e_prev = np.zeros(n), np.zeros(n), np.zeros(n)

    def _advance(self, use, held, went_lost, theta_held, e, ydd_m):
        e_prev, df = baselines.pid_acquire(OPS, self.lost, self.e_prev, self.df, e)
        theta, saturated, i, df = baselines.pid_sample(self.co, OPS, self.i, df, e_prev, e,
                                                       ydd_m)
        self.i, self.df = _pick(use, i, self.i), _pick(use, df, self.df)
        self.e_prev = _pick(use, e, self.e_prev)
        return theta, saturated


class _LQRAxis(_BatchAxis):
    def __init__(self, params: baselines.LQRParams, n: int) -> None:
        super().__init__(params, n)
        self.co = baselines.LQRCoefficients(params, baselines.lqr_design(params))
        self.xbar = tuple(np.zeros(n) for _ in range(self.co.n))

    def step(self, t, called, use, e, ydd_m):
        # The one-axis law takes a non-finite ÿ_m as 0, on either path.
        return super().step(t, called, use, e, np.where(np.isfinite(ydd_m), ydd_m, 0.0))

    def _advance(self, use, held, went_lost, theta_held, e, ydd_m):
        xbar = baselines.lqr_acquire(OPS, self.lost, self.xbar, e)
        theta, saturated, xbar = baselines.lqr_sample(self.co, OPS, xbar, e, ydd_m)
        # Without a measurement the model coasts on the held command.
        coasted = baselines.lqr_predict(self.co, self.xbar, theta_held, ydd_m)
        self.xbar = tuple(_pick(use, m, _pick(held, c, old))
                          for m, c, old in zip(xbar, coasted, self.xbar, strict=True))
        return theta, saturated


#: The batched axis of each algorithm of ``ballplate_control.algorithms``.
BATCH_AXES: dict[str, type[_BatchAxis]] = {
    "consecutive": _CompensatorAxis, "pid": _PIDAxis, "lqr": _LQRAxis,
}


class _Gate:
    """One axis' outlier gates, a row per plant (``shaping.gate_update``)."""

    def __init__(self, gate_m: float, h: float, n: int) -> None:
        self.gate_m, self.h = gate_m, h
        self.tracking = np.zeros(n, dtype=bool)
        self.x, self.v = np.zeros(n), np.zeros(n)
        self.rejected = np.zeros(n, dtype=np.int64)
        self.total_rejected = 0

    def accept(self, rows: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Which of ``rows`` (readings y, finite there) pass; the others keep their track."""
        if not self.gate_m:
            return rows
        dropped, x, v, rejected = gate_update(OPS, self.gate_m, self.h, self.tracking,
                                              self.x, self.v, self.rejected,
                                              np.where(rows, y, 0.0))
        dropped &= rows
        self.x, self.v = _pick(rows, x, self.x), _pick(rows, v, self.v)
        self.rejected = _pick(rows, rejected, self.rejected)
        self.tracking = self.tracking | rows
        self.total_rejected += int(dropped.sum())
        return rows & ~dropped

    def reset(self, rows: np.ndarray) -> None:
        self.tracking = self.tracking & ~rows
        self.rejected = _pick(rows, 0, self.rejected)


class _Approach:
    """One axis' approach paths, a row per plant (``shaping.approach_start/shape``)."""

    def __init__(self, accel: float, n: int) -> None:
        self.accel = accel
        self.offset, self.t0, self.duration = np.zeros(n), np.zeros(n), np.zeros(n)

    def shape(self, t: float, starting: np.ndarray, use: np.ndarray, e: np.ndarray,
              ydd_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(e', ÿ_m') on the ``use`` rows; the ``starting`` rows start a path first."""
        if not self.accel:
            return e, np.full(e.shape, ydd_m)
        offset, t0, duration = approach_start(OPS, self.accel, t, e)
        self.offset = _pick(starting, offset, self.offset)
        self.t0 = _pick(starting, t0, self.t0)
        self.duration = _pick(starting, duration, self.duration)
        e_s, ydd_s, duration = approach_shape(OPS, self.offset, self.t0, self.duration,
                                              t, e, ydd_m)
        self.duration = _pick(use, duration, self.duration)
        return _pick(use, e_s, e), _pick(use, ydd_s, ydd_m)


class BatchController:
    """N controllers of one gain set (``algorithm`` of ``ballplate_control.algorithms``
    with its x and y parameter sets), stepped at once; each starts lost, plate level."""

    def __init__(self, algorithm: str, params_x: LawParams, params_y: LawParams | None,
                 n: int) -> None:
        if algorithm not in BATCH_AXES:
            raise ValueError(f"algorithm must be one of {sorted(BATCH_AXES)}, got {algorithm!r}")
        if n < 1:
            raise ValueError(f"a batch needs at least one plant, got n = {n}")
        py = params_y if params_y is not None else params_x
        axis = BATCH_AXES[algorithm]
        self.axes = (axis(params_x, n), axis(py, n))
        self.gates = tuple(_Gate(p.outlier_gate_m, p.h, n) for p in (params_x, py))
        self.approaches = tuple(_Approach(p.approach_accel, n) for p in (params_x, py))
        self.n = n

    @property
    def lost(self) -> np.ndarray:
        """Per row: either axis is lost (the plate is held level there)."""
        return self.axes[0].lost | self.axes[1].lost

    @property
    def outliers_rejected(self) -> int:
        return self.gates[0].total_rejected + self.gates[1].total_rejected

    def step(self, t: float, called: np.ndarray, y: np.ndarray, y_m: tuple[float, float],
             ydd_m: tuple[float, float]) -> np.ndarray:
        """t: sample time (s); ``called`` (N,) bool: the rows that have a measurement
        this sample; y (N, 2): measured positions (m), used on those rows; y_m, ydd_m:
        the reference (m, m/s²), the same for every row. Returns (N, 2) servo angle
        commands (rad), already saturated; rows not called keep their last command."""
        out = np.empty((self.n, 2))
        for i, (axis, gate, approach) in enumerate(zip(self.axes, self.gates,
                                                       self.approaches, strict=True)):
            yi = np.asarray(y[:, i], dtype=float)
            finite = called & np.isfinite(yi)
            use = gate.accept(finite, yi)
            e = np.where(use, yi - y_m[i], 0.0)
            e, ydd = approach.shape(t, use & axis.lost, use, e, ydd_m[i])
            out[:, i] = axis.step(t, called, use, e, ydd)
            gate.reset(called & axis.lost)
        return out
