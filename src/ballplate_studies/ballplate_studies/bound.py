"""The paper's tracking bound (19)–(21), computed for a gain set and a plant (pure Python).

The paper proves (Statement, §II.C) that the error enters a ball of radius (21),
√(θ / (ζ λ_min(P₁))), through the inequalities (15)–(18). As printed, those cannot be
evaluated (docs/tuning.md §17 says where): (15) and (18) disagree on the sign of the
β term, H acts on η ∈ R^{ρ−1} while LᵀL(A + Y + W) maps ε ∈ R^n, ψ and φ have no
bound of their own, and the conditions "R₁, R₂ > 0 by the choice of α, β, σ" come
with no numbers. What is computed here is the nearest correct statement, for the loop
that runs:

1. **The loop.** One axis, linearised about the plate's centre and discretised
   exactly at h: the ball (ë = b s, b = ``ballplate_sim.plant.nominal_linear_gain``),
   the servo's second-order small-signal model (ω_n, ζ), the extra transport delay of
   Ξ, the discrete observer (10), the law (12), the integral term and the
   feed-forward, the command held over each sample. Disturbances w: the reference
   acceleration ÿ_m (through the plant and the feed-forward), the plate's level error
   (a constant acceleration) and the screen noise on e.
2. **The conditions.** The paper's R₁, R₂ > 0 become: the closed loop x⁺ = A x + B w is
   Schur stable. Where it is not, the report names the eigenvalue.
3. **The certificate.** With the inputs scaled to |w_i| ≤ 1 (so ‖w‖₂ ≤ √3), and for
   α ∈ (0, 1 − ρ(A)²), X solves X = A X Aᵀ/(1 − α) + 3 B Bᵀ/α (a discrete Lyapunov
   equation) and P = X⁻¹. Then V = xᵀPx obeys V(k+1) ≤ (1 − ζ) V(k) + θ for every
   admissible w, the discrete (19), with ζ = α and θ = α: by Schur complements that
   inequality is exactly the equation for X (Boyd et al., *Linear Matrix Inequalities
   in System and Control Theory*, §6.1.3). So V → θ/ζ = 1 and |e| ≤ √(C X Cᵀ); the
   paper's form (21), √(θ / (ζ λ_min(P))), is √(λ_max(X)), a bound on the whole state
   (metres, m/s and radians mixed). α is chosen to make √(C X Cᵀ) smallest.
4. **The exact peak.** Any Lyapunov ellipsoid over-bounds; the smallest bound that
   holds for every disturbance within w̄ is the ℓ₁ norm of the impulse response,
   Σ_k |C A^k B| w̄ (per input). It is reported beside (21), so the reader sees how
   much the Lyapunov route gives away.

All of it is about the linearised loop: the servo's slew limit and
clipping, the screen's quantisation and the ball's rolling resistance are outside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from ballplate_control.compensator import CompensatorCoefficients, CompensatorParams
from ballplate_sim.plant import PlantParams, nominal_linear_gain

__all__ = ["AxisBound", "Disturbance", "LoopMatrices", "axis_bound", "closed_loop"]

#: The impulse response is summed until the spectral radius's power is this small.
PEAK_TAIL = 1e-9
PEAK_MAX_STEPS = 200_000


@dataclass(frozen=True)
class Disturbance:
    """Bounds on the loop's inputs: |ÿ_m| (m/s²), the level error (rad), |noise| (m)."""

    reference_accel_m_s2: float
    level_error_rad: float
    noise_m: float

    def bounds(self, plant: PlantParams) -> np.ndarray:
        """w̄ in the loop's input order: ÿ_m, the level's acceleration, the noise."""
        level_accel = plant.rolling_gain * plant.gravity_m_s2 * math.sin(abs(self.level_error_rad))
        return np.array([abs(self.reference_accel_m_s2), level_accel, abs(self.noise_m)])


@dataclass(frozen=True)
class LoopMatrices:
    """x(k+1) = A x(k) + B w(k), e(k) = C x(k) (true error, m); C is a row vector."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    states: tuple[str, ...]


def _plant_zoh(plant: PlantParams, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact ZOH of [e, ė, s, ṡ] with inputs (u, ÿ_m, a_level): ë = b s − ÿ_m + a_level,
    s̈ = ω²(u − s) − 2ζω ṡ (the plant's unloaded small-signal servo)."""
    b = nominal_linear_gain(plant)
    wn, zeta = plant.servo_bandwidth_rad_s, plant.servo_effective_damping_ratio
    a = np.array([[0, 1, 0, 0], [0, 0, b, 0], [0, 0, 0, 1], [0, 0, -wn * wn, -2 * zeta * wn]],
                 dtype=float)
    bu = np.array([[0], [0], [0], [wn * wn]], dtype=float)
    bw = np.array([[0, 0], [-1, 1], [0, 0], [0, 0]], dtype=float)
    m = np.zeros((7, 7))
    m[:4, :4], m[:4, 4:5], m[:4, 5:] = a * h, bu * h, bw * h
    ex = scipy.linalg.expm(m)
    return ex[:4, :4], ex[:4, 4:5], ex[:4, 5:]


