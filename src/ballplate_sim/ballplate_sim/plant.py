"""Ball-and-plate plant: a ball rolling on a plate tilted by two hobby servos.

Physics from section IV of the paper, eqs. (30a)–(30d), with its typos fixed
(see "Equations" below). Frame ``plate`` (origin at the plate centre, x and y along
the two tilt axes, z up), SI units throughout except where a name says otherwise.

State (one row per plant; ``Plant.state`` has shape ``(N, 8)``)

    =====  ===========================================  =======  ==============================
    index  meaning                                      unit     range
    =====  ===========================================  =======  ==============================
    0      x, ball position along plate x               m        |x| <= plate_half_size_m[0]
    1      y, ball position along plate y               m        |y| <= plate_half_size_m[1]
    2      ẋ, ball velocity along x                     m/s      unbounded
    3      ẏ, ball velocity along y                     m/s      unbounded
    4      θx, servo-x arm angle (tilts α, drives x)    rad      ≈ ±servo_angle_limit_rad
    5      θy, servo-y arm angle (tilts β, drives y)    rad      ≈ ±servo_angle_limit_rad
    6      θ̇x, servo-x arm rate                         rad/s    <= no-load speed (full)
    7      θ̇y, servo-y arm rate                         rad/s    <= no-load speed (full)
    =====  ===========================================  =======  ==============================

    Beside the state each plant has a ``contact`` flag (bool) and the servo target it
    is currently tracking (the command after limits, pulse quantisation and deadband).

Input: servo arm angle commands ``(θx*, θy*)`` in rad, held constant (zero-order
hold) for the whole ``step()``. Positive servo angle → positive plate angle → the
ball accelerates towards −x / −y, so a position controller needs direction −1.

Start state: ``reset()`` puts the ball at the given position and velocity (default
at rest in the centre), both servos settled (rate 0) at the given arm angle (default
0, plate level), time 0, contact = the ball is on the plate.

Contact ends when the ball centre leaves the plate, |x| > half_x or |y| > half_y
(checked after every substep). The ball then falls: ``contact`` becomes False and
stays False until ``reset()``; the ball's row of the state freezes at its last value
(just past the edge) and the servos stop carrying its weight. No NaNs are produced.

Equations (k = m_b/(m_b + I_b/r_b²) = 5/7 solid, 3/5 hollow; G = r_arm/L)

    linkage          sin α = G sin θx,  sin β = G sin θy
    (30a)            (m_b + I_b/r_b²) ẍ = m_b (x α̇² + y α̇ β̇) − m_b g sin α
    (30b)            (m_b + I_b/r_b²) ÿ = m_b (y β̇² + x α̇ β̇) − m_b g sin β
    (30c)            τα = (I_p,α + I_b + m_b x²) α̈ + m_b x y β̈ + 2 m_b x ẋ α̇
                          + m_b ẋ y β̇ + m_b x ẏ β̇ + m_b g x cos α
    (30d)            τβ = (I_p,β + I_b + m_b y²) β̈ + m_b x y α̈ + 2 m_b y ẏ β̇
                          + m_b ẋ y α̇ + m_b x ẏ α̇ + m_b g y cos β
    servo (per axis) J_s θ̈ = τ_s (u − θ̇/ω_nl) − (dα/dθ) τα,
                     u = tanh(K (θ* − θ) − D θ̇)

The paper's (30c) prints "m_b y_b ẏ_b β̇" and "m_b y_b y_b α̇" where the Lagrangian
(26)–(29) gives m_b x ẏ β̇ and the gravity term m_b g x cos α (its (30d) has them right);
(30a)–(30b) are printed as "... − m(...) + m_b g sin α = 0", i.e. the signs above.

Fidelity ``full`` (default) integrates all of the above: the ball is coupled to both
plate axes (centripetal and cross terms), the plate follows the arms through the
nonlinear linkage, and the plate + ball inertia and the ball's weight (30c)–(30d),
reflected through the linkage (virtual work: τ_servo = τα·dα/dθ), load the servos.
The servo is a DC gear-motor under a saturating position loop: the drive u ∈ (−1, 1)
gives torque τ_s(u − θ̇/ω_nl), so the stall torque limits acceleration against the
reflected inertia and gravity load, and back-EMF limits the arm rate to the no-load
speed (Table I). K and D are set so the *unloaded* servo has the small-signal natural
frequency ``servo_bandwidth_rad_s`` and damping ``servo_damping_ratio``; if back-EMF
alone already damps more, D = 0 (a pure P servo) and the damping is the back-EMF
value. The plate and ball then act as the paper's "uncounted" load: they lower the
loop bandwidth and make the servo droop under the ball's weight.

Imperfections of a built rig (per plant, keywords of ``Plant``; 0 by default, and then
the equations above run unchanged, bit for bit):

- ``level_error_rad`` (α₀, β₀): the plate is level at servo angle 0 only up to a
  mounting error, so the plate angles are α = arcsin(G sin θx) + α₀, β likewise. The
  ball's weight then pulls it along −x by k g sin α₀ with the servos centred.
- ``rolling_resistance`` c_rr: a rolling-resistance force c_rr m_b g opposing the ball's
  velocity on each axis (smoothed as tanh(v / 5 mm/s) so RK4 keeps its order), i.e.
  ẍ −= k c_rr g tanh(ẋ / v₀) in (30a), likewise ÿ in (30b).

Fidelity ``linear`` is the small-signal design model: ẍ = −k g G θx, ÿ = −k g G θy
(no coupling), and the servo is the linearisation of the unloaded full servo,
θ̈ = ω_n² (θ* − θ) − 2 ζ_eff ω_n θ̇. Commands are only clipped to the angle limits.
``nominal_linear_gain(params)`` returns b = k g G, the controller's b̂.

Integration: fixed-step classical RK4 with ``ceil(duration / substep_s)`` equal
substeps, so any requested duration is hit exactly. All non-smooth parts are kept out
of the ODE so RK4 keeps its fourth order: the command is clipped to the angle limits,
quantised to whole pulse steps and passed through the deadband once per ``step()``
(the deadband holds the previous pulse while the new one differs by less than
``servo_deadband_us``, the way a servo ignores sub-deadband changes of its pulse); the
servo's torque and speed limits are the smooth tanh / back-EMF above. The plant has
no randomness: the same inputs give bit-identical results.

Batch: the same code simulates N plants, one row each. ``Plant(params, batch=N)``
copies one parameter set; ``Plant([p0, p1, ...])`` gives each plant its own
(``PlantParams.scaled`` builds the robustness-study variants); all plants must share
the fidelity and integrate with the smallest ``substep_s`` among them. The ODE and its
RK4 are written once, in ``ballplate_sim.plant_ode`` and compiled (numba): every row,
one plant alone included, is integrated by the same machine code, so row k of a batch
is bit-identical to the same plant run alone. The command path (limits, pulse,
deadband) is written per component, on floats for one plant and on (N,) arrays for a
batch (``ballplate_common.components``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ballplate_common.components import ARRAY_OPS, FLOAT_OPS
from ballplate_common.params import check_ranges, ranged
from ballplate_sim.plant_ode import (
    COEFFICIENTS,
    derivatives_rows,
    rk4_rows,
)

STATE_SIZE = 8
STATE_NAMES = (
    "x_m", "y_m", "vx_m_s", "vy_m_s",
    "servo_x_rad", "servo_y_rad", "servo_rate_x_rad_s", "servo_rate_y_rad_s",
)
KG_CM_TO_N_M = 0.0980665
FIDELITIES = ("full", "linear")
BALL_TYPES = {"solid": 2.0 / 5.0, "hollow": 2.0 / 3.0}  # I_b / (m_b r_b²)


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of one ball-and-plate rig; validated on construction.

    Defaults describe the paper's rig (section III, Table I) where the paper gives a
    number and a plausible build of it where it does not:

    - plate = the AST-150C 15" 4:3 touch screen glued to an acrylic sheet: active area
      0.304 × 0.228 m (15" diagonal), mass ≈ 0.6 kg → I ≈ m a²/12 about each tilt axis.
      The paper's circle (radius 60 mm) fits with 54 mm to spare on the short side.
    - ball: 30 mm steel ball (0.11 kg), heavy enough to press a resistive screen.
    - linkage: 20 mm servo horn, rod attached 100 mm from the pivot, G = 0.2, so the
      ±45° servo range tilts the plate ±8.1°.
    - servo: Hitec HS-8330SH at 6 V (Table I, lower row): 0.08 s/60°, 10 kg·cm. Output-
      referred gear-motor inertia 8e-4 kg·m² (a ~16 mm coreless motor, ~1e-7 kg·m²,
      through a ~95:1 train), giving a ~11 ms mechanical time constant. Small-signal
      loop ω_n = 100 rad/s, ζ = 0.8 (a fast digital servo, ≈12 Hz bandwidth). Pulse
      1500 ± 500 µs ↔ ±π/4, 1 µs resolution, 2 µs deadband (typical digital servo).
    """

    fidelity: str = "full"
    ball: str = "solid"
    ball_mass_kg: float = ranged(0.11, 1e-3, 10.0)
    ball_radius_m: float = ranged(0.015, 1e-3, 0.5)
    plate_half_size_m: tuple[float, float] = (0.152, 0.114)
    plate_inertia_kg_m2: tuple[float, float] = (4.6e-3, 2.6e-3)  # about the α and β axes
    servo_arm_m: float = ranged(0.020, 1e-3, 1.0)
    link_lever_m: float = ranged(0.100, 1e-3, 2.0)
    servo_speed_s_per_60deg: float = ranged(0.08, 5e-3, 5.0)
    servo_torque_kg_cm: float = ranged(10.0, 0.1, 1000.0)
    servo_inertia_kg_m2: float = ranged(8.0e-4, 1e-7, 1.0)
    servo_bandwidth_rad_s: float = ranged(100.0, 1.0, 1e4)
    servo_damping_ratio: float = ranged(0.8, 0.01, 10.0)
    servo_angle_limit_rad: float = ranged(math.pi / 4, 0.01, 1.57)
    servo_deadband_us: float = ranged(2.0, 0.0, 1000.0)
    pulse_us_per_rad: float = ranged(500.0 / (math.pi / 4), 1.0, 1e5)
    pulse_step_us: float = ranged(1.0, 0.0, 1000.0)
    substep_s: float = ranged(0.001, 1e-6, 0.01)
    gravity_m_s2: float = ranged(9.80665, 0.1, 100.0)

    def __post_init__(self) -> None:
        for name in ("plate_half_size_m", "plate_inertia_kg_m2"):
            value = getattr(self, name)
            try:
                pair = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"PlantParams.{name} must be a pair of numbers "
                                 f"(got {value!r})") from None
            _require(len(pair) == 2, name, "must have exactly two entries (x, y)", value)
            _require(all(math.isfinite(v) and v > 0 for v in pair), name,
                     "entries must be finite and > 0", value)
            object.__setattr__(self, name, pair)
        _require(self.fidelity in FIDELITIES, "fidelity", f"must be one of {FIDELITIES}",
                 self.fidelity)
        _require(self.ball in BALL_TYPES, "ball", f"must be one of {tuple(BALL_TYPES)}",
                 self.ball)
        for f in fields(self):
            if f.name in ("fidelity", "ball", "plate_half_size_m", "plate_inertia_kg_m2"):
                continue
            value = getattr(self, f.name)
            _require(isinstance(value, (int, float)) and not isinstance(value, bool)
                     and math.isfinite(value), f.name, "must be a finite number", value)
            if f.name in ("servo_deadband_us", "pulse_step_us"):
                _require(value >= 0, f.name, "must be >= 0", value)
            else:
                _require(value > 0, f.name, "must be > 0", value)
        check_ranges(self)  # the ranges the ROS descriptors show (plant_node)
        _require(self.servo_arm_m < self.link_lever_m, "servo_arm_m",
                 f"must be shorter than link_lever_m={self.link_lever_m} "
                 "(sin α = r_arm/L·sin θ needs r_arm/L < 1)", self.servo_arm_m)
        _require(self.servo_angle_limit_rad < math.pi / 2, "servo_angle_limit_rad",
                 "must be < π/2 (the linkage folds beyond)", self.servo_angle_limit_rad)
        _require(self.substep_s <= 0.01, "substep_s", "must be <= 0.01 s", self.substep_s)
        # RK4 is stable to |hλ| ≈ 2.8; keep the fastest servo poles well inside so the
        # substep, not the servo, sets the accuracy.
        _require(self.servo_bandwidth_rad_s * self.substep_s <= 0.5, "substep_s",
                 f"must be <= 0.5/servo_bandwidth_rad_s = "
                 f"{0.5 / self.servo_bandwidth_rad_s:.3g} s for a stable RK4", self.substep_s)
        back_emf_rate = self.servo_stall_torque_n_m / (
            self.servo_no_load_speed_rad_s * self.servo_inertia_kg_m2)
        _require(back_emf_rate * self.substep_s <= 1.0, "substep_s",
                 f"must be <= {1.0 / back_emf_rate:.3g} s (servo mechanical time "
                 "constant) for a stable RK4", self.substep_s)

    @property
    def rolling_gain(self) -> float:
        """k = m_b/(m_b + I_b/r_b²): 5/7 for a solid ball, 3/5 for a hollow one."""
        return 1.0 / (1.0 + BALL_TYPES[self.ball])

    @property
    def ball_inertia_kg_m2(self) -> float:
        return BALL_TYPES[self.ball] * self.ball_mass_kg * self.ball_radius_m**2

    @property
    def linkage_gain(self) -> float:
        """G = r_arm/L, the small-angle plate angle per servo angle."""
        return self.servo_arm_m / self.link_lever_m

    @property
    def servo_no_load_speed_rad_s(self) -> float:
        return (math.pi / 3) / self.servo_speed_s_per_60deg

    @property
    def servo_stall_torque_n_m(self) -> float:
        return self.servo_torque_kg_cm * KG_CM_TO_N_M

    @property
    def servo_effective_damping_ratio(self) -> float:
        """Unloaded small-signal damping: max(requested, back-EMF alone)."""
        emf = self.servo_stall_torque_n_m / (
            self.servo_no_load_speed_rad_s * self.servo_inertia_kg_m2)
        return max(self.servo_damping_ratio, emf / (2 * self.servo_bandwidth_rad_s))

    def scaled(self, *, ball_mass: float = 1.0, linkage_gain: float = 1.0,
               servo_speed: float = 1.0, servo_bandwidth: float = 1.0,
               **changes: object) -> PlantParams:
        """A validated variant for robustness studies: multiply the ball mass, the
        linkage gain r_arm/L (via r_arm), the servo no-load speed and its bandwidth;
        ``changes`` replace fields outright (e.g. ``ball="hollow"``)."""
        return replace(
            self,
            ball_mass_kg=self.ball_mass_kg * ball_mass,
            servo_arm_m=self.servo_arm_m * linkage_gain,
            servo_speed_s_per_60deg=self.servo_speed_s_per_60deg / servo_speed,
            servo_bandwidth_rad_s=self.servo_bandwidth_rad_s * servo_bandwidth,
            **changes,
        )


