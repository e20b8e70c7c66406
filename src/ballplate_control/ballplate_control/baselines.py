"""Baseline controllers for the benchmarks: PID and LQR + observer, per axis.

Both implement :class:`~ballplate_control.law.PlateController` exactly like the
consecutive compensator (same step/reset/bumpless_from/set_params, same lost-ball
behaviour, same direction and clipping), so the controller node can switch between
them live. Their parameter sets add their own fields to the ones every law shares
(:class:`~ballplate_control.law.LawParams`: h, direction, u_limit_rad, …).

Sign convention shared with the compensator (ballplate_control.law): the control u is
in the frame with a positive high-frequency gain, ë = b̂·u − ÿ_m, and the servo command
is θ = direction·u; with direction = −1 a positive servo angle accelerates the ball to
−x ((30a)).

PID (per axis), on e = y − y_m:

======  =================================================  =============
symbol  meaning                                            unit
======  =================================================  =============
I       integrator state (in u units)                      rad
D       filtered derivative, first-order, time constant    rad
        tf_s, backward Euler (stable for any h)
u       −(kp e + I + D) + u_ff                             rad
======  =================================================  =============

Anti-windup: back-calculation I += h·ki·e + (h/tt_s)(u − u_sat), or conditional
integration (stop integrating while saturated and the error drives further in).

LQR (per axis): state x = [e, ė, θ_s] (θ_s the servo angle reached through the
first-order lag τ; without it when servo_tau_s = 0), model ë = direction·b̂·θ_s − ÿ_m,
θ̇_s = (θ − θ_s)/τ, discretised with a zero-order hold at h. State feedback from the
discrete algebraic Riccati equation (scipy.linalg.solve_discrete_are), the state from a
current-estimator Kalman filter designed by the dual DARE; ÿ_m enters the prediction as
a known input, measurements as e = y − y_m.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import scipy.linalg

from ballplate_common.components import FLOAT_OPS, Ops
from ballplate_common.validation import non_negative as _non_negative
from ballplate_common.validation import positive as _positive

from .law import AxisLaw, AxisPairController, LawParams

__all__ = [
    "ANTI_WINDUP",
    "LQRAxis",
    "LQRCoefficients",
    "LQRController",
    "LQRDesign",
    "LQRParams",
    "PIDAxis",
    "PIDCoefficients",
    "PIDController",
    "PIDParams",
    "lqr_acquire",
    "lqr_design",
    "lqr_feedback",
    "lqr_posterior",
    "lqr_predict",
    "lqr_sample",
    "nominal_axis_model",
    "pid_acquire",
    "pid_sample",
    "validate_lqr_params",
    "validate_pid_params",
]

ANTI_WINDUP = ("back_calculation", "conditional", "none")


def _build(cls: type, fields_: dict[str, Any]) -> Any:
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(fields_) - known)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} field(s) {unknown}; known: {sorted(known)}")
    return cls(**fields_)


# --------------------------------------------------------------------------- PID


@dataclass(frozen=True)
class PIDParams(LawParams):
    """One axis' PID set; constructing it validates it (ValueError with reason).

    Defaults: tuned on the nominal plant under the same constraints as the compensator
    defaults (docs/tuning.md). The fields every law shares: :class:`LawParams`.
    """

    kp: float = 12.0  # rad/m
    ki: float = 2.0  # rad/(m·s)
    kd: float = 4.0  # rad·s/m
    tf_s: float = 0.02  # derivative filter time constant
    anti_windup: str = "conditional"
    tt_s: float = 0.2  # back-calculation tracking time

    def __post_init__(self) -> None:
        values = {
            "kp": _positive("kp", self.kp, "rad/m"),
            "ki": _non_negative("ki", self.ki),
            "kd": _non_negative("kd", self.kd),
            "tf_s": _positive("tf_s", self.tf_s, "s"),
            "tt_s": _positive("tt_s", self.tt_s, "s"),
        }
        super().__post_init__()  # the fields every law has
        if self.anti_windup not in ANTI_WINDUP:
            raise ValueError(f"anti_windup must be one of {ANTI_WINDUP}, got {self.anti_windup!r}")
        if self.anti_windup == "back_calculation" and values["tt_s"] < self.h:
            raise ValueError(
                f"tt_s = {values['tt_s']!r} s is shorter than the sample time h = "
                f"{self.h!r} s: the back-calculation loop would overshoot (needs tt_s ≥ h)"
            )
        self._store(values)

    def replace(self, **changes: Any) -> PIDParams:
        return validate_pid_params(**{**self.as_dict(), **changes})


def validate_pid_params(**fields_: Any) -> PIDParams:
    """Build a :class:`PIDParams`; any problem (also unknown fields) → ValueError."""
    return _build(PIDParams, fields_)


class PIDAxis(AxisLaw):
    """PID of one axis with filtered derivative and anti-windup."""

    def __init__(self, params: PIDParams | None = None) -> None:
        super().__init__()
        self._pending: PIDParams | None = None
        self._load(params if params is not None else PIDParams())
        self._i = 0.0
        self._df = 0.0
        self._e_prev = 0.0

    def _load(self, p: PIDParams) -> None:
        self._p = p
        self._co = PIDCoefficients(p)

    @property
    def integrator(self) -> float:
        return self._i

    def reset(self) -> None:
        if self._pending is not None:
            self._load(self._pending)
            self._pending = None
        self._i = self._df = self._e_prev = 0.0
        self._clear_output()

    def set_params(self, params: PIDParams) -> None:
        """Takes effect at the next step; integrator and derivative state are kept."""
        if not isinstance(params, PIDParams):
            raise TypeError(f"expected PIDParams, got {type(params).__name__}")
        self._pending = params

    def bumpless_from(self, theta_prev: float, t: float, e: float, ydd_m: float = 0.0) -> None:
        """Derivative state zero (e_prev = e) and the integrator carries the difference,
        so a step at this sample outputs theta_prev."""
        if self._pending is not None:
            self._load(self._pending)
            self._pending = None
        p = self._p
        theta = min(max(float(theta_prev), -p.u_limit_rad), p.u_limit_rad)
        u_target = p.direction * theta
        self._e_prev = e
        self._df = 0.0
        self._i = self._co.ff * ydd_m - u_target - p.kp * e
        self._theta = theta
        self._t_last = t
        self.lost = False

    def step(self, t: float, e: float | None, ydd_m: float = 0.0) -> float:
        if e is not None and not math.isfinite(e):
            e = None
        if self._pending is not None and (e is not None or self.lost):
            self._load(self._pending)
            self._pending = None
        if e is None:
            self._no_measurement(t, self._p.lost_timeout_s)
            return self._theta
        self._e_prev, self._df = pid_acquire(FLOAT_OPS, self.lost, self._e_prev, self._df, e)
        self.lost = False
        self._t_last = t
        self._theta, self.saturated, self._i, self._df = pid_sample(
            self._co, FLOAT_OPS, self._i, self._df, self._e_prev, e, ydd_m)
        self._e_prev = e
        return self._theta


class PIDCoefficients:
    """Per-sample constants of one PID set, as plain floats."""

    __slots__ = ("a", "aw", "b", "direction", "ff", "haw", "hki", "kp", "limit")

    def __init__(self, p: PIDParams) -> None:
        # Backward Euler of kd·s/(tf·s + 1): D(k) = a·D(k−1) + b·(e(k) − e(k−1)).
        self.a = p.tf_s / (p.tf_s + p.h)
        self.b = p.kd / (p.tf_s + p.h)
        self.hki = p.h * p.ki
        self.aw = p.anti_windup
        self.haw = p.h / p.tt_s
        self.ff = 1.0 / p.b_hat if p.feedforward else 0.0
        self.kp, self.direction, self.limit = p.kp, p.direction, p.u_limit_rad


# The PID's equations, written once on components (floats for one axis, (N,) arrays
# for a batch; ballplate_common.components): PIDAxis runs them on floats,
# ballplate_control.batch on arrays.


def pid_acquire(ops: Ops, lost: Any, e_prev: Any, df: Any, e: Any) -> tuple[Any, Any]:
    """(e_prev, D) where a lost axis re-acquires: no derivative kick (e_prev = e, D = 0);
    the integrator keeps its value."""
    return ops.where(lost, e, e_prev), ops.where(lost, 0.0, df)


def pid_sample(co: PIDCoefficients, ops: Ops, i: Any, df: Any, e_prev: Any, e: Any,
               ydd_m: Any) -> tuple[Any, Any, Any, Any]:
    """One measured sample: u = −(kp e + I + D) + u_ff, the limit and the anti-windup.

    Returns (θ, saturated, I(k+1), D(k)); e(k) is the next sample's e_prev.
    """
    df = co.a * df + co.b * (e - e_prev)
    u = -(co.kp * e + i + df)
    if co.ff:
        u = ops.where(ops.isfinite(ydd_m), u + co.ff * ydd_m, u)
    lim, direction = co.limit, co.direction
    theta_raw = direction * u
    saturated = (theta_raw > lim) | (theta_raw < -lim)
    theta = ops.clip(theta_raw, -lim, lim)
    di = co.hki * e
    if co.aw == "back_calculation":
        di = di + co.haw * (u - direction * theta)
    elif co.aw == "conditional":
        excess = u - direction * theta
        # −di is the change of u: skip it while saturated if it pushes further in.
        di = ops.where(saturated & (excess * -di > 0.0), 0.0, di)
    return theta, saturated, i + di, df


class PIDController(AxisPairController):
    """Two independent PID axes behind the PlateController interface (ballplate_control.law)."""

    axis_type = PIDAxis
    params_type = PIDParams


# --------------------------------------------------------------------------- LQR


@dataclass(frozen=True)
class LQRParams(LawParams):
    """One axis' LQR + observer set; constructing it validates it and solves both DAREs.

    Cost J = Σ q_pos e² + q_vel ė² + r_u θ² (units 1/m², s²/m², 1/rad²; only ratios
    matter). Kalman design: white acceleration disturbance of standard deviation
    accel_noise (m/s², per sample, entering like ÿ_m), servo-state noise servo_noise_rad,
    measurement noise meas_noise_m. The fields every law shares: :class:`LawParams`.
    """

    q_pos: float = 700.0           # weight on e² (1/m²)
    q_vel: float = 15.0            # weight on ė² (s²/m²)
    r_u: float = 1.0               # weight on θ² (1/rad²)
    servo_tau_s: float = 0.03      # servo lag in the design model; 0 = none
    accel_noise: float = 0.4       # Kalman: acceleration disturbance std (m/s²)
    servo_noise_rad: float = 0.0   # Kalman: servo-state noise std
    meas_noise_m: float = 0.0005   # Kalman: measurement noise std

    def __post_init__(self) -> None:
        values = {
            "q_pos": _positive("q_pos", self.q_pos, "1/m²"),
            "q_vel": _non_negative("q_vel", self.q_vel),
            "r_u": _positive("r_u", self.r_u, "1/rad²"),
            "servo_tau_s": _non_negative("servo_tau_s", self.servo_tau_s),
            "accel_noise": _positive("accel_noise", self.accel_noise, "m/s²"),
            "servo_noise_rad": _non_negative("servo_noise_rad", self.servo_noise_rad),
            "meas_noise_m": _positive("meas_noise_m", self.meas_noise_m, "m"),
        }
        super().__post_init__()  # the fields every law has
        self._store(values)
        lqr_design(self)  # raises ValueError when a Riccati equation has no solution

    def replace(self, **changes: Any) -> LQRParams:
        return validate_lqr_params(**{**self.as_dict(), **changes})


def validate_lqr_params(**fields_: Any) -> LQRParams:
    """Build an :class:`LQRParams`; any problem (also unknown fields) → ValueError."""
    return _build(LQRParams, fields_)


def nominal_axis_model(
    h: float, b_hat: float, direction: int, servo_tau_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete (A, B, E) of one axis' error state under a zero-order hold.

    x = [e, ė] or [e, ė, θ_s]; x(k+1) = A x(k) + B θ(k) + E ÿ_m(k), with
    ë = direction·b̂·θ_s − ÿ_m and θ̇_s = (θ − θ_s)/servo_tau_s when servo_tau_s > 0.
    """
    g = direction * b_hat
    if servo_tau_s > 0.0:
        Ac = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, g], [0.0, 0.0, -1.0 / servo_tau_s]])
        Bc = np.array([0.0, 0.0, 1.0 / servo_tau_s])
        Ec = np.array([0.0, -1.0, 0.0])
    else:
        Ac = np.array([[0.0, 1.0], [0.0, 0.0]])
        Bc = np.array([0.0, g])
        Ec = np.array([0.0, -1.0])
    n = Ac.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = Ac * h
    M[:n, n] = Bc * h
    M[:n, n + 1] = Ec * h
    X = scipy.linalg.expm(M)
    return X[:n, :n], X[:n, n], X[:n, n + 1]


