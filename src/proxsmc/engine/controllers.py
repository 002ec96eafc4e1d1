"""Discrete-time control laws, each written once.

A law reads the controller parameter vector ``c``, updates its state vector
``s`` in place, writes its internal signals into ``sig`` and returns the
command ``u`` before actuator limits.  :func:`controller_step` is the single
entry point used by every path (Python ``Controller.step``, the simulation
loop, the batch engine): it evaluates the nominal model, guards ``b_hat``,
optionally replaces the model's ``f_hat`` by an estimate (time-delay or RBF network), runs the
law and applies the output limits.

Parameter vector layout: a common header (``C_*``), the law's gains, the estimator block
(``X_*``).  State layout: ``ST_*`` (the RBF weights from ``ST_RBF``).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import bind, dispatch, jit, py
from .plants import mode_of, plant_fb, plant_switch

EPSMC, PSMC, SMC, SMC_BL, PID, STSMC = 0, 1, 2, 3, 4, 5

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
# stsmc (Levant 1993): slope H, gains k1, k2, 1 implicit / 0 explicit, anti-windup of w,
# low-pass cutoff of the implicit form's perturbation estimate [Hz] (0: none)
W_H, W_K1, W_K2, W_IMPL, W_AW, W_PCUT = range(N_HEADER, N_HEADER + 6)
N_LAW = 7
# estimator of f (+ d), common to the model-based laws (docs/model-free.md)
# X_EST: EST_*; X_BBAR: constant b_bar (NaN: the model's guarded b_hat); X_CUT: low-pass cutoff of
# the TDE estimate [Hz] (0: none); RBF: centres per axis X_NQ x X_NV over [X_QLO, X_QHI] x
# [-X_VMAX, X_VMAX], widths X_WIDTH x spacing, adaptation gain X_GW, projection radius X_WMAX,
# X_PRIOR 1: f_hat = f_model + W'phi, 0: f_hat = W'phi
(X_EST, X_BBAR, X_CUT, X_NQ, X_NV, X_QLO, X_QHI, X_VMAX, X_GW, X_WMAX, X_PRIOR,
 X_WIDTH) = range(N_HEADER + N_LAW, N_HEADER + N_LAW + 12)
EST_MODEL, EST_TDE, EST_RBF = 0, 1, 2
EST_ANY = -1  # controller_step's est: read X_EST from c (a specialized kernel passes its own)
N_CPARAM = N_HEADER + N_LAW + 12

# state vector: proxy position, proxy rate (stsmc implicit: the predicted next s), integral
# (stsmc implicit: the perturbation estimate p_hat), last valid output (NaN: none yet),
# super-twisting integral w, velocity and time of the last valid sample (NaN: none; with ST_ULAST
# the TDE's samples k-1), the held (filtered) estimate of f + d (NaN: none), the RBF weights.
# A refused measurement changes none of them.
ST_P, ST_PDOT, ST_A, ST_ULAST, ST_W, ST_VPREV, ST_TPREV, ST_FEST = range(8)
ST_RBF = 8
N_RBF_MAX = 49
N_STATE = ST_RBF + N_RBF_MAX

# logged signals, in this order
SIGNALS = ("p", "p_dot", "sigma_p", "sigma_q", "coupling", "u_cmd", "saturated",
           "b_clamped", "f_hat", "b_hat", "invalid", "w", "w_norm")
(SIG_P, SIG_PDOT, SIG_SIGMA_P, SIG_SIGMA_Q, SIG_COUPLING, SIG_UCMD, SIG_SAT, SIG_BCLAMP,
 SIG_FHAT, SIG_BHAT, SIG_INVALID, SIG_W, SIG_WNORM) = range(len(SIGNALS))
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
def ball_sgn_solve(x0, xstar, alpha, bound, x, force):
    """The vector form of :func:`implicit_sgn_solve` with one isotropic bound (the "ball"
    proxy of n joints): the unique ``x`` with ``alpha (x - x0) in bound * Sgn(xstar - x)``,
    ``Sgn(y) = y / ||y||`` for ``y != 0`` and the closed unit ball at 0, alpha > 0.

    It is the optimality condition of the strictly convex
    ``min_x alpha / 2 ||x - x0||^2 + bound ||xstar - x||``, so the solution is unique and, with
    ``d = xstar - x0``: ``x = xstar`` and ``force = alpha d`` when ``alpha ||d|| <= bound``;
    otherwise ``x = x0 + (bound / alpha) d / ||d||`` and ``force = bound d / ||d||`` (then
    ``xstar - x = d (1 - bound / (alpha ||d||))`` points along ``d``, so the inclusion
    holds).  A saturated coupling keeps the direction of ``d``, and ``||force|| <= bound``
    (to one rounding of the norm).  Writes ``x`` and ``force`` (arrays of the size of
    ``x0``); returns whether the bound was reached.  (Per joint, a box of bounds, is
    :func:`implicit_sgn_solve` on each.)"""
    n2 = 0.0
    for i in range(x0.shape[0]):
        di = xstar[i] - x0[i]
        n2 += di * di
    norm = math.sqrt(n2)
    lim = bound / alpha
    if norm <= lim:
        for i in range(x0.shape[0]):
            x[i] = xstar[i]
            force[i] = alpha * (xstar[i] - x0[i])
        if norm > 0.0 and alpha * norm > bound:  # rounding at the boundary: keep the bound
            for i in range(x0.shape[0]):
                force[i] *= bound / (alpha * norm)
        return False
    scale = lim / norm
    for i in range(x0.shape[0]):
        di = xstar[i] - x0[i]
        x[i] = x0[i] + scale * di
        force[i] = bound * (di / norm)
    return True


@jit(inline=True)
def epsmc_gap(q, v, qd, qd_d, qd_dd, c, s):
    """The implicit step of :func:`epsmc_law` as ``alpha (x - x0) in Gamma Sgn(xstar - x)``:
    returns ``(x0, xstar, alpha)``, ``x`` the proxy position ``p_k`` (``m_p = 0``) or its
    rate ``p'_k`` (``m_p > 0``).  Written once: the scalar law solves it with
    :func:`implicit_sgn_solve`, the n-joint "ball" proxy couples the joints' gaps
    (:mod:`proxsmc.engine.joints`)."""
    T = c[C_T]
    kp = c[E_KP]
    kd = c[E_KD]
    h = c[E_H]
    mp = c[E_MP]
    P = s[ST_P]
    if mp == 0.0:
        # K_P (p-q) + K_D ((p-P)/T - v) in Gamma Sgn(qd' - (p-P)/T + H (qd - p)), eq. (7), m_p = 0
        alpha = kp + kd / T
        p0 = (kp * q + kd * P / T + kd * v) / alpha
        pstar = (qd_d + P / T + h * qd) / (1.0 / T + h)
        return p0, pstar, alpha
    # eq. (7) with m_p > 0: backward Euler on p' and p, unknown w = p'_k
    W = s[ST_PDOT]
    a = mp / T + mp * h + kp * T + kd
    w0 = (mp * W / T - kp * (P - q) + kd * v + mp * qd_dd + mp * h * qd_d) / a
    wstar = (qd_d + h * (qd - P)) / (1.0 + h * T)
    return w0, wstar, a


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
    x0, xstar, alpha = epsmc_gap(q, v, qd, qd_d, qd_dd, c, s)
    if mp == 0.0:
        p, coupling = implicit_sgn_solve(x0, xstar, alpha, gam)
        pdot = (p - P) / T
    else:
        pdot, _ = implicit_sgn_solve(x0, xstar, alpha, gam)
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
def psmc_gap(q, v, qd, qd_d, qd_dd, c, s):
    """The implicit step of :func:`psmc_law` as ``alpha (p - p0) in F Sgn(pstar - p)``:
    ``(p0, pstar, alpha)`` (see :func:`epsmc_gap`)."""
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
    return p0, pstar, alpha


@jit(inline=True)
def psmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """Kikuuwe's PSMC: PID coupling, massless proxy, backward Euler, closed form."""
    T = c[C_T]
    h = c[K_H]
    P = s[ST_P]
    a_prev = s[ST_A]
    p0, pstar, alpha = psmc_gap(q, v, qd, qd_d, qd_dd, c, s)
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
def sta_implicit_solve(xi, a, c):
    """Unique ``y`` of ``y + a |y|^(1/2) sgn(y) + c Sgn(y) ∋ xi`` (a, c >= 0) and the selection
    ``g`` of ``Sgn(y)`` that solves it: the implicit super-twisting step in closed form.

    The left side is strictly increasing in ``y`` with a jump of ``2 c`` at 0: ``y = 0`` with
    ``g = xi / c`` when ``|xi| <= c``; otherwise ``y = sgn(xi) r^2`` with ``r > 0`` the root of
    ``r^2 + a r - (|xi| - c) = 0``, written without cancellation.
    """
    m = abs(xi)
    if m <= c:
        return 0.0, (xi / c if c > 0.0 else 0.0)
    g = 1.0 if xi > 0.0 else -1.0
    d = m - c
    r = 2.0 * d / (a + math.sqrt(a * a + 4.0 * d))
    return g * r * r, g


