"""Plant integration between samples: the exact step, explicit RK4 or 3-stage Radau IIA.

Three methods, chosen per run (:meth:`proxsmc.plants.Plant.choose_integrator`): the exact
flow (:func:`exact_step`, below) for a plant affine in its state within a mode under a held
input (the PMA, the mass-spring-damper), stiff or not; else classical RK4 (order 4;
:func:`rk4_step`) where the substep times the spectral radius is small, Radau IIA (order 5,
L-stable) where the plant is stiff.  ``method`` (EXACT, RK4 or RADAU) and ``dk`` (the
disturbance kind, or DYNAMIC) are the first arguments of the general functions; a
specialized kernel passes them as compile-time constants.

The input is held (zero-order hold) over a sample period ``T``, split into
``n`` equal substeps.  Each substep solves the collocation equations by a
simplified Newton iteration on the three stage velocities (the stage
positions follow from ``q' = v``), with a finite-difference Jacobian frozen
over the substep.  L-stability keeps stiff plants (the PMA with a light load
has a pole beyond -10^4 1/s) stable at any substep; the order gives 1e-8
agreement with a tight-tolerance reference at a few substeps.

Plants whose equations switch on the state (the PMA's damping on the sign of
the velocity) are integrated with their mode frozen over a substep; when the
mode at the end differs, the switching instant is located by an Illinois
iteration and the substep is split there, so accuracy does not drop at the
kink.
"""

from __future__ import annotations

import math

import numba

from .._jit import dispatch, jit
from .disturbance import (
    CONSTANT,
    D_A0,
    D_A1,
    D_A2,
    D_A3,
    D_TYPE,  # noqa: F401 (named in a dispatch case below)
    DYNAMIC,
    SINE,
    STEP,
    disturbance_at,
    sine_phase,
)
from .plants import mode_of, plant_fb, plant_linear, plant_switch

RADAU, RK4, EXACT = 0, 1, 2
METHODS = {"radau": RADAU, "rk4": RK4, "exact": EXACT}
# the exact method's substep where the input moves within it (behind a valve lag): no closed
# form, Radau substeps (radau_by_radius); :func:`hold` picks it, so that a kernel whose input
# is always held (no faults) compiles no Radau iteration at all
EXACT_LAG = 3
# classical RK4 weights (1/6, 1/3, 1/3, 1/6): named so a test can break one
RK_W1 = 1.0 / 6.0
RK_W2 = 1.0 / 3.0

_S6 = math.sqrt(6.0)
C1 = (4.0 - _S6) / 10.0
C2 = (4.0 + _S6) / 10.0
A11 = (88.0 - 7.0 * _S6) / 360.0
A12 = (296.0 - 169.0 * _S6) / 1800.0
A13 = (-2.0 + 3.0 * _S6) / 225.0
A21 = (296.0 + 169.0 * _S6) / 1800.0
A22 = (88.0 + 7.0 * _S6) / 360.0
A23 = (-2.0 - 3.0 * _S6) / 225.0
A31 = (16.0 - _S6) / 36.0
A32 = (16.0 + _S6) / 36.0
A33 = 1.0 / 9.0
# A @ A, for the Newton matrix I - h jv A - h^2 jq A^2
B11 = A11 * A11 + A12 * A21 + A13 * A31
B12 = A11 * A12 + A12 * A22 + A13 * A32
B13 = A11 * A13 + A12 * A23 + A13 * A33
B21 = A21 * A11 + A22 * A21 + A23 * A31
B22 = A21 * A12 + A22 * A22 + A23 * A32
B23 = A21 * A13 + A22 * A23 + A23 * A33
B31 = A31 * A11 + A32 * A21 + A33 * A31
B32 = A31 * A12 + A32 * A22 + A33 * A32
B33 = A31 * A13 + A32 * A23 + A33 * A33

MAX_NEWTON = 30
MAX_SWITCHES = 8
# substep rules (h * spectral radius), also what proxsmc.plants chooses by
RADAU_HRHO = 0.15  # Radau IIA substep
RK4_HRHO = 0.04  # RK4 substep (1e-8 of the PMA velocity range needs < 0.05)
RK4_MAX_SUBSTEPS = 50  # beyond, the plant counts as stiff: Radau
MAX_SUBSTEPS = 2000


@jit(inline=True)
def accel(ptype, pp, q, v, t, mode, u, dp):
    """Eq. (1): q'' = f + b u + d(t), in a frozen mode."""
    return accel_k(ptype, DYNAMIC, pp, q, v, t, mode, u, dp)


@jit(inline=True)
def accel_k(ptype, dk, pp, q, v, t, mode, u, dp):
    """Eq. (1) with the disturbance of kind ``dk`` (see disturbance_at)."""
    return _fbud(ptype, pp, q, v, t, mode, u, disturbance_at(dk, t, dp))


