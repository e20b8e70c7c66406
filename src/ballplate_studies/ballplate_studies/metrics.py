"""Tracking metrics of a run (docs/benchmarks.md), from time series; pure numpy, no ROS.

The same functions serve the demo, the benchmarks and the tests.  Errors are
e = y − y_m with the reference interpolated at each measurement stamp (in lockstep
the stamps coincide exactly, so nothing is interpolated).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass(frozen=True)
class RunSeries:
    """Time series of one run (s, m, rad), each sorted by time."""

    t_meas: np.ndarray       # (n,) measurement stamps
    y: np.ndarray            # (n, 2) measured ball position
    t_ref: np.ndarray        # (m,) reference stamps
    y_m: np.ndarray          # (m, 2) reference
    t_cmd: np.ndarray        # (k,) command stamps
    u: np.ndarray            # (k, 2) servo commands
    h: float                 # sample period
    duration_s: float        # sim time covered by the run
    u_limit_rad: float       # servo command limit, for the saturation share
    # The ball's true position (simulated runs only; empty where unknown).
    t_true: np.ndarray = field(default_factory=lambda: np.zeros(0))
    y_true: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    origin_ns: int = 0       # the stamp (ns) of t = 0: a bag's first measurement
    # servo/state where recorded (empty where not): the simulator's arm angles
    # reached, the driver's angles of the pulses the device reports in force.
    t_state: np.ndarray = field(default_factory=lambda: np.zeros(0))
    u_state: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def reference_at(self, t: np.ndarray) -> np.ndarray:
        """(len(t), 2) y_m interpolated at the times t."""
        return np.column_stack([np.interp(t, self.t_ref, self.y_m[:, i]) for i in (0, 1)])

    def has_reference(self, t: np.ndarray) -> np.ndarray:
        """(len(t),) True where a reference sample lies within one period h of t: only
        there is y_m(t) known. (A bag started mid-run, or whose reference started
        later, holds measurements with no reference to compare them with.)"""
        t = np.asarray(t, dtype=float)
        n = self.t_ref.size
        if n == 0:
            return np.zeros(t.shape, dtype=bool)
        i = np.searchsorted(self.t_ref, t)
        before, after = self.t_ref[np.maximum(i - 1, 0)], self.t_ref[np.minimum(i, n - 1)]
        nearest = np.minimum(np.abs(t - before), np.abs(after - t))
        return nearest <= self.h * (1 + 1e-9)

    def errors(self) -> np.ndarray:
        """(n, 2) e = y − y_m at the measurement stamps."""
        return self.y - self.reference_at(self.t_meas)


@dataclass(frozen=True)
class Metrics:
    rms_error_mm: float
    max_error_mm: float
    rms_error_mm_x: float
    rms_error_mm_y: float
    settling_time_s: float | None
    control_effort_rms_rad: float
    # RMS of the sample-to-sample change of the command vector, as the robustness
    # bench defines it: what screen noise does to the servos.
    command_jitter_mrad: float
    saturation_share: float | None  # None: the servo limit is not known (a foreign bag)
    lost_contact_s: float
    samples: int             # every measurement of the run
    # The same two figures from the ball's true position (what the robustness bench
    # scores); None for a run without it (the rig: only the screen knows the ball).
    true_rms_error_mm: float | None = None
    true_max_error_mm: float | None = None
    # The measurements the error figures use (after the transient, with a reference
    # within h), and those left out for want of a reference.
    samples_used: int = 0
    unmatched_samples: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


def settling_time(t: np.ndarray, err_norm: np.ndarray, band: float) -> float | None:
    """First time after which |e| stays within ``band`` for good (None if never)."""
    outside = np.nonzero(err_norm > band)[0]
    if outside.size == 0:
        return float(t[0]) if t.size else None
    last = outside[-1]
    return None if last + 1 >= t.size else float(t[last + 1])


def saturation_share(saturated: np.ndarray, u_limit_rad: float) -> float | None:
    """The share of commands at the servo limit; None when the limit is not known
    (a bag without it): no command can be said to be at it."""
    if not math.isfinite(u_limit_rad):
        return None
    return float(saturated.mean()) if saturated.size else 0.0


def saturation_text(share: float | None) -> str:
    """The saturation share as the report, inspect and the plot all print it."""
    return "n/a (no servo limit recorded)" if share is None else f"{share:.1%}"


def compute(series: RunSeries, transient_s: float = 5.0, settle_band_m: float = 0.005) -> Metrics:
    """Metrics after the transient T (docs/benchmarks.md); raises ValueError without data."""
    if series.t_meas.size == 0 or series.t_ref.size == 0:
        raise ValueError("no measurements or no reference samples were recorded")
    e = series.errors()
    norm = np.hypot(e[:, 0], e[:, 1])
    matched = series.has_reference(series.t_meas)
    keep = (series.t_meas >= transient_s) & matched
    if not keep.any():
        raise ValueError(f"no measurement after the transient of {transient_s} s has a "
                         "reference within a sample period")
    ek, nk = e[keep], norm[keep]
    cmd_keep = series.t_cmd >= transient_s
    uk = series.u[cmd_keep] if cmd_keep.any() else series.u
    saturated = np.any(np.abs(uk) >= series.u_limit_rad * (1 - 1e-9), axis=1)
    true_rms = true_max = None
    true_keep = (series.t_true >= transient_s) & series.has_reference(series.t_true)
    if true_keep.any():
        e_true = series.y_true[true_keep] - series.reference_at(series.t_true[true_keep])
        n_true = np.hypot(e_true[:, 0], e_true[:, 1])
        true_rms = float(np.sqrt(np.mean(n_true**2)) * 1e3)
        true_max = float(n_true.max() * 1e3)
    return Metrics(
        rms_error_mm=float(np.sqrt(np.mean(nk**2)) * 1e3),
        max_error_mm=float(nk.max() * 1e3),
        rms_error_mm_x=float(np.sqrt(np.mean(ek[:, 0] ** 2)) * 1e3),
        rms_error_mm_y=float(np.sqrt(np.mean(ek[:, 1] ** 2)) * 1e3),
        settling_time_s=settling_time(series.t_meas, norm, settle_band_m),
        control_effort_rms_rad=float(np.sqrt(np.mean(uk**2))) if uk.size else 0.0,
        command_jitter_mrad=command_jitter_mrad(uk),
        saturation_share=saturation_share(saturated, series.u_limit_rad),
        lost_contact_s=lost_contact(series.t_meas, series.h, series.duration_s),
        samples=int(series.t_meas.size),
        true_rms_error_mm=true_rms,
        true_max_error_mm=true_max,
        samples_used=int(np.count_nonzero(keep)),
        unmatched_samples=int(np.count_nonzero(~matched)),
    )


def command_jitter_mrad(u: np.ndarray) -> float:
    """RMS over samples of |u_k − u_{k−1}| (mrad); 0 with fewer than two commands."""
    if len(u) < 2:
        return 0.0
    du = np.diff(np.asarray(u, dtype=float), axis=0)
    return float(np.sqrt(np.mean(np.sum(du**2, axis=1))) * 1e3)


def lost_contact(t_meas: np.ndarray, h: float, duration_s: float) -> float:
    """Sim time without a measurement: h for every sample t_k = 0, h, …, duration_s
    that has none."""
    if t_meas.size == 0:
        return float(duration_s)
    # Bracket the expected samples with one virtual sample before and after.
    edges = np.concatenate([[-h], t_meas, [duration_s + h]])
    gaps = np.diff(edges) - h
    return float(min(np.sum(gaps[gaps > 0.5 * h]), duration_s))