def _require(ok: bool, name: str, why: str, value: object) -> None:
    if not ok:
        raise ValueError(f"PlantParams.{name} {why} (got {value!r})")


def nominal_linear_gain(params: PlantParams) -> float:
    """b = k g r_arm/L (m/s² per rad of servo angle): ẍ ≈ −b θx near level."""
    return params.rolling_gain * params.gravity_m_s2 * params.linkage_gain


# One plant's state, servo target, …: a tuple of components, each a float (batch 1) or
# an (N,) array. Plant.state and the other accessors build the documented arrays.
Components = tuple[Any, ...]


@dataclass(frozen=True)
class _Coefficients:
    """Everything the ODE needs, as floats (one parameter set) or (N,) arrays."""

    linear: bool
    substep_s: float
    b: float | NDArray  # k g G, the linear model's gain
    k: float | NDArray
    g: float | NDArray
    G: float | NDArray
    m: float | NDArray
    Ib: float | NDArray
    Ip_a: float | NDArray  # plate inertia about the α axis
    Ip_b: float | NDArray  # … and about the β axis
    Js: float | NDArray
    tau: float | NDArray
    inv_wnl: float | NDArray
    K: float | NDArray
    D: float | NDArray
    wn2: float | NDArray
    c1: float | NDArray
    half_x: float | NDArray
    half_y: float | NDArray
    limit: float | NDArray
    us_per_rad: float | NDArray
    step_us: float | NDArray
    deadband_us: float | NDArray
    # Rig imperfections (see the module docstring); ``imperfect`` False skips them all.
    imperfect: bool = False
    sin_a0: float | NDArray = 0.0
    cos_a0: float | NDArray = 1.0
    sin_b0: float | NDArray = 0.0
    cos_b0: float | NDArray = 1.0
    a0: float | NDArray = 0.0
    b0: float | NDArray = 0.0
    friction: float | NDArray = 0.0  # k c_rr g, m/s²