@jit(inline=True)
def input_at(t, ui):
    """The plant input over an interval: ``ui = (u_set, u_delta, t_ref, 1/tau)`` gives
    ``u(t) = u_set + u_delta exp(-(t - t_ref) / tau)`` (first-order valve); u_delta = 0 is
    the plain zero-order hold."""
    if ui[1] == 0.0:
        return ui[0]
    return ui[0] + ui[1] * math.exp(-(t - ui[2]) * ui[3])


@jit(inline=True)
def _acc(ptype, dk, pp, q, v, t, mode, ui, dp):
    return accel_k(ptype, dk, pp, q, v, t, mode, input_at(t, ui), dp)


@jit(inline=True, inner=True)
def rk4_step(ptype, dk, pp, q0, v0, t0, h, mode, ui, dp):
    """One classical RK4 substep of length h from (q0, v0), mode frozen, input ``ui`` (see
    input_at); (q1, v1)."""
    th = t0 + 0.5 * h
    t1 = t0 + h
    return rk4_core(ptype, pp, q0, v0, t0, h, mode, input_at(t0, ui), input_at(th, ui),
                    input_at(t1, ui), disturbance_at(dk, t0, dp), disturbance_at(dk, th, dp),
                    disturbance_at(dk, t1, dp))


@jit(inline=True, inner=True)
def rk4_core(ptype, pp, q0, v0, t0, h, mode, u0, uh, u1, d0, dh, d1):
    """RK4 on q'' = f + b u + d with the input and the disturbance given at the substep's
    start, middle and end (they depend on time only).  Straight-line arithmetic: no branch,
    no allocation, so a kernel stepping many runs in lockstep vectorizes it (and a GPU
    backend can reuse it)."""
    th = t0 + 0.5 * h
    t1 = t0 + h
    a1 = _fbud(ptype, pp, q0, v0, t0, mode, u0, d0)
    q2 = q0 + 0.5 * h * v0
    v2 = v0 + 0.5 * h * a1
    a2 = _fbud(ptype, pp, q2, v2, th, mode, uh, dh)
    q3 = q0 + 0.5 * h * v2
    v3 = v0 + 0.5 * h * a2
    a3 = _fbud(ptype, pp, q3, v3, th, mode, uh, dh)
    q4 = q0 + h * v3
    v4 = v0 + h * a3
    a4 = _fbud(ptype, pp, q4, v4, t1, mode, u1, d1)
    q1 = q0 + h * (RK_W1 * v0 + RK_W2 * v2 + RK_W2 * v3 + RK_W1 * v4)
    v1 = v0 + h * (RK_W1 * a1 + RK_W2 * a2 + RK_W2 * a3 + RK_W1 * a4)
    return q1, v1


@jit(inline=True)
def _fbud(ptype, pp, q, v, t, mode, u, d):
    """Eq. (1) with the disturbance value d given."""
    f, b = plant_fb(ptype, q, v, t, mode, pp)
    return f + b * u + d


NO_JAC = (0.0, 0.0, -1)


