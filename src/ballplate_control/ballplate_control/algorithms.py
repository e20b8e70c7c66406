"""The control laws the controller node can run, behind one interface (pure Python).

Each entry maps an ``algorithm`` name to its validated per-axis parameter dataclass
and its two-axis controller class (:class:`ballplate_control.law.PlateController`).
Fields every law shares (:class:`ballplate_control.law.LawParams`: sample time,
direction, servo limit …) are set once at the node's top level; the rest are per law
and per axis.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from ballplate_common.params import ParamSpec
from ballplate_common.validation import vec2
from ballplate_control.baselines import (
    ANTI_WINDUP,
    LQRController,
    LQRParams,
    PIDController,
    PIDParams,
)
from ballplate_control.compensator import (
    ADAPTATIONS,
    DISCRETIZATIONS,
    CompensatorParams,
    ConsecutiveCompensator,
)
from ballplate_control.law import LawParams
from ballplate_control.pairing import PAIRING_MODES

ALGORITHMS: dict[str, tuple[type, type]] = {
    "consecutive": (CompensatorParams, ConsecutiveCompensator),
    "pid": (PIDParams, PIDController),
    "lqr": (LQRParams, LQRController),
}

#: Fields present in every law's parameters (each inherits LawParams): one top-level
#: parameter each.
COMMON_FIELDS = tuple(f.name for f in dataclasses.fields(LawParams))

FIELD_DESCRIPTIONS = {
    # shared
    "h": "sample period of the discrete law (s)",
    "direction": "θ = direction·u (±1): −1 when +θ accelerates the ball towards −x",
    "u_limit_rad": "servo arm angle command limit, symmetric (rad)",
    "lost_timeout_s": "no measurement this long → level the plate and hold (s)",
    "feedforward": "add u_ff = ÿ_m / b̂ (off reproduces the paper's law)",
    "b_hat": "nominal ball acceleration per servo angle (m/s² per rad)",
    "outlier_gate_m": "a reading further than this from the tracked ball is dropped like a "
                      "contact dropout, at most 3 in a row (m); 0 = off",
    "approach_accel": "on acquisition the law's target starts at the ball and joins the "
                      "reference along a minimum-jerk path of this peak acceleration "
                      "(m/s²); 0 = off",
    # consecutive compensator (the paper's §II)
    "rho": "design relative degree ρ ∈ {2, 3, 4}",
    "sigma": "observer speed σ (1/s), eq. (5); σ > α + β",
    "kappa": "gain κ = α + β (rad/m), eq. (12)",
    "c": "observer polynomial (c_1 … c_{ρ−1}), Hurwitz, ascending",
    "d": "D(λ) coefficients (d_0 … d_{ρ−1}), Hurwitz, ascending",
    "discretization": "observer (10): euler (paper) | zoh (exact)",
    "integral_rate": "integral zero ω_I (1/s): u −= κ d_0 ω_I ∫e, conditional anti-windup; "
                     "0 = off (the paper's law); an extension beyond the paper",
    "adaptation": "adapt κ online (Remark 2): none (the paper's law) | kappa",
    "adapt_rate": "adaptation speed γ (1/(m²·s)): κ̂' = γ κ dz(z)² − σ_l (κ̂ − κ), "
                  "z = D(p)ê",
    "adapt_leakage": "adaptation leakage σ_l (1/s): the pull of κ̂ back to κ",
    "adapt_dead_zone_m": "adaptation dead zone z_0 (m): κ̂ does not grow while |z| ≤ z_0",
    "adapt_kappa_range": "(r_min, r_max): κ̂ is kept in [r_min κ, r_max κ], r_min ≤ 1 ≤ r_max",
    # PID baseline
    "kp": "proportional gain (rad/m)",
    "ki": "integral gain (rad/(m·s))",
    "kd": "derivative gain (rad·s/m)",
    "tf_s": "derivative filter time constant (s)",
    "anti_windup": "integrator clamp: conditional | back_calculation | none",
    "tt_s": "back-calculation tracking time (s)",
    # LQR + observer baseline
    "q_pos": "LQR weight on e² (1/m²)",
    "q_vel": "LQR weight on ė² (s²/m²)",
    "r_u": "LQR weight on θ² (1/rad²)",
    "servo_tau_s": "servo lag time constant in the design model (s); 0 = none",
    "accel_noise": "Kalman: acceleration disturbance std per sample (m/s²)",
    "servo_noise_rad": "Kalman: servo-state noise std (rad)",
    "meas_noise_m": "Kalman: measurement noise std (m)",
}

#: Coarse bounds shown by `ros2 param describe` (and enforced by rclpy); the
#: parameter dataclasses do the precise checks (Hurwitz, Euler region, …).
FIELD_RANGES: dict[str, tuple[float, float]] = {
    "h": (1e-4, 1.0), "u_limit_rad": (1e-3, math.pi / 2), "lost_timeout_s": (1e-3, 60.0),
    "b_hat": (1e-3, 100.0), "outlier_gate_m": (0.0, 1.0), "approach_accel": (0.0, 100.0),
    "rho": (2, 4), "sigma": (1e-3, 1e4), "kappa": (1e-6, 1e4),
    "integral_rate": (0.0, 1e3),
    "adapt_rate": (0.0, 1e9), "adapt_leakage": (0.0, 1e3), "adapt_dead_zone_m": (0.0, 1.0),
    "kp": (1e-6, 1e4), "ki": (0.0, 1e4), "kd": (0.0, 1e4), "tf_s": (1e-4, 10.0),
    "tt_s": (1e-4, 100.0),
    "q_pos": (1e-9, 1e12), "q_vel": (0.0, 1e12), "r_u": (1e-9, 1e12), "servo_tau_s": (0.0, 1.0),
    "accel_noise": (1e-9, 1e3), "servo_noise_rad": (0.0, 10.0), "meas_noise_m": (1e-9, 1.0),
}
FIELD_CHOICES: dict[str, tuple[str, ...]] = {
    "discretization": DISCRETIZATIONS,
    "adaptation": ADAPTATIONS,
    "anti_windup": ANTI_WINDUP,
}


# The rig's timing: it must match the plant's (or the device's) sample period, which
# only a restart of the rig changes; a live change would desynchronise the loop.
READ_ONLY_FIELDS = frozenset({"h"})


def _spec(name: str, field_name: str, value, description: str) -> ParamSpec:
    lo, hi = FIELD_RANGES.get(field_name, (None, None))
    return ParamSpec(name, value, description, lo, hi, read_only=field_name in READ_ONLY_FIELDS,
                     choices=FIELD_CHOICES.get(field_name, ()))


# ------------------------------------------------- the controller node's parameters

AXES = ("x", "y")
SYNC_MODES = ("auto", *PAIRING_MODES)  # auto: exact on sim time, else stamp


def _axis_specs() -> list[ParamSpec]:
    specs = []
    for algo, (params_cls, _) in ALGORITHMS.items():
        default = params_cls()
        for f in dataclasses.fields(params_cls):
            if f.name in COMMON_FIELDS:
                continue
            value = getattr(default, f.name)
            if isinstance(value, tuple):
                value = [float(v) for v in value]
            for axis in AXES:
                specs.append(
                    _spec(f"{algo}.{axis}.{f.name}", f.name, value,
                          f"{algo}, {axis} axis: {FIELD_DESCRIPTIONS[f.name]}")
                )
    return specs


def _common_specs() -> list[ParamSpec]:
    default = ALGORITHMS["consecutive"][0]()
    specs = []
    for name in COMMON_FIELDS:
        value = getattr(default, name)
        if name == "direction":
            specs.append(ParamSpec("direction", [int(value), int(value)],
                                      "θ = direction·u per axis (x, y), each ±1"))
        else:
            specs.append(_spec(name, name, value, FIELD_DESCRIPTIONS[name]))
    return specs


def controller_specs() -> tuple[ParamSpec, ...]:
    """Every parameter of the controller node, as `ros2 param describe` shows them:
    the node-wide ones, the fields every law shares, then each law's per axis."""
    return (
        ParamSpec("algorithm", "consecutive", "control law, switchable live",
                  choices=tuple(ALGORITHMS)),
        ParamSpec("reference_sync", "auto",
                  "pairing of measurement and reference: exact = wait for the reference "
                  "of the same stamp (lockstep); stamp = at once, the reference "
                  "interpolated or extrapolated to the measurement's stamp (wall clock); "
                  "latest = the newest reference, whatever its stamp; auto = exact with "
                  "use_sim_time, else stamp", choices=SYNC_MODES),
        ParamSpec("sync_timeout_s", 10.0,
                  "exact sync: wall time to wait for the reference of a stamp (s); past it "
                  "the latest reference is used, logged as an ERROR and counted", 0.0, 600.0),
        ParamSpec("measurement_bound_m", [0.172, 0.134],
                  "|x|, |y| of a ball/position beyond these (m) is no ball on the plate: "
                  "dropped and counted (screen half extent + 20 mm)"),
        *_common_specs(),
        *_axis_specs(),
    )


