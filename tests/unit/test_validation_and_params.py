"""The one validation library and the parameter specs: what a value that enters any
model or node is held to. Each case is a value a user could type in a YAML file or
with ``ros2 param set``, and the answer they would get."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from ballplate_common import validation as v
from ballplate_common.params import (
    ParamSpec,
    check_value,
    dataclass_specs,
    dataclass_values,
    values_from_file,
)

# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize("value", [True, np.bool_(False), "0.05", b"1", None, [1.0], object()])
def test_finite_refuses_what_is_not_a_number_and_names_it(value):
    with pytest.raises(ValueError, match=r"^kappa must be a number"):
        v.finite("kappa", value)


@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan, 10**400])
def test_finite_refuses_infinities_and_overflow(value):
    with pytest.raises(ValueError, match=r"^kappa must be (finite|a number)"):
        v.finite("kappa", value)


@pytest.mark.parametrize("value, out", [(3, 3.0), (np.float32(0.5), 0.5), (-2.25, -2.25)])
def test_finite_gives_a_float(value, out):
    got = v.finite("kappa", value)
    assert got == out and type(got) is float


def test_positive_refuses_zero_and_negatives_with_the_unit():
    assert v.positive("h", 1e-9) == 1e-9
    with pytest.raises(ValueError, match=r"^h must be > 0 \(s\), got 0\.0$"):
        v.positive("h", 0.0, "s")
    with pytest.raises(ValueError, match=r"^h must be > 0, got -1\.0$"):
        v.positive("h", -1)


def test_non_negative_takes_zero_and_refuses_below():
    assert v.non_negative("delta", 0) == 0.0
    with pytest.raises(ValueError, match=r"^delta must be ≥ 0, got -1e-09$"):
        v.non_negative("delta", -1e-9)


def test_in_range_holds_both_ends_closed():
    assert v.in_range("zeta", 0.0, 0.0, 1.0) == 0.0
    assert v.in_range("zeta", 1.0, 0.0, 1.0) == 1.0
    for outside in (-1e-12, 1.0 + 1e-12):
        with pytest.raises(ValueError, match=r"^zeta must be in \[0, 1\], got "):
            v.in_range("zeta", outside, 0.0, 1.0)


def test_integer_takes_integral_floats_and_refuses_fractions():
    assert v.integer("n", 2.0) == 2 and type(v.integer("n", 2.0)) is int
    with pytest.raises(ValueError, match=r"^n must be an integer, got 2\.5$"):
        v.integer("n", 2.5)
    with pytest.raises(ValueError, match=r"^n must be a number"):
        v.integer("n", True)


def test_integer_bounds_each_on_their_own():
    assert v.integer("n", 1, low=1, high=3) == 1
    assert v.integer("n", 3, low=1, high=3) == 3
    assert v.integer("n", -50, high=3) == -50
    assert v.integer("n", 50, low=1) == 50
    with pytest.raises(ValueError, match=r"^n must be in \[1, 3\], got 0$"):
        v.integer("n", 0, low=1, high=3)
    with pytest.raises(ValueError, match=r"^n must be in \[1, 3\], got 4$"):
        v.integer("n", 4, low=1, high=3)
    with pytest.raises(ValueError, match=r"^n must be in \[None, 3\], got 4$"):
        v.integer("n", 4, high=3)
    with pytest.raises(ValueError, match=r"^n must be in \[1, None\], got 0$"):
        v.integer("n", 0, low=1)


def test_direction_is_plus_or_minus_one():
    assert v.direction(1) == 1 and v.direction(-1.0) == -1
    for bad in (0, 2, 0.5):
        with pytest.raises(ValueError, match=r"^servo_direction must be -1 or \+1, got "):
            v.direction(bad, "servo_direction")
    with pytest.raises(ValueError, match=r"^direction must be"):
        v.direction(3)


def test_boolean_is_strict():
    assert v.boolean("adapt", True) is True
    assert v.boolean("adapt", np.bool_(False)) is False
    for bad in (1, 0, "true", None):
        with pytest.raises(ValueError, match=r"^adapt must be a bool, got "):
            v.boolean("adapt", bad)


def test_choice_is_one_of_the_named_strings():
    assert v.choice("law", "pid", ("consecutive", "pid")) == "pid"
    with pytest.raises(ValueError, match=r"^law must be one of consecutive, pid; got 'lqr'$"):
        v.choice("law", "lqr", ("consecutive", "pid"))
    with pytest.raises(ValueError, match=r"^law must be one of"):
        v.choice("law", 1, ("consecutive", "pid"))


def test_float_tuple_checks_kind_length_and_each_entry():
    assert v.float_tuple("gains", [1, 2.5], 2) == (1.0, 2.5)
    assert v.float_tuple("gains", np.array([0.5, 1.5, 2.5]), 3) == (0.5, 1.5, 2.5)
    for not_a_sequence in ("12", b"12", 3.0, {1, 2}):
        with pytest.raises(ValueError, match=r"^gains must be a sequence of 2 numbers"):
            v.float_tuple("gains", not_a_sequence, 2)
    with pytest.raises(ValueError, match=r"^gains must have 2 entries \(kp, kd\), got 3"):
        v.float_tuple("gains", [1, 2, 3], 2, "kp, kd")
    with pytest.raises(ValueError, match=r"^gains must have 2 entries, got 1"):
        v.float_tuple("gains", [1], 2)
    with pytest.raises(ValueError, match=r"^gains\[1\] must be finite"):
        v.float_tuple("gains", [1, math.nan], 2)


def test_vec2_is_an_x_y_pair():
    assert v.vec2("center", (0.01, -0.02)) == (0.01, -0.02)
    assert v.vec2("center", iter([1, 2])) == (1.0, 2.0)
    assert v.vec2("center", np.array([3, 4])) == (3.0, 4.0)
    for bad in ("xy", 5.0, None):
        with pytest.raises(ValueError, match=r"^center must be 2 numbers \(x, y\)"):
            v.vec2("center", bad)
    with pytest.raises(ValueError, match=r"^center must have 2 entries \(x, y\), got 3"):
        v.vec2("center", [1, 2, 3])


# --------------------------------------------------------------------------- params


def test_check_value_is_as_strict_about_types_as_rclpy():
    spec = ParamSpec("kappa", 30.0, "gain")
    check_value(spec, 31.5)
    with pytest.raises(ValueError, match=r"is of type integer, expected double \(write 30\.0\)"):
        check_value(spec, 30)
    with pytest.raises(ValueError, match=r"is of type bool, expected double$"):
        check_value(spec, True)
    with pytest.raises(ValueError, match=r"is of type string, expected integer$"):
        check_value(ParamSpec("n", 3, "order"), "3")
    with pytest.raises(ValueError, match=r"is of type double, expected bool$"):
        check_value(ParamSpec("on", False, "switch"), 1.0)


def test_check_value_arrays_by_element_type_and_empty_arrays_fit_any():
    spec = ParamSpec("gains", [1.0, 2.0], "gains")
    check_value(spec, [3.0])
    check_value(spec, np.array([3.0, 4.0]))
    check_value(spec, [])
    check_value(ParamSpec("names", ["a"], "names"), [])
    with pytest.raises(ValueError, match=r"is of type integer array, expected double array"):
        check_value(spec, [1, 2])
    with pytest.raises(ValueError, match=r"is of type double, expected double array"):
        check_value(spec, 1.0)
    with pytest.raises(ValueError, match=r"expected double$"):
        check_value(ParamSpec("kappa", 30.0, "gain"), [])
    # An empty default is taken for a double array, as rcl does.
    check_value(ParamSpec("list", [], "any"), [1.0])


def test_check_value_choices_and_ranges():
    law = ParamSpec("law", "consecutive", "law", choices=("consecutive", "pid"))
    check_value(law, "pid")
    with pytest.raises(ValueError, match=r"^law = 'lqr' must be one of consecutive, pid$"):
        check_value(law, "lqr")
    bounded = ParamSpec("zeta", 0.5, "damping", min_value=0.0, max_value=1.0)
    check_value(bounded, 0.0)
    check_value(bounded, 1.0)
    with pytest.raises(ValueError, match=r"^zeta = 1\.5 must be in \[0, 1\]$"):
        check_value(bounded, 1.5)
    with pytest.raises(ValueError, match=r"^zeta = -0\.1 must be in \[0, 1\]$"):
        check_value(bounded, -0.1)
    below = ParamSpec("n", 3, "order", min_value=1)
    check_value(below, 10**6)
    with pytest.raises(ValueError, match=r"^n = 0 must be in \[1, inf\]$"):
        check_value(below, 0)
    above = ParamSpec("n", 3, "order", max_value=5)
    check_value(above, -(10**6))
    with pytest.raises(ValueError, match=r"^n = 6 must be in \[-inf, 5\]$"):
        check_value(above, 6)


@dataclass(frozen=True)
class _Law:
    gain: float = 2.0
    order: int = 3
    poles: tuple = (0.5, 1)
    names: tuple = ("a", "b")


DESCRIPTIONS = {"gain": "g", "order": "n", "poles": "p", "names": "labels"}


def test_dataclass_specs_take_defaults_from_the_dataclass_and_tuples_become_arrays():
    specs = dataclass_specs(_Law, DESCRIPTIONS, prefix="law.", read_only=True)
    assert [s.name for s in specs] == ["law.gain", "law.order", "law.poles", "law.names"]
    assert [s.default for s in specs] == [2.0, 3, [0.5, 1.0], ["a", "b"]]
    assert type(specs[2].default[1]) is float  # a double array, not an integer one
    assert [s.description for s in specs] == ["g", "n", "p", "labels"]
    assert all(s.read_only for s in specs)
    assert not any(s.read_only for s in dataclass_specs(_Law, DESCRIPTIONS))
    with pytest.raises(KeyError):
        dataclass_specs(_Law, {"gain": "g"})


def test_dataclass_values_build_the_dataclass_from_parameter_values():
    values = {"law.gain": 4.0, "law.order": 2, "law.poles": [0.1, 0.2],
              "law.names": np.array(["c", "d"]), "other": 1}
    out = dataclass_values(_Law, values, prefix="law.")
    assert out == {"gain": 4.0, "order": 2, "poles": (0.1, 0.2), "names": ("c", "d")}
    assert isinstance(out["poles"], tuple) and isinstance(out["names"], tuple)
    assert _Law(**out).poles == (0.1, 0.2)


SPECS = (ParamSpec("rate", 50.0, "Hz"), ParamSpec("law.gain", 1.0, "g", min_value=0.0),
         ParamSpec("law.name", "a", "n", choices=("a", "b")))


def test_values_from_file_layers_defaults_file_and_overrides(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("/**/controller:\n  ros__parameters:\n    rate: 100.0\n"
                 "    law:\n      gain: 2.0\n      name: b\n"
                 "other:\n  ros__parameters:\n    rate: 7.0\n")
    assert values_from_file(SPECS, None, "controller") == {
        "rate": 50.0, "law.gain": 1.0, "law.name": "a"}
    assert values_from_file(SPECS, f, "controller") == {
        "rate": 100.0, "law.gain": 2.0, "law.name": "b"}
    got = values_from_file(SPECS, f, "controller", {"law.gain": 3.0})
    assert got["law.gain"] == 3.0 and got["rate"] == 100.0
    assert values_from_file(SPECS, f, "other")["rate"] == 7.0


def test_values_from_file_matches_sections_with_or_without_a_namespace(tmp_path):
    for key in ("controller", "/controller", "/ns/controller", "/**/controller"):
        f = tmp_path / "p.yaml"
        f.write_text(f"{key}:\n  ros__parameters:\n    rate: 10.0\n")
        assert values_from_file(SPECS, f, "controller")["rate"] == 10.0, key
        assert values_from_file(SPECS, f, "troller")["rate"] == 50.0, key


def test_values_from_file_refuses_what_the_node_would_refuse(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("controller:\n  ros__parameters:\n    law:\n      gain: -1.0\n")
    with pytest.raises(ValueError, match=r"law.gain = -1.0 must be in"):
        values_from_file(SPECS, f, "controller")
    with pytest.raises(ValueError, match=r"law.name = 'c' must be one of a, b"):
        values_from_file(SPECS, None, "controller", {"law.name": "c"})
    # A name no spec declares is passed on, as rcl passes undeclared overrides.
    assert values_from_file(SPECS, None, "controller", {"x": "y"})["x"] == "y"


def test_values_from_file_takes_an_empty_file_and_a_section_without_parameters(tmp_path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert values_from_file(SPECS, empty, "controller")["rate"] == 50.0
    bare = tmp_path / "bare.yaml"
    bare.write_text("controller:\n  other_key: 1\nplant: 3\n")
    assert values_from_file(SPECS, bare, "controller")["rate"] == 50.0


def test_a_models_refusal_names_the_parameter_not_the_dataclass_field():
    from ballplate_common.params import dataclass_from_values, dataclass_specs
    from ballplate_sim.touchscreen import TouchScreenParams

    values = {s.name: s.default for s in dataclass_specs(
        TouchScreenParams, {f: "" for f in TouchScreenParams.__dataclass_fields__},
        prefix="screen.")}
    assert dataclass_from_values(TouchScreenParams, values, "screen.") == TouchScreenParams()
    values["screen.noise_std_m"] = -1.0
    with pytest.raises(ValueError) as bad:
        dataclass_from_values(TouchScreenParams, values, "screen.")
    assert str(bad.value).startswith("parameter screen.noise_std_m must be")
    assert "TouchScreenParams" not in str(bad.value)


def test_a_ranged_field_gives_its_descriptor_and_its_validation_one_range():
    """The plant's physical parameters: `ros2 param describe` shows the range the
    model itself refuses values outside of, and the offline tools refuse the same."""
    from ballplate_common.params import check_value, dataclass_from_values
    from ballplate_sim.plant import PlantParams

    specs = {s.name: s for s in dataclass_specs(
        PlantParams, {f: "" for f in PlantParams.__dataclass_fields__})}
    mass = specs["ball_mass_kg"]
    assert (mass.min_value, mass.max_value) == (1e-3, 10.0)
    assert specs["fidelity"].min_value is None  # a string: no range
    values = {name: s.default for name, s in specs.items()}
    values["ball_mass_kg"] = 12.0  # a bowling ball: > 0, yet not this rig's
    with pytest.raises(ValueError, match=r"^parameter ball_mass_kg must be in \[0.001, 10\] "
                                         r"\(got 12.0\)$"):
        dataclass_from_values(PlantParams, values)
    with pytest.raises(ValueError, match=r"ball_mass_kg = 12.0 must be in \[0.001, 10\]"):
        check_value(mass, 12.0)
    for name, spec in specs.items():  # every default lies inside its own range
        if spec.min_value is not None:
            assert spec.min_value <= spec.default <= spec.max_value, name
