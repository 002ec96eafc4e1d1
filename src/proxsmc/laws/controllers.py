"""Discrete-time control laws, each written once.

A law reads the controller parameter vector ``c``, updates its state vector
``s`` in place, writes its internal signals into ``sig`` and returns the
command ``u`` before actuator limits.  :func:`controller_step` is the single
entry point used by every path (Python ``Controller.step``, the simulation
loop, the batch engine): it evaluates the nominal model, guards ``b_hat``,
runs the law and applies the output limits.

Parameter vector layout: a common header (``C_*``) then the law's gains.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit, py
from .plants import mode_of, plant_fb, plant_switch

EPSMC, PSMC, SMC, SMC_BL, PID = 0, 1, 2, 3, 4

# common header
# C_P0: initial proxy position p_{-1} (NaN: the measured q_0)
# C_QLO, C_QHI: valid measurement range; C_ONINV: 0 hold last output, 1 output C_USAFE
C_T, C_UMIN, C_UMAX, C_BSIGN, C_BMIN, C_P0, C_QLO, C_QHI, C_ONINV, C_USAFE = range(10)
N_HEADER = 10
ON_INVALID_HOLD, ON_INVALID_SAFE = 0, 1
# epsmc
E_KP, E_KD, E_H, E_GAMMA, E_MP = range(N_HEADER, N_HEADER + 5)
# psmc (Kikuuwe et al. 2010)
K_KP, K_KI, K_KD, K_H, K_F, K_OUT, K_U0 = range(N_HEADER, N_HEADER + 7)
# smc / smc-bl
S_H, S_GAMMA, S_PHI = range(N_HEADER, N_HEADER + 3)
# pid
P_KP, P_KI, P_KD, P_U0, P_AW = range(N_HEADER, N_HEADER + 5)
N_CPARAM = N_HEADER + 7

# state vector: proxy position, proxy rate, integral, last valid output (NaN: none yet)
ST_P, ST_PDOT, ST_A, ST_ULAST = range(4)
N_STATE = 4

# logged signals, in this order
SIGNALS = ("p", "p_dot", "sigma_p", "sigma_q", "coupling", "u_cmd", "saturated",
           "b_clamped", "f_hat", "b_hat", "invalid")
(SIG_P, SIG_PDOT, SIG_SIGMA_P, SIG_SIGMA_Q, SIG_COUPLING, SIG_UCMD, SIG_SAT, SIG_BCLAMP,
 SIG_FHAT, SIG_BHAT, SIG_INVALID) = range(len(SIGNALS))
N_SIG = len(SIGNALS)


@jit(inline=True)
def implicit_sgn_solve(x0, xstar, alpha, bound):
    """Unique solution of ``alpha (x - x0) in bound * Sgn(xstar - x)``, alpha > 0.

    This is the set-valued equation of a backward-Euler proxy: the coupling
    ``alpha (x - x0)`` grows with ``x`` while the sliding variable, a positive
    multiple of ``xstar - x``, falls.  Returns ``(x, force)`` with
    ``|force| <= bound`` exactly: ``x = xstar`` when that needs no more than
    ``bound``, otherwise the coupling saturates (REFERENCE section 3).
    """
    d = xstar - x0
    lim = bound / alpha
    if d > lim:
        return x0 + lim, bound
    if d < -lim:
        return x0 - lim, -bound
    force = alpha * d
    return xstar, min(max(force, -bound), bound)


@jit(inline=True)
def epsmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """Extended model-based PSMC, eq. (2)-(7), backward Euler, exact closed form."""
    T = c[C_T]
    kp = c[E_KP]
    kd = c[E_KD]
    h = c[E_H]
    gam = c[E_GAMMA]
    mp = c[E_MP]
    P = s[ST_P]
    if mp == 0.0:
        # K_P (p-q) + K_D ((p-P)/T - v) in Gamma Sgn(qd' - (p-P)/T + H (qd - p)), eq. (7), m_p = 0
        alpha = kp + kd / T
        p0 = (kp * q + kd * P / T + kd * v) / alpha
        pstar = (qd_d + P / T + h * qd) / (1.0 / T + h)
        p, coupling = implicit_sgn_solve(p0, pstar, alpha, gam)
        pdot = (p - P) / T
    else:
        # eq. (7) with m_p > 0: backward Euler on p' and p, unknown w = p'_k
        W = s[ST_PDOT]
        a = mp / T + mp * h + kp * T + kd
        w0 = (mp * W / T - kp * (P - q) + kd * v + mp * qd_dd + mp * h * qd_d) / a
        wstar = (qd_d + h * (qd - P)) / (1.0 + h * T)
        pdot, _ = implicit_sgn_solve(w0, wstar, a, gam)
        p = P + T * pdot
        coupling = kp * (p - q) + kd * (pdot - v)
    s[ST_P] = p
    s[ST_PDOT] = pdot
    sig[SIG_P] = p
    sig[SIG_PDOT] = pdot
    sig[SIG_SIGMA_P] = qd_d - pdot + h * (qd - p)  # eq. (2)
    sig[SIG_SIGMA_Q] = qd_d - v + h * (qd - q)  # eq. (3)
    sig[SIG_COUPLING] = coupling
    return (coupling - fh - h * v + h * qd_d + qd_dd) / bh  # eq. (6)


@jit(inline=True)
def psmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """Kikuuwe's PSMC: PID coupling, massless proxy, backward Euler, closed form."""
    T = c[C_T]
    kp = c[K_KP]
    ki = c[K_KI]
    kd = c[K_KD]
    h = c[K_H]
    P = s[ST_P]
    a_prev = s[ST_A]
    # tau = K_P (p-q) + K_I (a_prev + T (p-q)) + K_D ((p-P)/T - v)
    #     in F Sgn((qd-p) + H (qd' - (p-P)/T))
    alpha = kp + ki * T + kd / T
    p0 = (kp * q + ki * T * q - ki * a_prev + kd * P / T + kd * v) / alpha
    pstar = (qd + h * qd_d + h * P / T) / (1.0 + h / T)
    p, tau = implicit_sgn_solve(p0, pstar, alpha, c[K_F])
    pdot = (p - P) / T
    s[ST_P] = p
    s[ST_PDOT] = pdot
    s[ST_A] = a_prev + T * (p - q)
    sig[SIG_P] = p
    sig[SIG_PDOT] = pdot
    sig[SIG_SIGMA_P] = (qd - p) + h * (qd_d - pdot)
    sig[SIG_SIGMA_Q] = (qd - q) + h * (qd_d - v)
    sig[SIG_COUPLING] = tau
    if c[K_OUT] == 0.0:
        return (tau + qd_dd - fh) / bh  # acceleration command through the nominal model
    return c[K_U0] + tau  # force-input plant


