"""Run metrics, the graph description and parameter files: pure Python, no ROS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ballplate_bringup.graph import load_graph, ros_args
from ballplate_bringup.metrics import RunSeries, compute, lost_contact, settling_time
from ballplate_common.params import values_from_file
from ballplate_control.algorithms import SPECS, build_config

H = 0.02


def _series(err_mm: float, n: int = 1501, drop=()):
    t = np.arange(n) * H
    ref = np.column_stack([0.06 * np.sin(t), 0.06 * np.cos(t)])
    keep = np.array([k not in drop for k in range(n)])
    y = ref + np.array([err_mm * 1e-3, 0.0])
    u = np.tile([0.1, -0.35], (n, 1))
    return RunSeries(t[keep], y[keep], t, ref, t, u, H, t[-1], 0.35)


def test_metrics_of_a_known_constant_error():
    m = compute(_series(2.0), transient_s=5.0)
    assert m.rms_error_mm == pytest.approx(2.0) and m.max_error_mm == pytest.approx(2.0)
    assert m.rms_error_mm_x == pytest.approx(2.0) and m.rms_error_mm_y == pytest.approx(0.0)
    assert m.saturation_share == 1.0  # θ_y sits on the limit throughout
    assert m.control_effort_rms_rad == pytest.approx(math.sqrt((0.1**2 + 0.35**2) / 2))
    assert m.lost_contact_s == 0.0 and m.samples == 1501
    assert m.command_jitter_mrad == 0.0  # a constant command does not jitter


def test_command_jitter_is_the_rms_of_the_sample_to_sample_command_change():
    s = _series(0.0)
    u = s.u.copy()
    u[1::2, 0] += 0.004  # x steps by 4 mrad at every sample, up and down
    jittery = RunSeries(s.t_meas, s.y, s.t_ref, s.y_m, s.t_cmd, u, H, s.duration_s, 0.35)
    assert compute(jittery, transient_s=5.0).command_jitter_mrad == pytest.approx(4.0)


def test_command_jitter_is_an_rms_so_a_rare_large_step_weighs_more_than_its_mean():
    s = _series(0.0)
    u = s.u.copy()
    # Every other step is 8 mrad and the rest are still: the RMS is 8/√2 = 5.66 mrad,
    # the mean step only 4 mrad (the servos feel the large steps).
    u[0::4, 0] += 0.008
    u[1::4, 0] += 0.008
    jittery = RunSeries(s.t_meas, s.y, s.t_ref, s.y_m, s.t_cmd, u, H, s.duration_s, 0.35)
    assert compute(jittery, transient_s=5.0).command_jitter_mrad == pytest.approx(
        8.0 / math.sqrt(2), rel=1e-3)


def test_commands_of_the_transient_count_in_no_command_figure():
    s = _series(0.0)
    u = s.u.copy()
    # Before T the servos swing from limit to limit; after it they hold one command.
    before = s.t_cmd < 5.0
    u[before] = np.where(np.arange(before.sum())[:, None] % 2 == 0, 0.35, -0.35)
    u[~before] = [0.05, -0.02]
    swung = RunSeries(s.t_meas, s.y, s.t_ref, s.y_m, s.t_cmd, u, H, s.duration_s, 0.35)
    m = compute(swung, transient_s=5.0)
    assert m.command_jitter_mrad == 0.0
    assert m.saturation_share == 0.0
    assert m.control_effort_rms_rad == pytest.approx(math.sqrt((0.05**2 + 0.02**2) / 2))


def test_lost_contact_counts_the_gaps_in_the_measurements():
    assert compute(_series(1.0, drop=range(500, 600))).lost_contact_s == pytest.approx(100 * H)
    assert lost_contact(np.array([]), H, 3.0) == 3.0
    assert lost_contact(np.arange(0, 1.0 + 1e-9, H), H, 2.0) == pytest.approx(1.0)


def test_settling_time_is_the_last_entry_into_the_band():
    t = np.arange(10) * 1.0
    err = np.array([9, 8, 1, 7, 1, 1, 1, 1, 1, 1]) * 1e-3
    assert settling_time(t, err, 5e-3) == 4.0
    assert settling_time(t, np.full(10, 9e-3), 5e-3) is None


def test_metrics_refuse_a_run_without_data():
    empty = RunSeries(np.zeros(0), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)),
                      np.zeros(0), np.zeros((0, 2)), H, 0.0, 0.35)
    with pytest.raises(ValueError, match="no measurements"):
        compute(empty)
    with pytest.raises(ValueError, match="transient"):
        compute(_series(1.0, n=100), transient_s=5.0)


def test_graph_description_and_its_errors(tmp_path):
    g = load_graph("config/sim_graph.yaml")
    assert [n.executable for n in g.nodes] == ["plant", "reference", "controller"]
    assert g.params_file.name == "ballplate.yaml" and g.params_file.exists()
    assert g.node("plant").parameters["mode"] == "lockstep"
    assert ros_args(None, "/plate2", {"a": True, "b": [1.0, 2.0]}) == [
        "--ros-args", "-r", "__ns:=/plate2", "-p", "a:=true", "-p", "b:=[1.0,2.0]"]
    bad = tmp_path / "bad.yaml"
    bad.write_text("nodes: [{package: x}]")
    with pytest.raises(ValueError, match="needs 'package' and 'executable'"):
        load_graph(bad)
    bad.write_text("nodes: [")
    with pytest.raises(ValueError, match="cannot read"):
        load_graph(bad)


def test_parameter_file_values_reach_the_validated_config(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text(
        "/**/controller:\n  ros__parameters:\n    u_limit_rad: 0.3\n"
        "    consecutive:\n      x:\n        kappa: 20.0\n"
    )
    values = values_from_file(SPECS, f, "controller", {"consecutive.y.sigma": 30.0})
    cfg = build_config(values)
    px, py = cfg.params["consecutive"]
    assert px.kappa == 20.0 and py.sigma == 30.0 and px.u_limit_rad == 0.3
    values["consecutive.x.d"] = [1.0, -0.2]
    with pytest.raises(ValueError, match=r"consecutive\.x: .*D\(λ\)"):
        build_config(values)


def test_params_file_reader_refuses_what_the_node_refuses(tmp_path):
    """`kappa: 30` crashes nothing: the node exits 2 on it, and so the offline reader
    must refuse it too, or the ROS-free loop would run a file the graph cannot."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**/controller:\n  ros__parameters:\n    consecutive:\n"
                   "      x:\n        kappa: 30\n")
    with pytest.raises(ValueError, match=r"consecutive\.x\.kappa = 30 is of type integer"):
        values_from_file(SPECS, bad, "controller")
    bad.write_text("controller:\n  ros__parameters:\n    algorithm: bogus\n")
    with pytest.raises(ValueError, match="algorithm"):
        values_from_file(SPECS, bad, "controller")
    good = tmp_path / "good.yaml"
    good.write_text("controller:\n  ros__parameters:\n    consecutive:\n"
                    "      x:\n        kappa: 30.0\n")
    assert values_from_file(SPECS, good, "controller")["consecutive.x.kappa"] == 30.0
