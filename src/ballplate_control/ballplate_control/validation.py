"""Small value checks shared by every validated parameter set (pure Python).

Each raises ValueError with a message that names the value and says why, so a node
can hand ``str(error)`` back as the reason a parameter change was rejected.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

Vec2 = tuple[float, float]


def finite(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value} is not a finite number")
    return value


def positive(name: str, value) -> float:
    value = finite(name, value)
    if value <= 0.0:
        raise ValueError(f"{name} = {value} must be > 0")
    return value


def vec2(name: str, values: Iterable) -> Vec2:
    values = list(values)
    if len(values) != 2:
        raise ValueError(f"{name} must have 2 elements (x, y), got {len(values)}")
    return (finite(f"{name}[0]", values[0]), finite(f"{name}[1]", values[1]))