@dataclass(frozen=True)
class LQRDesign:
    """Matrices of one LQR axis: model (A, B, E), state feedback K, estimator gain L."""

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    K: np.ndarray
    L: np.ndarray


def lqr_design(p: LQRParams) -> LQRDesign:
    """K from the control DARE, L (current-estimator Kalman gain) from the filter DARE.

    Cached on the fields that enter the design (validation and both axes share one
    solution; limits, timeout and feed-forward do not change it). The arrays are
    read-only.
    """
    return _lqr_design(
        p.q_pos, p.q_vel, p.r_u, p.servo_tau_s, p.accel_noise, p.servo_noise_rad,
        p.meas_noise_m, p.h, p.direction, p.b_hat,
    )


@functools.lru_cache(maxsize=64)
def _lqr_design(
    q_pos: float, q_vel: float, r_u: float, servo_tau_s: float, accel_noise: float,
    servo_noise_rad: float, meas_noise_m: float, h: float, direction: int, b_hat: float,
) -> LQRDesign:
    A, B, E = nominal_axis_model(h, b_hat, direction, servo_tau_s)
    n = A.shape[0]
    Q = np.diag([q_pos, q_vel, 0.0][:n])
    R = np.array([[r_u]])
    Bm = B.reshape(-1, 1)
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    try:
        # Squares of absurd noise levels overflow a float (OverflowError): a bad
        # parameter set like any other, not a crash.
        Qw = accel_noise**2 * np.outer(E, E)
        if n == 3:
            Qw[2, 2] += servo_noise_rad**2
        Rv = np.array([[meas_noise_m**2]])
        with np.errstate(all="raise"):
            P = scipy.linalg.solve_discrete_are(A, Bm, Q, R)
            K = np.linalg.solve(R + Bm.T @ P @ Bm, Bm.T @ P @ A).ravel()
            S = scipy.linalg.solve_discrete_are(A.T, C.T, Qw, Rv)
            L = (S @ C.T / (C @ S @ C.T + Rv)).ravel()
    except (np.linalg.LinAlgError, ValueError, FloatingPointError, OverflowError) as exc:
        raise ValueError(f"LQR design failed for this parameter set: {exc}") from None
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(L))):
        raise ValueError("LQR design produced non-finite gains")
    closed = np.max(np.abs(np.linalg.eigvals(A - np.outer(B, K))))
    est = np.max(np.abs(np.linalg.eigvals((np.eye(n) - np.outer(L, C)) @ A)))
    if not (closed < 1.0 and est < 1.0):
        raise ValueError(
            f"LQR design not stabilising: spectral radius of A − BK is {closed:.6g}, "
            f"of (I − LC)A is {est:.6g} (both must be < 1)"
        )
    for arr in (A, B, E, K, L):
        arr.flags.writeable = False
    return LQRDesign(A=A, B=B, E=E, K=K, L=L)


