"""What every discrete-time control law shares: the controller step, the layouts, the tables.

A law (a module of :mod:`proxsmc.controllers`, beside its descriptor) reads the controller
parameter vector ``c``, updates its state vector ``s`` in place, writes its internal signals
into ``sig`` and returns the command ``u`` before actuator limits.  :func:`controller_step`
is the single entry point used by every path (Python ``Controller.step``, the simulation
loop, the batch engine): it evaluates the nominal model, guards ``b_hat``, optionally
replaces the model's ``f_hat`` by an estimate (:mod:`proxsmc.estimators`: time-delay or RBF
network), runs the law through the ``controller_law`` table and applies the output limits.
The proxy's set-valued step in closed form (:func:`implicit_sgn_solve`, the ball's
:func:`ball_sgn_solve`) is here, shared by the proxy laws.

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


# filled from the registered laws by install_laws (the sliding of each law's ``sliding``)
adapt_sliding = dispatch(globals(), "adapt_sliding", "ctype, q, v, qd, qd_d, c", {},
                         "qd_d - v + c[N_HEADER] * (qd - q)",
                         "The sliding variable the RBF weights adapt on: eq. (3) with the "
                         "law's H (its descriptor's ``sliding``: the index of H in ``c`` and "
                         "whether H is a time constant, as PSMC's; a law without one: its "
                         "first gain).", inline="always")


@jit(inline=True)
def _b_bar(c, bh):
    """b_bar: X_BBAR, or the model's guarded b_hat where it is NaN."""
    bb = c[X_BBAR]
    return bh if math.isnan(bb) else bb


EST_ARGS = "ctype, t, q, v, qd, qd_d, fh, bh, c, s, sig"  # the signature of every estimator


# filled from the estimators' descriptors by install_estimators (proxsmc.estimators)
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