@jit(inline=True)
def smc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig, boundary):
    """Model-based SMC; ``boundary`` uses sat(sigma_q / phi) instead of sgn(sigma_q)."""
    h = c[S_H]
    sq = qd_d - v + h * (qd - q)
    if boundary:
        sw = min(max(sq / c[S_PHI], -1.0), 1.0)
    else:
        sw = 1.0 if sq > 0.0 else (-1.0 if sq < 0.0 else 0.0)
    sig[SIG_SIGMA_Q] = sq
    return (qd_dd - fh + h * (qd_d - v) + c[S_GAMMA] * sw) / bh


@jit(inline=True)
def pid_law(t, q, v, qd, qd_d, qd_dd, c, s, sig):
    """Discrete PID ``u = u0 + sign(b) (KP e + KI a + KD (qd' - q'))``, D on the measured
    velocity, conditional-integration anti-windup (C P_AW != 0). sign(b) is the model's
    expected input direction (negative for the maglev), so the gains stay positive."""
    T = c[C_T]
    sgn = c[C_BSIGN]
    e = qd - q
    de = qd_d - v
    a_new = s[ST_A] + T * e
    u = c[P_U0] + sgn * (c[P_KP] * e + c[P_KI] * a_new + c[P_KD] * de)
    push = sgn * e  # > 0: integrating raises u
    if c[P_AW] != 0.0 and ((u > c[C_UMAX] and push > 0.0) or (u < c[C_UMIN] and push < 0.0)):
        # integrating would wind further into the limit: hold the integral
        u = c[P_U0] + sgn * (c[P_KP] * e + c[P_KI] * s[ST_A] + c[P_KD] * de)
    else:
        s[ST_A] = a_new
    return u


@jit(inline=True)
def guard_b(bh, bsign, bmin):
    """Clamp ``b_hat`` to sign ``bsign`` and magnitude >= ``bmin``; returns (b, clamped)."""
    if bsign * bh >= bmin:
        return bh, False
    return bsign * bmin, True