@jit(inline=True)
def stsmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """Super-twisting SMC on s = sigma_q of eq. (3):
    ``u = (qd'' - f_hat + H (qd' - q') + k1 |s|^(1/2) sgn(s) + w) / b_hat``, ``w' = k2 sgn(s)``.

    With ``v_k`` the switching term held over the period and ``p`` the perturbation the model
    leaves, the sampled loop is ``s_{k+1} = s_k + T (p - v_k)``.

    Explicit: ``v_k = k1 |s_k|^(1/2) sgn(s_k) + w_k``, then ``w_{k+1} = w_k + T k2 sgn(s_k)``.

    Implicit (Brogliato, Polyakov & Efimov 2020): both set-valued terms at the new sample
    ``y = s_{k+1}``, with the super-twisting state ``x2 = p - w`` at sample k:
    ``y + T k1 |y|^(1/2) sgn(y) + T^2 k2 Sgn(y) ∋ s_k + T (p_hat_k - w_k)``, solved in closed
    form (:func:`sta_implicit_solve`); ``w_{k+1} = w_k + T k2 g``, ``v_k = k1 |y|^(1/2) sgn(y)
    + w_{k+1}``.  ``p`` is not measured: ``p_hat_k = p_hat_{k-1} + lam (s_k - pi_{k-1}) / T``
    is the perturbation the last period showed, ``pi_{k-1} = s_{k-1} + T (p_hat_{k-1} -
    v_out)`` the s_k predicted with the switching term actually output (after the limits),
    ``lam = 1`` (W_PCUT = 0) or ``1 - exp(-2 pi W_PCUT T)`` (a first-order low-pass); updated
    only when the last valid sample is the previous one (as the TDE), held otherwise.  State:
    p_hat in ST_A, pi in ST_PDOT.  Under a constant p (lam = 1) p_hat = p from the second
    sample on and the step is the paper's exactly: fixed point ``s = 0``, ``w = p``.
    Anti-windup: when the command is beyond an input limit and the new w pushes further into
    it, w is held.
    """
    T = c[C_T]
    h = c[W_H]
    k1 = c[W_K1]
    k2 = c[W_K2]
    implicit = c[W_IMPL] != 0.0
    sq = qd_d - v + h * (qd - q)
    w = s[ST_W]
    ph = s[ST_A]
    if implicit:
        if abs(t - s[ST_TPREV] - T) <= 0.5 * T:
            inno = (sq - s[ST_PDOT]) / T  # p - p_hat over the last period
            if c[W_PCUT] > 0.0:
                ph = ph - math.expm1(-2.0 * math.pi * c[W_PCUT] * T) * inno
            else:
                ph = ph + inno
        y, g = sta_implicit_solve(sq + T * (ph - w), T * k1, T * T * k2)
        w_new = w + T * k2 * g
        root = k1 * math.sqrt(abs(y))
        sw = (root if y > 0.0 else (-root if y < 0.0 else 0.0)) + w_new
    else:
        root = k1 * math.sqrt(abs(sq))
        sgn = 1.0 if sq > 0.0 else (-1.0 if sq < 0.0 else 0.0)
        sw = root * sgn + w
        w_new = w + T * k2 * sgn
    nominal = qd_dd - fh + h * (qd_d - v)
    u = (nominal + sw) / bh
    if c[W_AW] != 0.0:
        push = (w_new - w) * (1.0 if bh > 0.0 else -1.0)  # > 0: the new w raises u
        if (u > c[C_UMAX] and push > 0.0) or (u < c[C_UMIN] and push < 0.0):
            if implicit:
                sw = sw - (w_new - w)
            w_new = w
            u = (nominal + sw) / bh
    if implicit:
        # the s_{k+1} this command predicts, with the limits controller_step applies
        sw_out = sw
        if u > c[C_UMAX]:
            sw_out = bh * c[C_UMAX] - nominal
        elif u < c[C_UMIN]:
            sw_out = bh * c[C_UMIN] - nominal
        s[ST_A] = ph
        s[ST_PDOT] = sq + T * (ph - sw_out)
    s[ST_W] = w_new
    sig[SIG_SIGMA_Q] = sq
    sig[SIG_W] = w_new
    return u


