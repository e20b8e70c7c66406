"""Rig identification: the project's plant fitted to a recorded run (pure, no ROS).

A bag of a run holds, per axis, the servo commands u(t_j) that were sent (stamped
with the measurement they answer) and the ball positions y(t_k) the screen reported.
Where it also holds servo/state as the driver records it, the pulses the device held
at each sample, the fit takes those for u instead (``applied_lag_samples``): on a busy
host a command can reach the servos a sample or more late.
The model that maps one to the other is ``ballplate_sim.plant`` itself (docs/
identification.md), one axis at a time, with:

- the dead time τ = (d + f)·h: the command stamped t_j drives the servo from t_j + τ
  (the loop's computation, the link, the device's servo frame, and Ξ's extra delay);
- the linkage gain r_arm/L, the servo's small-signal bandwidth and its no-load speed
  (slew), as factors on the base rig's;
- the plate's level error α₀ on that axis and the rolling resistance c_rr of (30a).

The ball enters (30a) only through k = m_b/(m_b + I_b/r_b²) times the linkage gain
G: the position data determine b = k g G (the controller's b̂), not k and G apart.
So the ball type is stated, not fitted, and so is its mass (``base.ball_mass_kg``: a
lab weighs its ball), which loads the servos: its weight on the plate makes them
droop, more the further out the ball is, and a fit with a mass 40 % off moves b by
about 5 %. The linkage gain is reported for the stated ball.

The fit is an output-error least squares (scipy) by multiple shooting: the run is
cut into segments of ``segment_s``, each simulated from an initial position and
velocity of its own (free parameters), which keeps the open-loop double integrator
from drifting over a long run. Every segment is one row of a batched plant, so one
evaluation of the residuals is one batched simulation. Readings are compared where
the screen reported contact; a Huber loss keeps the screen's spikes from pulling the
fit. The 95 % intervals come from the Gauss-Newton covariance at the optimum.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares

from ballplate_control.trajectories import ReferenceConfig
from ballplate_sim.plant import BALL_TYPES, Plant, PlantParams
from ballplate_sim.touchscreen import TouchScreenParams
from ballplate_sim.uncertainty import RigVariant
from ballplate_studies.metrics import RunSeries
from ballplate_studies.robustness import ControllerSet, record_run

__all__ = ["AxisFit", "Estimate", "RigFit", "fit_axis", "fit_rig", "fitted_variant", "prbs",
           "rig_file_text", "rig_parameters"]

#: The fitted parameters of one axis, in the order of the parameter vector.
GLOBALS = ("linkage_gain", "servo_bandwidth", "servo_speed", "level_error_rad",
           "rolling_resistance", "dead_time_samples")
#: Their search bounds: factors on the base rig, radians, c_rr, samples.
BOUNDS = {
    "linkage_gain": (0.3, 3.0), "servo_bandwidth": (0.1, 4.5),  # 450 rad/s: RK4 at 1 ms
    "servo_speed": (0.1, 3.0), "level_error_rad": (-math.radians(8), math.radians(8)),
    "rolling_resistance": (0.0, 0.05), "dead_time_samples": (0.0, 5.0),
}
#: A parameter is poorly determined when its 95 % half-interval exceeds this share
#: of its value (factors) or this much outright (α₀ in rad, c_rr, dead time).
POOR_RELATIVE = 0.2
POOR_ABSOLUTE = {"level_error_rad": math.radians(0.2), "rolling_resistance": 0.002,
                 "dead_time_samples": 0.25}
Z95 = 1.959964
#: Samples each segment's simulation runs before its first reading (4 time constants
#: of the slowest servo of Ξ), so that the servos' state there is the rig's.
WARMUP_SAMPLES = 5
#: The most whole samples of dead time the fit considers.
MAX_WHOLE_DELAY = int(BOUNDS["dead_time_samples"][1])
#: The segments' length (s). Each segment's start is fitted from its own readings,
#: and in closed loop those readings' noise has already moved the commands that
#: follow: the shorter the segment, the more of that correlation the fit takes for
#: plant, which shows as a larger b and a shorter lag. Measured on rigs of Ξ with
#: 1-2 mm of noise (docs/identification.md): b +11 % at 1 s, +3 % at 2 s, within ±2 %
#: at 3 s; at 5 s the open-loop stretches drift the other way (−5 %).
SEGMENT_S = 3.0
#: The simulated plate for the fit: large, so no candidate's ball falls off it.
FIT_PLATE_HALF_M = (5.0, 5.0)
#: A servo/state sample reports the command of L samples earlier when the two agree
#: to this (rad): the driver's state is the angle of a pulse rounded to the µs, within
#: 0.8 mrad of its command at the default 637 µs/rad, within 2 mrad down to 250 µs/rad.
APPLIED_TOLERANCE_RAD = 2e-3
#: servo/state reports the commands in force (the driver's: the pulses the device
#: holds) when more than this share of its samples agree with the commands of one
#: fixed lag. A servo's arm angle (the simulator's) agrees with a command by chance
#: only: in a quarter of a demo's samples at its likeliest lag.
APPLIED_SHARE = 0.5


#: The experiment's path (m): the ball led slowly between four points 40 and 30 mm
#: out, at rest at each, while the excitation rides on the controller's commands.
EXPERIMENT_WAYPOINTS_M = (-0.04, -0.03, 0.04, -0.03, 0.04, 0.03, -0.04, 0.03)
EXPERIMENT_SPEED_M_S = 0.03
#: The excitation's default amplitude on each servo (rad): steps of 0.2 rad, an eighth
#: of the servo's travel, each of which moves the ball by under a millimetre.
EXPERIMENT_AMPLITUDE_RAD = 0.1


def experiment_reference(h: float) -> ReferenceConfig:
    """The reference of the identification experiment."""
    return ReferenceConfig(trajectory="min_jerk", h=h, speed=EXPERIMENT_SPEED_M_S,
                           waypoints=EXPERIMENT_WAYPOINTS_M)


def simulate_experiment(cset: ControllerSet, variant: RigVariant, duration_s: float,
                        amplitude_rad: float = EXPERIMENT_AMPLITUDE_RAD, seed: int = 3,
                        h: float = 0.02) -> RunSeries:
    """The experiment on a simulated plant of Ξ: ``cset`` holds the ball on the path
    of ``experiment_reference``, ``prbs(seed, …)`` is added to its commands; the
    series a recorder would take."""
    excitation = prbs(seed, duration_s, h, amplitude_rad)
    last = len(excitation) - 1
    return record_run(cset, variant, duration_s,
                      lambda t: excitation[min(round(t / h), last)],
                      experiment_reference(h), h)


def held_hidden_rigs(cset: ControllerSet, count: int,
                     seed: int) -> list[tuple[int, RigVariant]]:
    """The first ``count`` (seed, rig) of the rigs the device emulator hides
    (``--hidden-rig-seed``, seeds drawn from a generator of ``seed``) on which 20 s
    of the experiment under ``cset``, ROS-free, keep the ball within 80 % of the
    plate: Ξ holds rigs no fixed set can hold, and they say nothing of a fit."""
    from ballplate_sim.emulator import hidden_rig

    rng = np.random.default_rng(seed)
    found: list[tuple[int, RigVariant]] = []
    while len(found) < count:
        rig_seed = int(rng.integers(1, 2**31 - 1))
        rig = hidden_rig(rig_seed)
        series = simulate_experiment(cset, replace(rig, initial_position_m=(0.0, 0.0)), 20.0)
        if np.all(np.abs(series.y_true) < 0.8 * np.array(rig.plant.plate_half_size_m)):
            found.append((rig_seed, rig))
    return found


def prbs(seed: int, duration_s: float, h: float, amplitude_rad: float,
         max_hold_samples: int = 8) -> np.ndarray:
    """(steps + 1, 2) a random binary excitation per axis: ±``amplitude_rad``, each
    level held 1 … ``max_hold_samples`` samples, the two axes independent. Its power
    spreads from DC to about 2 / (h · (1 + max_hold)) Hz (11 Hz at h = 20 ms): the
    fast part is where the servo's lag and the dead time show, the slow part moves
    the ball, where the gain shows."""
    if not (amplitude_rad >= 0 and math.isfinite(amplitude_rad)):
        raise ValueError(f"amplitude_rad must be finite and >= 0 (got {amplitude_rad!r})")
    if max_hold_samples < 1:
        raise ValueError(f"max_hold_samples must be >= 1 (got {max_hold_samples})")
    steps = round(duration_s / h)
    rng = np.random.default_rng(seed)
    out = np.empty((steps + 1, 2))
    for axis in (0, 1):
        k, level = 0, 1.0 if rng.random() < 0.5 else -1.0
        while k <= steps:
            hold = int(rng.integers(1, max_hold_samples + 1))
            out[k:k + hold, axis] = level * amplitude_rad
            k, level = k + hold, -level
    return out


@dataclass(frozen=True)
class Estimate:
    """One fitted number with its 95 % interval."""

    value: float
    half_width: float
    poorly_determined: bool

    @property
    def low(self) -> float:
        return self.value - self.half_width

    @property
    def high(self) -> float:
        return self.value + self.half_width


@dataclass(frozen=True)
class AxisFit:
    """The fit of one axis (0 = x, 1 = y) for the stated ball."""

    axis: int
    estimates: dict[str, Estimate]
    b_m_s2_per_rad: Estimate   # k g G: the identifiable combination
    lag_s: Estimate            # dead time + servo lag: the other one
    residual_std_m: float      # robust std of the fit's residuals
    segments: int
    readings: int
    # Whole samples from a command's stamp to the servo/state that first reports it
    # in force, where the fit took the commands from servo/state; None: from the
    # commands sent (servo/command).
    state_lag_samples: int | None = None


@dataclass(frozen=True)
class RigFit:
    """Both axes, and what the readings say of the screen and its contact."""

    ball: str
    axes: tuple[AxisFit, AxisFit]
    noise_std_m: tuple[float, float]
    quantisation_m: tuple[float | None, float | None]
    dropout_rate: float
    notes: tuple[str, ...] = field(default=())


# ---------------------------------------------------------------- the data

@dataclass(frozen=True)
class _AxisData:
    """One axis of a run on the sample grid t_0 + k·h."""

    u: np.ndarray          # (K,) command in force over [t_k, t_{k+1}) with no dead time
    y: np.ndarray          # (K,) reading (NaN where the screen gave none)
    starts: np.ndarray     # (S,) first grid index of each segment
    length: int            # samples per segment


def sample_period(series: RunSeries) -> float:
    """The readings' own median period (s): the grid's step, and the simulation's. A
    rig's clock that runs 0.05 % off its nominal h would otherwise put the readings
    of a minute-long run a sample off their index; a bag without the run's h (no
    reference recorded) still has its readings' period."""
    steps = np.diff(series.t_meas)
    return float(np.median(steps)) if steps.size else float(series.h)