@jit
def controller_reset(ctype, q0, v0, c, s):
    """Initial state: proxy at p_{-1} = q_0 measured (or C_P0), p'_{-1} = q'_0, integral 0."""
    for i in range(N_STATE):
        s[i] = 0.0
    p0 = c[C_P0]
    if not math.isnan(p0):
        s[ST_P] = p0
    elif math.isfinite(q0) and c[C_QLO] <= q0 <= c[C_QHI]:
        s[ST_P] = q0
    else:
        s[ST_P] = math.nan  # no valid first measurement: taken from the first valid one
    s[ST_PDOT] = v0 if math.isfinite(v0) else 0.0
    s[ST_A] = 0.0
    s[ST_ULAST] = math.nan


@jit(inline=True)
def controller_law(ctype, t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """Registry dispatch of the control laws (no limits, no model evaluation)."""
    if ctype == EPSMC:
        return epsmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig)
    if ctype == PSMC:
        return psmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig)
    if ctype == SMC:
        return smc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig, False)
    if ctype == SMC_BL:
        return smc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig, True)
    if ctype == PID:
        return pid_law(t, q, v, qd, qd_d, qd_dd, c, s, sig)
    return math.nan


@jit(inline=True)
def measurement_valid(t, q, v, qd, qd_d, qd_dd, c):
    """Finite measurement and reference, position inside the declared range."""
    return (math.isfinite(q) and math.isfinite(v) and math.isfinite(qd) and math.isfinite(qd_d)
            and math.isfinite(qd_dd) and c[C_QLO] <= q <= c[C_QHI])


@jit
def controller_step(ctype, t, q, v, qd, qd_d, qd_dd, mtype, mp, c, s, sig):
    """One sample of a controller: measurement guard, nominal model at the measured state,
    b guard, law, output limits. The output is always finite and inside [u_min, u_max].

    A refused measurement (non-finite, or q outside [C_QLO, C_QHI]) never reaches the law:
    the state is left untouched and the output is the last valid one (C_ONINV = hold) or
    C_USAFE (safe); ``sig[SIG_INVALID]`` = 1 flags it.  A law that returns a non-finite
    value is treated the same way, its state restored.
    """
    for i in range(N_SIG):
        sig[i] = math.nan
    sig[SIG_INVALID] = 0.0
    u = math.nan
    if measurement_valid(t, q, v, qd, qd_d, qd_dd, c):
        s0 = s[0]
        s1 = s[1]
        s2 = s[2]
        if math.isnan(s[ST_P]):
            s[ST_P] = q  # proxy starts at the first valid measurement
        mode = mode_of(plant_switch(mtype, q, v, mp))
        fh, bh_raw = plant_fb(mtype, q, v, t, mode, mp)
        bh, clamped = guard_b(bh_raw, c[C_BSIGN], c[C_BMIN])
        u = controller_law(ctype, t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig)
        sig[SIG_UCMD] = u
        sig[SIG_FHAT] = fh
        sig[SIG_BHAT] = bh
        sig[SIG_BCLAMP] = 1.0 if clamped else 0.0
        if not (math.isfinite(u) and math.isfinite(s[0]) and math.isfinite(s[1])
                and math.isfinite(s[2])):  # (s0 may be NaN: the proxy not started yet)
            s[0] = s0
            s[1] = s1
            s[2] = s2
            u = math.nan
    if math.isnan(u):
        sig[SIG_INVALID] = 1.0
        if c[C_ONINV] == ON_INVALID_HOLD and not math.isnan(s[ST_ULAST]):
            u = s[ST_ULAST]
        else:
            u = c[C_USAFE]
    sat = 0.0
    if u >= c[C_UMAX]:
        sat = 1.0 if u > c[C_UMAX] else 0.0
        u = c[C_UMAX]
    elif u <= c[C_UMIN]:
        sat = 1.0 if u < c[C_UMIN] else 0.0
        u = c[C_UMIN]
    sig[SIG_SAT] = sat
    if sig[SIG_INVALID] == 0.0:
        s[ST_ULAST] = u
    return u


# the same two functions inlined into their caller at numba's level (the lockstep kernel:
# its loop over lanes then pays no call and keeps the law's state in registers; about a
# third faster per sample, at some compile time)
controller_step_inline = jit(py(controller_step), inline=True)
controller_reset_inline = jit(py(controller_reset), inline=True)


def new_state():
    return np.zeros(N_STATE)


def new_signals():
    return np.full(N_SIG, np.nan)
