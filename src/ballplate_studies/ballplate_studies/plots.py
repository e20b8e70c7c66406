"""The run plot, in the manner of Fig. 3–4 of the paper."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: the demo also runs on machines without a screen
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from ballplate_studies.metrics import Metrics, RunSeries, saturation_text

# The look, in one place: what the figure shows is built below from the run alone.
FIGURE_SIZE_IN = (12, 7.5)
DPI = 110
REFERENCE_LINE = dict(color="k", ls="--", lw=1)
PATH_LINE = dict(color="C0", lw=1)
TRACE = dict(lw=0.8)
LIMIT_LINE = dict(color="0.5", lw=0.6, ls=":")
AXIS_COLORS = ("C0", "C1")
GRID_ALPHA = 0.3
LEGEND_AT = "upper right"


def _finish(ax, **legend) -> None:
    ax.legend(loc=LEGEND_AT, **legend)
    ax.grid(alpha=GRID_ALPHA)


def _path_axes(fig: Figure, slot, series: RunSeries) -> None:
    ax = fig.add_subplot(slot)
    ax.plot(series.y_m[:, 0] * 1e3, series.y_m[:, 1] * 1e3, label="reference $y_m$",
            **REFERENCE_LINE)
    ax.plot(series.y[:, 0] * 1e3, series.y[:, 1] * 1e3, label="ball $y$", **PATH_LINE)
    ax.set(xlabel="x (mm)", ylabel="y (mm)", title="path in the plate frame", aspect="equal")
    _finish(ax)


def error_title(metrics: Metrics) -> str:
    truth = "" if metrics.true_rms_error_mm is None else (
        f"\ntrue ball: RMS {metrics.true_rms_error_mm:.2f} mm, "
        f"max {metrics.true_max_error_mm:.2f} mm")
    return (f"measured error  (RMS {metrics.rms_error_mm:.2f} mm, "
            f"max {metrics.max_error_mm:.2f} mm after the transient{truth})")


def command_title(metrics: Metrics) -> str:
    return (f"servo commands  (saturated {saturation_text(metrics.saturation_share)}, jitter "
            f"{metrics.command_jitter_mrad:.0f} mrad RMS sample to sample)")


def run_figure(series: RunSeries, metrics: Metrics, title: str) -> Figure:
    """x–y path against the reference, e_x and e_y against time, the positions against
    their references, and the servo commands with their limits (mm, s, rad)."""
    e = series.errors()
    fig = plt.figure(figsize=FIGURE_SIZE_IN, constrained_layout=True)
    grid = fig.add_gridspec(3, 2, width_ratios=(1, 1.4))
    _path_axes(fig, grid[:, 0], series)
    ax_e = fig.add_subplot(grid[0, 1])
    ax_p = fig.add_subplot(grid[1, 1], sharex=ax_e)
    ax_u = fig.add_subplot(grid[2, 1], sharex=ax_e)
    for i, (name, color) in enumerate(zip(("x", "y"), AXIS_COLORS, strict=True)):
        ax_e.plot(series.t_meas, e[:, i] * 1e3, color, label=f"$e_{name}$", **TRACE)
        ax_p.plot(series.t_ref, series.y_m[:, i] * 1e3, color, ls="--", label=f"${name}_m$",
                  **TRACE)
        ax_p.plot(series.t_meas, series.y[:, i] * 1e3, color, label=f"${name}$", **TRACE)
        ax_u.plot(series.t_cmd, series.u[:, i], color, label=rf"$\theta_{name}$", **TRACE)
    for side in (-1, 1):
        ax_u.axhline(side * series.u_limit_rad, **LIMIT_LINE)
    ax_e.set(ylabel="error (mm)", title=error_title(metrics))
    ax_p.set(ylabel="position (mm)")
    ax_u.set(xlabel="time (s)", ylabel="servo command (rad)", title=command_title(metrics))
    _finish(ax_e)
    _finish(ax_p, ncol=4)
    _finish(ax_u)
    fig.suptitle(title)
    return fig


def plot_run(series: RunSeries, metrics: Metrics, title: str, path: Path) -> Path:
    """The run figure as a PNG at ``path``."""
    fig = run_figure(series, metrics, title)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