@jit
def _radau(ptype, dk, pp, q0, v0, t0, h, mode, u, dp, jac):
    """A Radau substep; ``jac = (jq, jv, mode)`` is a Jacobian to reuse if its mode matches
    (the simplified Newton iteration converges with any good approximation). Returns
    (q1, v1, converged, jac)."""
    f0, b0 = plant_fb(ptype, q0, v0, t0, mode, pp)
    bu0 = b0 * input_at(t0, u)
    d0 = disturbance_at(dk, t0, dp)
    a0 = f0 + bu0 + d0
    # rounding floor of the Newton residuals: h times the size of the terms of q''
    floor = 64.0 * 2.220446049250313e-16 * h * (abs(f0) + abs(bu0) + abs(d0))
    if jac[2] == mode:
        jq = jac[0]
        jv = jac[1]
    else:
        dq = 1.5e-8 * (1.0 + abs(q0))
        dv = 1.5e-8 * (1.0 + abs(v0))
        jq = (_acc(ptype, dk, pp, q0 + dq, v0, t0, mode, u, dp) - a0) / dq
        jv = (_acc(ptype, dk, pp, q0, v0 + dv, t0, mode, u, dp) - a0) / dv
    # Newton matrix M = I - h jv A - h^2 jq A^2, inverted once (3x3, adjugate)
    x = h * jv
    y = h * h * jq
    m11 = 1.0 - x * A11 - y * B11
    m12 = -x * A12 - y * B12
    m13 = -x * A13 - y * B13
    m21 = -x * A21 - y * B21
    m22 = 1.0 - x * A22 - y * B22
    m23 = -x * A23 - y * B23
    m31 = -x * A31 - y * B31
    m32 = -x * A32 - y * B32
    m33 = 1.0 - x * A33 - y * B33
    i11 = m22 * m33 - m23 * m32
    i12 = m13 * m32 - m12 * m33
    i13 = m12 * m23 - m13 * m22
    i21 = m23 * m31 - m21 * m33
    i22 = m11 * m33 - m13 * m31
    i23 = m13 * m21 - m11 * m23
    i31 = m21 * m32 - m22 * m31
    i32 = m12 * m31 - m11 * m32
    i33 = m11 * m22 - m12 * m21
    det = m11 * i11 + m12 * i21 + m13 * i31
    i11 /= det
    i12 /= det
    i13 /= det
    i21 /= det
    i22 /= det
    i23 /= det
    i31 /= det
    i32 /= det
    i33 /= det
    V1 = v0 + C1 * h * a0
    V2 = v0 + C2 * h * a0
    V3 = v0 + h * a0
    t1 = t0 + C1 * h
    t2 = t0 + C2 * h
    t3 = t0 + h
    converged = False
    prev = math.inf
    for it in range(MAX_NEWTON):
        Q1 = q0 + h * (A11 * V1 + A12 * V2 + A13 * V3)
        Q2 = q0 + h * (A21 * V1 + A22 * V2 + A23 * V3)
        Q3 = q0 + h * (A31 * V1 + A32 * V2 + A33 * V3)
        g1 = _acc(ptype, dk, pp, Q1, V1, t1, mode, u, dp)
        g2 = _acc(ptype, dk, pp, Q2, V2, t2, mode, u, dp)
        g3 = _acc(ptype, dk, pp, Q3, V3, t3, mode, u, dp)
        r1 = v0 + h * (A11 * g1 + A12 * g2 + A13 * g3) - V1
        r2 = v0 + h * (A21 * g1 + A22 * g2 + A23 * g3) - V2
        r3 = v0 + h * (A31 * g1 + A32 * g2 + A33 * g3) - V3
        d1 = i11 * r1 + i12 * r2 + i13 * r3
        d2 = i21 * r1 + i22 * r2 + i23 * r3
        d3 = i31 * r1 + i32 * r2 + i33 * r3
        V1 += d1
        V2 += d2
        V3 += d3
        scale = abs(v0) + abs(V3) + h * abs(a0) + 1e-300
        err = max(abs(d1), abs(d2), abs(d3))
        tol = max(1e-14 * scale, floor)
        if err <= tol:
            converged = True
            break
        if not math.isfinite(err):
            break
        if it >= 1:
            theta = err / prev
            # contraction estimate (Hairer & Wanner): remaining error ~ theta/(1-theta) err
            if theta < 1.0 and theta / (1.0 - theta) * err <= tol:
                converged = True
                break
            if it >= 2 and theta >= 1.0 and err <= 1e-10 * scale:
                converged = True  # at the rounding floor: corrections no longer shrink
                break
        prev = err
    # stiffly accurate: the solution is the last stage
    q1 = q0 + h * (A31 * V1 + A32 * V2 + A33 * V3)
    return q1, V3, converged, (jq, jv, mode)


@jit(inline=True)
def _rk4_substep(ptype, dk, pp, q, v, t, h, mode, u, dp, jac):
    q1, v1 = rk4_step(ptype, dk, pp, q, v, t, h, mode, u, dp)
    return q1, v1, True, jac


@jit(inline=True)
def _exact_substep(ptype, dk, pp, q, v, t, h, mode, u, dp, jac, lagged):
    q1, v1, ok = exact_step(ptype, dk, pp, q, v, t, h, mode, u, dp, lagged)
    return q1, v1, ok, jac


substep = dispatch(globals(), "substep", "method, ptype, dk, pp, q, v, t, h, mode, u, dp, jac", {
    RK4: "_rk4_substep(ptype, dk, pp, q, v, t, h, mode, u, dp, jac)",
    EXACT: "_exact_substep(ptype, dk, pp, q, v, t, h, mode, u, dp, jac, False)",
    EXACT_LAG: "_exact_substep(ptype, dk, pp, q, v, t, h, mode, u, dp, jac, True)",
}, "_radau(ptype, dk, pp, q, v, t, h, mode, u, dp, jac)",
    "One substep of ``method`` in a frozen mode: (q1, v1, converged, jac).", inner=True)


