"""Independent oracles shared by the tests (not part of the package)."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp


def radau_replay(plant, result, disturbance=None, rtol=1e-10, atol=1e-12):
    """Integrate the plant with scipy's Radau interval by interval on the logged held inputs.

    The vector field is the plant's own ``fb`` with the mode chosen from the state
    at each evaluation (the true switching field), plus ``disturbance(t)``.
    """
    t = result["t"]
    u = result["u"]
    x = np.array([result["q"][0], result["qdot"][0]])
    out = np.empty((len(t), 2))
    out[0] = x
    d = disturbance or (lambda s: 0.0)
    for k in range(len(t) - 1):
        uk = u[k]

        def rhs(s, y, uk=uk):
            f, b = plant.fb(y[0], y[1], s)
            return [y[1], f + b * uk + d(s)]

        sol = solve_ivp(rhs, (t[k], t[k + 1]), x, method="Radau", rtol=rtol, atol=atol)
        x = sol.y[:, -1]
        out[k + 1] = x
    return out


def radau_intervals(plant, result, disturbance=None, rtol=1e-10, atol=1e-12, intervals=None):
    """Like :func:`radau_replay`, but each interval restarts from the logged state at t_k.

    For open-loop unstable plants (the maglev) a continuous replay diverges from the
    simulation by chaos amplification of rounding; one interval at a time compares the
    integrator's local result on the same held input instead.  ``intervals``: the indices k
    of the intervals [t_k, t_k+1] to replay (default all); rows not replayed are NaN.
    """
    t = result["t"]
    u = result["u"]
    q, v = result["q"], result["qdot"]
    out = np.full((len(t), 2), np.nan)
    out[0] = q[0], v[0]
    d = disturbance or (lambda s: 0.0)
    for k in (range(len(t) - 1) if intervals is None else intervals):
        uk = u[k]

        def rhs(s, y, uk=uk):
            f, b = plant.fb(y[0], y[1], s)
            return [y[1], f + b * uk + d(s)]

        sol = solve_ivp(rhs, (t[k], t[k + 1]), [q[k], v[k]], method="Radau", rtol=rtol,
                        atol=atol)
        out[k + 1] = sol.y[:, -1]
    return out


# ---------------------------------------------------------------------------------------
# Brute-force solution of the implicit (backward-Euler) proxy equations.
#
# Each discrete proxy law asks for the unknown x (proxy position or rate) such that
#     force(x) in bound * Sgn(sigma(x)),
# with force increasing and sigma decreasing in x.  Then g(x) = force(x) - bound*sgn(sigma(x))
# is nondecreasing; it is solved here by expanding a bracket and bisecting down to adjacent
# floating-point numbers, vectorized over many cases.  No closed form is used.

def _sgn(x):
    return np.sign(x)


def solve_inclusion(force, sigma, bound, guess, max_iter=4000):
    """Vectorized root of ``force(x) - bound * sgn(sigma(x))``.

    Returns ``(x, f, on_surface)``: the solution, the force there (``bound * sgn`` when
    the bound is active, else ``force(x)``) and whether sigma vanishes at the solution.
    """
    bound = np.asarray(bound, dtype=float)
    guess = np.asarray(guess, dtype=float)

    def g(x):
        return force(x) - bound * _sgn(sigma(x))

    w = 1e-6 * (1.0 + np.abs(guess))
    lo = guess - w
    for _ in range(2000):
        bad = g(lo) >= 0
        if not bad.any():
            break
        lo = np.where(bad, lo - w, lo)
        w = np.where(bad, 2 * w, w)
    else:
        raise RuntimeError("no lower bracket")
    w = 1e-6 * (1.0 + np.abs(guess))
    hi = guess + w
    for _ in range(2000):
        bad = g(hi) <= 0
        if not bad.any():
            break
        hi = np.where(bad, hi + w, hi)
        w = np.where(bad, 2 * w, w)
    else:
        raise RuntimeError("no upper bracket")
    for _ in range(max_iter):
        mid = lo + 0.5 * (hi - lo)
        active = (mid > lo) & (mid < hi)
        if not active.any():
            break
        gm = g(mid)
        lo = np.where(active & (gm < 0), mid, lo)
        hi = np.where(active & (gm > 0), mid, hi)
        exact = active & (gm == 0)
        lo = np.where(exact, mid, lo)
        hi = np.where(exact, mid, hi)
    else:
        raise RuntimeError("bisection did not close")
    s_lo, s_hi = sigma(lo), sigma(hi)
    pos = (s_lo > 0) & (s_hi > 0)
    neg = (s_lo < 0) & (s_hi < 0)
    on = ~(pos | neg)
    # on the surface: the point of the bracket where |sigma| is smaller
    x_surf = np.where(np.abs(s_lo) <= np.abs(s_hi), lo, hi)
    # bound active: the point of the bracket where the force is closer to the bound
    target = np.where(pos, bound, -bound)
    x_bound = np.where(np.abs(force(lo) - target) <= np.abs(force(hi) - target), lo, hi)
    x = np.where(on, x_surf, x_bound)
    f = np.where(on, force(x), target)
    return x, f, on


def epsmc_step_massless(T, KP, KD, H, Gamma, P, q, v, qd, qd_dot):
    """EPSMC, m_p = 0: K_P (p - q) + K_D (p' - q') in Gamma Sgn(sigma), p' = (p - P)/T,
    sigma = qd' - p' + H (qd - p).  Returns p, p', coupling, on_surface."""

    def pdot(p):
        return (p - P) / T

    def sigma(p):
        return qd_dot - pdot(p) + H * (qd - p)

    def coupling(p):
        return KP * (p - q) + KD * (pdot(p) - v)

    p, c, on = solve_inclusion(coupling, sigma, Gamma, q)
    return p, pdot(p), c, on


