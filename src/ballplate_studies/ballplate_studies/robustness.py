"""Robustness over Ξ: one gain set run on a batch of plants, and its table (pure, no ROS).

The loop is the lockstep protocol of ``closed_loop.simulate`` (measure at t_k, the
controller answers, the rig holds that command to t_{k+1}) on a batch of N plants drawn
from Ξ (``ballplate_sim.uncertainty``), each row with its own controller of the same
gain set (``ballplate_control.batch``: every row's controller stepped at once, as
arrays), plus what Ξ adds outside the plant: ``extra_delay_samples`` delays the
command that reaches the servos, and a contact dropout withholds the measurement
(the controller is not called and the last command is held, as when the screen reports
no contact).

Figures per plant, after the transient T (docs/benchmarks.md), from the
ball's true position (what the robustness claim is about, not the noisy reading):

- ``stable``: the ball stayed on the plate the whole run and |e| < δ for every t ≥ T;
- RMS and max of |e| = |y − y_m| (mm);
- jitter: RMS of the sample-to-sample change of the command vector (mrad);
- saturation share: samples with either command at its limit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ballplate_control.batch import BatchController
from ballplate_control.trajectories import ReferenceConfig, ReferenceGenerator
from ballplate_sim.rig import SimulatedRig
from ballplate_sim.uncertainty import Dropouts, RigVariant
from ballplate_studies.metrics import RunSeries

__all__ = ["BatchResult", "ControllerSet", "record_run", "run_batch", "run_sets", "summarise"]

DELTA_M = 0.010      # δ of the stable share
TRANSIENT_S = 5.0    # T


@dataclass(frozen=True)
class ControllerSet:
    """A named gain set: the law and its (x, y) parameter objects."""

    name: str
    algorithm: str
    params_x: object
    params_y: object


@dataclass(frozen=True)
class BatchResult:
    """Per-plant figures of one gain set on a batch (arrays of length N)."""

    name: str
    variants: tuple[RigVariant, ...]
    stable: np.ndarray
    rms_mm: np.ndarray
    max_mm: np.ndarray
    jitter_mrad: np.ndarray
    saturation_share: np.ndarray
    on_plate: np.ndarray
    plant_seconds: float
    wall_s: float
    #: (N, steps + 1) true |e| (m) per sample, when ``run_batch(..., trace=True)``.
    error_trace: np.ndarray | None = None
    h: float = 0.02
    #: (N, 2): the least and the largest κ̂/κ of either axis over the whole run (1 and 1
    #: for a law that does not adapt).
    kappa_ratio_range: np.ndarray | None = None

    def settled_after(self, band_m: float) -> np.ndarray:
        """Per plant, the first time (s) after which |e| ≤ band_m for good (inf if never)."""
        if self.error_trace is None:
            raise ValueError("run_batch(..., trace=True) records the error trace")
        outside = self.error_trace > band_m
        last = np.where(outside.any(axis=1),
                        outside.shape[1] - 1 - np.argmax(outside[:, ::-1], axis=1), -1)
        t = (last + 1) * self.h
        return np.where(last + 1 >= outside.shape[1], np.inf, t)


class _DelayLine:
    """Ξ's extra transport delay: plant i's servos get the command of d_i samples ago
    (0 before the first command)."""

    def __init__(self, variants: Sequence[RigVariant]) -> None:
        self.delays = np.array([v.extra_delay_samples for v in variants], dtype=np.int64)
        depth = int(self.delays.max()) + 1
        self.history = np.zeros((depth, len(variants), 2))  # [d]: the command d samples ago
        self.rows = np.arange(len(variants))

    def applied(self, command: np.ndarray) -> np.ndarray:
        self.history = np.roll(self.history, 1, axis=0)
        self.history[0] = command
        return self.history[self.delays, self.rows]


class _Tally:
    """The per-plant sums the figures come from, over the samples after T."""

    def __init__(self, n: int, limit: np.ndarray) -> None:
        self.sq_err, self.max_err = np.zeros(n), np.zeros(n)
        self.sq_jit, self.sat = np.zeros(n), np.zeros(n)
        self.count = 0
        self.limit = np.asarray(limit, dtype=float)[:, None] * (1 - 1e-9)  # per row
        self.prev_cmd: np.ndarray | None = None
        self.gain_range = np.ones((n, 2))  # least and largest κ̂/κ, every sample

    def add_gains(self, ratios: np.ndarray) -> None:
        """(N, 2) κ̂/κ of the x and y axes at this sample."""
        np.minimum(self.gain_range[:, 0], ratios.min(axis=1), out=self.gain_range[:, 0])
        np.maximum(self.gain_range[:, 1], ratios.max(axis=1), out=self.gain_range[:, 1])

    def add(self, e: np.ndarray, cmd: np.ndarray) -> None:
        self.sq_err += e * e
        np.maximum(self.max_err, e, out=self.max_err)
        if self.prev_cmd is not None:
            d = cmd - self.prev_cmd
            self.sq_jit += np.einsum("ij,ij->i", d, d)
        self.sat += np.any(np.abs(cmd) >= self.limit, axis=1)
        self.count += 1

    def rows(self, part: slice) -> _Tally:
        """The sums of some rows only."""
        out = _Tally.__new__(_Tally)
        for name in ("sq_err", "max_err", "sq_jit", "sat", "limit", "gain_range"):
            setattr(out, name, getattr(self, name)[part])
        out.count, out.prev_cmd = self.count, None
        return out


def _batch_rig(variants: Sequence[RigVariant]) -> SimulatedRig:
    n = len(variants)
    rig = SimulatedRig([v.plant for v in variants], [v.screen for v in variants],
                       seed=[v.screen_seed for v in variants], batch=n,
                       level_error_rad=[v.level_error_rad for v in variants],
                       rolling_resistance=[v.rolling_resistance for v in variants])
    rig.reset(ball_position=[v.initial_position_m for v in variants])
    return rig


def _check_batch(variants: Sequence[RigVariant], duration_s: float) -> None:
    if len(variants) == 0:
        raise ValueError("no plants to run")
    if duration_s <= TRANSIENT_S:
        raise ValueError(f"duration_s = {duration_s} must exceed the transient {TRANSIENT_S} s")


def run_batch(cset: ControllerSet, variants: Sequence[RigVariant], duration_s: float,
              reference: ReferenceConfig | None = None, h: float = 0.02,
              trace: bool = False) -> BatchResult:
    """Run ``cset`` on every plant of ``variants`` for ``duration_s`` of sim time."""
    return run_sets([cset], variants, duration_s, reference, h, trace)[0]


def run_sets(csets: Sequence[ControllerSet], variants: Sequence[RigVariant],
             duration_s: float, reference: ReferenceConfig | None = None, h: float = 0.02,
             trace: bool = False,
             progress: Callable[[float], None] | None = None) -> list[BatchResult]:
    """Run every gain set of ``csets`` on every plant of ``variants``, in one batch of
    len(csets) × N rows, so the plant's cost per step is shared. A row depends on its
    own plant, screen, streams and controller only, so each set's result is the one
    ``run_batch`` gives it alone, bit for bit; its ``plant_seconds`` and ``wall_s``
    are the joint run's. ``progress`` is called with the share of the run done, at
    every tenth of it."""
    import time

    t_wall = time.perf_counter()
    variants = tuple(variants)
    _check_batch(variants, duration_s)
    if not csets:
        raise ValueError("no gain sets to run")
    n = len(variants)
    rows = variants * len(csets)
    ctrls = [BatchController(cs.algorithm, cs.params_x, cs.params_y, n) for cs in csets]
    limits = np.repeat([float(cs.params_x.u_limit_rad) for cs in csets], n)
    steps = round(duration_s / h)
    tally, on_plate, errors = _loop(rows, ctrls, limits, steps, h, trace,
                                    reference or ReferenceConfig(trajectory="circle", h=h),
                                    progress)
    wall = time.perf_counter() - t_wall
    out = []
    for j, cs in enumerate(csets):
        part = slice(j * n, (j + 1) * n)
        out.append(_result(cs, variants, tally.rows(part), on_plate[part],
                           None if errors is None else errors[part],
                           len(rows) * steps * h, wall, h))
    return out


class _Experiment:
    """One plant's identification run: a known excitation added to the commands the
    controller answers measurements with, and the series a recorder would take.

    As on the rig, a command goes out only when a measurement came in: during a
    dropout the servos hold the last command sent, excitation included."""

    def __init__(self, excitation: Callable[[float], np.ndarray], limit: float) -> None:
        self.excitation, self.limit = excitation, limit
        self.last_sent = np.zeros((1, 2))
        self.t_meas, self.y, self.t_cmd, self.u, self.y_true = [], [], [], [], []

    def sent(self, t: float, called: np.ndarray, cmd: np.ndarray, pos: np.ndarray,
             true: np.ndarray) -> np.ndarray:
        if called[0]:
            excited = np.clip(cmd + self.excitation(t), -self.limit, self.limit)
            self.last_sent = excited
            self.t_meas.append(t)
            self.y.append(pos[0].copy())
            self.t_cmd.append(t)
            self.u.append(excited[0].copy())
        self.y_true.append(true[0].copy())
        return self.last_sent

    def series(self, h: float, steps: int) -> RunSeries:
        def arr(rows):
            return np.array(rows, dtype=float).reshape(-1, 2)

        t_all = np.arange(steps + 1) * h
        return RunSeries(np.array(self.t_meas), arr(self.y), t_all, np.zeros((steps + 1, 2)),
                         np.array(self.t_cmd), arr(self.u), h, steps * h, self.limit,
                         t_all, arr(self.y_true))


def record_run(cset: ControllerSet, variant: RigVariant, duration_s: float,
               excitation: Callable[[float], np.ndarray],
               reference: ReferenceConfig | None = None, h: float = 0.02) -> RunSeries:
    """One plant of Ξ under ``cset``, with ``excitation(t)`` (rad, per axis) added to
    every command sent (then clipped to the set's limit): the measurements and the
    commands a recorder would take, and the ball's true position. The references are
    not kept (zeros): an identification uses the commands and the measurements."""
    _check_batch((variant,), duration_s)
    ctrl = BatchController(cset.algorithm, cset.params_x, cset.params_y, 1)
    limit = float(cset.params_x.u_limit_rad)
    experiment = _Experiment(excitation, limit)
    steps = round(duration_s / h)
    _loop((variant,), [ctrl], np.array([limit]), steps, h, False,
          reference or ReferenceConfig(trajectory="circle", h=h), None, experiment)
    return experiment.series(h, steps)


def _loop(rows: tuple[RigVariant, ...], ctrls: list[BatchController], limits: np.ndarray,
          steps: int, h: float, trace: bool, reference: ReferenceConfig,
          progress: Callable[[float], None] | None, experiment: _Experiment | None = None,
          ) -> tuple[_Tally, np.ndarray, np.ndarray | None]:
    """The lockstep loop over every row; ``ctrls`` drive consecutive equal slices."""
    n_all, n = len(rows), len(rows) // len(ctrls)
    rig = _batch_rig(rows)
    ref = ReferenceGenerator(reference, time_origin=0.0)
    dropouts, delay_line = Dropouts.of(rows), _DelayLine(rows)
    k0 = round(TRANSIENT_S / h)
    tally = _Tally(n_all, limits)
    adapting = any(getattr(p, "adaptation", "none") != "none"
                   for c in ctrls for p in (c.axes[0].params, c.axes[1].params))
    on_plate = np.ones(n_all, dtype=bool)
    errors = np.empty((n_all, steps + 1)) if trace else None
    sample = rig.measure_now()
    for k in range(steps + 1):
        t = k * h
        r = ref.sample(t)
        ym = r.position
        # A batch of one reports plain Python values: make every field (N, …).
        called = ~dropouts.withheld_rows() & np.atleast_1d(sample.contact)
        pos = np.atleast_2d(np.asarray(sample.position_m, dtype=float))
        cmd = np.concatenate([
            ctrl.step(t, called[j * n:(j + 1) * n], pos[j * n:(j + 1) * n], ym,
                      r.acceleration) for j, ctrl in enumerate(ctrls)])
        true = np.atleast_2d(np.asarray(sample.true_position_m, dtype=float))
        if experiment is not None:
            cmd = experiment.sent(t, called, cmd, pos, true)
        on_plate &= rig.plant.contact
        e = np.hypot(true[:, 0] - ym[0], true[:, 1] - ym[1])
        if errors is not None:
            errors[:, k] = np.where(on_plate, e, np.inf)
        if k >= k0:
            tally.add(e, cmd)
        tally.prev_cmd = cmd
        if adapting:
            tally.add_gains(np.concatenate([_gain_ratios(c) for c in ctrls]))
        if k < steps:
            sample = rig.advance(delay_line.applied(cmd), h)
        if progress is not None and k % max(steps // 10, 1) == 0 and k:
            progress(k / steps)
    return tally, on_plate, errors


def _gain_ratios(ctrl: BatchController) -> np.ndarray:
    """(N, 2) κ̂/κ of a batch's x and y axes (ones for a law without κ̂)."""
    return np.stack([getattr(a, "kappa_hat", a.params.kappa) / a.params.kappa
                     if hasattr(a.params, "kappa") else np.ones(ctrl.n) for a in ctrl.axes],
                    axis=1)


def _result(cset, variants, tally: _Tally, on_plate, errors, plant_seconds: float,
            wall_s: float, h: float) -> BatchResult:
    max_err = np.where(on_plate, tally.max_err, np.inf)
    rms = np.where(on_plate, np.sqrt(tally.sq_err / tally.count), np.inf)
    return BatchResult(
        name=cset.name, variants=variants, stable=on_plate & (max_err < DELTA_M),
        rms_mm=rms * 1e3, max_mm=max_err * 1e3,
        jitter_mrad=np.sqrt(tally.sq_jit / max(tally.count - 1, 1)) * 1e3,
        saturation_share=tally.sat / tally.count, on_plate=on_plate,
        plant_seconds=plant_seconds, wall_s=wall_s, error_trace=errors, h=h,
        kappa_ratio_range=tally.gain_range,
    )


def _quantile(a: np.ndarray, q: float) -> float:
    return float(np.quantile(a, q, method="higher"))


def summarise(res: BatchResult) -> dict[str, float]:
    """The table's figures of one gain set (inf where a ball fell off)."""
    return {
        "plants": float(res.stable.size),
        "stable_share": float(res.stable.mean()),
        "rms_median_mm": _quantile(res.rms_mm, 0.5),
        "rms_p90_mm": _quantile(res.rms_mm, 0.9),
        "rms_worst_mm": float(res.rms_mm.max()),
        "max_worst_mm": float(res.max_mm.max()),
        "jitter_median_mrad": _quantile(res.jitter_mrad, 0.5),
        "saturation_share": float(res.saturation_share.mean()),
        "plant_s_per_wall_s": res.plant_seconds / res.wall_s if res.wall_s > 0 else 0.0,
    }


def worst(res: BatchResult, count: int = 5) -> list[tuple[RigVariant, float, float]]:
    """The ``count`` plants with the largest RMS error: (variant, RMS mm, max mm)."""
    order = np.argsort(-np.nan_to_num(res.rms_mm, posinf=1e9), kind="stable")[:count]
    return [(res.variants[i], float(res.rms_mm[i]), float(res.max_mm[i])) for i in order]
