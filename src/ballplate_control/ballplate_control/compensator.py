"""Consecutive compensator: the discrete robust output controller of the paper, §II.

Decentralised (4): one independent compensator per plate axis i ∈ {x, y}; the MIMO
wrapper :class:`ConsecutiveCompensator` only pairs two :class:`AxisCompensator`
through :class:`ballplate_control.law.AxisPairController`. The fields every law shares
(h, direction, u_limit_rad, …) and their checks are
:class:`ballplate_control.law.LawParams`; :class:`CompensatorParams` adds the
compensator's own.

Signals of one axis (docs/tuning.md)

=========  =============================================  =====  ==========================
symbol     meaning                                        unit   range / note
=========  =============================================  =====  ==========================
e          tracking error y − y_m                         m      input; None = no measurement
ξ_1        observer estimate of e                         m      ê = ξ_1
ξ_{j+1}    scaled derivative, ê^{(j)} = σ^j ξ_{j+1}       m      j = 1 … ρ−2
u          control in the law's frame (12)                rad    positive high-frequency gain
u_ff       optional feed-forward ÿ_m / b̂                  rad    off by default
θ          servo arm angle command direction·(u + u_ff)   rad    clipped to ±u_limit_rad
=========  =============================================  =====  ==========================

Equations (per axis, σ > 0, κ = α + β > 0):

* observer (5): ξ̇ = σ(Γξ + G e), Γ companion with last row [−c_1 … −c_{ρ−1}],
  G = [0 … 0 c_1]ᵀ; for ρ = 2, Γ = [−c_1] and G = [c_1];
* discrete observer (10), forward Euler (with the paper's last-row typo corrected):
  ξ(k+1) = ξ(k) + hσ(Γξ(k) + G e(k)); or the exact zero-order-hold map
  ξ(k+1) = Φ ξ(k) + Γ_d e(k), [Φ Γ_d; 0 1] = expm(h[σΓ σG; 0 0]);
* derivative estimates: ê^{(j)} = σ^j ξ_{j+1} (j ≤ ρ−2),
  ê^{(ρ−1)} = σ^{ρ−1}(c_1(e − ξ_1) − c_2ξ_2 − … − c_{ρ−1}ξ_{ρ−1}), i.e. the right-hand
  difference (ξ_{ρ−1}(k+1) − ξ_{ρ−1}(k))/h of the Euler observer scaled by σ^{ρ−2};
* control law (12): u = −κ Σ_{j=0}^{ρ−1} d_j ê^{(j)}, D(λ) = d_{ρ−1}λ^{ρ−1} + … + d_0.

Extension beyond the paper (docs/tuning.md §11), off by default: integral action
against a constant disturbance such as a plate that is not level. With ω_I =
``integral_rate`` > 0, u = (12) − q, where q (rad, in the law's frame) is the integral
κ d_0 ω_I ∫e dt, discretised like (10) (forward Euler, q(k) is used at sample k):

  q(k+1) = clip(q(k) + h κ d_0 ω_I e(k), ±u_limit_rad)   unless the output is clipped
                                                         and the step drives it further

(conditional integration: anti-windup). At DC the law is κ d_0 (e + ω_I ∫e), a PI
zero at ω_I on the paper's D(λ), which keeps the observer and D untouched.

Remark 2's "possible solution" (docs/tuning.md §16), off by default: with
``adaptation = 'kappa'`` the gain κ of (12) becomes a state κ̂, u = −κ̂ z with
z = Σ d_j ê^{(j)} = D(p)ê the law's own filtered error, adapted after each sample by

  κ̂(k+1) = clip(κ̂(k) + h[γ κ dz(z(k))² − σ_l (κ̂(k) − κ)], r_min κ, r_max κ)

where dz is a dead zone of half-width z_0 and the growth term is skipped while the
output is clipped. The projection keeps κ̂ in the designer's interval, the leakage σ_l
(σ-modification) pulls it back to κ, and the dead zone keeps measurement noise alone
from driving it up. κ̂ starts at κ, so switching it on changes nothing at once. The
integral term keeps its rate at the nominal κ: it holds the level error, not the gain.

The law is linear in (ξ, e), so it is evaluated as u = K_e e + Σ K_i ξ_i with
coefficients computed once per parameter set; the per-sample work is plain float
arithmetic (numpy/scipy are used only when a parameter set is built).

Coefficient tuples are in ascending order everywhere: ``c = (c_1, …, c_{ρ−1})`` for
λ^{ρ−1} + c_{ρ−1}λ^{ρ−2} + … + c_1 and ``d = (d_0, …, d_{ρ−1})`` for D(λ).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import scipy.linalg

from ballplate_common.components import FLOAT_OPS, Ops
from ballplate_common.validation import finite as _finite
from ballplate_common.validation import float_tuple as _float_tuple
from ballplate_common.validation import non_negative as _non_negative
from ballplate_common.validation import positive as _positive
from ballplate_control.law import AxisLaw, AxisPairController, LawParams

__all__ = [
    "ADAPTATIONS",
    "DISCRETIZATIONS",
    "AxisCompensator",
    "CompensatorCoefficients",
    "CompensatorParams",
    "ConsecutiveCompensator",
    "acquire",
    "default_params",
    "euler_max_h_sigma",
    "observer_matrices",
    "sample",
    "validate_compensator_params",
]

DISCRETIZATIONS = ("euler", "zoh")
#: ``none`` is the paper's law; ``kappa`` adapts κ online (Remark 2, docs/tuning.md §16).
ADAPTATIONS = ("none", "kappa")


# --------------------------------------------------------------------------- validation
# Field checks come from ballplate_common.validation (the project's one library);
# every problem is a ValueError that names the field, its value and the reason, so
# the node can hand str(exc) back as the rejection reason of a parameter set.


def _format_poly(desc: Sequence[float]) -> str:
    """'0.3λ + 1' from descending coefficients (for error messages)."""
    deg = len(desc) - 1
    terms = []
    for k, a in enumerate(desc):
        p = deg - k
        mono = "" if p == 0 else ("λ" if p == 1 else f"λ^{p}")
        coef = f"{a:.6g}"
        if mono and coef == "1":
            coef = ""
        terms.append(f"{coef}{mono}" if (coef or mono) else "0")
    return " + ".join(terms).replace("+ -", "- ")


def _format_root(r: complex) -> str:
    if abs(r.imag) <= 1e-12 * max(1.0, abs(r)):
        return f"{r.real:.4g}"
    return f"{r.real:.4g}{r.imag:+.4g}j"


def _require_hurwitz(label: str, desc: Sequence[float]) -> None:
    roots = np.roots(np.asarray(desc, dtype=float))
    bad = [r for r in roots if not (np.isfinite(r) and r.real < 0.0)]
    if bad:
        shown = ", ".join(_format_root(r) for r in roots)
        raise ValueError(
            f"{label} = {_format_poly(desc)} has roots [{shown}] not in the open left "
            "half-plane (must be Hurwitz)"
        )


def euler_max_h_sigma(c: Sequence[float]) -> float:
    """Largest hσ for which the Euler observer (10) is stable (Remark 1).

    The eigenvalues of I + hσΓ are 1 + hσλ_i with λ_i the roots of the c polynomial,
    and |1 + hσλ_i| < 1 ⇔ hσ < −2 Re λ_i / |λ_i|².
    """
    lam = np.roots(np.concatenate(([1.0], np.asarray(c, dtype=float)[::-1])))
    return float(np.min(-2.0 * lam.real / np.abs(lam) ** 2))


def _companion(c: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    n = len(c)
    Gamma = np.zeros((n, n))
    Gamma[:-1, 1:] = np.eye(n - 1)
    Gamma[-1, :] = -np.asarray(c, dtype=float)
    G = np.zeros(n)
    G[-1] = c[0]
    return Gamma, G


def observer_matrices(
    c: Sequence[float], sigma: float, h: float, discretization: str
) -> tuple[np.ndarray, np.ndarray]:
    """(Φ, Γ_d) of the discrete observer ξ(k+1) = Φξ(k) + Γ_d e(k), without any check.

    ``euler`` is (10): Φ = I + hσΓ, Γ_d = hσG. ``zoh`` is exact for e held over the
    sample: the matrix exponential of the augmented generator of (5).
    """
    Gamma, G = _companion(c)
    n = len(c)
    if discretization == "euler":
        return np.eye(n) + h * sigma * Gamma, h * sigma * G
    if discretization == "zoh":
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = h * sigma * Gamma
        M[:n, n] = h * sigma * G
        E = scipy.linalg.expm(M)
        return E[:n, :n], E[:n, n]
    raise ValueError(f"discretization must be one of {DISCRETIZATIONS}, got {discretization!r}")


# --------------------------------------------------------------------------- parameters

#: Tuned defaults per design relative degree (see docs/tuning.md for the reasoning).
#: ρ = 2 counts the ball only (ẍ ∝ θ); ρ = 3 adds the servo lag; ρ = 4 a second lag.
_DEFAULTS: dict[int, dict[str, Any]] = {
    # D(λ) = 1 + 0.35λ (lead zero at 2.9 rad/s); observer pole σc_1 = 25 rad/s.
    2: {"sigma": 25.0, "kappa": 12.0, "c": (1.0,), "d": (1.0, 0.35)},
    # D(λ) = (1 + 0.4λ)(1 + 0.01λ); observer (λ + 1)² scaled by σ = 40.
    3: {"sigma": 40.0, "kappa": 12.0, "c": (1.0, 2.0), "d": (1.0, 0.41, 0.004)},
    # D(λ) = (1 + 0.35λ)(1 + 0.02λ)²; observer (λ + 1)³ scaled by σ = 40.
    4: {"sigma": 40.0, "kappa": 12.0, "c": (1.0, 3.0, 3.0), "d": (1.0, 0.39, 0.0144, 0.00014)},
}


def _require_polynomials(rho: int, c: tuple[float, ...], d: tuple[float, ...]) -> None:
    """The observer's c polynomial and D(λ) Hurwitz, D(λ) of degree ρ − 1."""
    _require_hurwitz("c polynomial (Γ of (5))", (1.0, *c[::-1]))
    if d[-1] <= 0.0:
        raise ValueError(
            f"D(λ) must have degree rho − 1 = {rho - 1} with a positive leading "
            f"coefficient, got d[{rho - 1}] = {d[-1]!r}"
        )
    _require_hurwitz("D(λ)", d[::-1])
    # Hurwitz with d_{ρ−1} > 0 already makes every d_j > 0 (u has the right sign).