def _scalars(p: PlantParams) -> dict[str, float]:
    wn = p.servo_bandwidth_rad_s
    Js = p.servo_inertia_kg_m2
    tau = p.servo_stall_torque_n_m
    inv_wnl = 1.0 / p.servo_no_load_speed_rad_s
    zeta = p.servo_effective_damping_ratio
    # Unloaded small-signal servo: Js θ̈ = τ (K e − (D + 1/ω_nl) θ̇) = Js (ω_n² e − 2ζω_n θ̇).
    return {
        "b": nominal_linear_gain(p),
        "k": p.rolling_gain, "g": p.gravity_m_s2, "G": p.linkage_gain,
        "m": p.ball_mass_kg, "Ib": p.ball_inertia_kg_m2,
        "Ip_a": p.plate_inertia_kg_m2[0], "Ip_b": p.plate_inertia_kg_m2[1],
        "Js": Js, "tau": tau, "inv_wnl": inv_wnl,
        "K": wn * wn * Js / tau, "D": 2 * zeta * wn * Js / tau - inv_wnl,
        "wn2": wn * wn, "c1": 2 * zeta * wn,
        "half_x": p.plate_half_size_m[0], "half_y": p.plate_half_size_m[1],
        "limit": p.servo_angle_limit_rad, "us_per_rad": p.pulse_us_per_rad,
        "step_us": p.pulse_step_us, "deadband_us": p.servo_deadband_us,
    }