SPECS = controller_specs()
NAMES = tuple(s.name for s in SPECS)


@dataclass(frozen=True)
class ControllerConfig:
    """A complete validated parameter set: one (x, y) pair of param objects per law."""

    algorithm: str                            # the active law, a key of ALGORITHMS
    reference_sync: str                       # one of SYNC_MODES
    sync_timeout_s: float
    measurement_bound_m: tuple[float, float]  # |x|, |y| beyond these: no ball
    h: float
    params: dict[str, tuple[Any, Any]]        # law → (x, y) parameter objects


def build_config(values: dict[str, Any]) -> ControllerConfig:
    """The one validation of the node: proposed values → ControllerConfig or ValueError."""
    if values["algorithm"] not in ALGORITHMS:
        raise ValueError(
            f"algorithm '{values['algorithm']}' is unknown; choose one of {', '.join(ALGORITHMS)}"
        )
    if values["reference_sync"] not in SYNC_MODES:
        raise ValueError(f"reference_sync must be one of {', '.join(SYNC_MODES)}")
    direction = list(values["direction"])
    if len(direction) != 2:
        raise ValueError(f"direction must have 2 elements (x, y), got {len(direction)}")
    params = {}
    for algo, (params_cls, _) in ALGORITHMS.items():
        pair = []
        for i, axis in enumerate(AXES):
            kwargs = {}
            for f in dataclasses.fields(params_cls):
                if f.name == "direction":
                    kwargs[f.name] = direction[i]
                elif f.name in COMMON_FIELDS:
                    kwargs[f.name] = values[f.name]
                else:
                    # Lists (as ROS gives them) too: each law's params store float tuples.
                    kwargs[f.name] = values[f"{algo}.{axis}.{f.name}"]
            try:
                pair.append(params_cls(**kwargs))
            except ValueError as exc:
                raise ValueError(f"{algo}.{axis}: {exc}") from exc
        params[algo] = tuple(pair)
    sync_timeout = float(values["sync_timeout_s"])
    if not (math.isfinite(sync_timeout) and sync_timeout >= 0):
        raise ValueError(f"sync_timeout_s = {sync_timeout} must be ≥ 0")
    bound = vec2("measurement_bound_m", values["measurement_bound_m"])
    if min(bound) <= 0.0:
        raise ValueError(f"measurement_bound_m = {list(bound)} must be > 0 on both axes")
    return ControllerConfig(values["algorithm"], values["reference_sync"], sync_timeout,
                            bound, float(values["h"]), params)