def _require_stable_observer(
    c: tuple[float, ...], sigma: float, h: float, discretization: str
) -> None:
    """The discrete observer (10) is representable and, for Euler, stable (Remark 1)."""
    hs = h * sigma
    with np.errstate(all="ignore"):
        Phi, Gd = observer_matrices(c, sigma, h, discretization)
    if not (np.all(np.isfinite(Phi)) and np.all(np.isfinite(Gd))):
        raise ValueError(
            f"observer matrices of (10) overflow at hσ = {hs:.6g} with c = {list(c)}"
        )
    if discretization != "euler":
        return
    radius = float(np.max(np.abs(np.linalg.eigvals(Phi))))
    hs_max = euler_max_h_sigma(c)
    if not radius < 1.0 and hs < hs_max:
        raise ValueError(
            f"Euler observer (10) is frozen: hσ = {hs:.6g} is so small that I + hσΓ "
            f"rounds to spectral radius {radius:.17g}; increase σ or h"
        )
    if not radius < 1.0:
        raise ValueError(
            f"Euler observer (10) is unstable (Remark 1): spectral radius of "
            f"I + hσΓ is {radius:.6g} ≥ 1 at hσ = {hs:.6g}; with c = {list(c)} the "
            f"largest admissible hσ is {hs_max:.6g} (σ < {hs_max / h:.6g} 1/s at "
            f"h = {h:g} s); reduce h or σ, or use discretization='zoh'"
        )