# filled from the registered laws by install_laws (the sliding of each law's ``sliding``)
adapt_sliding = dispatch(globals(), "adapt_sliding", "ctype, q, v, qd, qd_d, c", {},
                         "qd_d - v + c[S_H] * (qd - q)",
                         "The sliding variable the RBF weights adapt on: eq. (3) with the "
                         "law's H (its descriptor's ``sliding``: the index of H in ``c`` and "
                         "whether H is a time constant, as PSMC's).", inline="always")


@jit(inline=True)
def tde_estimate(t, v, fh, bb, c, s):
    """Time-delay estimate of f + d: ``a_hat_{k-1} - b_bar u_{k-1}``, a_hat the backward
    difference of the measured velocity, through a first-order low-pass (cutoff X_CUT Hz,
    0: none).  Without the samples k-1 (the first sample, or the last valid sample is not the
    previous one: after a refused sample): the held estimate ST_FEST, or the model's f before
    any.  (controller_step stores the result in ST_FEST.)"""
    T = c[C_T]
    held = s[ST_FEST]
    raw = (v - s[ST_VPREV]) / T - bb * s[ST_ULAST]
    if not abs(t - s[ST_TPREV] - T) <= 0.5 * T:
        raw = math.nan
    if not math.isfinite(raw):
        f = held if math.isfinite(held) else fh
    elif c[X_CUT] > 0.0 and math.isfinite(held):
        f = held - math.expm1(-2.0 * math.pi * c[X_CUT] * T) * (raw - held)
    else:
        f = raw
    return f


