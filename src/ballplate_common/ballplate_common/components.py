"""Equations written once for one system or a batch: the functions beyond arithmetic.

The plant's command path (``ballplate_sim.plant``), the touch screen's forward model
and every control law (``ballplate_control``) write their equations component by
component: each state component is a Python float for one system or an (N,) numpy
array for a batch of N, with arithmetic operators and the functions of an
:class:`Ops`. One rig or one
controller runs on floats (~30 ns an operation); a batch runs on arrays (~1 µs an
operation, whatever N). Both give the same bits (the batch tests check it): IEEE
arithmetic, sqrt and rounding are exact in either. (The plant's ODE, which needs sin,
cos and tanh, is compiled instead: ``ballplate_sim.plant_ode``.)

Branches become selections: ``where(condition, if_true, if_false)`` evaluates both
sides, so an equation must be safe to evaluate on the rows it does not select.
Powers are written as products (``x * x * x``), since numpy may take ``x ** 3``
through a SIMD kernel of its own where Python calls libm's pow.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

__all__ = ["ARRAY_OPS", "FLOAT_OPS", "Ops"]


class Ops(NamedTuple):
    """The functions the equations use beyond arithmetic, for one kind of operand."""

    sqrt: Callable[[Any], Any]
    where: Callable[[Any, Any, Any], Any]  # where(condition, if_true, if_false)
    clip: Callable[[Any, Any, Any], Any]
    rint: Callable[[Any], Any]  # round half to even
    isfinite: Callable[[Any], Any]
    not_: Callable[[Any], Any]  # logical not of a condition (``~`` on a bool is an int)


def _float_where(condition: bool, if_true: float, if_false: float) -> float:
    return if_true if condition else if_false


def _float_clip(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


def _float_rint(value: float) -> float:
    return float(round(value))  # round() on a float rounds half to even, like np.rint


FLOAT_OPS = Ops(math.sqrt, _float_where, _float_clip, _float_rint, math.isfinite,
                operator.not_)
ARRAY_OPS = Ops(np.sqrt, np.where, np.clip, np.rint, np.isfinite, np.logical_not)