def _coefficients(params: PlantParams | Sequence[PlantParams]) -> _Coefficients:
    plist = [params] if isinstance(params, PlantParams) else list(params)
    if not plist or not all(isinstance(p, PlantParams) for p in plist):
        raise ValueError("params must be a PlantParams or a non-empty sequence of them")
    fidelity = {p.fidelity for p in plist}
    if len(fidelity) != 1:
        raise ValueError(f"all plants in a batch must share one fidelity (got {fidelity})")
    rows = [_scalars(p) for p in plist]
    if len(rows) == 1:
        values: dict[str, float | NDArray] = dict(rows[0])
    else:
        values = {name: np.array([r[name] for r in rows]) for name in rows[0]}
    return _Coefficients(linear=fidelity == {"linear"},
                         substep_s=min(p.substep_s for p in plist), **values)


def _on_plate(x: Any, y: Any, c: _Coefficients) -> Any:
    return (abs(x) <= c.half_x) & (abs(y) <= c.half_y)


def derivatives(state: ArrayLike, command: ArrayLike,
                params: PlantParams | Sequence[PlantParams],
                contact: ArrayLike | None = None) -> NDArray:
    """ds/dt for ``state`` (8,) or (N, 8) under servo targets ``command`` (2,) or (N, 2).

    ``command`` is the target the servo tracks, i.e. after the per-step limits,
    quantisation and deadband of ``Plant.step``. ``contact`` (bool, (N,)) defaults to
    all in contact. Pure: the function RK4 integrates inside ``Plant``
    (``ballplate_sim.plant_ode``), a fallen ball's row 0 but for its servos.
    """
    s = np.asarray(state, dtype=float)
    single = s.ndim == 1
    s2 = np.ascontiguousarray(np.atleast_2d(s))
    n = s2.shape[0]
    cmd = np.ascontiguousarray(np.broadcast_to(np.asarray(command, dtype=float), (n, 2)))
    cont = np.ascontiguousarray(
        np.broadcast_to(np.asarray(True if contact is None else contact, dtype=bool), (n,)))
    c = _coefficients(params)
    d = derivatives_rows(_coefficient_matrix(c, n), s2, cmd, cont, c.linear, c.imperfect)
    return d[0].copy() if single else d