@jit
def advance(method, ptype, dk, pp, q, v, t, h, u, dp, jac):
    """Integrate over [t, t + h] with input ``u = (u_set, u_delta, t_ref, 1/tau)`` (see
    input_at) by ``method``, locating mode switches exactly; ``jac`` as in _radau. Returns
    (q, v, ok, jac)."""
    left = h
    ok = True
    for _ in range(MAX_SWITCHES):
        s0 = plant_switch(ptype, q, v, pp)
        mode = mode_of(s0)
        q1, v1, conv, jac = substep(method, ptype, dk, pp, q, v, t, left, mode, u, dp, jac)
        ok = ok and conv
        s1 = plant_switch(ptype, q1, v1, pp)
        if mode_of(s1) == mode:
            return q1, v1, ok, jac
        if s0 == 0.0:
            # starting on the switching surface and leaving it: use the other mode
            q2, v2, conv, jac2 = substep(method, ptype, dk, pp, q, v, t, left, 1 - mode, u, dp,
                                         NO_JAC)
            if mode_of(plant_switch(ptype, q2, v2, pp)) != mode:
                return q2, v2, ok and conv, jac2
            return q1, v1, ok, jac
        # Illinois iteration on the fraction th of the remaining step where s = 0
        lo, glo = 0.0, s0
        hi, ghi = 1.0, s1
        qh, vh = q1, v1
        side = 0
        for _ in range(60):
            th = (lo * ghi - hi * glo) / (ghi - glo)
            if not (lo < th < hi):
                th = 0.5 * (lo + hi)
            qt, vt, conv, jac = substep(method, ptype, dk, pp, q, v, t, th * left, mode, u, dp, jac)
            gt = plant_switch(ptype, qt, vt, pp)
            if mode_of(gt) == mode:
                lo, glo = th, gt
                if side == -1:
                    ghi *= 0.5
                side = -1
            else:
                hi, ghi = th, gt
                qh, vh = qt, vt
                if side == 1:
                    glo *= 0.5
                side = 1
            if (hi - lo) * left <= 1e-15 * (1.0 + abs(t)) or gt == 0.0:
                break
        # continue from the far side of the switch, in the new mode
        q, v = qh, vh
        t += hi * left
        left -= hi * left
        if left <= 0.0:
            return q, v, ok, jac
    q1, v1, conv, jac = substep(method, ptype, dk, pp, q, v, t, left,
                               mode_of(plant_switch(ptype, q, v, pp)), u, dp, jac)
    return q1, v1, ok and conv, jac


@jit
def hold_interval(ptype, pp, q, v, t, T, nsub, u, dp):
    """Integrate one sample period T in nsub equal Radau substeps (zero-order hold on u)."""
    return hold(RADAU, ptype, DYNAMIC, pp, q, v, t, T, nsub, u, u, 0.0, dp)


@jit
def hold(method, ptype, dk, pp, q, v, t, T, nsub, u_set, u_start, tau, dp):
    """One sample period T in nsub equal substeps of ``method`` (RK4, RADAU or EXACT), the
    input held at ``u_set`` or reaching the plant through a first-order lag of time constant
    tau (0: none) from ``u_start``; switches located (the exact method behind a moving
    input: EXACT_LAG). Returns (q, v, converged).  For a caller whose method is known at run
    time only (the generic kernel, Python): one integrator call site, compiled once;
    :func:`hold_const` is the same for a compile-time constant method."""
    if tau > 0.0 and u_start != u_set:
        m = EXACT_LAG if method == EXACT else method
        return _substeps_of(m, ptype, dk, pp, q, v, t, T, nsub,
                            (u_set, u_start - u_set, t, 1.0 / tau), dp)
    return _substeps_of(method, ptype, dk, pp, q, v, t, T, nsub, (u_set, 0.0, t, 0.0), dp)


# the exact method behind a moving input: its lagged form, EXACT_LAG (a constant method
# stays one: each kernel compiles the one it uses)
_lagged = dispatch(globals(), "_lagged", "method, ptype, dk, pp, q, v, t, T, nsub, ui, dp", {
    EXACT: "_substeps_of(EXACT_LAG, ptype, dk, pp, q, v, t, T, nsub, ui, dp)",
}, "_substeps_of(method, ptype, dk, pp, q, v, t, T, nsub, ui, dp)")


@jit
def hold_const(method, ptype, dk, pp, q, v, t, T, nsub, u_set, u_start, tau, dp):
    """:func:`hold` for a caller passing ``method`` as a compile-time constant (a specialized
    kernel): the lagged substeps of the exact method are EXACT_LAG's as a constant too
    (:func:`_lagged`), so that only the method in use is compiled (hold's run-time choice
    would compile every method)."""
    if tau > 0.0 and u_start != u_set:
        return _lagged(method, ptype, dk, pp, q, v, t, T, nsub,
                       (u_set, u_start - u_set, t, 1.0 / tau), dp)
    return _substeps_of(method, ptype, dk, pp, q, v, t, T, nsub, (u_set, 0.0, t, 0.0), dp)


@jit(inline=True)
def _substeps_of(method, ptype, dk, pp, q, v, t, T, nsub, ui, dp):
    """hold's nsub substeps of ``method`` over [t, t + T], input ``ui`` (see input_at)."""
    h = T / nsub
    ok = True
    jac = NO_JAC  # one Jacobian per interval and mode (it depends on the held input)
    for i in range(nsub):
        q, v, conv, jac = advance(method, ptype, dk, pp, q, v, t + i * h, h, ui, dp, jac)
        ok = ok and conv
    return q, v, ok