@jit(inline=True)
def rbf_basis(i, j, q, v, c):
    """Gaussian basis function (i, j) of the grid over [X_QLO, X_QHI] x [-X_VMAX, X_VMAX]."""
    nq = int(c[X_NQ])
    nv = int(c[X_NV])
    span_q = c[X_QHI] - c[X_QLO]
    span_v = 2.0 * c[X_VMAX]
    if nq > 1:
        wq = c[X_WIDTH] * span_q / (nq - 1)
        cq = c[X_QLO] + i * span_q / (nq - 1)
    else:
        wq = c[X_WIDTH] * span_q
        cq = c[X_QLO] + 0.5 * span_q
    if nv > 1:
        wv = c[X_WIDTH] * span_v / (nv - 1)
        cv = -c[X_VMAX] + j * span_v / (nv - 1)
    else:
        wv = c[X_WIDTH] * span_v
        cv = 0.0
    dq = (q - cq) / wq
    dv = (v - cv) / wv
    return math.exp(-0.5 * (dq * dq + dv * dv))


@jit(inline=True)
def rbf_estimate(ctype, q, v, qd, qd_d, fh, c, s, sig):
    """Online RBF network ``f_hat = [f_model +] W' phi(q, q')``; the weights first take the
    explicit Euler step of ``W' = -Gamma_w phi sigma`` (sigma: :func:`adapt_sliding`), then the
    projection onto ``||W|| <= X_WMAX`` (docs/model-free.md derives the law)."""
    T = c[C_T]
    nq = int(c[X_NQ])
    nv = int(c[X_NV])
    inc = -T * c[X_GW] * adapt_sliding(ctype, q, v, qd, qd_d, c)
    if not math.isfinite(inc):
        inc = 0.0
    dot = 0.0
    n2 = 0.0
    for i in range(nq):
        for j in range(nv):
            k = ST_RBF + i * nv + j
            phi = rbf_basis(i, j, q, v, c)
            wk = s[k] + inc * phi
            s[k] = wk
            dot += wk * phi
            n2 += wk * wk
    norm = math.sqrt(n2)
    if norm > c[X_WMAX]:
        scale = c[X_WMAX] / norm
        for k in range(ST_RBF, ST_RBF + nq * nv):
            s[k] = s[k] * scale
        dot = dot * scale
        norm = c[X_WMAX]
    sig[SIG_WNORM] = norm
    return (fh + dot) if c[X_PRIOR] != 0.0 else dot