class LQRCoefficients:
    """Per-sample constants of one LQR set, as plain floats."""

    __slots__ = ("A", "B", "E", "K", "L", "ff", "limit", "n")

    def __init__(self, p: LQRParams, d: LQRDesign) -> None:
        self.n = d.A.shape[0]
        self.A = tuple(tuple(float(v) for v in row) for row in d.A)
        self.B = tuple(float(v) for v in d.B)
        self.E = tuple(float(v) for v in d.E)
        self.K = tuple(float(v) for v in d.K)
        self.L = tuple(float(v) for v in d.L)
        self.ff = p.direction / p.b_hat if p.feedforward else 0.0
        self.limit = p.u_limit_rad


# The LQR's equations, written once on components (floats for one axis, (N,) arrays
# for a batch; ballplate_common.components): LQRAxis runs them on floats,
# ballplate_control.batch on arrays. Sums are written out left to right: Python 3.12's
# sum() of floats is compensated, numpy's is not.


def lqr_posterior(co: LQRCoefficients, xbar: tuple[Any, ...], e: Any) -> tuple[Any, ...]:
    """x̂(k|k) = x̄ + L (e − x̄_1): the current estimator's measurement update."""
    innov = e - xbar[0]
    return tuple(x + g * innov for x, g in zip(xbar, co.L, strict=True))