@dataclass(frozen=True)
class CompensatorParams(LawParams):
    """One axis' parameter set; constructing it validates it (ValueError with reason).

    The fields every law has come from :class:`ballplate_control.law.LawParams`
    (there ``h`` is the sample time of the discrete observer (10)); the
    compensator's own fields:

    ==================  ==========  ==================================================
    field               unit        meaning
    ==================  ==========  ==================================================
    rho                 –           design relative degree ρ ∈ {2, 3, 4}
    sigma               1/s         observer speed σ (5); its poles are σ × roots of c
    kappa               rad/m       κ = α + β (4); u = −κ d_0 e at DC
    c                   –           (c_1 … c_{ρ−1}): λ^{ρ−1} + c_{ρ−1}λ^{ρ−2} + … + c_1
    d                   s^j         (d_0 … d_{ρ−1}) of D(λ), Hurwitz, positive
    discretization      –           'euler' (paper (10)) or 'zoh' (exact)
    integral_rate       1/s         ω_I of the integral term (extension); 0 = off
    adaptation          –           'none' (the paper's law) or 'kappa' (Remark 2)
    adapt_rate          1/(m²·s)    γ: κ̂ grows by h γ κ dz(z)² a sample
    adapt_leakage       1/s         σ_l: the pull of κ̂ back to κ
    adapt_dead_zone_m   m           z_0: no growth while |z| ≤ z_0
    adapt_kappa_range   –           (r_min, r_max): κ̂ stays in [r_min κ, r_max κ]
    ==================  ==========  ==================================================
    """

    rho: int = 2
    sigma: float = _DEFAULTS[2]["sigma"]
    kappa: float = _DEFAULTS[2]["kappa"]
    c: tuple[float, ...] = _DEFAULTS[2]["c"]
    d: tuple[float, ...] = _DEFAULTS[2]["d"]
    discretization: str = "euler"
    integral_rate: float = 0.0
    adaptation: str = "none"
    # Defaults from docs/tuning.md §16: a dead zone above what 2 mm of screen noise
    # gives z through the observer's derivatives, and a slow, leaky growth.
    adapt_rate: float = 500.0
    adapt_leakage: float = 0.02
    adapt_dead_zone_m: float = 0.03
    adapt_kappa_range: tuple[float, ...] = (0.5, 1.5)

    def __post_init__(self) -> None:
        rho_f = _finite("rho", self.rho)
        if rho_f not in (2.0, 3.0, 4.0):
            raise ValueError(f"rho must be 2, 3 or 4, got {self.rho!r}")
        rho = int(rho_f)
        sigma = _positive("sigma", self.sigma, "1/s")
        kappa = _positive("kappa", self.kappa, "rad/m")
        c_what = "c_1" if rho == 2 else f"c_1 … c_{rho - 1}"
        c = _float_tuple("c", self.c, rho - 1, f"{c_what} for rho = {rho}")
        d = _float_tuple("d", self.d, rho, f"d_0 … d_{rho - 1} for rho = {rho}")
        if self.discretization not in DISCRETIZATIONS:
            raise ValueError(
                f"discretization must be one of {DISCRETIZATIONS}, got {self.discretization!r}"
            )
        super().__post_init__()  # the fields every law has, h among them
        h = self.h
        integral_rate = _non_negative("integral_rate", self.integral_rate)
        # hω_I < 1 keeps the Euler update of q a slow accumulation, not a second
        # proportional path acting within one sample.
        if integral_rate * h >= 1.0:
            raise ValueError(
                f"integral_rate = {integral_rate!r} 1/s must be < 1/h = {1.0 / h:.6g} 1/s "
                "(the integrator would act within one sample)"
            )
        _require_polynomials(rho, c, d)
        _require_stable_observer(c, sigma, h, self.discretization)
        adaptive = _adaptation_fields(self, h)
        # Overflow guard: σ^{ρ−1}, hence the law's coefficients, must stay representable
        # up to the largest gain the adaptation may reach.
        top = kappa * adaptive["adapt_kappa_range"][1]
        coeffs = _law_coefficients(rho, sigma, top, c, d)
        if not all(math.isfinite(k) for k in coeffs):
            raise ValueError(
                f"sigma = {sigma!r}, kappa = {top!r} give non-finite law coefficients"
            )
        self._store({"rho": rho, "sigma": sigma, "kappa": kappa, "c": c, "d": d,
                     "integral_rate": integral_rate, **adaptive})

    def replace(self, **changes: Any) -> CompensatorParams:
        """A validated copy with some fields changed (ValueError on a bad set)."""
        return validate_compensator_params(**{**self.as_dict(), **changes})