@jit(inline=True)
def _b_bar(c, bh):
    """b_bar: X_BBAR, or the model's guarded b_hat where it is NaN."""
    bb = c[X_BBAR]
    return bh if math.isnan(bb) else bb


EST_ARGS = "ctype, t, q, v, qd, qd_d, fh, bh, c, s, sig"  # the signature of every estimator


@jit(inline=True)
def tde_law(ctype, t, q, v, qd, qd_d, fh, bh, c, s, sig):
    """The time-delay estimator in the estimators' signature: (f_hat + d_hat, b_bar)."""
    return tde_estimate(t, v, fh, _b_bar(c, bh), c, s), _b_bar(c, bh)


@jit(inline=True)
def rbf_law(ctype, t, q, v, qd, qd_d, fh, bh, c, s, sig):
    """The RBF network in the estimators' signature: (f_hat + d_hat, b_bar)."""
    return rbf_estimate(ctype, q, v, qd, qd_d, fh, c, s, sig), _b_bar(c, bh)


# filled from the estimators' descriptors by install_estimators (proxsmc.controllers)
_estimator = dispatch(globals(), "_estimator", "est, " + EST_ARGS, {},
                      "(math.nan, _b_bar(c, bh))", "(f_hat + d_hat, b_hat) of estimator ``est``.")


def install_estimators(estimators) -> None:
    """Build :func:`_estimator` from the estimators' descriptors: ``(code, law)`` each (law
    None: the nominal model's f_hat, which controller_step evaluates itself)."""
    ns = globals()
    _estimator.set_cases({code: f"{bind(ns, fn, 'est', code)}({EST_ARGS})"
                          for code, fn in estimators if fn is not None})


estimate = dispatch(globals(), "estimate", "est, ctype, t, q, v, qd, qd_d, fh, bh, c, s, sig", {
    EST_ANY: "_estimator(c[X_EST], ctype, t, q, v, qd, qd_d, fh, bh, c, s, sig)",
}, "_estimator(est, ctype, t, q, v, qd, qd_d, fh, bh, c, s, sig)",
    "(f_hat + d_hat, b_hat) of estimator ``est`` (EST_ANY: the one ``c[X_EST]`` names; not "
    "EST_MODEL): b_hat = b_bar (constant, or the model's guarded b_hat when X_BBAR is NaN).")


@jit(inline=True)
def guard_b(bh, bsign, bmin):
    """Clamp ``b_hat`` to sign ``bsign`` and magnitude >= ``bmin``; returns (b, clamped)."""
    if bsign * bh >= bmin:
        return bh, False
    return bsign * bmin, True


@jit
def controller_reset(ctype, q0, v0, c, s):
    """Initial state: proxy at p_{-1} = q_0 measured (or C_P0), p'_{-1} = q'_0, integral 0,
    super-twisting w = 0, RBF weights 0, no TDE samples (k-1) and no estimate yet."""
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
    s[ST_VPREV] = math.nan
    s[ST_TPREV] = math.nan
    s[ST_FEST] = math.nan


LAW_ARGS = "t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig"  # the signature of every law
# filled from the registered laws by install_laws
controller_law = dispatch(globals(), "controller_law", "ctype, " + LAW_ARGS, {}, "math.nan",
                          "Registry dispatch of the control laws (no limits, no model "
                          "evaluation).", inline="always")


@jit(inline=True)
def smc_plain_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """SMC with sgn (:func:`smc_law` without the boundary layer)."""
    return smc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig, False)


@jit(inline=True)
def smc_bl_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """SMC with the boundary layer (:func:`smc_law`)."""
    return smc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig, True)


@jit(inline=True)
def pid_std_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """:func:`pid_law` in the laws' signature (it takes no model)."""
    return pid_law(t, q, v, qd, qd_d, qd_dd, c, s, sig)


