"""The run plot shows the run: every curve is the run's data in the units on its axis,
and the titles carry the run's figures."""

from __future__ import annotations

import struct

import matplotlib.pyplot as plt
import numpy as np
import pytest

from ballplate_control.algorithms import ALGORITHMS
from ballplate_control.trajectories import ReferenceConfig
from ballplate_studies import metrics
from ballplate_studies.closed_loop import LoopSetup, simulate
from ballplate_studies.plots import DPI, FIGURE_SIZE_IN, plot_run, run_figure


@pytest.fixture(scope="module")
def run():
    params = ALGORITHMS["consecutive"][0]()
    setup = LoopSetup(ReferenceConfig(trajectory="circle", h=0.02), "consecutive",
                      params, params, initial_position=(0.02, -0.01))
    series = simulate(setup, 6.0)
    return series, metrics.compute(series, transient_s=5.0)


@pytest.fixture
def fig(run):
    """The run's figure, titled "circle"; closed after the test."""
    fig = run_figure(*run, "circle")
    yield fig
    plt.close(fig)


def _lines(ax):
    return [(line.get_xdata(), line.get_ydata(), line.get_label()) for line in ax.lines]


def test_the_path_is_the_reference_and_the_ball_in_mm(run, fig):
    series, _ = run
    path = fig.axes[0]
    (rx, ry, rl), (bx, by, bl) = _lines(path)
    np.testing.assert_array_equal(rx, series.y_m[:, 0] * 1e3)
    np.testing.assert_array_equal(ry, series.y_m[:, 1] * 1e3)
    np.testing.assert_array_equal(bx, series.y[:, 0] * 1e3)
    np.testing.assert_array_equal(by, series.y[:, 1] * 1e3)
    assert (rl, bl) == ("reference $y_m$", "ball $y$")
    assert path.get_xlabel() == "x (mm)" and path.get_ylabel() == "y (mm)"
    assert fig.get_suptitle() == "circle"


def test_the_errors_and_positions_against_time_per_axis(run, fig):
    series, _ = run
    e = series.errors()
    ax_e, ax_p = fig.axes[1], fig.axes[2]
    for i, (t, value, label) in enumerate(_lines(ax_e)):
        np.testing.assert_array_equal(t, series.t_meas)
        np.testing.assert_array_equal(value, e[:, i] * 1e3)
        assert label == ("$e_x$", "$e_y$")[i]
    expected = [(series.t_ref, series.y_m[:, 0]), (series.t_meas, series.y[:, 0]),
                (series.t_ref, series.y_m[:, 1]), (series.t_meas, series.y[:, 1])]
    got = _lines(ax_p)
    assert [g[2] for g in got] == ["$x_m$", "$x$", "$y_m$", "$y$"]
    for (t, value, _), (t_want, want) in zip(got, expected, strict=True):
        np.testing.assert_array_equal(t, t_want)
        np.testing.assert_array_equal(value, want * 1e3)
    assert ax_e.get_ylabel() == "error (mm)" and ax_p.get_ylabel() == "position (mm)"


def test_the_commands_and_both_limits_in_rad(run, fig):
    series, _ = run
    ax_u = fig.axes[3]
    got = _lines(ax_u)
    for i in range(2):
        np.testing.assert_array_equal(got[i][0], series.t_cmd)
        np.testing.assert_array_equal(got[i][1], series.u[:, i])
    assert [g[2] for g in got[:2]] == [r"$\theta_x$", r"$\theta_y$"]
    limits = sorted(float(g[1][0]) for g in got[2:])
    assert limits == [-series.u_limit_rad, series.u_limit_rad]
    assert ax_u.get_xlabel() == "time (s)"


def test_the_titles_carry_the_figures_of_the_run(run, fig):
    series, m = run
    title = fig.axes[1].get_title()
    assert f"RMS {m.rms_error_mm:.2f} mm, max {m.max_error_mm:.2f} mm" in title
    assert (f"true ball: RMS {m.true_rms_error_mm:.2f} mm, "
            f"max {m.true_max_error_mm:.2f} mm") in title
    assert (f"saturated {m.saturation_share:.1%}, jitter {m.command_jitter_mrad:.0f} mrad"
            in fig.axes[3].get_title())
    measured_only = metrics.compute(
        metrics.RunSeries(series.t_meas, series.y, series.t_ref, series.y_m, series.t_cmd,
                          series.u, series.h, series.duration_s, series.u_limit_rad),
        transient_s=5.0)
    plain = run_figure(series, measured_only, "t")
    try:
        assert "true ball" not in plain.axes[1].get_title()
    finally:
        plt.close(plain)


def test_plot_run_writes_a_png_of_the_documented_size(run, tmp_path):
    series, m = run
    path = plot_run(series, m, "circle", tmp_path / "plot.png")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])
    assert (width, height) == (round(FIGURE_SIZE_IN[0] * DPI), round(FIGURE_SIZE_IN[1] * DPI))
    assert not plt.get_fignums()  # closed: a long study plotting runs leaks no figures


def test_the_command_caption_says_when_no_servo_limit_was_recorded(run):
    from dataclasses import replace

    from ballplate_studies.plots import command_title

    m = run[1]
    assert "saturated 0.0%," in command_title(replace(m, saturation_share=0.0))
    assert "saturated n/a (no servo limit recorded)," in command_title(
        replace(m, saturation_share=None))
