"""What every law does with a measurement before it sees an error (pure Python).

Two options shared by the compensator and both baselines (fields of
``ballplate_control.law.LawParams``, which every law's parameter set inherits, so one
setting treats every law alike; ``ballplate_control.law.AxisPairController`` runs them
per axis), both extensions beyond the paper and both off (0) by default, which leaves
every law exactly as it was:

- **Outlier gate** (``outlier_gate_m``). A 4-wire screen under a light ball reads
  with little pressure and then jumps by centimetres for a sample (contact
  resistance; ``ballplate_sim.touchscreen``). A linear law turns such a jump straight
  into a servo kick. The gate tracks the ball per axis with an α-β filter and treats a
  reading further than the gate from the filter's one-step prediction as missing
  (the law holds its command and freezes its observer, exactly as for a contact
  dropout). At most ``MAX_REJECTED`` readings in a row are dropped; the next one is
  believed and restarts the filter, so a ball that really moved (a hand) is followed.
- **Approach** (``approach_accel``, m/s²). A ball picked up anywhere on the plate
  starts with an error of up to a plate's width; a law tuned for low noise gain then
  saturates and overshoots off the edge. On acquisition (the first measurement, the
  first after the ball was lost, or a live switch of law) the error the law sees is
  measured from a moving target that starts at the ball and joins the reference along
  a minimum-jerk path, e' = e − o·s(τ), with o the error at acquisition, s going from
  1 to 0 over a duration D chosen so the path's peak acceleration is
  ``approach_accel`` (D = √(10/√3 · |o| / a)); the path's acceleration o·s̈ is added to
  ÿ_m, so the feed-forward, where on, carries it too. Once τ ≥ 1 the law sees e itself.
  Each axis has its own path (the laws are per axis): on a diagonal pick-up the axis
  with the larger error takes longer, so the path is not a straight line.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ballplate_common.components import FLOAT_OPS, Ops
from ballplate_common.validation import non_negative

__all__ = ["MAX_REJECTED", "Approach", "MeasurementGate", "approach_shape", "approach_start",
           "gate_update", "shaping_fields"]

#: Readings dropped in a row before the gate believes the next one (60 ms at 20 ms,
#: well inside every law's 0.2 s lost timeout).
MAX_REJECTED = 3
#: α-β gains of the gate's tracker, a Benedict–Bordner pair (β = α²/(2 − α)): it
#: follows the ball's accelerations (≤ 0.5 m/s²: a lag of well under 1 mm at 20 ms)
#: and smooths the reading noise in the prediction.
GATE_ALPHA = 0.5
GATE_BETA = GATE_ALPHA**2 / (2.0 - GATE_ALPHA)
#: Peak acceleration of the minimum-jerk path 10τ³ − 15τ⁴ + 6τ⁵ is this × o / D².
_MIN_JERK_PEAK = 10.0 / math.sqrt(3.0)


def shaping_fields(params: Any) -> dict[str, float]:
    """Validate a parameter set's two shaping fields; returns them normalised."""
    return {"outlier_gate_m": non_negative("outlier_gate_m", params.outlier_gate_m),
            "approach_accel": non_negative("approach_accel", params.approach_accel)}


class MeasurementGate:
    """One axis' outlier gate; ``gate_m`` = 0 passes every reading."""

    def __init__(self, gate_m: float, h: float) -> None:
        self.gate_m = gate_m
        self.h = h
        self.rejected = 0       # readings dropped in a row
        self.total_rejected = 0
        self._tracking = False
        self._x = 0.0
        self._v = 0.0

    def reset(self) -> None:
        """Forget the track (the ball was lost): the next reading is believed."""
        self._tracking = False
        self.rejected = 0

    def accept(self, y: float) -> bool:
        """True if the reading y (m) is to be used; False if it is an outlier."""
        if not self.gate_m:
            return True
        dropped, self._x, self._v, self.rejected = gate_update(
            FLOAT_OPS, self.gate_m, self.h, self._tracking, self._x, self._v, self.rejected, y)
        self._tracking = True
        self.total_rejected += int(dropped)
        return not dropped


class Approach:
    """One axis' approach path; ``accel`` = 0 (off) leaves the error as it is."""

    def __init__(self, accel: float) -> None:
        self.accel = accel
        self._offset = 0.0
        self._t0 = 0.0
        self._duration = 0.0

    def start(self, t: float, e: float) -> None:
        """Acquisition at time t (s) with error e (m): the path starts at the ball."""
        if not self.accel:
            self._duration = 0.0
            return
        self._offset, self._t0, self._duration = approach_start(FLOAT_OPS, self.accel, t, e)

    def shape(self, t: float, e: float, ydd_m: float) -> tuple[float, float]:
        """(e', ÿ_m') at time t: the error from the path and the path's acceleration."""
        if not self._duration:
            return e, ydd_m
        e, ydd_m, self._duration = approach_shape(FLOAT_OPS, self._offset, self._t0,
                                                  self._duration, t, e, ydd_m)
        return e, ydd_m


# The equations, written once on components (floats for one axis, (N,) arrays for a
# batch; ballplate_common.components): the classes above run them on floats,
# ballplate_control.batch on arrays.


def gate_update(ops: Ops, gate_m: float, h: float, tracking: Any, x: Any, v: Any,
                rejected: Any, y: Any) -> tuple[Any, Any, Any, Any]:
    """One reading y through an α-β gate of half-width ``gate_m`` > 0.

    Returns (dropped, x, v, rejected): a reading further than the gate from the
    prediction x + v h is dropped (the track coasts) unless ``MAX_REJECTED`` were
    dropped in a row; then, or without a track, the reading restarts it.
    """
    predicted = x + v * h
    residual = y - predicted
    far = abs(residual) > gate_m
    dropped = tracking & far & (rejected < MAX_REJECTED)
    restart = ops.not_(tracking) | (far & ops.not_(dropped))
    x_new = ops.where(dropped, predicted,
                      ops.where(restart, y, predicted + GATE_ALPHA * residual))
    v_new = ops.where(dropped, v, ops.where(restart, 0.0, v + GATE_BETA * residual / h))
    return dropped, x_new, v_new, ops.where(dropped, rejected + 1, 0)


def approach_start(ops: Ops, accel: float, t: Any, e: Any) -> tuple[Any, Any, Any]:
    """(offset, t0, duration) of a path that starts at the ball (error e at time t) and
    peaks at ``accel`` > 0; duration 0 (no path) for a zero or non-finite error."""
    with np.errstate(invalid="ignore"):  # the rows with no path are not selected
        duration = ops.sqrt(_MIN_JERK_PEAK * abs(e) / accel)
    return e, t, ops.where(ops.isfinite(e) & (e != 0.0), duration, 0.0)


def approach_shape(ops: Ops, offset: Any, t0: Any, duration: Any, t: Any, e: Any,
                   ydd_m: Any) -> tuple[Any, Any, Any]:
    """(e', ÿ_m', duration) at time t along the path, e' = e − o·s(τ); the duration
    becomes 0 (the path ends) once τ ≥ 1."""
    on = duration != 0.0
    span = ops.where(on, duration, 1.0)
    tau = (t - t0) / span
    on = on & (tau < 1.0)
    tau = ops.clip(tau, 0.0, 1.0)
    s = 1.0 - tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * (tau * tau))
    s_dd = -tau * (60.0 - 180.0 * tau + 120.0 * (tau * tau)) / (span * span)
    return (ops.where(on, e - offset * s, e), ops.where(on, ydd_m + offset * s_dd, ydd_m),
            ops.where(on, duration, 0.0))