def _adaptation_fields(p: CompensatorParams, h: float) -> dict[str, Any]:
    """The adaptation's fields checked (they are checked with it off too, so that
    switching it on live cannot meet a bad set)."""
    if p.adaptation not in ADAPTATIONS:
        raise ValueError(f"adaptation must be one of {ADAPTATIONS}, got {p.adaptation!r}")
    rate = _non_negative("adapt_rate", p.adapt_rate)
    leakage = _non_negative("adapt_leakage", p.adapt_leakage)
    dead_zone = _non_negative("adapt_dead_zone_m", p.adapt_dead_zone_m)
    # h σ_l < 1: the leakage is a slow pull, not a reset of κ̂ within one sample.
    if leakage * h >= 1.0:
        raise ValueError(
            f"adapt_leakage = {leakage!r} 1/s must be < 1/h = {1.0 / h:.6g} 1/s"
        )
    lo, hi = _float_tuple("adapt_kappa_range", p.adapt_kappa_range, 2,
                          "(r_min, r_max), factors of kappa")
    # κ̂ starts at κ, so κ must lie inside its own range.
    if not 0.0 < lo <= 1.0 <= hi:
        raise ValueError(
            f"adapt_kappa_range = {[lo, hi]} must satisfy 0 < r_min ≤ 1 ≤ r_max "
            "(κ̂ starts at kappa)"
        )
    return {"adapt_rate": rate, "adapt_leakage": leakage, "adapt_dead_zone_m": dead_zone,
            "adapt_kappa_range": (lo, hi)}


