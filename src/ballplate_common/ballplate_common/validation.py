"""The one validation library of the project (pure Python, no ROS).

Every parameter dataclass (compensator, baselines, reference, plant, screen) and
every node's parameter callback checks values through these functions, so a value
is judged by the same rules wherever it enters.  Each raises ValueError with a
message that names the value and says why, so a node can hand ``str(error)`` back
as the reason a parameter change was rejected.

Numbers are numbers: ``bool``, ``str`` and ``bytes`` are refused where a number is
meant (``float("0.05")`` and ``float(True)`` would otherwise slip through).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

Vec2 = tuple[float, float]

_NOT_NUMBERS = (bool, np.bool_, str, bytes)


def finite(name: str, value: Any) -> float:
    """A finite real number, as float."""
    if isinstance(value, _NOT_NUMBERS):
        raise ValueError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {out!r}")
    return out


def positive(name: str, value: Any, unit: str = "") -> float:
    out = finite(name, value)
    if out <= 0.0:
        raise ValueError(f"{name} must be > 0{f' ({unit})' if unit else ''}, got {out!r}")
    return out


def non_negative(name: str, value: Any) -> float:
    out = finite(name, value)
    if out < 0.0:
        raise ValueError(f"{name} must be ≥ 0, got {out!r}")
    return out


def in_range(name: str, value: Any, low: float, high: float) -> float:
    out = finite(name, value)
    if not low <= out <= high:
        raise ValueError(f"{name} must be in [{low:g}, {high:g}], got {out!r}")
    return out


def integer(name: str, value: Any, low: int | None = None, high: int | None = None) -> int:
    """An integral number (2 or 2.0, not 2.5 or True), optionally within [low, high]."""
    out = finite(name, value)
    if out != int(out):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    out_int = int(out)
    if (low is not None and out_int < low) or (high is not None and out_int > high):
        raise ValueError(f"{name} must be in [{low}, {high}], got {out_int}")
    return out_int


def direction(value: Any, name: str = "direction") -> int:
    out = finite(name, value)
    if out not in (-1.0, 1.0):
        raise ValueError(f"{name} must be -1 or +1, got {value!r}")
    return int(out)


def boolean(name: str, value: Any) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"{name} must be a bool, got {value!r}")


def choice(name: str, value: Any, choices: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}; got {value!r}")
    return value


def float_tuple(name: str, value: Any, length: int, what: str = "") -> tuple[float, ...]:
    """A sequence of exactly ``length`` finite numbers, as a tuple of floats."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ValueError(
            f"{name} must be a sequence of {length} numbers{f' ({what})' if what else ''}, "
            f"got {value!r}"
        )
    items = tuple(value)
    if len(items) != length:
        raise ValueError(
            f"{name} must have {length} entries{f' ({what})' if what else ''}, "
            f"got {len(items)}: {list(items)!r}"
        )
    return tuple(finite(f"{name}[{i}]", v) for i, v in enumerate(items))


def vec2(name: str, values: Iterable) -> Vec2:
    """An (x, y) pair of finite numbers."""
    if isinstance(values, (str, bytes)) or not isinstance(values, (Iterable, np.ndarray)):
        raise ValueError(f"{name} must be 2 numbers (x, y), got {values!r}")
    x, y = float_tuple(name, list(values), 2, "x, y")
    return (x, y)
