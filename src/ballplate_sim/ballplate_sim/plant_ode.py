"""The plant's ODE and its RK4 integration, compiled (numba): the equations of
``ballplate_sim.plant``'s module docstring, written once, for one plant or N.

Each row of a batch is integrated on its own, by the same compiled code whatever N,
so row k of a batch is bit-identical to the same plant run alone. Compiled without
fast-math: IEEE arithmetic in the order written (no contraction into fused
multiply-adds, no reassociation) and libm's sin, cos, tanh and sqrt, so the results do
not depend on how the loop is vectorised. ``error_model="numpy"``: a division by zero
gives IEEE's inf or nan instead of raising, which spares a check per division (about
12 % of the integration's time, with bit-identical results); the plants the parameters
allow never divide by zero (G = r_arm/L < 1 keeps cos α > 0, and the servos' mass
matrix has a positive determinant). ``cache=True`` keeps the machine code beside this
file: only the first process after an install pays for compiling it.

A plant's constants are one row of a coefficient matrix, its columns named by
``COEFFICIENTS`` (``coefficient_row`` builds it), so a batch of different plants is
one (N, len(COEFFICIENTS)) array.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["COEFFICIENTS", "ROLLING_SMOOTHING_M_S", "accelerations", "derivatives_rows",
           "rk4_rows"]

#: Velocity scale of the smoothed rolling resistance (m/s).
ROLLING_SMOOTHING_M_S = 0.005

#: The columns of a coefficient row (``ballplate_sim.plant._scalars`` names them).
COEFFICIENTS = ("b", "k", "g", "G", "m", "Ib", "Ip_a", "Ip_b", "Js", "tau", "inv_wnl", "K",
                "D", "wn2", "c1", "half_x", "half_y", "sin_a0", "cos_a0", "sin_b0",
                "cos_b0", "friction")
(_B, _K, _GRAV, _LINK, _M, _IB, _IPA, _IPB, _JS, _TAU, _INV_WNL, _KS, _DS, _WN2, _C1,
 _HALF_X, _HALF_Y, _SIN_A0, _COS_A0, _SIN_B0, _COS_B0, _FRICTION) = range(len(COEFFICIENTS))


@njit(cache=True, error_model="numpy")
def _linear(c, x, y, vx, vy, tx, ty, wx, wy, gx, gy, imperfect):
    """Fidelity ``linear``: ẍ = −k g G θx (the small-signal (30a) about level, no
    coupling) and the unloaded servo's linearisation; the contact does not enter, as
    the design model has no load on the servos."""
    ax = -c[_B] * tx
    ay = -c[_B] * ty
    if imperfect:
        friction = c[_FRICTION]
        ax = ax - c[_K] * c[_GRAV] * c[_SIN_A0] - friction * math.tanh(vx / ROLLING_SMOOTHING_M_S)
        ay = ay - c[_K] * c[_GRAV] * c[_SIN_B0] - friction * math.tanh(vy / ROLLING_SMOOTHING_M_S)
    wn2, c1 = c[_WN2], c[_C1]
    return ax, ay, wn2 * (gx - tx) - c1 * wx, wn2 * (gy - ty) - c1 * wy


@njit(cache=True, error_model="numpy")
def _full(c, x, y, vx, vy, tx, ty, wx, wy, gx, gy, on, imperfect):
    """Fidelity ``full``: linkage, ball (30a)–(30b), plate torques (30c)–(30d) and the
    servos that carry them; ``on`` is 1.0 with the ball on the plate, 0.0 without (a
    fallen ball loads nothing)."""
    G, g, k = c[_LINK], c[_GRAV], c[_K]
    sa = G * math.sin(tx)                   # linkage: sin α = G sin θx, sin β = G sin θy
    sb = G * math.sin(ty)
    ca = math.sqrt(1.0 - sa * sa)
    cb = math.sqrt(1.0 - sb * sb)
    Ja = G * math.cos(tx) / ca              # dα/dθx, dβ/dθy
    Jb = G * math.cos(ty) / cb
    ra = Ja * wx                            # α̇, β̇
    rb = Jb * wy
    qa = sa * (ra * ra - wx * wx) / ca      # α̈ = Ja θ̈x + qa: velocity part of the linkage
    qb = sb * (rb * rb - wy * wy) / cb
    lam = x * ra + y * rb                   # x α̇ + y β̇
    if imperfect:                           # α = α_linkage + α₀: sin, cos of the sum
        sa, ca = sa * c[_COS_A0] + ca * c[_SIN_A0], ca * c[_COS_A0] - sa * c[_SIN_A0]
        sb, cb = sb * c[_COS_B0] + cb * c[_SIN_B0], cb * c[_COS_B0] - sb * c[_SIN_B0]
    # (30a), (30b): ẍ = k (α̇ (x α̇ + y β̇) − g sin α), likewise ÿ
    ax = k * (ra * lam - g * sa)
    ay = k * (rb * lam - g * sb)
    if imperfect:
        ax = ax - c[_FRICTION] * math.tanh(vx / ROLLING_SMOOTHING_M_S)
        ay = ay - c[_FRICTION] * math.tanh(vy / ROLLING_SMOOTHING_M_S)
    # (30c), (30d): τ = M [α̈, β̈]ᵀ + h, with h's velocity terms regrouped as
    # m (ẋ (x α̇ + y β̇) + x (ẋ α̇ + ẏ β̇)) plus the ball's weight m g x cos α
    m = c[_M] * on
    mx = m * x
    Ma = (c[_IPA] + c[_IB] * on) + mx * x
    Mb = (c[_IPB] + c[_IB] * on) + m * y * y
    M12 = mx * y
    mu = vx * ra + vy * rb
    ha = m * (vx * lam + x * mu + g * x * ca)
    hb = m * (vy * lam + y * mu + g * y * cb)
    # Servo motors: drive u saturates smoothly; back-EMF caps the speed. Each servo
    # carries its plate axis through the linkage (virtual work: τ_servo = J τ).
    K, D, tau, inv_wnl, Js = c[_KS], c[_DS], c[_TAU], c[_INV_WNL], c[_JS]
    ua = math.tanh(K * (gx - tx) - D * wx)
    ub = math.tanh(K * (gy - ty) - D * wy)
    r_a = tau * (ua - wx * inv_wnl) - Ja * (Ma * qa + M12 * qb + ha)
    r_b = tau * (ub - wy * inv_wnl) - Jb * (Mb * qb + M12 * qa + hb)
    # α̈ = Ja θ̈x + qa, β̈ = Jb θ̈y + qb couple the servos via M12: A θ̈ = r, by Cramer.
    Aa = Js + Ja * Ja * Ma
    Ab = Js + Jb * Jb * Mb
    A12 = Ja * Jb * M12
    det = Aa * Ab - A12 * A12
    return ax, ay, (Ab * r_a - A12 * r_b) / det, (Aa * r_b - A12 * r_a) / det


@njit(cache=True, error_model="numpy")
def accelerations(c, x, y, vx, vy, tx, ty, wx, wy, gx, gy, on, linear, imperfect):
    """(ẍ, ÿ, θ̈x, θ̈y) of one plant: coefficient row ``c``, its state, servo targets
    (gx, gy), ``on`` 1.0/0.0 for contact."""
    if linear:
        return _linear(c, x, y, vx, vy, tx, ty, wx, wy, gx, gy, imperfect)
    return _full(c, x, y, vx, vy, tx, ty, wx, wy, gx, gy, on, imperfect)


@njit(cache=True, error_model="numpy")
def _rk4_row(c, s, gx, gy, contact, n_sub, h, linear, imperfect):
    """``n_sub`` classical RK4 substeps of length ``h`` of one plant, in place on its
    state ``s`` (8,); returns its contact. Per substep: k1..k4 at s, s + h/2·k1,
    s + h/2·k2, s + h·k3, then s + h/6·(k1 + 2 (k2 + k3) + k4), per component on local
    variables; the derivatives of x, y, θx, θy are the stage point's own ẋ, ẏ, θ̇x,
    θ̇y. Contact is checked after every substep; a ball that has left its plate keeps
    its row from then on."""
    hh, h6 = 0.5 * h, h / 6.0
    x, y, vx, vy, tx, ty, wx, wy = s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]
    for _ in range(n_sub):
        on = 1.0 if contact else 0.0
        ax1, ay1, dwx1, dwy1 = accelerations(c, x, y, vx, vy, tx, ty, wx, wy, gx, gy, on,
                                             linear, imperfect)
        vx2, vy2, wx2, wy2 = vx + hh * ax1, vy + hh * ay1, wx + hh * dwx1, wy + hh * dwy1
        ax2, ay2, dwx2, dwy2 = accelerations(
            c, x + hh * vx, y + hh * vy, vx2, vy2, tx + hh * wx, ty + hh * wy, wx2, wy2,
            gx, gy, on, linear, imperfect)
        vx3, vy3, wx3, wy3 = vx + hh * ax2, vy + hh * ay2, wx + hh * dwx2, wy + hh * dwy2
        ax3, ay3, dwx3, dwy3 = accelerations(
            c, x + hh * vx2, y + hh * vy2, vx3, vy3, tx + hh * wx2, ty + hh * wy2, wx3, wy3,
            gx, gy, on, linear, imperfect)
        vx4, vy4, wx4, wy4 = vx + h * ax3, vy + h * ay3, wx + h * dwx3, wy + h * dwy3
        ax4, ay4, dwx4, dwy4 = accelerations(
            c, x + h * vx3, y + h * vy3, vx4, vy4, tx + h * wx3, ty + h * wy3, wx4, wy4,
            gx, gy, on, linear, imperfect)
        tx, wx = (tx + h6 * (wx + 2.0 * (wx2 + wx3) + wx4),
                  wx + h6 * (dwx1 + 2.0 * (dwx2 + dwx3) + dwx4))
        ty, wy = (ty + h6 * (wy + 2.0 * (wy2 + wy3) + wy4),
                  wy + h6 * (dwy1 + 2.0 * (dwy2 + dwy3) + dwy4))
        if contact:  # a fallen ball's row freezes
            x, y, vx, vy = (x + h6 * (vx + 2.0 * (vx2 + vx3) + vx4),
                            y + h6 * (vy + 2.0 * (vy2 + vy3) + vy4),
                            vx + h6 * (ax1 + 2.0 * (ax2 + ax3) + ax4),
                            vy + h6 * (ay1 + 2.0 * (ay2 + ay3) + ay4))
            contact = abs(x) <= c[_HALF_X] and abs(y) <= c[_HALF_Y]
    s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7] = x, y, vx, vy, tx, ty, wx, wy
    return contact


@njit(cache=True, error_model="numpy")
def rk4_rows(coefficients, state, target, contact, n_sub, h, linear, imperfect):
    """Integrate every row: ``coefficients`` (N, K), ``state`` (N, 8) and ``contact``
    (N,) in place, servo targets ``target`` (N, 2) held over ``n_sub`` substeps of ``h``."""
    for row in range(state.shape[0]):
        contact[row] = _rk4_row(coefficients[row], state[row], target[row, 0],
                                target[row, 1], contact[row], n_sub, h, linear, imperfect)


@njit(cache=True, error_model="numpy")
def derivatives_rows(coefficients, state, target, contact, linear, imperfect):
    """ds/dt of every row (N, 8): what ``rk4_rows`` integrates (a fallen ball's row 0)."""
    out = np.zeros(state.shape)
    for row in range(state.shape[0]):
        s = state[row]
        on = 1.0 if contact[row] else 0.0
        a = accelerations(coefficients[row], s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7],
                          target[row, 0], target[row, 1], on, linear, imperfect)
        if contact[row]:
            out[row, 0], out[row, 1], out[row, 2], out[row, 3] = s[2], s[3], a[0], a[1]
        out[row, 4], out[row, 5], out[row, 6], out[row, 7] = s[6], s[7], a[2], a[3]
    return out
