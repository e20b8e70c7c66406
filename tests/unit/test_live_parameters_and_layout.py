"""The live view's pure parts: parameter names and values as the Foxglove protocol
carries them, and the shipped layout."""

from __future__ import annotations

import array
import json
import re
import sys
from pathlib import Path

import foxglove
import pytest

from ballplate_common.topics import CONTRACT_TYPES
from ballplate_live import layout, live_params
from ballplate_live.live_params import (
    BOOL,
    BOOL_ARRAY,
    BYTE_ARRAY,
    DOUBLE,
    DOUBLE_ARRAY,
    INTEGER,
    INTEGER_ARRAY,
    NOT_SET,
    STRING,
    STRING_ARRAY,
)

SHIPPED = Path(__file__).resolve().parents[2] / "config" / "foxglove" / "ballplate.json"


def test_a_parameter_is_named_as_foxglove_bridge_names_it():
    name = live_params.foxglove_name("/plate2/controller", "consecutive.x.kappa")
    assert name == "/plate2/controller.consecutive.x.kappa"
    assert live_params.split_name(name) == ("/plate2/controller", "consecutive.x.kappa")


@pytest.mark.parametrize("name", ["kappa", "controller.kappa", "/controller.", "/controller"])
def test_a_name_without_a_node_and_a_parameter_is_refused(name):
    with pytest.raises(ValueError, match=re.escape("/node.parameter")):
        live_params.split_name(name)


@pytest.mark.parametrize(("type_code", "value", "expected"), [
    (DOUBLE, 3, 3.0), (DOUBLE, 2.5, 2.5), (INTEGER, 4, 4), (INTEGER, 4.0, 4),
    (BOOL, True, True), (STRING, "circle", "circle"),
    (DOUBLE_ARRAY, [1, 0.5], [1.0, 0.5]), (INTEGER_ARRAY, [1, 2.0], [1, 2]),
    (STRING_ARRAY, ["a"], ["a"]),
])
def test_a_protocol_value_becomes_the_parameters_ros_type(type_code, value, expected):
    got = live_params.coerce(type_code, value)
    assert got == expected and type(got) is type(expected)
    if isinstance(got, list):
        assert [type(v) for v in got] == [type(v) for v in expected]


@pytest.mark.parametrize(("type_code", "value", "reason"), [
    (DOUBLE, "fast", "'fast' is not a double"), (DOUBLE, True, "True is not a double"),
    (INTEGER, 2.5, "2.5 is not an integer"), (BOOL, 1, "1 is not a bool"),
    (STRING, 3, "3 is not a string"), (DOUBLE_ARRAY, 1.0, "1.0 is not a double array"),
    (INTEGER_ARRAY, [1, 1.5], "1.5 is not an integer"),
    (BYTE_ARRAY, [1], "a byte array parameter cannot be set from Foxglove"),
    (NOT_SET, 1, "an unset parameter cannot be set from Foxglove"),
])
def test_a_value_of_the_wrong_type_is_refused_with_the_reason(type_code, value, reason):
    with pytest.raises(ValueError, match=re.escape(reason)):
        live_params.coerce(type_code, value)


def test_doubles_keep_their_type_on_the_way_out():
    p = live_params.to_foxglove("/controller.h", DOUBLE, 1)
    assert (p.name, p.type, p.get_value()) == ("/controller.h", foxglove.ParameterType.Float64,
                                               1.0)
    for value in ([1, 2], array.array("d", [1.0, 2.0]), []):
        arr = live_params.to_foxglove("/controller.v", DOUBLE_ARRAY, value)
        assert arr.type == foxglove.ParameterType.Float64Array
        assert arr.get_value() == [float(v) for v in value]


def test_every_other_value_goes_out_as_the_node_has_it():
    # Arrays off the wire are array.array: they must not go as bytes.
    cases = [(INTEGER, 3, 3), (BOOL, True, True), (STRING, "circle", "circle"),
             (INTEGER_ARRAY, array.array("q", [1, -2]), [1, -2]),
             (BOOL_ARRAY, [True, False], [True, False]), (STRING_ARRAY, ["a", "b"], ["a", "b"])]
    for type_code, value, expected in cases:
        p = live_params.to_foxglove("/c.n", type_code, value)
        assert (p.name, p.get_value()) == ("/c.n", expected), type_code
    unset = live_params.to_foxglove("/c.u", NOT_SET, None)
    assert (unset.name, unset.get_value()) == ("/c.u", None)
    assert live_params.to_foxglove("/controller.b", BYTE_ARRAY, b"x") is None


def _panels(node) -> list[dict]:
    if node.get("type") == "panel":
        return [node]
    children = [i["content"] for i in node.get("items", [])]
    return [p for c in children for p in _panels(c)]


def test_the_shipped_layout_is_the_one_the_module_builds():
    assert SHIPPED.read_text() == layout.layout_json(), \
        "run python -m ballplate_live.layout to write it again"


def test_the_layout_asks_only_for_topics_the_live_view_serves():
    served = {n if n.startswith("/") else f"/{n}" for n in CONTRACT_TYPES}
    panels = _panels(json.loads(SHIPPED.read_text())["content"])
    kinds = {p["panelType"] for p in panels}
    assert kinds == {"ThreeDee", "Plot", "Parameters", "DiagnosticsSummary"}, kinds
    paths = [s["value"] for p in panels if p["panelType"] == "Plot"
             for s in p["config"]["paths"]]
    assert {"/controller/error.vector.x", "/controller/error.vector.y",
            "/servo/command.position[0]", "/servo/command.position[1]"} <= set(paths)
    asked = {re.match(r"(/[^.]+)\.", path).group(1) for path in paths}
    scene = next(p for p in panels if p["panelType"] == "ThreeDee")["config"]
    asked |= set(scene["topics"])
    asked |= {p["config"]["topicToRender"] for p in panels if "topicToRender"
              in p.get("config", {})}
    assert asked <= served, asked - served
    assert scene["followTf"] == "plate" and "/plate/markers" in scene["topics"]


def test_the_layout_command_writes_the_layout_where_it_is_told(tmp_path, capsys,
                                                               monkeypatch):
    told, default = tmp_path / "told.json", tmp_path / "default.json"
    monkeypatch.setattr(sys, "argv", ["layout", str(told)])
    assert layout.main() == 0 and told.read_text() == layout.layout_json()
    monkeypatch.setattr(layout, "LAYOUT_FILE", default)
    assert layout.main([]) == 0 and default.read_text() == layout.layout_json()
    assert capsys.readouterr().out == f"layout: wrote {told}\nlayout: wrote {default}\n"


def test_the_demo_names_the_layout_that_ships():
    # ballplate_bringup may not import ballplate_live, so the path is spelled twice.
    from ballplate_bringup import demo

    assert demo.LIVE_LAYOUT == layout.LAYOUT_FILE
    # The shipped file's bytes, not its path: mutation testing runs a copy of the tree.
    assert layout.LAYOUT_FILE.read_bytes() == SHIPPED.read_bytes()