def epsmc_step_massive(T, KP, KD, H, Gamma, m_p, P, W, q, v, qd, qd_dot, qd_ddot):
    """EPSMC, m_p > 0, eq. (7) with backward Euler on p' and p (unknown w = p'_k):
    m_p (w - W)/T = Gamma sgn(sigma) - m_p H w - K_P (p - q) - K_D (w - q') + m_p qd'' + m_p H qd',
    p = P + T w, sigma = qd' - w + H (qd - p).  Returns p, p', coupling, on_surface."""

    def p_of(w):
        return P + T * w

    def force(w):
        return (m_p * (w - W) / T + m_p * H * w + KP * (p_of(w) - q) + KD * (w - v)
                - m_p * qd_ddot - m_p * H * qd_dot)

    def sigma(w):
        return qd_dot - w + H * (qd - p_of(w))

    w, _, on = solve_inclusion(force, sigma, Gamma, W)
    p = p_of(w)
    return p, w, KP * (p - q) + KD * (w - v), on


def psmc_step(T, KP, KI, KD, H, F, P, A, q, v, qd, qd_dot):
    """Kikuuwe's PSMC: tau = K_P (p-q) + K_I a + K_D (p'-q'), a = A + T (p - q),
    tau in F Sgn((qd - p) + H (qd' - p')), p' = (p - P)/T.  Returns p, p', a, tau, on."""

    def pdot(p):
        return (p - P) / T

    def a_of(p):
        return A + T * (p - q)

    def tau(p):
        return KP * (p - q) + KI * a_of(p) + KD * (pdot(p) - v)

    def sigma(p):
        return (qd - p) + H * (qd_dot - pdot(p))

    p, f, on = solve_inclusion(tau, sigma, F, q)
    return p, pdot(p), a_of(p), f, on


# ---------------------------------------------------------------------------------------
# Exact solution of a plant whose acceleration is affine in (q, v) within each mode of the
# velocity sign (the PMA under a held pressure; a linear plant has a single mode).

def affine_coefficients(plant, u, sign, t=0.0):
    """(a0, aq, av) with q'' = a0 + aq q + av v in the mode of velocity sign ``sign``,
    read off the plant's own ``fb`` by central differences (exact for affine fields)."""
    q_ref, dq = 0.03, 0.01
    v_ref, dv = 0.1 * sign, 0.05 * sign

    def acc(q, v):
        f, b = plant.fb(q, v, t)
        return f + b * u

    aq = (acc(q_ref + dq, v_ref) - acc(q_ref - dq, v_ref)) / (2 * dq)
    av = (acc(q_ref, v_ref + dv) - acc(q_ref, v_ref - dv)) / (2 * dv)
    return acc(q_ref, v_ref) - aq * q_ref - av * v_ref, aq, av


def _flow(coef, y, s):
    from scipy.linalg import expm

    a0, aq, av = coef
    m = np.array([[0.0, 1.0, 0.0], [aq, av, a0], [0.0, 0.0, 0.0]])
    return (expm(m * s) @ np.array([y[0], y[1], 1.0]))[:2]


def piecewise_affine_exact(plant, q0, v0, u, T, grid=4000):
    """Exact state after a time T under the held input u, switching mode where v = 0.

    Within a mode the flow is a matrix exponential; a sign change of v is bracketed on a
    fine grid and located by brentq, and the flow continues in the other mode.
    """
    from scipy.linalg import expm
    from scipy.optimize import brentq

    y = np.array([q0, v0], dtype=float)
    left = T
    for _ in range(20):
        if y[1] != 0.0:
            sign = 1.0 if y[1] > 0 else -1.0
        else:  # on the switching surface: the acceleration says where it goes
            f, b = plant.fb(y[0], 0.0)
            sign = 1.0 if f + b * u >= 0 else -1.0
        coef = affine_coefficients(plant, u, sign)
        a0, aq, av = coef
        ds = left / grid
        step = expm(np.array([[0.0, 1.0, 0.0], [aq, av, a0], [0.0, 0.0, 0.0]]) * ds)
        z = np.array([y[0], y[1], 1.0])
        crossed = None
        for j in range(1, grid + 1):
            z = step @ z
            if np.sign(z[1]) == -sign:
                crossed = j
                break
        if crossed is None:
            return _flow(coef, y, left)
        lo, hi = (crossed - 1) * ds, crossed * ds
        s = brentq(lambda x, c=coef, y0=y: _flow(c, y0, x)[1], lo, hi, xtol=1e-18)
        y = _flow(coef, y, s)
        y[1] = 0.0
        left -= s
        if left <= 0:
            return y
    raise RuntimeError("too many mode switches")