def _coefficient_matrix(c: _Coefficients, n: int) -> NDArray:
    """The (N, len(COEFFICIENTS)) rows ``plant_ode`` integrates with."""
    return np.ascontiguousarray(np.stack(
        [np.broadcast_to(np.asarray(getattr(c, name), dtype=float), (n,))
         for name in COEFFICIENTS], axis=1))


class Plant:
    """N ball-and-plate rigs integrated together; see the module docstring.

    ``Plant(params, batch=1)`` or ``Plant([params_0, ..., params_{N-1}])``;
    ``level_error_rad`` (2,) or (N, 2) and ``rolling_resistance`` () or (N,) are the
    rig imperfections of the module docstring.
    """

    def __init__(self, params: PlantParams | Sequence[PlantParams],
                 batch: int | None = None, *, level_error_rad: ArrayLike = (0.0, 0.0),
                 rolling_resistance: ArrayLike = 0.0) -> None:
        self._c = _coefficients(params)
        n = 1 if isinstance(params, PlantParams) else len(params)
        if batch is None:
            batch = n
        elif n != 1 and batch != n:
            raise ValueError(f"batch={batch} but {n} parameter sets were given")
        if batch < 1:
            raise ValueError(f"batch must be >= 1 (got {batch})")
        self._n = int(batch)
        self._c = self._with_imperfections(level_error_rad, rolling_resistance)
        self._matrix = _coefficient_matrix(self._c, self._n)
        # The command path of one rig (its coefficients are floats too) runs on floats.
        self._ops = FLOAT_OPS if self._n == 1 else ARRAY_OPS
        self._params = params
        self.reset()

    # ------------------------------------------------------------------ control
    def reset(self, ball_position: ArrayLike = (0.0, 0.0),
              ball_velocity: ArrayLike = (0.0, 0.0),
              servo_angle: ArrayLike = (0.0, 0.0)) -> None:
        """Time 0; ball at ``ball_position`` (2,) or (N, 2) m with ``ball_velocity``;
        servos at rest at ``servo_angle`` (clipped to the limits and quantised)."""
        x, y = self._columns(ball_position, "ball_position")
        vx, vy = self._columns(ball_velocity, "ball_velocity")
        self._time = 0.0
        self._pulse: Components | None = None  # the deadband lets the first pulse through
        self._target = self._process(self._columns(servo_angle, "servo_angle"))
        rest = 0.0 if self._n == 1 else np.zeros(self._n)
        self._s = self._rows((x, y, vx, vy, *self._target, rest, rest))  # (N, 8)
        self._contact = np.array(_on_plate(x, y, self._c), dtype=bool).reshape(self._n)

    def step(self, servo_command_rad: ArrayLike, duration_s: float) -> None:
        """Hold ``servo_command_rad`` (2,) or (N, 2) for ``duration_s`` and integrate."""
        if not (math.isfinite(duration_s) and duration_s >= 0):
            raise ValueError(f"duration_s must be finite and >= 0 (got {duration_s!r})")
        self._target = self._process(self._columns(servo_command_rad, "servo_command_rad"))
        n_sub = math.ceil(duration_s / self._c.substep_s - 1e-9)
        if n_sub == 0:
            return
        rk4_rows(self._matrix, self._s, self._rows(self._target), self._contact, n_sub,
                 duration_s / n_sub, self._c.linear, self._c.imperfect)
        self._time += duration_s

    # --------------------------------------------------------------- read-outs
    @property
    def batch(self) -> int:
        return self._n

    @property
    def params(self) -> PlantParams | Sequence[PlantParams]:
        return self._params

    @property
    def time_s(self) -> float:
        return self._time

    @property
    def state(self) -> NDArray:
        """Copy of the state, (N, 8); columns as in ``STATE_NAMES``."""
        return self._s.copy()

    @property
    def ball_position(self) -> NDArray:
        return self._s[:, 0:2].copy()

    @property
    def ball_velocity(self) -> NDArray:
        return self._s[:, 2:4].copy()

    @property
    def servo_angle(self) -> NDArray:
        """Servo arm angles actually reached (N, 2), rad."""
        return self._s[:, 4:6].copy()

    @property
    def servo_target(self) -> NDArray:
        """What the servos track (N, 2): the command after limits, pulse and deadband."""
        return self._rows(self._target)

    @property
    def plate_angle(self) -> NDArray:
        """(α, β) per plant (N, 2), rad; G·θ in the linear model."""
        return self._rows(self._plate_angles())

    @property
    def contact(self) -> NDArray:
        return self._contact.copy()

    @property
    def normal_force_n(self) -> NDArray:
        """Ball weight pressed into the plate, m_b g cos α cos β (N,); 0 without contact."""
        return np.array(self._normal_force(), dtype=float).reshape(self._n)

    # ---------------------------------------------------------------- helpers
    def _with_imperfections(self, level_error_rad: ArrayLike,
                            rolling_resistance: ArrayLike) -> _Coefficients:
        a0, b0 = self._columns(level_error_rad, "level_error_rad")
        crr = np.broadcast_to(np.asarray(rolling_resistance, dtype=float), (self._n,))
        bound = math.radians(10.0)
        if not (np.all(np.abs(np.asarray(a0)) <= bound)
                and np.all(np.abs(np.asarray(b0)) <= bound)):
            raise ValueError(f"level_error_rad must be within ±{bound:.4g} rad (10°)")
        if not (np.all(np.isfinite(crr)) and np.all((crr >= 0) & (crr <= 0.1))):
            raise ValueError("rolling_resistance must be in [0, 0.1]")
        if not (np.any(np.asarray(a0) != 0) or np.any(np.asarray(b0) != 0) or np.any(crr)):
            return self._c  # a perfect rig: the published equations, untouched
        c = self._c
        if self._n == 1:
            fr: float | NDArray = float(crr[0])
            trig = (math.sin(a0), math.cos(a0), math.sin(b0), math.cos(b0))
        else:
            fr = crr.copy()
            trig = (np.sin(a0), np.cos(a0), np.sin(b0), np.cos(b0))
        return replace(c, imperfect=True, sin_a0=trig[0], cos_a0=trig[1], sin_b0=trig[2],
                       cos_b0=trig[3], a0=a0, b0=b0, friction=c.k * fr * c.g)

    def _plate_angles(self) -> Components:
        """(α, β), each an (N,) array."""
        c = self._c
        servo = (self._s[:, 4], self._s[:, 5])
        if c.linear:
            angles = tuple([c.G * th for th in servo])
        else:
            angles = tuple([np.arcsin(c.G * np.sin(th)) for th in servo])
        if c.imperfect:
            angles = (angles[0] + c.a0, angles[1] + c.b0)
        return angles

    def _normal_force(self) -> Any:
        """``normal_force_n`` as an (N,) array."""
        c = self._c
        alpha, beta = self._plate_angles()
        return np.where(self._contact, c.m * c.g * np.cos(alpha) * np.cos(beta), 0.0)

    def _rows(self, components: Components) -> NDArray:
        """Components (floats or (N,) arrays) → a fresh C-ordered (N, len) array."""
        return np.ascontiguousarray(
            np.array(components, dtype=float).reshape(len(components), self._n).T)

    def _columns(self, value: ArrayLike, name: str) -> Components:
        """A (2,) or (N, 2) input as its two columns: floats (batch 1) or (N,) arrays."""
        arr = np.asarray(value, dtype=float)
        if arr.shape != (2,):
            try:
                arr = np.broadcast_to(arr, (self._n, 2))
            except ValueError:
                raise ValueError(f"{name} must have shape (2,) or ({self._n}, 2), "
                                 f"got {arr.shape}") from None
        if self._n == 1:
            cols: Components = tuple(arr.reshape(2).tolist())
            finite = math.isfinite(cols[0]) and math.isfinite(cols[1])
        else:
            arr = np.broadcast_to(arr, (self._n, 2))
            cols = (arr[:, 0].copy(), arr[:, 1].copy())
            finite = bool(np.all(np.isfinite(arr)))
        if not finite:
            raise ValueError(f"{name} must be finite (got {value!r})")
        return cols

    def _process(self, command: Components) -> Components:
        """Angle limits, then (full fidelity) pulse quantisation and deadband."""
        c, ops = self._c, self._ops
        angles = [ops.clip(a, -c.limit, c.limit) for a in command]
        if c.linear:
            return tuple(angles)
        quantise = c.step_us > 0
        step = ops.where(quantise, c.step_us, 1.0)
        pulses = []
        for axis, angle in enumerate(angles):
            pulse = angle * c.us_per_rad  # µs from the 1500 µs centre
            pulse = ops.where(quantise, ops.rint(pulse / step) * c.step_us, pulse)
            if self._pulse is not None:
                last = self._pulse[axis]
                pulse = ops.where(abs(pulse - last) >= c.deadband_us, pulse, last)
            pulses.append(pulse)
        self._pulse = tuple(pulses)
        return tuple([p / c.us_per_rad for p in pulses])