def _grid(series: RunSeries) -> tuple[float, int, np.ndarray, np.ndarray]:
    """The grid's origin and size, and the grid index of each reading and command."""
    h = sample_period(series)
    t0 = float(min(series.t_meas[0], series.t_cmd[0]))
    k_meas = np.rint((series.t_meas - t0) / h).astype(np.int64)
    k_cmd = np.rint((series.t_cmd - t0) / h).astype(np.int64)
    return t0, int(max(k_meas[-1], k_cmd[-1])) + 1, k_meas, k_cmd


def _axis_data(series: RunSeries, axis: int, segment_s: float) -> _AxisData:
    _, size, k_meas, k_cmd = _grid(series)
    y = np.full(size, np.nan)
    y[k_meas] = series.y[:, axis]
    u = np.zeros(size)
    # A command holds until the next one (the device keeps the last it was sent).
    index = np.searchsorted(k_cmd, np.arange(size), side="right") - 1
    has = index >= 0
    u[has] = series.u[index[has], axis]
    length = max(round(segment_s / sample_period(series)), 10)
    # Past the first commands: the warm-up and the dead time reach back before a start.
    first = int(k_cmd[0]) + WARMUP_SAMPLES + 8
    starts = np.arange(first, size - length + 1, length)
    enough = np.array([np.isfinite(y[a:a + length]).sum() >= length // 2 for a in starts],
                      dtype=bool)
    return _AxisData(u, y, starts[enough] if starts.size else starts, length)


def applied_lag_samples(series: RunSeries) -> int | None:
    """Where servo/state reports the commands in force (``APPLIED_SHARE``): the whole
    samples L from a command's stamp to the first state that reports it, the lag most
    state samples agree at. None where it does not, or was not recorded."""
    if min(series.t_state.size, series.t_cmd.size) < 10:
        return None
    t0, size, _, k_cmd = _grid(series)
    k_state = np.rint((series.t_state - t0) / sample_period(series)).astype(np.int64)
    sent = np.full((max(size, int(k_state.max()) + 1), 2), np.nan)
    sent[k_cmd] = series.u
    shares = []
    for lag in range(1, MAX_WHOLE_DELAY + 2):
        j = k_state - lag
        ok = j >= 0
        close = np.abs(series.u_state[ok] - sent[j[ok]]) <= APPLIED_TOLERANCE_RAD
        shares.append(np.count_nonzero(np.all(close, axis=1)) / k_state.size)
    best = int(np.argmax(shares))
    return best + 1 if shares[best] > APPLIED_SHARE else None


def _in_force(series: RunSeries) -> tuple[RunSeries, int | None]:
    """The series with the commands the device held, where servo/state reports them,
    and their lag L (``applied_lag_samples``); else the series as it is and None."""
    lag = applied_lag_samples(series)
    if lag is None:
        return series, None
    # The pulses a state reports at t_k took effect within (t_{k-1}, t_k]. Stamped
    # t_{k-1}, they leave the fit the fraction of a sample in which they did; the
    # L - 1 whole samples before it are the lag's.
    return replace(series, t_cmd=series.t_state - sample_period(series),
                   u=series.u_state), lag


# ---------------------------------------------------------------- the model

def _axis_params(base: PlantParams, ball: str, g: np.ndarray) -> PlantParams:
    return base.scaled(linkage_gain=float(g[0]), servo_bandwidth=float(g[1]),
                       servo_speed=float(g[2]), ball=ball,
                       plate_half_size_m=FIT_PLATE_HALF_M)


def _simulate(data: _AxisData, axis: int, base: PlantParams, ball: str, h: float,
              g: np.ndarray, x0: np.ndarray, v0: np.ndarray) -> np.ndarray:
    """(M, S, L) the axis's position at every sample of every segment, for each of M
    parameter sets: globals ``g`` (M, 6), starts ``x0`` and ``v0`` (M, S). One batched
    plant runs them all, so they must share the dead time (it sets the steps'
    durations); each row of the batch is integrated alone (``rk4_rows``), so a set's
    answer does not depend on the others beside it."""
    n_sets, n_seg, length = g.shape[0], data.starts.size, data.length
    dead_time = float(g[0, GLOBALS.index("dead_time_samples")])
    if np.any(g[:, GLOBALS.index("dead_time_samples")] != dead_time):
        raise ValueError("the parameter sets of one simulation must share the dead time")
    level = np.zeros((n_sets * n_seg, 2))
    level[:, axis] = np.repeat(g[:, 3], n_seg)
    plant = Plant([p for row in g for p in [_axis_params(base, ball, row)] * n_seg],
                  level_error_rad=level, rolling_resistance=np.repeat(g[:, 4], n_seg))
    whole = math.floor(dead_time)
    rest = dead_time - whole
    u = data.u

    def command(k: np.ndarray) -> np.ndarray:
        cmd = np.zeros((n_sets * n_seg, 2))
        cmd[:, axis] = np.tile(u[np.clip(k, 0, u.size - 1)], n_sets)
        return cmd

    # Each segment is simulated from WARMUP_SAMPLES before its first reading. The
    # servos start settled at the oldest command any dead time in BOUNDS could still
    # apply then, the same for every τ, so the residuals are continuous in τ (a start
    # at the command in force for this τ would jump as τ crosses a whole sample). By
    # the first reading the servos follow the commands as the rig's did; the kick the
    # start leaves on the ball, the segment's own (x0, v0) take up: they are the
    # ball's state at the start of the warm-up.
    first = data.starts - WARMUP_SAMPLES
    position, velocity = np.zeros((n_sets * n_seg, 2)), np.zeros((n_sets * n_seg, 2))
    position[:, axis], velocity[:, axis] = np.ravel(x0), np.ravel(v0)
    plant.reset(position, velocity, command(first - MAX_WHOLE_DELAY - 1))
    out = np.empty((n_sets * n_seg, length))
    for j in range(1, WARMUP_SAMPLES + length):
        k = first + j - 1  # the interval [t_k, t_{k+1})
        if rest > 0:
            # Within it the command of k − d − 1 still drives for f·h, then k − d's.
            plant.step(command(k - whole - 1), rest * h)
        plant.step(command(k - whole), (1.0 - rest) * h)
        if j >= WARMUP_SAMPLES:
            out[:, j - WARMUP_SAMPLES] = plant.ball_position[:, axis]
    return out.reshape(n_sets, n_seg, length)


# ---------------------------------------------------------------- the fit

def _initial_states(data: _AxisData, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Per segment, a line through its first readings: where it starts and how fast,
    at the start of its warm-up."""
    x0, v0 = np.empty(data.starts.size), np.empty(data.starts.size)
    for s, a in enumerate(data.starts):
        window = data.y[a:a + 8]
        t = np.arange(window.size) * h
        ok = np.isfinite(window)
        if ok.sum() >= 2:
            slope, intercept = np.polyfit(t[ok], window[ok], 1)
        else:
            slope, intercept = 0.0, float(np.nanmean(data.y[a:a + data.length]))
        # Back to the warm-up's start, where the simulation takes them.
        x0[s], v0[s] = intercept - slope * WARMUP_SAMPLES * h, slope
    return x0, v0


def third_difference_std(y: np.ndarray) -> float | None:
    """The std (m) of one reading's noise and rounding together, from the third
    differences of consecutive readings on the grid (NaN: no reading): for white
    noise their variance is 20σ², while the ball's own motion adds little (its jerk
    times h³, a tenth of a millimetre at a step of the excitation). The screen's
    spikes are left out (``_spike_free``). None with fewer than 10."""
    d3 = y[3:] - 3.0 * y[2:-1] + 3.0 * y[1:-2] - y[:-3]
    finite = np.isfinite(d3)
    if np.count_nonzero(finite) < 10:
        return None
    return float(np.std(d3[_spike_free(d3, finite)]) / math.sqrt(20.0))


def _spike_free(d3: np.ndarray, finite: np.ndarray, passes: int = 3) -> np.ndarray:
    """The third differences no spike enters. A spike (10-30 mm on a screen of 1 mm of
    noise) enters four of them, times 1, 3, 3 and 1: the two times 3 stand out beyond
    4 robust σ, and all four go with them, with their neighbours. Spikes, common
    under a light ball, inflate the robust σ itself, so it is taken again from what
    is left, ``passes`` times. On a hollow ball of half the mass (rig 1456756035 of
    the emulator, 10 % of its third differences spiked) the noise came out 67 % high
    at 5 σ with the spikes' small footprints kept; 3 % with this."""
    keep = finite.copy()
    for _ in range(passes):
        centre = np.median(d3[keep])
        robust = 1.4826 * np.median(np.abs(d3[keep] - centre))
        if robust == 0:
            return keep
        spiked = finite & (np.abs(d3 - centre) > 4.0 * robust)
        near = np.convolve(spiked.astype(float), np.ones(7), mode="same") > 0
        keep = finite & ~near
    return keep


def reading_noise_std(y: np.ndarray, step_m: float | None) -> float | None:
    """The screen's noise std (m) from the readings on the grid, not from a fit's
    residuals (which hold the model's misfit too): ``third_difference_std`` holds the
    noise and the rounding to the step (q²/12) together; this is less the latter."""
    total = third_difference_std(y)
    if total is None:
        return None
    rounding = 0.0 if step_m is None else step_m * step_m / 12.0
    return math.sqrt(max(total * total - rounding, 0.0))


def _noise_scale(y: np.ndarray) -> float:
    """The Huber loss's scale: the readings' noise, roughly."""
    std = third_difference_std(y)
    return 1e-3 if std is None else max(std, 1e-5)


def _jacobian(simulate, p: np.ndarray, steps: np.ndarray, n_seg: int,
              seen: np.ndarray, scale: float) -> np.ndarray:
    """Forward differences of the residuals, dense. Every global moves every
    residual; a segment's start moves only its own row of the batch, so all the
    segments' positions are stepped in one parameter set, and all their velocities
    in one more. ``simulate`` takes a stack of sets that share the dead time: ``p``,
    each other global stepped and the two groups go in one batch, τ stepped in a
    second (2 simulations per Jacobian, not 6 + 2S)."""
    n_glob = len(GLOBALS)
    tau = GLOBALS.index("dead_time_samples")
    others = [i for i in range(n_glob) if i != tau]
    groups = (slice(n_glob, n_glob + n_seg), slice(n_glob + n_seg, None))
    stepped = [_stepped(p, steps, i) for i in others] + [_stepped(p, steps, g)
                                                         for g in groups]
    base, *moved = simulate(np.stack([p, *stepped]))
    moved.append(simulate(_stepped(p, steps, tau)[None])[0])
    length = base.shape[1]
    jac = np.zeros((n_seg * length, p.size))
    for i, m in zip([*others, tau], [*moved[:len(others)], moved[-1]], strict=True):
        jac[:, i] = (np.where(seen, m - base, 0.0) / (steps[i] * scale)).ravel()
    rows = np.arange(n_seg * length).reshape(n_seg, length)
    for group, m in zip(groups, moved[len(others):-1], strict=True):
        change = np.where(seen, m - base, 0.0) / (steps[group][:, None] * scale)
        columns = np.arange(p.size)[group]
        for s in range(n_seg):
            jac[rows[s], columns[s]] = change[s]
    return jac


def _stepped(p: np.ndarray, steps: np.ndarray, which: int | slice) -> np.ndarray:
    """``p`` with the parameters ``which`` moved by their difference steps."""
    q = p.copy()
    q[which] += steps[which]
    return q


def fit_axis(series: RunSeries, axis: int, base: PlantParams | None = None,
             ball: str | None = None, segment_s: float = SEGMENT_S,
             dead_time_guess_samples: float = 0.5, reading_lead_s: float = 0.0,
             servo_state: bool = True) -> AxisFit:
    """Fit one axis of ``series`` (see the module docstring). ``reading_lead_s``: how
    long before its stamp the screen read this axis (x is read before y); the
    readings then lag the commands by that much less, and the dead time reported is
    the one from the stamp, what the loop sees. The dead time's start is half a
    sample: at a whole number of samples the servo's deadband makes the residuals
    jump by a little, and a fit started exactly there can stop at its first step.
    ``servo_state``: where servo/state reports the commands in force, fit those
    (``_in_force``): they are what the servos got, a command that came late, was
    clipped or slew-limited included, where the commands sent would each be placed
    one fixed dead time after their stamp. On a busy host a tenth of them is not."""
    base = PlantParams() if base is None else base
    ball = base.ball if ball is None else ball
    if ball not in BALL_TYPES:
        raise ValueError(f"ball must be one of {tuple(BALL_TYPES)} (got {ball!r})")
    series, state_lag = _in_force(series) if servo_state else (series, None)
    h = sample_period(series)
    if not (math.isfinite(h) and h > 0):
        raise ValueError("the run's readings have no sample period (fewer than two)")
    data = _axis_data(series, axis, segment_s)
    n_seg, length = data.starts.size, data.length
    if n_seg < 3:
        raise ValueError(f"the run holds {n_seg} usable segments of {segment_s} s; "
                         "an identification needs at least 3")
    target = np.stack([data.y[a:a + length] for a in data.starts])
    seen = np.isfinite(target)
    target = np.where(seen, target, 0.0)
    scale = _noise_scale(data.y)
    n_glob = len(GLOBALS)

    def simulate(sets: np.ndarray) -> np.ndarray:  # (M, P) → (M, S, L)
        return _simulate(data, axis, base, ball, h, sets[:, :n_glob],
                         sets[:, n_glob:n_glob + n_seg], sets[:, n_glob + n_seg:])

    def residuals(p: np.ndarray) -> np.ndarray:
        return (np.where(seen, simulate(p[None])[0] - target, 0.0) / scale).ravel()

    x0, v0 = _initial_states(data, h)
    glob0 = np.array([1.0, 1.0, 1.0, 0.0, 0.001, dead_time_guess_samples])
    lower = np.concatenate([[BOUNDS[n][0] for n in GLOBALS], x0 - 0.05, v0 - 0.5])
    upper = np.concatenate([[BOUNDS[n][1] for n in GLOBALS], x0 + 0.05, v0 + 0.5])
    start = np.clip(np.concatenate([glob0, x0, v0]), lower, upper)
    # Absolute difference steps. The dead time's is a fiftieth of a sample: the plant
    # takes ceil(duration / substep) substeps per piece of a sample, so a step of τ
    # that moves the switching instant by less than RK4's own error measures that.
    steps = np.concatenate([[1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 0.02],
                            np.full(n_seg, 1e-6), np.full(n_seg, 1e-5)])
    # ftol 1e-5: the cost is a sum of squares in units of the noise, so a relative
    # change of 1e-5 at the end is far below one unit of χ², what an interval is made of.
    fit = least_squares(residuals, start, bounds=(lower, upper), loss="huber",
                        f_scale=3.0, x_scale="jac", tr_solver="exact", max_nfev=100,
                        ftol=1e-5,
                        jac=lambda p: _jacobian(simulate, _inside(p, steps, upper), steps,
                                                n_seg, seen, scale))
    offset = (0 if state_lag is None else state_lag - 1) - reading_lead_s / h
    return replace(_axis_result(fit, axis, base, ball, h, scale, int(seen.sum()), n_seg,
                                offset), state_lag_samples=state_lag)


def _inside(p: np.ndarray, steps: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """``p`` moved back from the upper bounds by a difference step, where it sits."""
    return np.minimum(p, upper - steps)


def poorly_determined(name: str, value: float, half_width: float) -> bool:
    """The rule of ``POOR_RELATIVE`` / ``POOR_ABSOLUTE`` for one fitted parameter."""
    if name in POOR_ABSOLUTE:
        return bool(half_width > POOR_ABSOLUTE[name])
    return bool(half_width > POOR_RELATIVE * abs(value))


def _axis_result(fit, axis: int, base: PlantParams, ball: str, h: float, scale: float,
                 readings: int, n_seg: int, dead_time_offset_samples: float) -> AxisFit:
    n_glob = len(GLOBALS)
    glob = fit.x[:n_glob].copy()
    glob[GLOBALS.index("dead_time_samples")] += dead_time_offset_samples  # see fit_axis
    jac = fit.jac.toarray() if hasattr(fit.jac, "toarray") else np.asarray(fit.jac)
    r = fit.fun * scale
    dof = max(readings - fit.x.size, 1)
    inlier = np.abs(fit.fun) <= 3.0
    s2 = float(np.sum(r[inlier] ** 2) / dof) / scale**2
    # Columns scaled to unit norm first: the segments' velocities and the factors
    # differ by orders of magnitude, and an unscaled inverse would lose the small.
    norms = np.linalg.norm(jac, axis=0)
    norms[norms == 0] = 1.0
    scaled = jac / norms
    cov = s2 * (np.linalg.pinv(scaled.T @ scaled) / np.outer(norms, norms))[:n_glob, :n_glob]
    half = Z95 * np.sqrt(np.maximum(np.diag(cov), 0.0))
    half[np.linalg.norm(jac[:, :n_glob], axis=0) == 0] = np.inf  # no effect: unknown
    estimates = {}
    for i, name in enumerate(GLOBALS):
        value = float(glob[i])
        estimates[name] = Estimate(value, float(half[i]),
                                   poorly_determined(name, value, float(half[i])))
    # b = k g G is linear in the linkage factor: its interval is that factor's.
    b_unit = _b(base, ball, 1.0)
    link = estimates["linkage_gain"]
    b = Estimate(b_unit * link.value, b_unit * link.half_width,
                 link.half_width > POOR_RELATIVE * link.value)
    used = r[fit.fun != 0.0]
    mad = float(np.median(np.abs(used - np.median(used)))) if used.size else 0.0
    return AxisFit(axis, estimates, b, _lag(base, ball, h, glob, cov),
                   1.4826 * mad, n_seg, readings)


def _lag_s(base: PlantParams, ball: str, h: float, g: np.ndarray) -> float:
    """The low-frequency lag from command to plate: the dead time plus the servo's
    2ζ/ω_n (its linearisation's first-order term). Dead time and servo lag look
    alike below the servo's bandwidth, where most of a run's information is; their
    sum is what the data pin down."""
    p = _axis_params(base, ball, g)
    return float(g[5] * h + 2.0 * p.servo_effective_damping_ratio / p.servo_bandwidth_rad_s)


def _lag(base: PlantParams, ball: str, h: float, g: np.ndarray, cov: np.ndarray) -> Estimate:
    """``_lag_s`` with its interval by the delta method (forward differences)."""
    value = _lag_s(base, ball, h, g)
    grad = np.zeros(g.size)
    for i in range(g.size):
        step = 1e-6 * max(1.0, abs(g[i]))
        q = g.copy()
        q[i] += step if q[i] + step <= BOUNDS[GLOBALS[i]][1] else -step
        grad[i] = (_lag_s(base, ball, h, q) - value) / (q[i] - g[i])
    half = Z95 * math.sqrt(max(float(grad @ cov @ grad), 0.0)) if np.all(np.isfinite(cov)) \
        else math.inf
    return Estimate(value, half, half > POOR_RELATIVE * value)


def _b(base: PlantParams, ball: str, linkage_factor: float) -> float:
    p = base.scaled(linkage_gain=linkage_factor, ball=ball)
    return p.rolling_gain * p.gravity_m_s2 * p.linkage_gain


# ---------------------------------------------------------------- the screen

def quantisation_step(values: np.ndarray) -> float | None:
    """The step of the lattice the readings of one axis lie on (counts → metres), or
    None when they lie on none: a calibration that mixes the axes, or too few."""
    v = np.unique(values[np.isfinite(values)])
    if v.size < 20:
        return None
    step = float(np.median(np.diff(v)))
    if step <= 0:
        return None
    off = (v - v[0]) / step
    on_lattice = np.abs(off - np.rint(off)) < 0.05
    return step if on_lattice.mean() > 0.95 else None


def dropout_rate(series: RunSeries) -> float:
    """Dropouts started per sample outside one: the runs of grid samples, between the
    first and the last reading, that brought no reading."""
    _, _, k_meas, _ = _grid(series)
    k = np.unique(k_meas)
    gaps = np.diff(k) - 1
    missing = int(gaps.sum())
    inside = int(k[-1] - k[0] + 1) - missing
    return float((gaps > 0).sum() / max(inside, 1))


def fit_rig(series: RunSeries, base: PlantParams | None = None, ball: str | None = None,
            segment_s: float = SEGMENT_S, x_read_lead_s: float | None = None,
            progress: Callable[[str], None] | None = None) -> RigFit:
    """Both axes of ``series``, the screen's noise and step, and the dropout rate.
    ``x_read_lead_s``: how long before y the screen reads x (default: the screen
    model's)."""
    base = PlantParams() if base is None else base
    ball = base.ball if ball is None else ball
    if x_read_lead_s is None:
        x_read_lead_s = TouchScreenParams().x_to_y_read_offset_s
    axes = []
    for axis in (0, 1):
        if progress is not None:
            progress(f"fitting axis {'xy'[axis]}")
        axes.append(fit_axis(series, axis, base, ball, segment_s,
                             reading_lead_s=x_read_lead_s if axis == 0 else 0.0))
    steps = tuple(quantisation_step(series.y[:, axis]) for axis in (0, 1))
    noise = []
    for axis, q in enumerate(steps):
        std = reading_noise_std(_axis_data(series, axis, segment_s).y, q)
        noise.append(axes[axis].residual_std_m if std is None else std)
    notes = [f"{name} of axis {'xy'[a.axis]} is poorly determined by this run"
             for a in axes for name, e in a.estimates.items() if e.poorly_determined]
    lag = axes[0].state_lag_samples
    if lag is not None:
        notes.insert(0, "fitted to the commands servo/state reports in force, most of them "
                        f"{lag} samples after the command's stamp")
    return RigFit(ball, (axes[0], axes[1]), (noise[0], noise[1]), steps,
                  dropout_rate(series), tuple(notes))


# ---------------------------------------------------------------- the rig file

def _pooled(a: Estimate, b: Estimate, otherwise: float) -> float:
    """Both axes' estimates of one shared parameter, weighted by inverse variance,
    from the axes that determine it; ``otherwise`` (the base rig's value) when
    neither does: a number the run does not pin down is not written as if it did."""
    good = [e for e in (a, b) if not e.poorly_determined and math.isfinite(e.half_width)]
    if not good:
        return otherwise
    weights = [1.0 / max(e.half_width, 1e-12) ** 2 for e in good]
    return sum(w * e.value for w, e in zip(weights, good, strict=True)) / sum(weights)


def rig_parameters(fit: RigFit, base: PlantParams | None = None) -> dict[str, dict]:
    """The ROS parameters of the identified rig, per node: the plant node's physical
    parameters and the controller's b̂. The plant has one linkage gain, servo and
    rolling resistance for both axes: the axes' estimates are pooled."""
    base = PlantParams() if base is None else base
    x, y = (a.estimates for a in fit.axes)
    unchanged = {"linkage_gain": 1.0, "servo_bandwidth": 1.0, "servo_speed": 1.0,
                 "rolling_resistance": 0.0}
    shared = {name: _pooled(x[name], y[name], value) for name, value in unchanged.items()}

    def level(e: Estimate) -> float:
        return 0.0 if e.poorly_determined else round(e.value, 6)

    plant = base.scaled(linkage_gain=shared["linkage_gain"],
                        servo_bandwidth=shared["servo_bandwidth"],
                        servo_speed=shared["servo_speed"], ball=fit.ball)
    plant_values: dict[str, object] = {
        "ball": fit.ball,
        "ball_mass_kg": plant.ball_mass_kg,
        "servo_arm_m": round(plant.servo_arm_m, 6),
        "servo_bandwidth_rad_s": round(plant.servo_bandwidth_rad_s, 3),
        "servo_speed_s_per_60deg": round(plant.servo_speed_s_per_60deg, 5),
        "level_error_rad": [level(x["level_error_rad"]), level(y["level_error_rad"])],
        "rolling_resistance": round(shared["rolling_resistance"], 6),
        "screen.noise_std_m": round(0.5 * sum(fit.noise_std_m), 7),
    }
    if all(q is not None for q in fit.quantisation_m):
        plant_values["screen.counts_per_m"] = [round(1.0 / q, 3) for q in fit.quantisation_m]
    b_hat = _pooled(fit.axes[0].b_m_s2_per_rad, fit.axes[1].b_m_s2_per_rad,
                    _b(base, fit.ball, 1.0))
    return {"plant": plant_values, "controller": {"b_hat": round(b_hat, 5)}}


def pooled_dead_time(fit: RigFit) -> Estimate:
    """Both axes' dead times pooled by inverse variance, and judged pooled: the dead
    time is the link's and the firmware's, the same for both servos, so two axes that
    each leave it a little open (2.5 ± 0.3 and 2.2 ± 0.3 samples) pin it down together."""
    both = [a.estimates["dead_time_samples"] for a in fit.axes]
    both = [e for e in both if math.isfinite(e.half_width) and e.half_width > 0]
    if not both:
        return Estimate(0.0, math.inf, True)
    weights = [1.0 / e.half_width**2 for e in both]
    value = sum(w * e.value for w, e in zip(weights, both, strict=True)) / sum(weights)
    half = 1.0 / math.sqrt(sum(weights))
    return Estimate(value, half, poorly_determined("dead_time_samples", value, half))


def dead_time_samples(fit: RigFit) -> int:
    """The whole samples of dead time (what a lockstep study's extra delay and the
    emulator's take). Where the fit took servo/state, whose pulses the commands reached
    L samples after their stamps: L - 1, the whole samples before the one in which
    they took effect, measured, where the fit's fraction trades off against the
    servo's lag. Else the pooled dead time rounded, 0 (the base rig's) when even
    pooled it is undetermined."""
    lag = fit.axes[0].state_lag_samples
    if lag is not None:
        return lag - 1
    pooled = pooled_dead_time(fit)
    return 0 if pooled.poorly_determined else max(0, round(pooled.value))


def rig_file_text(fit: RigFit, source: str, base: PlantParams | None = None) -> str:
    """``rig_parameters`` as a ROS parameters file, with the fit in its comments and
    under ``identification`` (a section no node reads; the studies do)."""
    import yaml

    params = rig_parameters(fit, base)
    lines = [f"# The rig identified from {source} (docs/identification.md).",
             f"# Ball stated as {fit.ball}: the data give b = k g G, not k and G apart.",
             "# Use: --params-file config/ballplate.yaml --params-file <this file>."]
    lines += [f"# {note}" for note in fit.notes]
    body = {f"/**/{node}": {"ros__parameters": values} for node, values in params.items()}
    body["/**/identification"] = {"ros__parameters": _fit_record(fit)}
    return "\n".join(lines) + "\n" + yaml.safe_dump(body, sort_keys=False)


def _fit_record(fit: RigFit) -> dict[str, object]:
    record: dict[str, object] = {"dead_time_samples": dead_time_samples(fit),
                                 "dropout_rate": round(fit.dropout_rate, 5)}
    for a in fit.axes:
        key = "xy"[a.axis]
        for name, e in (*a.estimates.items(), ("b_m_s2_per_rad", a.b_m_s2_per_rad),
                        ("lag_s", a.lag_s)):
            record[f"{key}.{name}"] = [round(e.value, 7), round(e.half_width, 7)]
    return record


def fitted_variant(fit: RigFit, base: PlantParams | None = None,
                   screen: TouchScreenParams | None = None, seed: int = 1,
                   initial_position_m: tuple[float, float] = (0.0, 0.0)) -> RigVariant:
    """The identified rig as a plant of the studies (``robustness.run_batch``): the
    rig file's plant, level error and rolling resistance, the pooled dead time as
    extra delay, the screen's fitted noise and step, the dropout rate; ``seed`` for
    its noise streams."""
    base = PlantParams() if base is None else base
    screen = TouchScreenParams() if screen is None else screen
    values = rig_parameters(fit, base)["plant"]
    plant = replace(base, **{k: values[k] for k in (
        "ball", "ball_mass_kg", "servo_arm_m", "servo_bandwidth_rad_s",
        "servo_speed_s_per_60deg")})
    scr = replace(screen, noise_std_m=values["screen.noise_std_m"],
                  counts_per_m=tuple(values.get("screen.counts_per_m", screen.counts_per_m)))
    level = values["level_error_rad"]
    return RigVariant(index=0, plant=plant, screen=scr, level_error_rad=(level[0], level[1]),
                      rolling_resistance=values["rolling_resistance"],
                      extra_delay_samples=dead_time_samples(fit),
                      dropout_rate=fit.dropout_rate,
                      initial_position_m=initial_position_m, screen_seed=seed,
                      dropout_seed=seed, factors=(("identified", "rig"),))
