"""The run plot, in the manner of the seed paper's Fig. 3–4."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: the demo also runs on machines without a screen
import matplotlib.pyplot as plt

from ballplate_bringup.metrics import Metrics, RunSeries


def plot_run(series: RunSeries, metrics: Metrics, title: str, path: Path) -> Path:
    """x–y path against the reference, e_x and e_y against time, and servo commands."""
    e = series.errors()
    fig = plt.figure(figsize=(12, 7.5), constrained_layout=True)
    grid = fig.add_gridspec(3, 2, width_ratios=(1, 1.4))
    ax_xy = fig.add_subplot(grid[:, 0])
    ax_xy.plot(series.y_m[:, 0] * 1e3, series.y_m[:, 1] * 1e3, "k--", lw=1, label="reference $y_m$")
    ax_xy.plot(series.y[:, 0] * 1e3, series.y[:, 1] * 1e3, "C0", lw=1, label="ball $y$")
    ax_xy.set(xlabel="x (mm)", ylabel="y (mm)", title="path in the plate frame", aspect="equal")
    ax_xy.legend(loc="upper right")
    ax_xy.grid(alpha=0.3)

    ax_e = fig.add_subplot(grid[0, 1])
    ax_e.plot(series.t_meas, e[:, 0] * 1e3, "C0", lw=0.8, label="$e_x$")
    ax_e.plot(series.t_meas, e[:, 1] * 1e3, "C1", lw=0.8, label="$e_y$")
    truth = "" if metrics.true_rms_error_mm is None else (
        f"\ntrue ball: RMS {metrics.true_rms_error_mm:.2f} mm, "
        f"max {metrics.true_max_error_mm:.2f} mm")
    ax_e.set(ylabel="error (mm)", title=f"measured error  (RMS {metrics.rms_error_mm:.2f} mm, "
             f"max {metrics.max_error_mm:.2f} mm after the transient{truth})")
    ax_e.legend(loc="upper right")
    ax_e.grid(alpha=0.3)

    ax_p = fig.add_subplot(grid[1, 1], sharex=ax_e)
    for i, (name, c) in enumerate((("x", "C0"), ("y", "C1"))):
        ax_p.plot(series.t_ref, series.y_m[:, i] * 1e3, c, ls="--", lw=0.8, label=f"${name}_m$")
        ax_p.plot(series.t_meas, series.y[:, i] * 1e3, c, lw=0.8, label=f"${name}$")
    ax_p.set(ylabel="position (mm)")
    ax_p.legend(loc="upper right", ncol=4)
    ax_p.grid(alpha=0.3)

    ax_u = fig.add_subplot(grid[2, 1], sharex=ax_e)
    ax_u.plot(series.t_cmd, series.u[:, 0], "C0", lw=0.8, label=r"$\theta_x$")
    ax_u.plot(series.t_cmd, series.u[:, 1], "C1", lw=0.8, label=r"$\theta_y$")
    for s in (-1, 1):
        ax_u.axhline(s * series.u_limit_rad, color="0.5", lw=0.6, ls=":")
    ax_u.set(xlabel="time (s)", ylabel="servo command (rad)",
             title=f"servo commands  (saturated {metrics.saturation_share:.1%}, jitter "
                   f"{metrics.command_jitter_mrad:.0f} mrad RMS sample to sample)")
    ax_u.legend(loc="upper right")
    ax_u.grid(alpha=0.3)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