def validate_compensator_params(**fields_: Any) -> CompensatorParams:
    """Build a :class:`CompensatorParams`; any problem (also unknown fields) → ValueError."""
    known = {f.name for f in fields(CompensatorParams)}
    unknown = sorted(set(fields_) - known)
    if unknown:
        raise ValueError(f"unknown compensator parameter(s) {unknown}; known: {sorted(known)}")
    return CompensatorParams(**fields_)


def default_params(rho: int = 2, **overrides: Any) -> CompensatorParams:
    """The tuned default set for design relative degree ρ, with optional overrides."""
    if rho not in _DEFAULTS:
        raise ValueError(f"rho must be 2, 3 or 4, got {rho!r}")
    return validate_compensator_params(rho=rho, **{**_DEFAULTS[rho], **overrides})


def _law_coefficients(
    rho: int, sigma: float, kappa: float, c: Sequence[float], d: Sequence[float]
) -> tuple[float, ...]:
    """(K_e, K_1 … K_{ρ−1}) with u = K_e e + Σ K_i ξ_i, expanding (12) with the estimates.

    u = −κ[Σ_{j<ρ−1} d_j σ^j ξ_{j+1} + d_{ρ−1} σ^{ρ−1}(c_1 e − Σ_i c_i ξ_i)].
    """
    n = rho - 1
    try:
        top = d[n] * sigma**n
    except OverflowError:
        return (math.inf,)
    k_e = -kappa * top * c[0]
    k = tuple(-kappa * (d[i] * sigma**i - top * c[i]) for i in range(n))
    return (k_e, *k)


class CompensatorCoefficients:
    """Per-sample constants of one parameter set, as plain floats."""

    __slots__ = ("adapt", "adapt_gain", "dead_zone", "ff_gain", "gam", "i_gain", "k", "k_e",
                 "kappa", "kappa_hi", "kappa_lo", "leak", "limit", "n", "params", "phi",
                 "timeout")

    def __init__(self, p: CompensatorParams) -> None:
        Phi, Gd = observer_matrices(p.c, p.sigma, p.h, p.discretization)
        if not (np.all(np.isfinite(Phi)) and np.all(np.isfinite(Gd))):
            raise ValueError(f"observer matrices overflow for hσ = {p.h * p.sigma!r}")
        k_e, *k = _law_coefficients(p.rho, p.sigma, p.kappa, p.c, p.d)
        self.params = p
        self.n = p.rho - 1
        self.phi = tuple(tuple(float(v) for v in row) for row in Phi)
        self.gam = tuple(float(v) for v in Gd)
        self.k_e = float(k_e)
        self.k = tuple(float(v) for v in k)
        self.limit = p.u_limit_rad
        self.timeout = p.lost_timeout_s
        self.ff_gain = 1.0 / p.b_hat if p.feedforward else 0.0
        # q(k+1) = q(k) + i_gain·e(k): h κ d_0 ω_I (0 when the extension is off).
        self.i_gain = p.h * p.kappa * p.d[0] * p.integral_rate
        # The adaptation of κ (Remark 2): κ̂(k+1) = κ̂ + adapt_gain·dz² − leak·(κ̂ − κ).
        self.adapt = p.adaptation == "kappa"
        self.kappa = p.kappa
        self.adapt_gain = p.h * p.adapt_rate * p.kappa
        self.leak = p.h * p.adapt_leakage
        self.dead_zone = p.adapt_dead_zone_m
        self.kappa_lo = p.kappa * p.adapt_kappa_range[0]
        self.kappa_hi = p.kappa * p.adapt_kappa_range[1]