# --- the exact step of a plant affine in the state (plants.plant_linear) -----------------
#
# Within a mode and at a held input, q'' = c0 + cq q + cv q' + d(t): x' = A x + (0, c0 + d)
# with A = [[0, 1], [cq, cv]].  Over a substep of length h the solution is
# x(t0 + h) = x*(t0 + h) + E (x(t0) - x*(t0)), E = exp(A h) and x* a particular solution:
# the equilibrium of the constant part plus, for a sine disturbance, the steady
# oscillation it forces.  Cayley-Hamilton gives E = exp(mu h) (C I + h S (A - mu I)) with
# mu = cv / 2, z = (mu^2 + cq) h^2, C = cosh(sqrt z), S = sinh(sqrt z) / sqrt z (cos and
# sin for z < 0), entire functions of z: their series where |z| and |mu h| are small
# (straight-line arithmetic, so a lockstep kernel vectorizes it), the closed forms beyond.
Z_SERIES = 1.0  # |z| up to which C and S are summed as series (terms to z^10: error < 1e-19)
MUH_SERIES = 0.5  # |mu h| up to which exp(mu h) is a series (terms to x^17: error < 1e-20)


@jit(inline=True)
def linear_coeffs(ptype, pp, t, mode, u):
    """(c0, cq, cv) of q'' = c0 + cq q + cv q' (no disturbance) at held input u, evaluated
    from the plant's own law (exact to rounding for an affine plant) at (q, q') = (0, 0),
    (1, 0) and (0, 1).  A loop over the three, so that a kernel compiles one copy of the
    law, not three (LLVM unrolls it again: straight-line code, the lane loop vectorizes)."""
    a0 = a1 = a2 = 0.0
    for i in range(3):
        a = _fbud(ptype, pp, 1.0 if i == 1 else 0.0, 1.0 if i == 2 else 0.0, t, mode, u, 0.0)
        if i == 0:
            a0 = a
        elif i == 1:
            a1 = a
        else:
            a2 = a
    return a0, a1 - a0, a2 - a0


@jit(inline=True)
def series_ok(cq, cv, h):
    """Whether :func:`propagator_series` applies (else :func:`propagator_closed`)."""
    mu = 0.5 * cv
    z = (mu * mu + cq) * h * h
    return abs(z) <= Z_SERIES and abs(mu * h) <= MUH_SERIES


# the series' coefficients 1/(2k)!, 1/(2k+1)!, 1/k! (multiplied: a division per term would
# cost more than the rest of the step), as scalars: propagator_series writes its Horner steps
# out, since a loop over a coefficient tuple compiles to indexed loads that keep the lane loop
# from vectorizing (measured: the PMA sweep kernel 0.18 -> 0.26 s on 2048 runs, one thread)
_IC = tuple(1.0 / math.factorial(2 * k) for k in range(11))
_IS = tuple(1.0 / math.factorial(2 * k + 1) for k in range(11))
_IE = tuple(1.0 / math.factorial(k) for k in range(18))
IC0, IC1, IC2, IC3, IC4, IC5, IC6, IC7, IC8, IC9, IC10 = _IC
IS0, IS1, IS2, IS3, IS4, IS5, IS6, IS7, IS8, IS9, IS10 = _IS
(IE0, IE1, IE2, IE3, IE4, IE5, IE6, IE7, IE8, IE9, IE10, IE11, IE12, IE13, IE14, IE15, IE16,
 IE17) = _IE


@jit(inline=True)
def propagator_series(cq, cv, h):
    """exp(mu h) C and exp(mu h) h S (see above) by their series (Horner); no branch, no
    division."""
    mu = 0.5 * cv
    z = (mu * mu + cq) * h * h
    x = mu * h
    c = IC10
    c = c * z + IC9
    c = c * z + IC8
    c = c * z + IC7
    c = c * z + IC6
    c = c * z + IC5
    c = c * z + IC4
    c = c * z + IC3
    c = c * z + IC2
    c = c * z + IC1
    c = c * z + IC0
    sn = IS10
    sn = sn * z + IS9
    sn = sn * z + IS8
    sn = sn * z + IS7
    sn = sn * z + IS6
    sn = sn * z + IS5
    sn = sn * z + IS4
    sn = sn * z + IS3
    sn = sn * z + IS2
    sn = sn * z + IS1
    sn = sn * z + IS0
    e = IE17
    e = e * x + IE16
    e = e * x + IE15
    e = e * x + IE14
    e = e * x + IE13
    e = e * x + IE12
    e = e * x + IE11
    e = e * x + IE10
    e = e * x + IE9
    e = e * x + IE8
    e = e * x + IE7
    e = e * x + IE6
    e = e * x + IE5
    e = e * x + IE4
    e = e * x + IE3
    e = e * x + IE2
    e = e * x + IE1
    e = e * x + IE0
    return e * c, e * sn * h


