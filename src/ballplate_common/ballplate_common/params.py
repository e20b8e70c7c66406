"""Parameter specifications, independent of ROS (pure Python).

A :class:`ParamSpec` says what a node declares: name, default, description, range.
The nodes turn them into declared parameters with descriptors; tools that run the
same models without ROS (the offline loop, benchmarks) read the same specs and the
same YAML files, so both see identical values.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter: default, description and the range ROS tools show."""

    name: str
    default: Any
    description: str
    min_value: float | None = None
    max_value: float | None = None
    read_only: bool = False
    choices: tuple[str, ...] = ()


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        items = list(value.tolist() if hasattr(value, "tolist") else value)
        return (_type_name(items[0]) if items else "double") + " array"
    return type(value).__name__


def check_value(spec: ParamSpec, value: Any) -> None:
    """The checks ROS applies to a parameter value, plus choices (ValueError with reason).

    Types are strict as in rclpy: ``30`` for a double parameter is refused, as the
    node would refuse it, so the offline tools and the nodes agree on every file.
    """
    expected, got = _type_name(spec.default), _type_name(value)
    empty_array = got.endswith("array") and not list(value)
    if got != expected and not (empty_array and expected.endswith("array")):
        hint = f" (write {float(value)!r})" if (expected, got) == ("double", "integer") else ""
        raise ValueError(f"{spec.name} = {value!r} is of type {got}, expected {expected}{hint}")
    if spec.choices and value not in spec.choices:
        raise ValueError(f"{spec.name} = {value!r} must be one of {', '.join(spec.choices)}")
    if expected in ("integer", "double") and (spec.min_value is not None
                                             or spec.max_value is not None):
        lo = -math.inf if spec.min_value is None else spec.min_value
        hi = math.inf if spec.max_value is None else spec.max_value
        if not lo <= value <= hi:
            raise ValueError(f"{spec.name} = {value!r} must be in [{lo:g}, {hi:g}]")


# The key of a dataclass field's metadata that holds its (low, high) range: one
# range, checked by the dataclass's own validation and shown in the ROS descriptor.
RANGE_KEY = "ballplate.range"


def ranged(default: Any, low: float, high: float) -> Any:
    """A dataclass field whose value must lie in [low, high]: the parameter's range
    in its ROS descriptor and in the dataclass's validation (``check_ranges``)."""
    return dataclasses.field(default=default, metadata={RANGE_KEY: (low, high)})


def check_ranges(obj: Any) -> None:
    """ValueError ``<Class>.<field> must be in [low, high] (got v)`` for the first
    field of the dataclass ``obj`` outside the range its field declares (``ranged``)."""
    for f in dataclasses.fields(obj):
        bounds = f.metadata.get(RANGE_KEY)
        value = getattr(obj, f.name)
        if bounds is not None and not bounds[0] <= value <= bounds[1]:
            raise ValueError(f"{type(obj).__name__}.{f.name} must be in "
                             f"[{bounds[0]:g}, {bounds[1]:g}] (got {value!r})")


def dataclass_specs(
    cls, descriptions: dict[str, str], prefix: str = "", read_only: bool = False
) -> tuple[ParamSpec, ...]:
    """One ParamSpec per field of a validated parameter dataclass.

    Defaults come from the dataclass itself, so the model's defaults and the node's
    cannot drift apart; tuples become ROS arrays.  Every field needs a description.
    """
    default = cls()
    specs = []
    for f in dataclasses.fields(cls):
        value = getattr(default, f.name)
        if isinstance(value, tuple):
            value = [float(v) if isinstance(v, (int, float)) else v for v in value]
        low, high = f.metadata.get(RANGE_KEY, (None, None))
        specs.append(ParamSpec(prefix + f.name, value, descriptions[f.name], low, high,
                               read_only=read_only))
    return tuple(specs)


def dataclass_from_values(cls, values: dict[str, Any], prefix: str = "") -> Any:
    """``cls`` built from parameter values; a ValueError that names a field of ``cls``
    (``PlantParams.ball_mass_kg must be > 0``) names the parameter instead
    (``parameter screen.noise_std_m must be …``), as every other refusal does."""
    try:
        return cls(**dataclass_values(cls, values, prefix))
    except ValueError as exc:
        text, head = str(exc), f"{cls.__name__}."
        if text.startswith(head):
            text = f"parameter {prefix}{text[len(head):]}"
        raise ValueError(text) from None


def dataclass_values(cls, values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """The constructor arguments of ``cls`` from parameter values (arrays → tuples)."""
    out = {}
    for f in dataclasses.fields(cls):
        v = values[prefix + f.name]
        out[f.name] = tuple(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v
    return out


def node_sections(data: Any, node_name: str) -> list[dict[str, Any]]:
    """The ``ros__parameters`` of each section of a parsed ROS parameters file that
    names ``node_name``, with or without a namespace wildcard (``/**/controller``,
    ``controller``), in file order."""
    if not isinstance(data, dict):
        return []
    out = []
    for key, section in data.items():
        if str(key).strip("/").split("/")[-1] == node_name and isinstance(section, dict):
            params = section.get("ros__parameters", {})
            if isinstance(params, dict):
                out.append(params)
    return out


def values_from_file(
    specs, params_file: str | Path | Sequence[str | Path] | None, node_name: str,
    overrides: dict | None = None
) -> dict[str, Any]:
    """What a node would run with: spec defaults < its section of a ROS params file
    (or of each file of a sequence, later ones winning, as repeated --params-file) <
    ``overrides`` (like ``-p name:=value``).  Sections are matched by node name, with
    or without a namespace wildcard (``/**/controller``, ``controller``)."""
    specs = {s.name: s for s in specs}
    values = {name: s.default for name, s in specs.items()}
    files = ([] if params_file is None else [params_file]
             if isinstance(params_file, (str, Path)) else list(params_file))
    for path in files:
        for section in node_sections(yaml.safe_load(Path(path).read_text()), node_name):
            values.update(_flatten(section))
    values.update(overrides or {})
    for name, value in values.items():
        if name in specs:
            check_value(specs[name], value)
    return values


def _flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    """Nested YAML mappings are dotted parameter names, as rcl reads them."""
    flat = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            flat.update(_flatten(v, f"{prefix}{k}."))
        else:
            flat[f"{prefix}{k}"] = v
    return flat