def install_laws(laws) -> None:
    """Build :func:`controller_law` and :func:`adapt_sliding` from the registered laws
    (``(code, law function, sliding)`` each, ``sliding`` None or (index of H in ``c``,
    H is a time constant)): a case calls the law's function by the name
    :func:`proxsmc._jit.bind` gives it, see :func:`proxsmc._jit.dispatch`.  Called by
    :mod:`proxsmc.controllers` for the built-in laws, and again when a law registers."""
    ns = globals()
    law_cases, slide_cases = {}, {}
    for code, fn, sliding in laws:
        law_cases[code] = f"{bind(ns, fn, 'law', code)}({LAW_ARGS})"
        if sliding is not None:
            i, time_constant = sliding
            slide_cases[code] = (f"qd_d - v + (qd - q) / c[{i}]" if time_constant
                                 else f"qd_d - v + c[{i}] * (qd - q)")
    controller_law.set_cases(law_cases)
    adapt_sliding.set_cases(slide_cases)


@jit(inline=True)
def measurement_valid(t, q, v, qd, qd_d, qd_dd, c):
    """Finite measurement and reference, position inside the declared range."""
    return (math.isfinite(q) and math.isfinite(v) and math.isfinite(qd) and math.isfinite(qd_d)
            and math.isfinite(qd_dd) and c[C_QLO] <= q <= c[C_QHI])


@jit
def controller_step(ctype, t, q, v, qd, qd_d, qd_dd, mtype, mp, c, s, sig, est=EST_ANY):
    """One sample of a controller: measurement guard, nominal model at the measured state,
    b guard, law, output limits. The output is always finite and inside [u_min, u_max].

    A refused measurement (non-finite, or q outside [C_QLO, C_QHI]) never reaches the law:
    the state is left untouched and the output is the last valid one (C_ONINV = hold) or
    C_USAFE (safe); ``sig[SIG_INVALID]`` = 1 flags it.  A law that returns a non-finite value is
    treated the same way, its state restored (all but the RBF weights: finite and inside
    their projection ball by construction).

    With an estimator (``c[X_EST]`` not EST_MODEL) the law receives the estimate of f + d and
    b_bar in place of the model's f_hat, b_hat (:func:`estimate`).  ``est``: EST_ANY (read
    ``c[X_EST]``), or the estimator ``c[X_EST]`` holds, passed as a constant by a specialized
    kernel so that the others are not compiled in (:func:`proxsmc._jit.dispatch`).
    """
    for i in range(N_SIG):
        sig[i] = math.nan
    sig[SIG_INVALID] = 0.0
    u = math.nan
    valid = measurement_valid(t, q, v, qd, qd_d, qd_dd, c)
    if valid:
        s0 = s[0]
        s1 = s[1]
        s2 = s[2]
        s4 = s[ST_W]
        s7 = s[ST_FEST]
        if math.isnan(s[ST_P]):
            s[ST_P] = q  # proxy starts at the first valid measurement
        mode = mode_of(plant_switch(mtype, q, v, mp))
        fh, bh_raw = plant_fb(mtype, q, v, t, mode, mp)
        bh, clamped = guard_b(bh_raw, c[C_BSIGN], c[C_BMIN])
        if est == EST_ANY:
            if c[X_EST] != EST_MODEL:
                fh, bh = estimate(est, ctype, t, q, v, qd, qd_d, fh, bh, c, s, sig)
        elif est != EST_MODEL:
            fh, bh = estimate(est, ctype, t, q, v, qd, qd_d, fh, bh, c, s, sig)
        s[ST_FEST] = fh  # the estimate of f + d at the last valid sample (TDE: the held one)
        u = controller_law(ctype, t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig)
        sig[SIG_UCMD] = u
        sig[SIG_FHAT] = fh
        sig[SIG_BHAT] = bh
        sig[SIG_BCLAMP] = 1.0 if clamped else 0.0
        if not (math.isfinite(u) and math.isfinite(s[0]) and math.isfinite(s[1])
                and math.isfinite(s[2]) and math.isfinite(s[ST_W])):
            # (s0 may be NaN: the proxy not started yet)
            s[0] = s0
            s[1] = s1
            s[2] = s2
            s[ST_W] = s4
            s[ST_FEST] = s7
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
        s[ST_VPREV] = v
        s[ST_TPREV] = t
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