@jit(inline=True)
def propagator_closed(cq, cv, h):
    """exp(mu h) C and exp(mu h) h S in closed form, for any z (stiff plants included: the
    real eigenvalues are formed without cancellation, the exponentials taken apart)."""
    mu = 0.5 * cv
    disc = mu * mu + cq
    if disc > 0.0:
        s = math.sqrt(disc)
        if s * h <= 1.0:
            g = math.exp(mu * h)
            return g * math.cosh(s * h), g * math.sinh(s * h) / s
        # eigenvalues mu +- s; the one of smaller magnitude from their product (-cq)
        big = mu - s if mu < 0.0 else mu + s
        small = -cq / big
        ea = math.exp(small * h)
        eb = math.exp(big * h)
        if mu < 0.0:  # mu + s = small
            return 0.5 * (ea + eb), (ea - eb) / (2.0 * s)
        return 0.5 * (ea + eb), (eb - ea) / (2.0 * s)
    g = math.exp(mu * h)
    if disc < 0.0:
        s = math.sqrt(-disc)
        return g * math.cos(s * h), g * math.sin(s * h) / s
    return g, g * h


@jit(inline=True)
def propagator(cq, cv, h):
    """(E11, E12, E21, E22) of E = exp(A h), A = [[0, 1], [cq, cv]]."""
    if series_ok(cq, cv, h):
        ec, es = propagator_series(cq, cv, h)
    else:
        ec, es = propagator_closed(cq, cv, h)
    return propagator_matrix(ec, es, cq, cv)


@jit(inline=True)
def propagator_matrix(ec, es, cq, cv):
    """E = exp(mu h) C I + exp(mu h) h S (A - mu I) from (ec, es) = (exp(mu h) C,
    exp(mu h) h S)."""
    mu = 0.5 * cv
    return ec - es * mu, es, es * cq, ec + es * mu


@jit(inline=True)
def propagate(E, qs0, vs0, qs1, vs1, q, v):
    """x(t1) = x*(t1) + E (x(t0) - x*(t0)), x* = (qs, vs) at t0 and t1."""
    dq = q - qs0
    dv = v - vs0
    return qs1 + (E[0] * dq + E[1] * dv), vs1 + (E[2] * dq + E[3] * dv)


@jit(inline=True)
def sine_response(cq, cv, amp, w):
    """Coefficients (a, b) of the steady response to ``amp sin(theta)``, theta = w t + phase:
    q = a sin(theta) - b cos(theta), q' = w (a cos(theta) + b sin(theta)); (NaN, NaN) at an
    undamped resonance."""
    dr = -(w * w + cq)
    di = -w * cv
    n = dr * dr + di * di
    if n == 0.0:
        return math.nan, math.nan
    k = amp / n
    return k * dr, k * di


@jit(inline=True)
def sine_at(ra, rb, w, sn, cs):
    """The steady sine response (q, q') from its coefficients and sin/cos of the phase."""
    return ra * sn - rb * cs, w * (ra * cs + rb * sn)


@jit(inline=True)
def _held_value(kind, t0, h, dp):
    """The disturbance's constant part over [t0, t0 + h) (STEP: the value after t0)."""
    if kind == CONSTANT:
        return dp[D_A0]
    if kind == SINE:
        return dp[D_A3]
    if kind == STEP:
        return dp[D_A2] if t0 >= dp[D_A0] else dp[D_A1]
    return 0.0


@jit(inline=True)
def exact_step(ptype, dk, pp, q0, v0, t0, h, mode, ui, dp, lagged=False):
    """The exact flow of an affine plant over [t0, t0 + h], mode frozen, the input held at
    ``ui[0]``; a step disturbance's jump inside is stepped across.  Closed forms throughout,
    a plant without an equilibrium (cq = 0) and an undamped resonance included.  ``lagged``
    (a compile-time constant): the input moves within the substep as ``ui`` says (see
    input_at; behind a valve lag), which has no closed form: Radau substeps instead
    (:func:`radau_by_radius`).  Returns (q1, v1, converged)."""
    return _exact_of(dk, ptype, pp, q0, v0, t0, h, mode, ui, dp, lagged)


# the disturbance's kind: the vector's (DYNAMIC; as an int, the type of a run-time code, so
# that the generic kernel compiles the exact step once), or the caller's constant, kept one
_exact_of = dispatch(globals(), "_exact_of", "dk, ptype, pp, q0, v0, t0, h, mode, ui, dp, lagged", {
    DYNAMIC: "_exact_kind(ptype, int(dp[D_TYPE]), pp, q0, v0, t0, h, mode, ui, dp, lagged)",
}, "_exact_kind(ptype, dk, pp, q0, v0, t0, h, mode, ui, dp, lagged)")