def lqr_predict(co: LQRCoefficients, xhat: tuple[Any, ...], theta: Any,
                ydd_m: Any) -> tuple[Any, ...]:
    """x̄(k+1) = A x̂ + B θ + E ÿ_m, driven by the command actually sent."""
    out = []
    for row, b, g in zip(co.A, co.B, co.E, strict=True):
        acc = 0.0
        for a, x in zip(row, xhat, strict=True):
            acc = acc + a * x
        out.append(acc + b * theta + g * ydd_m)
    return tuple(out)


def lqr_feedback(co: LQRCoefficients, xhat: tuple[Any, ...], theta_ff: Any) -> Any:
    """θ = θ_ff − K x̂; with feed-forward the servo state is regulated about θ_ff."""
    K = co.K
    acc = K[0] * xhat[0] + K[1] * xhat[1]
    if co.n == 3:
        acc = acc + K[2] * (xhat[2] - theta_ff)
    return theta_ff - acc


def lqr_acquire(ops: Ops, lost: Any, xbar: tuple[Any, ...], e: Any) -> tuple[Any, ...]:
    """x̄ where a lost axis re-acquires: [e, 0(, θ_s kept)]."""
    return (ops.where(lost, e, xbar[0]), ops.where(lost, 0.0, xbar[1]), *xbar[2:])


