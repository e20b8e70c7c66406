"""Run metrics, the graph description and parameter files: pure Python, no ROS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ballplate_bringup.graph import load_graph, ros_args
from ballplate_common.params import values_from_file
from ballplate_control.algorithms import SPECS, build_config
from ballplate_studies.metrics import RunSeries, compute, lost_contact, settling_time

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


def test_later_params_files_win_as_repeated_params_file_does(tmp_path):
    """The demo's --rig-params loads a rig file after config/ballplate.yaml: the
    offline reader (the ROS-free loop's) must take the files in the order rcl does."""
    first, rig = tmp_path / "a.yaml", tmp_path / "rig.yaml"
    first.write_text("/**/controller:\n  ros__parameters:\n    b_hat: 1.0\n"
                     "    u_limit_rad: 0.3\n")
    rig.write_text("/**/controller:\n  ros__parameters:\n    b_hat: 1.25\n")
    values = values_from_file(SPECS, [first, rig], "controller")
    assert values["b_hat"] == 1.25 and values["u_limit_rad"] == 0.3
    assert values_from_file(SPECS, [rig, first], "controller")["b_hat"] == 1.0


def test_a_rig_file_reaches_the_ros_free_loop_of_the_demo(tmp_path):
    from ballplate_bringup.demo import demo_setup

    rig = tmp_path / "rig.yaml"
    rig.write_text("/**/plant:\n  ros__parameters:\n    level_error_rad: [0.02, -0.01]\n"
                   "    rolling_resistance: 0.002\n    servo_arm_m: 0.024\n"
                   "/**/controller:\n  ros__parameters:\n    b_hat: 1.6\n")
    plain, on_rig = demo_setup("circle", "consecutive"), demo_setup("circle", "consecutive",
                                                                   rig_params=rig)
    assert plain.level_error_rad == (0.0, 0.0) and plain.rolling_resistance == 0.0
    assert on_rig.level_error_rad == (0.02, -0.01) and on_rig.rolling_resistance == 0.002
    assert on_rig.plant.servo_arm_m == 0.024 and on_rig.params_x.b_hat == 1.6
    assert plain.plant.servo_arm_m != 0.024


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


def _run(t_meas, y, t_cmd=(), u=(), t_true=(), y_true=(), duration_s=None, limit=0.35,
         at=(0.0, 0.0)):
    """A run whose reference, a sample every H, stays at ``at``; y and y_true are given
    relative to it."""
    t_meas = np.asarray(t_meas, dtype=float)
    end = float(t_meas[-1]) if duration_s is None else duration_s
    t_ref = np.arange(round(end / H) + 1) * H
    return RunSeries(t_meas, np.asarray(y, dtype=float).reshape(-1, 2) + at,
                     t_ref, np.tile(at, (t_ref.size, 1)),
                     np.asarray(t_cmd, dtype=float), np.asarray(u, dtype=float).reshape(-1, 2),
                     H, end, limit, np.asarray(t_true, dtype=float),
                     np.asarray(y_true, dtype=float).reshape(-1, 2) + at)


def test_each_axis_and_the_true_ball_have_their_own_figures():
    t = [5.0, 5.02, 5.04, 5.06]
    measured = [(0.003, 0.004)] * 4               # 3 mm in x, 4 mm in y: 5 mm
    true = [(0.0, 0.001), (0.0, -0.001), (0.002, 0.0), (0.0, 0.0)]
    m = compute(_run(t, measured, t_true=t, y_true=true, at=(0.04, -0.03)), transient_s=5.0)
    assert (m.rms_error_mm_x, m.rms_error_mm_y) == (pytest.approx(3.0), pytest.approx(4.0))
    assert m.rms_error_mm == pytest.approx(5.0) and m.max_error_mm == pytest.approx(5.0)
    assert m.true_rms_error_mm == pytest.approx(math.sqrt((1 + 1 + 4 + 0) / 4))
    assert m.true_max_error_mm == pytest.approx(2.0)
    assert compute(_run(t, measured), settle_band_m=0.0051).settling_time_s == 5.0
    assert compute(_run(t, measured), settle_band_m=0.0049).settling_time_s is None
    plain = compute(_run(t, measured), transient_s=5.0)
    assert plain.true_rms_error_mm is None and plain.true_max_error_mm is None


def test_the_transient_ends_at_t_and_a_sample_at_t_counts():
    t = [4.98, 5.0, 5.02]
    y = [(0.050, 0.0), (0.002, 0.0), (0.0, 0.0)]
    u = [(0.35, 0.0), (0.1, 0.0), (0.1, 0.0)]
    m = compute(_run(t, y, t_cmd=t, u=u, t_true=t, y_true=y), transient_s=5.0)
    assert m.samples == 3 and m.max_error_mm == pytest.approx(2.0)
    assert m.rms_error_mm == pytest.approx(math.sqrt(4 / 2))
    assert m.true_max_error_mm == pytest.approx(2.0)
    assert m.saturation_share == 0.0 and m.control_effort_rms_rad == pytest.approx(0.1 / 2**0.5)


def test_saturation_is_the_share_of_samples_with_either_servo_on_its_limit():
    t = [5.0, 5.02, 5.04, 5.06]
    u = [(0.35, 0.0), (0.0, 0.0), (0.0, -0.35), (0.1, 0.1)]
    m = compute(_run(t, [(0.0, 0.0)] * 4, t_cmd=t, u=u), transient_s=5.0)
    assert m.saturation_share == 0.5


def test_commands_only_in_the_transient_still_give_figures_and_none_give_zeros():
    t = [5.0, 5.02]
    early = compute(_run(t, [(0.0, 0.0)] * 2, t_cmd=[1.0, 1.02], u=[(0.3, 0.0), (0.2, 0.0)]),
                    transient_s=5.0)
    assert early.control_effort_rms_rad == pytest.approx(math.sqrt((0.09 + 0.04) / 4))
    assert early.command_jitter_mrad == pytest.approx(100.0)
    none = compute(_run(t, [(0.0, 0.0)] * 2), transient_s=5.0)
    assert none.control_effort_rms_rad == 0.0 and none.saturation_share == 0.0
    assert none.command_jitter_mrad == 0.0


def test_jitter_needs_two_commands_and_takes_the_one_step_of_two():
    from ballplate_studies.metrics import command_jitter_mrad
    assert command_jitter_mrad(np.array([[0.1, 0.2]])) == 0.0
    assert command_jitter_mrad(np.array([[0.0, 0.0], [0.003, 0.004]])) == pytest.approx(5.0)
    assert command_jitter_mrad(np.zeros((3, 2))) == 0.0


def test_a_run_without_a_reference_or_with_one_sample_after_t():
    no_ref = RunSeries(np.array([5.0]), np.zeros((1, 2)), np.zeros(0), np.zeros((0, 2)),
                       np.zeros(0), np.zeros((0, 2)), H, 5.0, 0.35)
    with pytest.raises(ValueError, match="no reference"):
        compute(no_ref)
    one = compute(_run([5.0], [(0.001, 0.0)]), transient_s=5.0)
    assert one.samples == 1 and one.rms_error_mm == pytest.approx(1.0)


def test_lost_contact_counts_a_late_start_and_one_missing_sample():
    late = np.arange(25, 51) * H               # nothing before 0.5 s, all after
    assert lost_contact(late, H, 1.0) == pytest.approx(0.5)
    one_missing = np.delete(np.arange(51) * H, 20)
    assert lost_contact(one_missing, H, 1.0) == pytest.approx(H)


def test_settling_time_edges():
    t = np.arange(5) * 1.0
    assert settling_time(t, np.zeros(5), 5e-3) == 0.0          # inside from the start
    assert settling_time(t + 2.0, np.zeros(5), 5e-3) == 2.0    # …from the first sample
    assert settling_time(t, np.array([9, 9, 9, 9, 1]) * 1e-3, 5e-3) == 4.0  # the last one
    assert settling_time(t, np.full(5, 5e-3), 5e-3) == 0.0     # on the band is inside
    assert settling_time(np.zeros(0), np.zeros(0), 5e-3) is None


def test_the_default_settling_band_is_5_mm_and_the_figures_go_to_a_dict():
    t = [5.0, 5.02, 5.04]
    assert compute(_run(t, [(0.006, 0.0)] * 3)).settling_time_s is None
    assert compute(_run(t, [(0.004, 0.0)] * 3)).settling_time_s == 5.0
    figures = compute(_run(t, [(0.004, 0.0)] * 3)).as_dict()  # what metrics.json holds
    assert figures["rms_error_mm"] == pytest.approx(4.0) and figures["samples"] == 3


def test_no_saturation_share_without_a_servo_limit():
    """A bag without the limit: no command can be said to be at it (None, not 0)."""
    from dataclasses import replace

    from ballplate_studies import metrics

    t = np.arange(0, 8.02, 0.02)
    zeros = np.zeros((t.size, 2))
    series = metrics.RunSeries(t, zeros, t, zeros, t, zeros + 0.35, 0.02, 8.0, 0.35)
    assert metrics.compute(series, transient_s=5.0).saturation_share == 1.0
    unknown = replace(series, u_limit_rad=float("inf"))
    assert metrics.compute(unknown, transient_s=5.0).saturation_share is None
    assert metrics.saturation_text(None) == "n/a (no servo limit recorded)"
    assert metrics.saturation_text(0.25) == "25.0%"


def test_a_measurement_has_a_reference_only_within_one_period_of_one():
    t_ref = np.array([1.0, 1.02, 1.04])
    t_meas = np.array([0.97, 0.98, 1.0, 1.03, 1.06, 1.07])
    zeros = np.zeros((t_meas.size, 2))
    series = RunSeries(t_meas, zeros + 0.001, t_ref, np.zeros((3, 2)), t_meas, zeros, H,
                       1.07, 0.35)
    assert series.has_reference(t_meas).tolist() == [False, True, True, True, True, False]
    m = compute(series, transient_s=0.0)
    assert (m.samples, m.samples_used, m.unmatched_samples) == (6, 4, 2)
    assert m.max_error_mm == pytest.approx(math.sqrt(2))
    empty = RunSeries(t_meas, zeros, np.zeros(0), np.zeros((0, 2)), t_meas, zeros, H, 1.07,
                      0.35)
    assert not empty.has_reference(t_meas).any()


def test_a_simulated_run_compares_every_measurement_with_the_reference_of_its_stamp():
    from ballplate_bringup.demo import demo_setup
    from ballplate_studies.closed_loop import simulate

    m = compute(simulate(demo_setup("circle", "consecutive", seed=1), 6.0), transient_s=5.0)
    assert (m.samples, m.samples_used, m.unmatched_samples) == (301, 51, 0)


def test_remote_takes_only_the_nodes_that_can_run_elsewhere():
    import argparse

    import pytest

    from ballplate_bringup.demo import remote_nodes

    assert remote_nodes("controller, reference,controller") == ("controller", "reference")
    for bad in ("plant", "controller,driver", ","):
        with pytest.raises(argparse.ArgumentTypeError, match="reference and/or controller"):
            remote_nodes(bad)


def test_nodes_on_another_machine_open_discovery_to_the_subnet(monkeypatch):
    import pytest

    from ballplate_bringup.demo import graph_env

    monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
    assert graph_env(7)["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    env = graph_env(7, ("controller",))
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and env["ROS_DOMAIN_ID"] == "7"
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SYSTEM_DEFAULT")
    assert graph_env(7, ("controller",))["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    # A shell that keeps discovery on this machine would never find the other one.
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "localhost")
    with pytest.raises(ValueError, match="keeps discovery on this machine"):
        graph_env(7, ("reference",))
    assert graph_env(7)["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "localhost"