def closed_loop(params: CompensatorParams, plant: PlantParams,
                extra_delay_samples: int = 0) -> LoopMatrices:
    """The linearised closed loop of one axis (module docstring, 1), adaptation off.

    State: plant [e, ė, s, ṡ], the commands still in the delay line, the observer ξ
    and the integral q. The command u(k) = K_e ẽ + K ξ − q + ÿ_m/b̂ (ẽ = e + noise) is
    held over [t_k, t_{k+1}) after ``extra_delay_samples`` samples.
    """
    co = CompensatorCoefficients(params)
    h, n_xi, d = params.h, co.n, int(extra_delay_samples)
    ap, bu, bw = _plant_zoh(plant, h)
    ff = co.ff_gain  # 1/b̂ with the feed-forward on, else 0
    ke, k = co.k_e, np.array(co.k)
    phi, gam = np.array(co.phi), np.array(co.gam)
    n = 4 + d + n_xi + 1
    i_xi, i_q = 4 + d, 4 + d + n_xi
    A, B = np.zeros((n, n)), np.zeros((n, 3))
    # u(k) as a row over x and w: K_e (e + noise) + K ξ − q + ff ÿ_m.
    u_x, u_w = np.zeros(n), np.array([ff, 0.0, ke])
    u_x[0], u_x[i_xi:i_q], u_x[i_q] = ke, k, -1.0 if co.i_gain else 0.0
    applied_x, applied_w = (u_x, u_w) if d == 0 else (np.eye(n)[4 + d - 1], np.zeros(3))
    A[:4, :4] = ap
    A[:4] += bu @ applied_x[None, :]
    B[:4] = bu @ applied_w[None, :]
    B[:4, :2] += bw
    if d:  # the delay line: slot 0 takes u(k), slot j takes slot j − 1
        A[4] = u_x
        B[4] = u_w
        for j in range(1, d):
            A[4 + j, 4 + j - 1] = 1.0
    A[i_xi:i_q, i_xi:i_q] = phi
    A[i_xi:i_q, 0] = gam
    B[i_xi:i_q, 2] = gam
    A[i_q, i_q] = 1.0 if co.i_gain else 0.0
    A[i_q, 0] = co.i_gain
    B[i_q, 2] = co.i_gain
    C = np.zeros(n)
    C[0] = 1.0
    states = ("e", "ė", "s", "ṡ", *(f"u(k−{j + 1})" for j in range(d)),
              *(f"ξ{j + 1}" for j in range(n_xi)), "q")
    return LoopMatrices(A, B, C, states)


@dataclass(frozen=True)
class AxisBound:
    """What the analysis gives for one axis (module docstring); bounds in metres."""

    stable: bool
    spectral_radius: float
    reason: str                   # "" when the conditions hold
    zeta: float = math.nan        # per sample, of V(k+1) ≤ (1 − ζ)V(k) + θ
    theta: float = math.nan
    bound_21_m: float = math.nan  # √(θ / (ζ λ_min(P))), the paper's form (whole state)
    bound_ellipsoid_m: float = math.nan  # √(θ/ζ · C P⁻¹ Cᵀ), the error's own
    bound_peak_m: float = math.nan       # Σ |C A^k B| w̄, the exact worst case


def _peak_gain(loop: LoopMatrices, w_bar: np.ndarray, radius: float) -> float:
    """Σ_k |C A^k B| w̄, summed over enough samples for radius^k to fall below
    ``PEAK_TAIL`` (the impulse response decays at least that fast, give or take a
    polynomial factor, which the margin of 10 time constants covers)."""
    steps = PEAK_MAX_STEPS if radius <= 0.0 else min(
        PEAK_MAX_STEPS, int(math.log(PEAK_TAIL) / math.log(max(radius, 1e-12)) * 2) + 100)
    total, x = 0.0, loop.B.copy()
    for _ in range(steps):
        total += float(np.abs(loop.C @ x) @ w_bar)
        x = loop.A @ x
    return total


def _invariant_ellipsoid(loop: LoopMatrices, b_scaled: np.ndarray, alpha: float) -> np.ndarray:
    """X of X = A X Aᵀ/(1 − α) + 3 B Bᵀ/α (module docstring, 3)."""
    X = scipy.linalg.solve_discrete_lyapunov(loop.A / math.sqrt(1.0 - alpha),
                                             3.0 * b_scaled @ b_scaled.T / alpha)
    return 0.5 * (X + X.T)


def axis_bound(loop: LoopMatrices, w_bar: np.ndarray) -> AxisBound:
    """The conditions, the certificate and the bounds of one axis' loop (module
    docstring, 2–4) for inputs bounded by ``w_bar`` (``Disturbance.bounds``)."""
    eig = np.linalg.eigvals(loop.A)
    radius = float(np.max(np.abs(eig)))
    if not radius < 1.0:
        worst = eig[np.argmax(np.abs(eig))]
        return AxisBound(False, radius,
                         f"the linearised loop is not Schur stable: eigenvalue "
                         f"{worst.real:.4f}{worst.imag:+.4f}j, |λ| = {radius:.4f} ≥ 1, so no "
                         "P > 0 gives V(k+1) ≤ (1 − ζ)V(k) + θ and (19)–(21) give nothing")
    b_scaled = loop.B * w_bar[None, :]
    top = 1.0 - radius * radius

    def error_bound2(log_alpha: float) -> float:
        X = _invariant_ellipsoid(loop, b_scaled, top * math.exp(log_alpha))
        return float(loop.C @ X @ loop.C)

    # C X Cᵀ is convex in α on the interval (it blows up at both ends); search log α.
    opt = scipy.optimize.minimize_scalar(error_bound2, bounds=(math.log(1e-9), math.log(1 - 1e-9)),
                                         method="bounded", options={"xatol": 1e-4})
    alpha = top * math.exp(float(opt.x))
    X = _invariant_ellipsoid(loop, b_scaled, alpha)
    return AxisBound(True, radius, "", alpha, alpha,
                     math.sqrt(float(np.linalg.eigvalsh(X)[-1])),
                     math.sqrt(float(loop.C @ X @ loop.C)),
                     _peak_gain(loop, w_bar, radius))