def lqr_sample(co: LQRCoefficients, ops: Ops, xbar: tuple[Any, ...], e: Any,
               ydd_m: Any) -> tuple[Any, Any, tuple[Any, ...]]:
    """One measured sample: update, feedback, limit, prediction. Returns
    (θ, saturated, x̄(k+1)); the estimator sees the saturated command: no windup."""
    xhat = lqr_posterior(co, xbar, e)
    theta_raw = lqr_feedback(co, xhat, co.ff * ydd_m)
    lim = co.limit
    saturated = (theta_raw > lim) | (theta_raw < -lim)
    theta = ops.clip(theta_raw, -lim, lim)
    return theta, saturated, lqr_predict(co, xhat, theta, ydd_m)


class LQRAxis(AxisLaw):
    """LQR state feedback on a current-estimator Kalman filter, one axis."""

    def __init__(self, params: LQRParams | None = None) -> None:
        super().__init__()
        self._pending: tuple[LQRParams, LQRDesign] | None = None
        p = params if params is not None else LQRParams()
        self._load(p, lqr_design(p))
        self._xbar: tuple[float, ...] = (0.0,) * self._co.n  # prior estimate x̂(k|k−1)

    def _load(self, p: LQRParams, d: LQRDesign) -> None:
        self._p = p
        self._design = d
        self._co = LQRCoefficients(p, d)

    @property
    def design(self) -> LQRDesign:
        return self._design

    @property
    def estimate(self) -> tuple[float, ...]:
        """Prior state estimate x̂(k|k−1) = [e, ė(, θ_s)]."""
        return self._xbar

    def reset(self) -> None:
        if self._pending is not None:
            self._load(*self._pending)
            self._pending = None
        self._xbar = (0.0,) * self._co.n
        self._clear_output()

    def set_params(self, params: LQRParams) -> None:
        """Takes effect at the next step; the estimate is kept when its size is unchanged,
        otherwise the next measured step restarts it bumplessly from the last output."""
        if not isinstance(params, LQRParams):
            raise TypeError(f"expected LQRParams, got {type(params).__name__}")
        self._pending = (params, lqr_design(params))

    def _apply_pending(self, t: float, e: float | None, ydd_m: float) -> None:
        assert self._pending is not None
        n_old = self._co.n
        self._load(*self._pending)
        self._pending = None
        if self._co.n != n_old:
            self._xbar = (0.0,) * self._co.n
            if not self.lost and e is not None:
                self.bumpless_from(self._theta, t, e, ydd_m)

    def _natural(self, e: float, theta_servo: float) -> tuple[float, ...]:
        return (e, 0.0, theta_servo) if self._co.n == 3 else (e, 0.0)

    def bumpless_from(self, theta_prev: float, t: float, e: float, ydd_m: float = 0.0) -> None:
        """Least-squares prior estimate: nearest (Euclidean) to [e, 0, θ_prev] among those
        whose output at this sample is theta_prev."""
        if self._pending is not None:
            self._load(*self._pending)
            self._pending = None
        co = self._co
        theta = min(max(float(theta_prev), -co.limit), co.limit)
        theta_ff = co.ff * ydd_m
        x0 = self._natural(e, theta)
        # Output is affine in the prior x̄: θ = θ_ff − K((I − LC)x̄ + L e − [0, 0, θ_ff]).
        n, K, L = co.n, co.K, co.L
        m = [K[j] for j in range(n)]
        kl = sum(K[j] * L[j] for j in range(n))
        m[0] -= kl  # K(I − LC) with C = [1, 0, …]
        out0 = lqr_feedback(co, lqr_posterior(co, x0, e), theta_ff)
        mm = sum(v * v for v in m)
        if mm > 0.0:
            shift = (out0 - theta) / mm
            x0 = tuple(x + v * shift for x, v in zip(x0, m, strict=True))
        self._xbar = x0
        self._theta = theta
        self._t_last = t
        self.lost = False

    def step(self, t: float, e: float | None, ydd_m: float = 0.0) -> float:
        if e is not None and not math.isfinite(e):
            e = None
        if not math.isfinite(ydd_m):
            ydd_m = 0.0
        if self._pending is not None and (e is not None or self.lost):
            self._apply_pending(t, e, ydd_m)
        co = self._co
        if e is None:
            self._no_measurement(t, self._p.lost_timeout_s)
            # Coast the model (a Kalman filter without the update), so a short dropout
            # does not leave the estimate behind.
            self._xbar = lqr_predict(co, self._xbar, self._theta, ydd_m)
            return self._theta
        self._xbar = lqr_acquire(FLOAT_OPS, self.lost, self._xbar, e)
        self.lost = False
        self._t_last = t
        self._theta, self.saturated, self._xbar = lqr_sample(co, FLOAT_OPS, self._xbar, e,
                                                             ydd_m)
        return self._theta


class LQRController(AxisPairController):
    """Two independent LQR + Kalman axes behind the PlateController interface
    (ballplate_control.law)."""

    axis_type = LQRAxis
    params_type = LQRParams
