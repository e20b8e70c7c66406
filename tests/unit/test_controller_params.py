"""The controller node's parameters as `ros2 param list/describe` shows them, and the
one validation that turns a set of values into the laws' parameters (pure Python)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from ballplate_control.algorithms import (
    ALGORITHMS,
    COMMON_FIELDS,
    FIELD_RANGES,
    build_config,
    controller_specs,
)
from ballplate_control.baselines import LQRParams, PIDParams
from ballplate_control.compensator import CompensatorParams


# Built anew in each test, not read from the import-time SPECS: a change to how the
# specs are built then shows in these tests.
def specs():
    return controller_specs()


def by_name():
    return {s.name: s for s in controller_specs()}


def names():
    return tuple(s.name for s in controller_specs())


def _defaults() -> dict:
    return {s.name: s.default for s in specs()}


def test_every_law_field_is_a_parameter_per_axis_and_shared_fields_appear_once():
    assert len(names()) == len(set(names()))
    for algo, (params_cls, _) in ALGORITHMS.items():
        for f in dataclasses.fields(params_cls):
            if f.name in COMMON_FIELDS:
                assert f.name in by_name() and not any(
                    n.endswith(f".{f.name}") for n in names()), f.name
            else:
                for axis in ("x", "y"):
                    assert f"{algo}.{axis}.{f.name}" in by_name()


def test_shared_fields_are_those_every_law_has():
    every = set.intersection(*({f.name for f in dataclasses.fields(p)}
                               for p, _ in ALGORITHMS.values()))
    assert set(COMMON_FIELDS) <= every
    assert {"h", "direction", "u_limit_rad", "b_hat"} <= set(COMMON_FIELDS)


def test_defaults_are_the_dataclass_defaults_and_tuples_are_double_arrays():
    per_axis = [s for s in specs() if s.name.split(".")[0] in ALGORITHMS]
    assert per_axis
    for spec in per_axis:
        algo, _, field_name = spec.name.split(".")
        value = getattr(ALGORITHMS[algo][0](), field_name)
        if isinstance(value, tuple):
            assert spec.default == list(value)
            assert all(type(v) is float for v in spec.default), spec.name
        else:
            assert spec.default == value and type(spec.default) is type(value), spec.name
    shared = CompensatorParams()
    for name in COMMON_FIELDS:
        if name != "direction":
            assert by_name()[name].default == getattr(shared, name), name
    assert by_name()["direction"].default == [int(shared.direction)] * 2
    assert all(type(v) is int for v in by_name()["direction"].default)


def test_descriptions_name_the_law_and_the_axis():
    assert by_name()["consecutive.y.sigma"].description.startswith("consecutive, y axis: ")
    assert "eq. (5)" in by_name()["consecutive.y.sigma"].description
    assert by_name()["pid.x.kp"].description == "pid, x axis: proportional gain (rad/m)"
    assert by_name()["h"].description == "sample period of the discrete law (s)"
    assert all(s.description for s in specs())


def test_ranges_and_choices_are_what_ros2_param_describe_shows():
    assert (by_name()["consecutive.x.rho"].min_value, by_name()["consecutive.x.rho"].max_value) \
        == (2, 4)
    assert (by_name()["lqr.y.r_u"].min_value, by_name()["lqr.y.r_u"].max_value) == (1e-9, 1e12)
    assert (by_name()["u_limit_rad"].min_value, by_name()["u_limit_rad"].max_value) \
        == (1e-3, math.pi / 2)
    for spec in specs():
        field = spec.name.split(".")[-1]
        if field in FIELD_RANGES and spec.name not in ("sync_timeout_s",):
            assert (spec.min_value, spec.max_value) == FIELD_RANGES[field], spec.name
    assert by_name()["consecutive.x.discretization"].choices == ("euler", "zoh")
    assert set(by_name()["pid.y.anti_windup"].choices) == {
        "conditional", "back_calculation", "none"}
    assert "none" in by_name()["pid.y.anti_windup"].description
    assert by_name()["consecutive.x.c"].choices == ()
    assert by_name()["algorithm"].choices == ("consecutive", "pid", "lqr")
    assert by_name()["reference_sync"].choices == ("auto", "exact", "stamp", "latest")
    timeout = by_name()["sync_timeout_s"]
    assert (timeout.min_value, timeout.max_value) == (0.0, 600.0)


def test_only_the_sample_period_is_read_only():
    # h sizes the law's discretisation and the reference's grid for the node's life.
    assert [s.name for s in specs() if s.read_only] == ["h"]


def test_a_polynomial_given_as_a_list_reaches_the_law_as_a_tuple():
    # ROS parameters arrive as lists; the frozen law parameters hold tuples, so a
    # config compares equal to the same gains however they were given.
    values = _defaults()
    values["consecutive.x.d"] = [1.0, 0.4]
    px, _ = build_config(values).params["consecutive"]
    assert px.d == (1.0, 0.4) and isinstance(px.d, tuple)


def test_the_defaults_build_every_law_on_both_axes():
    cfg = build_config(_defaults())
    assert cfg.algorithm == "consecutive" and cfg.reference_sync == "auto"
    assert cfg.sync_timeout_s == 10.0 and cfg.measurement_bound_m == (0.172, 0.134)
    assert cfg.h == 0.02 and type(cfg.h) is float
    for algo, cls in (("consecutive", CompensatorParams), ("pid", PIDParams),
                      ("lqr", LQRParams)):
        px, py = cfg.params[algo]
        assert isinstance(px, cls) and isinstance(py, cls)


def test_shared_values_reach_every_law_and_direction_goes_per_axis():
    values = _defaults()
    values.update({"u_limit_rad": 0.3, "h": 0.01, "direction": [1, -1],
                   "pid.y.kp": 2.5, "consecutive.x.c": [7.0], "algorithm": "pid"})
    cfg = build_config(values)
    assert cfg.algorithm == "pid" and cfg.h == 0.01
    for px, py in cfg.params.values():
        assert px.u_limit_rad == py.u_limit_rad == 0.3 and px.h == 0.01
        assert (px.direction, py.direction) == (1, -1)
    assert cfg.params["pid"][1].kp == 2.5 and cfg.params["pid"][0].kp == PIDParams().kp
    assert cfg.params["consecutive"][0].c == (7.0,)


@pytest.mark.parametrize("change, message", [
    ({"algorithm": "mpc"}, r"^algorithm 'mpc' is unknown; choose one of consecutive, pid, lqr$"),
    ({"reference_sync": "soon"}, r"^reference_sync must be one of auto, exact, stamp, latest$"),
    ({"direction": [1]}, r"^direction must have 2 elements \(x, y\), got 1$"),
    ({"direction": [1, 1, 1]}, r"^direction must have 2 elements"),
    ({"lqr.y.r_u": -1.0}, r"^lqr\.y: "),
    ({"pid.x.kp": -1.0}, r"^pid\.x: "),
    ({"sync_timeout_s": -0.1}, r"^sync_timeout_s = -0\.1 must be ≥ 0$"),
    ({"sync_timeout_s": math.inf}, r"^sync_timeout_s = inf must be ≥ 0$"),
    ({"sync_timeout_s": math.nan}, r"^sync_timeout_s = nan must be ≥ 0$"),
    ({"measurement_bound_m": [0.1, 0.0]}, r"must be > 0 on both axes$"),
    ({"measurement_bound_m": [-0.1, 0.2]}, r"must be > 0 on both axes$"),
    ({"measurement_bound_m": [0.1]}, r"^measurement_bound_m must have 2 entries"),
])
def test_build_config_refuses_with_a_reason(change, message):
    values = _defaults()
    values.update(change)
    with pytest.raises(ValueError, match=message):
        build_config(values)


def test_build_config_takes_a_zero_sync_timeout():
    values = _defaults()
    values["sync_timeout_s"] = 0.0
    assert build_config(values).sync_timeout_s == 0.0