@jit(inline=True)
def _exact_kind(ptype, kind, pp, q0, v0, t0, h, mode, ui, dp, lagged):
    """:func:`exact_step` for the disturbance of kind ``kind``."""
    if kind == STEP and t0 < dp[D_A0] < t0 + h:
        first = dp[D_A0] - t0
        q1, v1, ok1 = _exact_piece(lagged, ptype, kind, pp, q0, v0, t0, first, mode, ui, dp)
        q2, v2, ok2 = _exact_piece(lagged, ptype, kind, pp, q1, v1, dp[D_A0], h - first, mode,
                                   ui, dp)
        return q2, v2, ok1 and ok2
    return _exact_piece(lagged, ptype, kind, pp, q0, v0, t0, h, mode, ui, dp)


@jit(inline=True)
def exact_forcing(ptype, kind, pp, t0, h, mode, u, dp):
    """What the exact step needs besides E: the equilibrium qc of the constant part and the
    sine response's (ra, rb, w); qc or ra non-finite where the step does not apply."""
    c0, cq, cv = linear_coeffs(ptype, pp, t0, mode, u)
    qc = -(c0 + _held_value(kind, t0, h, dp)) / cq
    ra = rb = w = 0.0
    if kind == SINE:
        w = 2.0 * math.pi * dp[D_A1]
        ra, rb = sine_response(cq, cv, dp[D_A0], w)
    return cq, cv, qc, ra, rb, w


@jit(inline=True)
def radius_2x2(jq, jv):
    """Spectral radius of [[0, 1], [jq, jv]]: the roots of l^2 - jv l - jq = 0 [1/s]."""
    disc = jv * jv + 4.0 * jq
    if disc >= 0.0:
        r = math.sqrt(disc)
        return 0.5 * max(abs(jv + r), abs(jv - r))
    return math.sqrt(-jq)  # complex pair: |l|^2 = l l* = -jq


@jit(inline=True)
def state_jacobians(ptype, pp, q, v, lo, hi, out):
    """The state Jacobian (dq''/dq, dq''/dq') of built-in plant ``ptype`` at (q, v) by
    forward differences (steps 1e-7 (1 + |q|) and 1e-7 (1 + |v|)), no disturbance, at the
    inputs lo, hi and (lo + hi) / 2 in modes 0 and 1: into row 2 i + mode of ``out`` (6, 2),
    i the input's index.  What :class:`proxsmc.plants.Plant` chooses a run's integrator and
    substeps from, in one call (a sweep makes it for every run): through
    :func:`plant_jacobians`, compiled per plant type, so that a first start compiles only its
    own plant's equations."""
    dq = 1e-7 * (1.0 + abs(q))
    dv = 1e-7 * (1.0 + abs(v))
    for i in range(3):
        u = lo if i == 0 else (hi if i == 1 else 0.5 * (lo + hi))
        for mode in range(2):
            a0 = _fbud(ptype, pp, q, v, 0.0, mode, u, 0.0)
            out[2 * i + mode, 0] = (_fbud(ptype, pp, q + dq, v, 0.0, mode, u, 0.0) - a0) / dq
            out[2 * i + mode, 1] = (_fbud(ptype, pp, q, v + dv, 0.0, mode, u, 0.0) - a0) / dv


@jit(inner=True)
def plant_jacobians(ptype, pp, q, v, lo, hi, out):
    """:func:`state_jacobians` of plant ``ptype``, compiled for each plant type apart
    (``numba.literally``: the type is a constant in each), so that a first start compiles
    only its own plant's equations.  Called from compiled code with a constant type (from
    Python, numba would type the argument as a plain integer first and fail, at every call:
    Python calls :func:`jacobians_of` instead)."""
    numba.literally(ptype)
    state_jacobians(ptype, pp, q, v, lo, hi, out)


_JACOBIANS: dict = {}


def jacobians_of(ptype: int):
    """``fn(pp, q, v, lo, hi, out)``: :func:`plant_jacobians` of the built-in plant type
    ``ptype``, compiled with the type as a constant (a closure's constant: numba caches one
    version per value on disk), called from Python by :class:`proxsmc.plants.Plant`.  (A
    plant registered at run time is not cached this way: its code is not its identity across
    processes; its Jacobians run interpreted.)"""
    fn = _JACOBIANS.get(ptype)
    if fn is None:
        code = int(ptype)

        @jit
        def jacobians(pp, q, v, lo, hi, out):
            plant_jacobians(code, pp, q, v, lo, hi, out)

        fn = _JACOBIANS[ptype] = jacobians
    return fn