# --------------------------------------------------------------------------- the equations
# Written once on components (floats for one axis, (N,) arrays for a batch; see
# ballplate_common.components): AxisCompensator runs them on floats,
# ballplate_control.batch on arrays, and both give the same bits.


def acquire(ops: Ops, lost: Any, xi: tuple[Any, ...], e: Any) -> tuple[Any, ...]:
    """ξ where the axis is lost and a measurement arrives: the natural (re)start
    ξ_1 = e, ξ_{j>1} = 0, so ê = e and ê^{(j≥1)} = 0; elsewhere ξ unchanged."""
    return (ops.where(lost, e, xi[0]), *(ops.where(lost, 0.0, x) for x in xi[1:]))


def sample(co: CompensatorCoefficients, ops: Ops, xi: tuple[Any, ...], q: Any,
           kappa_hat: Any, e: Any, ydd_m: Any) -> tuple[Any, Any, tuple[Any, ...], Any, Any]:
    """One measured sample: u of (12) from ξ(k) and e(k), then (10) advances ξ(k) →
    ξ(k+1); the feed-forward, the integral term with its anti-windup, the limit, and,
    with the adaptation on, κ̂(k) → κ̂(k+1).

    Returns (θ, saturated, ξ(k+1), q(k+1), κ̂(k+1)).
    """
    u = co.k_e * e
    for k, x in zip(co.k, xi):  # noqa: B905 - lengths fixed by construction
        u = u + k * x
    if co.adapt:
        z = u / -co.kappa  # D(p)ê: (12) is u = −κ z
        u = u * (kappa_hat / co.kappa)
    advanced = []
    for row, g in zip(co.phi, co.gam):  # noqa: B905
        acc = g * e
        for a, x in zip(row, xi):  # noqa: B905
            acc = acc + a * x
        advanced.append(acc)
    if co.ff_gain:
        u = ops.where(ops.isfinite(ydd_m), u + co.ff_gain * ydd_m, u)
    lim, direction = co.limit, co.params.direction
    if co.i_gain:
        u = u - q
        # Conditional integration: while clipped, only a step that pulls the output
        # back inside is taken, so q cannot wind up behind the limit.
        dq = co.i_gain * e
        theta_raw = direction * u
        winding = (((theta_raw > lim) & (direction * dq < 0.0))
                   | ((theta_raw < -lim) & (direction * dq > 0.0)))
        q = ops.where(winding, q, ops.clip(q + dq, -lim, lim))
    theta_raw = direction * u
    saturated = (theta_raw > lim) | (theta_raw < -lim)
    if co.adapt:
        kappa_hat = adapt_kappa(co, ops, kappa_hat, z, saturated)
    return ops.clip(theta_raw, -lim, lim), saturated, tuple(advanced), q, kappa_hat


def adapt_kappa(co: CompensatorCoefficients, ops: Ops, kappa_hat: Any, z: Any,
                saturated: Any) -> Any:
    """κ̂(k+1) from κ̂(k) and z(k) (docs/tuning.md §16): the Euler step of
    κ̂' = γ κ dz(z)² − σ_l (κ̂ − κ), projected onto [r_min κ, r_max κ].

    The growth term is the one that cancels the cross term (κ̂ − κ*) z² of the
    Lyapunov function (14) extended by (κ̂ − κ*)²/(γκ); while the servo is clipped a
    larger κ̂ changes nothing the plant sees, so it does not grow then (the integral
    term's anti-windup, for the gain).
    """
    excess = z - ops.clip(z, -co.dead_zone, co.dead_zone)  # dz(z): 0 inside ±z_0
    grow = ops.where(saturated, 0.0, co.adapt_gain * (excess * excess))
    return ops.clip(kappa_hat + grow - co.leak * (kappa_hat - co.kappa),
                    co.kappa_lo, co.kappa_hi)


