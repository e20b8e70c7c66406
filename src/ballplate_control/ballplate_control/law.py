"""What every control law shares (pure Python): the interface the controller node
drives, the parameter fields every law has, and the x/y pair that runs one law per axis.

- :class:`PlateController`: the two-axis protocol (step, reset, bumpless_from,
  set_params, saturated, lost). The consecutive compensator
  (``ballplate_control.compensator``) and both baselines (``ballplate_control.baselines``)
  implement it, so the node can switch between them live.
- :class:`LawParams`: the fields every law's per-axis parameter set has (sample time,
  direction, servo limit, lost timeout, feed-forward, b̂, and the two shaping options
  of ``ballplate_control.shaping``), validated here once. Each law's parameter
  dataclass inherits it and adds its own fields; ``ballplate_control.algorithms``
  makes each of these one top-level parameter of the node.
- :class:`AxisPairController`: two independent axis laws (the decentralised control
  (4) of the paper) behind :class:`PlateController`, each fed through its own outlier
  gate and approach path.

Sign convention of every law: the control u is in the frame with a positive
high-frequency gain, ë = b̂·u − ÿ_m, and the servo command is θ = direction·u; with
direction = −1 a positive servo angle accelerates the ball to −x ((30a)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Protocol, runtime_checkable

from ballplate_common.components import FLOAT_OPS, Ops
from ballplate_common.validation import boolean as _boolean
from ballplate_common.validation import direction as _direction
from ballplate_common.validation import positive as _positive
from ballplate_control.shaping import Approach, MeasurementGate, shaping_fields

Pair = tuple[float, float]  # (x, y): positions (m), commands (rad)

__all__ = [
    "ARM_TO_LINK_RATIO",
    "G_MPS2",
    "NOMINAL_B_HAT",
    "AxisPairController",
    "LawParams",
    "PlateController",
    "hold_output",
]

G_MPS2 = 9.81
#: Nominal r_arm / L of the servo-arm-to-plate linkage (sin α = (r_arm/L) sin θ).
ARM_TO_LINK_RATIO = 0.2
#: Nominal ball acceleration per servo angle, m/s² per rad: from (30a) linearised,
#: |ẍ| = (5/7) g sin α for a solid ball, sin α ≈ (r_arm/L) θ.
NOMINAL_B_HAT = 5.0 / 7.0 * G_MPS2 * ARM_TO_LINK_RATIO


@runtime_checkable
class PlateController(Protocol):
    """What the controller node drives; the compensator and both baselines implement it."""

    @property
    def saturated(self) -> tuple[bool, bool]:
        """Per axis: the last output was clipped to the servo limit."""
        ...

    @property
    def lost(self) -> bool:
        """No measurement for longer than the timeout: the plate is held level."""
        ...

    def step(self, t: float, y: Pair | None, y_m: Pair, ydd_m: Pair) -> Pair:
        """t: sample time (s); y: measured ball position (m) or None if no measurement
        this tick; returns servo angle commands (rad), already saturated."""
        ...

    def reset(self) -> None: ...

    def bumpless_from(self, u_prev: Pair, t: float, y: Pair, y_m: Pair,
                      ydd_m: Pair = (0.0, 0.0)) -> None:
        """Initialise the state so that a step at this sample outputs u_prev."""
        ...

    def set_params(self, params_x: Any, params_y: Any = None) -> None:
        """Apply an accepted parameter set at the next sample."""
        ...


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class LawParams:
    """The fields every law's parameter set has; constructing it validates them.

    Field checks come from ballplate_common.validation (the project's one library);
    every problem is a ValueError that names the field, its value and the reason, so
    the node can hand str(exc) back as the rejection reason of a parameter set.
    Accepted values are stored normalised (numbers as float, direction as int).

    ==================  ==========  ==================================================
    field               unit        meaning
    ==================  ==========  ==================================================
    h                   s           sample time of the discrete law
    direction           –           θ = direction·u; −1: +θ accelerates the ball to −x
    u_limit_rad         rad         servo angle command limit (symmetric)
    lost_timeout_s      s           no measurement this long → level plate, hold
    feedforward         –           add u_ff = ÿ_m / b̂ (off reproduces the paper)
    b_hat               m/s²/rad    nominal |ball acceleration| per servo angle
    outlier_gate_m      m           drop readings this far from the track; 0 = off
    approach_accel      m/s²        acquire along a path of this peak accel.; 0 = off
    ==================  ==========  ==================================================

    A law's parameter dataclass inherits these fields and calls
    ``super().__post_init__()`` among its own checks.
    """

    h: float = 0.02
    direction: int = -1
    u_limit_rad: float = 0.35
    lost_timeout_s: float = 0.2
    feedforward: bool = False
    b_hat: float = NOMINAL_B_HAT
    outlier_gate_m: float = 0.0  # ballplate_control.shaping
    approach_accel: float = 0.0  # ballplate_control.shaping

    def __post_init__(self) -> None:
        self._store({
            "h": _positive("h", self.h, "s"),
            "direction": _direction(self.direction),
            "u_limit_rad": _positive("u_limit_rad", self.u_limit_rad, "rad"),
            "lost_timeout_s": _positive("lost_timeout_s", self.lost_timeout_s, "s"),
            "feedforward": _boolean("feedforward", self.feedforward),
            "b_hat": _positive("b_hat", self.b_hat, "m/s² per rad"),
            **shaping_fields(self),
        })

    def _store(self, values: dict[str, Any]) -> None:
        """Write validated, normalised values into the frozen instance."""
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# --------------------------------------------------------------------------- both axes


class AxisLaw:
    """What every law's axis keeps beside its own state: the last command, whether it
    saturated, and the lost-ball bookkeeping (no measurement for ``lost_timeout_s``:
    level the plate and hold until the next one)."""

    def __init__(self) -> None:
        self._clear_output()

    def _clear_output(self) -> None:
        """Lost, plate level: the start state, and the state after reset()."""
        self._theta = 0.0
        self._t_last = -math.inf
        self.saturated = False
        self.lost = True

    @property
    def params(self):
        """The parameter set in force (a pending one applies at the next step)."""
        return self._p

    @property
    def output(self) -> float:
        """Last servo angle command (rad)."""
        return self._theta

    def _no_measurement(self, t: float, timeout: float) -> bool:
        """Hold the last command (see :func:`hold_output`); True if the ball was lost now."""
        self.lost, self._theta, self.saturated, went_lost = hold_output(
            FLOAT_OPS, self.lost, self._t_last, t, timeout, self._theta, self.saturated)
        return went_lost


def hold_output(ops: Ops, lost: Any, t_last: Any, t: float, timeout: Any, theta: Any,
                saturated: Any) -> tuple[Any, Any, Any, Any]:
    """A sample without a measurement, for every law: the last command θ is held until
    ``timeout`` after the last measurement (at ``t_last``); then the plate is levelled
    (θ = 0) and the axis is lost until a measurement re-acquires it.

    Returns (lost, θ, saturated, went_lost), ``went_lost`` true where the ball was
    lost at this sample (on floats or arrays, ``ops`` to match).
    """
    went_lost = ops.where(lost, False, t - t_last > timeout)
    return (ops.where(went_lost, True, lost), ops.where(went_lost, 0.0, theta),
            ops.where(went_lost, False, saturated), went_lost)


class AxisPairController:
    """Two independent axis controllers behind the :class:`PlateController` interface.

    Subclasses set ``axis_type`` (a class taking one parameter set and offering
    ``step(t, e, ydd_m)``, ``reset()``, ``bumpless_from(theta, t, e, ydd_m)``,
    ``set_params(p)``, ``params``, ``saturated``, ``lost``) and ``params_type`` (a
    :class:`LawParams` subclass).
    """

    axis_type: type = type(None)
    params_type: type = type(None)

    def __init__(self, params_x: Any = None, params_y: Any = None) -> None:
        px = params_x if params_x is not None else self.params_type()
        py = params_y if params_y is not None else px
        self.x = self.axis_type(px)
        self.y = self.axis_type(py)
        # The measurement's path to each law (ballplate_control.shaping): outlier gate
        # and approach path, per axis, from the fields every law's parameter set has.
        self._gates = (MeasurementGate(px.outlier_gate_m, px.h),
                       MeasurementGate(py.outlier_gate_m, py.h))
        self._approaches = (Approach(px.approach_accel), Approach(py.approach_accel))

    @property
    def outliers_rejected(self) -> int:
        """Readings the outlier gates dropped so far (both axes)."""
        return self._gates[0].total_rejected + self._gates[1].total_rejected

    @property
    def params(self) -> tuple[Any, Any]:
        return (self.x.params, self.y.params)

    @property
    def saturated(self) -> tuple[bool, bool]:
        return (self.x.saturated, self.y.saturated)

    @property
    def lost(self) -> bool:
        return self.x.lost or self.y.lost

    def step(
        self,
        t: float,
        y: tuple[float, float] | None,
        y_m: tuple[float, float],
        ydd_m: tuple[float, float] = (0.0, 0.0),
    ) -> tuple[float, float]:
        """t: sample time (s); y: measured ball position (m) or None (no measurement this
        tick); y_m, ydd_m: reference position (m) and acceleration (m/s²).
        Returns the servo angle commands (rad), already saturated."""
        if y is None:
            return (self.x.step(t, None, ydd_m[0]), self.y.step(t, None, ydd_m[1]))
        return (
            self._axis_step(0, self.x, t, y[0], y_m[0], ydd_m[0]),
            self._axis_step(1, self.y, t, y[1], y_m[1], ydd_m[1]),
        )

    def _axis_step(self, i: int, axis: Any, t: float, y: float, y_m: float,
                   ydd_m: float) -> float:
        gate, approach = self._gates[i], self._approaches[i]
        if not (math.isfinite(y) and gate.accept(y)):
            theta = axis.step(t, None, ydd_m)  # an outlier is handled as a dropout
        else:
            e = y - y_m
            if axis.lost:  # this sample (re)acquires the ball: the path starts here
                approach.start(t, e)
            e, ydd_m = approach.shape(t, e, ydd_m)
            theta = axis.step(t, e, ydd_m)
        if axis.lost:
            gate.reset()
        return theta

    def reset(self) -> None:
        """Start state: both axes lost (plate level) until the next measurement."""
        self.x.reset()
        self.y.reset()
        for gate in self._gates:
            gate.reset()

    def bumpless_from(
        self,
        u_prev: tuple[float, float],
        t: float,
        y: tuple[float, float],
        y_m: tuple[float, float],
        ydd_m: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        """Initialise the state so that a step at this sample (same t, y, y_m, ydd_m)
        outputs u_prev (servo angles, rad; clipped to the limits) — live switch.
        With ``approach_accel`` on, the approach path starts at this sample."""
        for i, axis in enumerate((self.x, self.y)):
            self._gates[i].reset()
            self._approaches[i].start(t, y[i] - y_m[i])
            e, ydd = self._approaches[i].shape(t, y[i] - y_m[i], ydd_m[i])
            axis.bumpless_from(u_prev[i], t, e, ydd)

    def set_params(self, params_x: Any, params_y: Any = None) -> None:
        """Accepted (already validated) sets take effect at the next step; params_y
        defaults to params_x. Wrong types raise TypeError before anything changes."""
        py = params_y if params_y is not None else params_x
        for p in (params_x, py):
            if not isinstance(p, self.params_type):
                raise TypeError(
                    f"expected {self.params_type.__name__}, got {type(p).__name__}"
                )
        self.x.set_params(params_x)
        self.y.set_params(py)
        for gate, approach, p in zip(self._gates, self._approaches, (params_x, py)):  # noqa: B905
            gate.gate_m, gate.h = p.outlier_gate_m, p.h
            approach.accel = p.approach_accel
