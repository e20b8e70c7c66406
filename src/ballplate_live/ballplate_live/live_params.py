"""ROS parameters as the Foxglove WebSocket protocol names and types them; no rclpy.

A node's parameter is ``<node>.<parameter>`` in Foxglove, ``/controller.consecutive.x.kappa``
say, as ``foxglove_bridge`` names it, so one layout works with either server. Node
names hold no dot and parameter names may, so the first dot splits the two.

The protocol carries JSON values: a number typed in a panel may come as ``3`` for a
double parameter. ``coerce`` turns it into what the parameter's ROS type takes, or
says why not; the node's own validation then accepts or refuses the value, with the
reason ``ros2 param set`` would print.
"""

from __future__ import annotations

import math
from typing import Any

import foxglove

SEPARATOR = "."

# rcl_interfaces/msg/ParameterType, mirrored so this module needs no ROS.
NOT_SET, BOOL, INTEGER, DOUBLE, STRING = 0, 1, 2, 3, 4
BYTE_ARRAY, BOOL_ARRAY, INTEGER_ARRAY, DOUBLE_ARRAY, STRING_ARRAY = 5, 6, 7, 8, 9
TYPE_NAMES = {BOOL: "bool", INTEGER: "integer", DOUBLE: "double", STRING: "string",
              BYTE_ARRAY: "byte array", BOOL_ARRAY: "bool array",
              INTEGER_ARRAY: "integer array", DOUBLE_ARRAY: "double array",
              STRING_ARRAY: "string array"}


def foxglove_name(node: str, parameter: str) -> str:
    """``/controller`` and ``consecutive.x.kappa`` → ``/controller.consecutive.x.kappa``."""
    return f"{node}{SEPARATOR}{parameter}"


def split_name(name: str) -> tuple[str, str]:
    """``/controller.consecutive.x.kappa`` → (``/controller``, ``consecutive.x.kappa``)."""
    node, sep, parameter = name.partition(SEPARATOR)
    if not (sep and node.startswith("/") and parameter):
        raise ValueError(f"{name!r} is not a parameter name of the form /node.parameter")
    return node, parameter


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _scalar(type_code: int, value: Any) -> Any:
    if type_code == BOOL and isinstance(value, bool):
        return value
    if type_code == STRING and isinstance(value, str):
        return value
    if type_code == DOUBLE and _number(value):
        return float(value)
    # A whole number typed as 3.0 is still the integer 3; 3.5 is not an integer.
    if type_code == INTEGER and _number(value) and math.isfinite(value) \
            and float(value).is_integer():
        return int(value)
    raise ValueError(f"{value!r} is not {_article(TYPE_NAMES[type_code])}")


def _article(type_name: str) -> str:
    return f"{'an' if type_name[0] in 'aeiou' else 'a'} {type_name}"


def coerce(type_code: int, value: Any) -> Any:
    """A protocol value as the Python value of a ROS parameter of ``type_code``, or
    ValueError with the reason."""
    if type_code in (BOOL, INTEGER, DOUBLE, STRING):
        return _scalar(type_code, value)
    item_type = {BOOL_ARRAY: BOOL, INTEGER_ARRAY: INTEGER, DOUBLE_ARRAY: DOUBLE,
                 STRING_ARRAY: STRING}.get(type_code)
    if item_type is None:
        raise ValueError(f"{_article(TYPE_NAMES.get(type_code, 'unset'))} parameter cannot "
                         "be set from Foxglove")
    if not isinstance(value, list):
        raise ValueError(f"{value!r} is not {_article(TYPE_NAMES[type_code])}")
    return [_scalar(item_type, v) for v in value]


def to_foxglove(name: str, type_code: int, value: Any) -> foxglove.Parameter | None:
    """A ROS parameter's value as a Foxglove parameter (None: one the protocol cannot
    show, a byte array). Doubles go as Python floats, which the SDK types Float64 (an
    empty list too, Float64Array), so 1.0 does not come back as 1. Arrays off the wire
    are ``array.array``, which the SDK would take for bytes: they go as lists."""
    if type_code == BYTE_ARRAY:
        return None
    if type_code == DOUBLE:
        return foxglove.Parameter(name, value=float(value))
    if type_code == DOUBLE_ARRAY:
        return foxglove.Parameter(name, value=[float(v) for v in value])
    if type_code == NOT_SET:
        return foxglove.Parameter(name)
    return foxglove.Parameter(name, value=list(value) if type_code > STRING else value)