# --------------------------------------------------------------------------- one axis


class AxisCompensator(AxisLaw):
    """Consecutive compensator of one axis: observer (10) + law (12) + limits + lost ball.

    Call :meth:`step` once per sample with the tracking error (or None). Until the first
    measurement (and after :meth:`reset` or a lost ball) the axis is ``lost`` and
    commands 0; the first measurement initialises ξ_1 = e, ξ_{j>1} = 0.
    """

    def __init__(self, params: CompensatorParams | None = None) -> None:
        self._co = CompensatorCoefficients(params if params is not None else CompensatorParams())
        self._pending: CompensatorCoefficients | None = None
        self._xi: tuple[float, ...] = (0.0,) * self._co.n
        self._q = 0.0  # integral term (rad, law's frame); stays 0 unless integral_rate > 0
        self._kappa_hat = self._co.kappa  # the adapted κ̂; stays κ unless adaptation is on
        self._clear_output()

    # -- inspection
    @property
    def params(self) -> CompensatorParams:
        """The parameter set in force (a pending one applies at the next step)."""
        return self._co.params

    @property
    def xi(self) -> tuple[float, ...]:
        return self._xi

    @property
    def integral(self) -> float:
        """The integral term q (rad, law's frame): the output is direction·((12) − q + u_ff)."""
        return self._q

    @property
    def kappa_hat(self) -> float:
        """The gain in force (rad/m): the adapted κ̂, or κ with the adaptation off."""
        return self._kappa_hat

    def estimates(self, e: float) -> tuple[float, ...]:
        """(ê, ê', …, ê^{(ρ−1)}) from the current observer state and error e."""
        p = self._co.params
        s, c, xi = p.sigma, p.c, self._xi
        out = [s**j * xi[j] for j in range(self._co.n)]
        last = c[0] * e - sum(ci * x for ci, x in zip(c, xi, strict=True))
        out.append(s ** self._co.n * last)
        return tuple(out)

    def law(self, e: float) -> float:
        """u of (12) for error e and the current state, before feed-forward and limits."""
        co = self._co
        return co.k_e * e + sum(k * x for k, x in zip(co.k, self._xi, strict=True))

    # -- state changes
    def reset(self) -> None:
        """Back to the start state: lost, plate level, observer cleared."""
        if self._pending is not None:
            self._take_pending()
        self._xi = (0.0,) * self._co.n
        self._q = 0.0
        self._kappa_hat = self._co.kappa
        self._clear_output()

    def initialize(self, e: float) -> None:
        """The natural (re)start: ξ_1 = e, higher states 0, so ê = e and ê^{(j≥1)} = 0."""
        self._xi = (float(e), *(0.0,) * (self._co.n - 1))

    def set_params(self, params: CompensatorParams) -> None:
        """Accept a validated set; it takes effect at the next step.

        Same ρ and discretization: ξ is rescaled so that the derivative estimates
        ê^{(j)} = σ^j ξ_{j+1} carry over unchanged when σ changes. Otherwise the
        observer is re-initialised bumplessly (:meth:`bumpless_from` the last output)
        at the next step that has a measurement.
        """
        if not isinstance(params, CompensatorParams):
            raise TypeError(f"expected CompensatorParams, got {type(params).__name__}")
        self._pending = CompensatorCoefficients(params)  # heavy part here, not in step()

    def _take_pending(self) -> bool:
        """The pending set in force; κ̂ keeps its ratio to κ across it (the adaptation's
        own range then clips it), and a set with the adaptation off runs at κ.
        Returns whether the gain ratio κ̂/κ, hence the output, is unchanged."""
        new, old = self._pending, self._co
        assert new is not None
        self._pending = None
        self._co = new
        gain_ratio = self._kappa_hat / old.kappa if (old.adapt and new.adapt) else 1.0
        kappa_hat = min(max(gain_ratio * new.kappa, new.kappa_lo), new.kappa_hi)
        same_gain = kappa_hat / new.kappa == self._kappa_hat / old.kappa
        self._kappa_hat = kappa_hat
        return same_gain

    def _apply_pending(self, t: float, e: float | None, ydd_m: float) -> None:
        old = self._co
        same_gain = self._take_pending()
        new = self._co
        if self.lost:
            self._xi = (0.0,) * new.n
            self._q = 0.0
            return
        p_new, p_old = new.params, old.params
        # q is kept in rad, so a new κ, d_0 or ω_I changes only its future growth; it
        # is re-clipped to the new limit. Switching the integral off folds q into ξ.
        keep_q = min(max(self._q, -new.limit), new.limit) if new.i_gain else 0.0
        same_structure = p_new.rho == p_old.rho and p_new.discretization == p_old.discretization
        if same_structure and keep_q == self._q and same_gain:
            ratio = p_old.sigma / p_new.sigma
            self._xi = tuple(x * ratio**j for j, x in enumerate(self._xi))
        else:
            assert e is not None
            self.bumpless_from(self._theta, t, e, ydd_m)  # sizes ξ for the new set

    def bumpless_from(self, theta_prev: float, t: float, e: float, ydd_m: float = 0.0) -> None:
        """Set ξ so that a step at this sample (same e, ÿ_m) outputs theta_prev.

        u = K_e e + K·ξ is affine in ξ, so the admissible states form a hyperplane; take
        the point of it nearest (Euclidean, all ξ_i are in metres) to the natural init
        ξ0 = (e, 0, …): ξ = ξ0 + K (r − K·ξ0)/(K·K), r = u_target − K_e e. If K = 0 the
        output does not depend on ξ and ξ0 is kept.

        With the integral term on, q first takes the difference between the natural
        init's output and u_target (as a PID's integrator does), clipped to ±u_limit;
        ξ takes whatever q could not. With the adaptation on, K is the one of κ̂.
        """
        if self._pending is not None:
            self._take_pending()
        co = self._co
        theta = min(max(float(theta_prev), -co.limit), co.limit)
        u_target = co.params.direction * theta - co.ff_gain * ydd_m
        self.initialize(e)
        gain = self._kappa_hat / co.kappa  # 1.0 (exactly) with the adaptation off
        natural = co.k_e * e + co.k[0] * e
        q = 0.0
        if co.i_gain:
            q = min(max(natural * gain - u_target, -co.limit), co.limit)
        self._q = q
        kk = sum(k * k for k in co.k)
        if kk > 0.0:
            r = (u_target + q) / gain - natural
            self._xi = tuple(x + k * r / kk for x, k in zip(self._xi, co.k, strict=True))
        self._theta = theta
        self._t_last = t
        self.lost = False

    # -- the sample
    def step(self, t: float, e: float | None, ydd_m: float = 0.0) -> float:
        """One sample at time t (s): returns the clipped servo angle command (rad).

        e = None (or non-finite) means no measurement: the last command is held until
        ``lost_timeout_s`` after the last measurement, then the plate is levelled (0) and
        the axis is ``lost`` until a measurement re-initialises it (ξ_1 = e).
        """
        if e is not None and not math.isfinite(e):
            e = None
        if self._pending is not None and (e is not None or self.lost):
            self._apply_pending(t, e, ydd_m)
        co = self._co
        if e is None:
            if self._no_measurement(t, co.timeout):
                self._q = 0.0  # the plate is levelled: nothing of the old tilt is held
            return self._theta
        self._xi = acquire(FLOAT_OPS, self.lost, self._xi, e)
        self.lost = False
        self._t_last = t
        self._theta, self.saturated, self._xi, self._q, self._kappa_hat = sample(
            co, FLOAT_OPS, self._xi, self._q, self._kappa_hat, e, ydd_m)
        return self._theta


# --------------------------------------------------------------------------- both axes


class ConsecutiveCompensator(AxisPairController):
    """Decentralised MIMO consecutive compensator (4): independent x and y axes.

    Implements :class:`~ballplate_control.law.PlateController` through
    :class:`~ballplate_control.law.AxisPairController` (which also feeds each axis
    through its outlier gate and approach path); the x and y parameter sets may differ.
    ``ConsecutiveCompensator()`` uses the tuned ρ = 2 defaults on both axes.
    """

    axis_type = AxisCompensator
    params_type = CompensatorParams