@jit
def radau_by_radius(ptype, kind, pp, q0, v0, t0, h, mode, ui, dp):
    """A substep of the exact method where it has no closed form (the input moving within it
    behind a valve lag): Radau IIA substeps by h * rho <= RADAU_HRHO, rho the spectral radius
    over the input's range in it.  Returns (q1, v1, converged)."""
    rho = 0.0
    for u in (input_at(t0, ui), ui[0]):  # a lag moves u monotonically towards u_set
        _, jq, jv = linear_coeffs(ptype, pp, t0, mode, u)
        rho = max(rho, radius_2x2(jq, jv))
    n = MAX_SUBSTEPS
    if math.isfinite(h * rho):
        n = int(min(max(math.ceil(h * rho / RADAU_HRHO), 1), MAX_SUBSTEPS))
    q, v, ok = q0, v0, True
    jac = NO_JAC
    for i in range(n):
        q, v, conv, jac = _radau(ptype, kind, pp, q, v, t0 + i * (h / n), h / n, mode, ui, dp,
                                 jac)
        ok = ok and conv
    return q, v, ok


# one piece of exact_step: where the input moves within it (lagged), it has no closed form
_exact_piece = dispatch(globals(), "_exact_piece",
                        "lagged, ptype, kind, pp, q0, v0, t0, h, mode, ui, dp", {
    True: "radau_by_radius(ptype, kind, pp, q0, v0, t0, h, mode, ui, dp)",
}, "_exact_closed(ptype, kind, pp, q0, v0, t0, h, mode, ui, dp)")


@jit
def _exact_closed(ptype, kind, pp, q0, v0, t0, h, mode, ui, dp):
    """A piece of :func:`exact_step` in closed form (a call: compiled once, not inlined at
    each piece)."""
    if not plant_linear(ptype):  # not affine in the state: the step does not apply (the
        return math.nan, math.nan, False  # integrator choice refuses it before a run)
    cq, cv, qc, ra, rb, w = exact_forcing(ptype, kind, pp, t0, h, mode, ui[0], dp)
    E = propagator(cq, cv, h)
    if not (math.isfinite(qc) and math.isfinite(ra)):  # no equilibrium, or a resonance
        qs0, vs0, qs1, vs1 = _particular_degenerate(ptype, kind, pp, t0, h, mode, ui[0], dp)
        q1, v1 = propagate(E, qs0, vs0, qs1, vs1, q0, v0)
        return q1, v1, math.isfinite(q1) and math.isfinite(v1)
    qs0 = qs1 = qc
    vs0 = vs1 = 0.0
    if kind == SINE:
        ph0 = sine_phase(t0, dp)
        ph1 = sine_phase(t0 + h, dp)
        a, b = sine_at(ra, rb, w, math.sin(ph0), math.cos(ph0))
        qs0 += a
        vs0 = b
        a, b = sine_at(ra, rb, w, math.sin(ph1), math.cos(ph1))
        qs1 += a
        vs1 = b
    q1, v1 = propagate(E, qs0, vs0, qs1, vs1, q0, v0)
    return q1, v1, True


@jit
def _particular_degenerate(ptype, kind, pp, t0, h, mode, u, dp):
    """A particular solution x* = (q*, q*') of q'' = c + cq q + cv q' + a sin(theta) at t0
    and t0 + h (theta = w t + phase; c the constant part, disturbance's included) where the
    regular one (an equilibrium, the steady sine response) does not exist:

    - no equilibrium (cq = 0): q* = -(c / cv) (t - t0), or c (t - t0)^2 / 2 without
      damping (cv = 0);
    - an undamped resonance (cv = 0, w^2 = -cq): q* = -a (t - t0) cos(theta) / (2 w);
    - a sine of zero frequency is a constant, a sin(phase).

    Returns (q*(t0), q*'(t0), q*(t0 + h), q*'(t0 + h)); NaN where the plant's coefficients
    are not finite."""
    c, cq, cv = linear_coeffs(ptype, pp, t0, mode, u)
    c += _held_value(kind, t0, h, dp)
    qs0 = vs0 = qs1 = vs1 = 0.0
    if kind == SINE:
        amp = dp[D_A0]
        w = 2.0 * math.pi * dp[D_A1]
        ph0 = sine_phase(t0, dp)
        ph1 = sine_phase(t0 + h, dp)
        ra, rb = sine_response(cq, cv, amp, w)
        if math.isfinite(ra):  # the steady response (the constant part has no equilibrium)
            qs0, vs0 = sine_at(ra, rb, w, math.sin(ph0), math.cos(ph0))
            qs1, vs1 = sine_at(ra, rb, w, math.sin(ph1), math.cos(ph1))
        elif w != 0.0:  # resonance: cv = 0, cq = -w^2
            al = -amp / (2.0 * w)
            vs0 = al * math.cos(ph0)
            qs1 = al * h * math.cos(ph1)
            vs1 = al * (math.cos(ph1) - h * w * math.sin(ph1))
        else:  # zero frequency: a constant
            c += amp * math.sin(ph0)
    if cq != 0.0:
        qc = -c / cq
        qs0 += qc
        qs1 += qc
    elif cv != 0.0:
        r = -c / cv
        qs1 += r * h
        vs0 += r
        vs1 += r
    else:
        qs1 += 0.5 * c * h * h
        vs1 += c * h
    return qs0, vs0, qs1, vs1
