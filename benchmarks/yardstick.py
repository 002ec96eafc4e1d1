"""The yardstick: a hand-written numba kernel for exactly one closed loop.

The pneumatic muscle (Reynolds model, eq. 24-26) under the extended PSMC with a massless
proxy (eq. 2-7), a constant acceleration disturbance, sampled at T with a zero-order hold
and integrated by the same 3-stage Radau IIA scheme as proxsmc (same substeps, same Newton
iteration and stopping test, same location of the damping switch at q' = 0).

Written the way one writes a kernel for speed: everything specialised (no type dispatch, no
fault or noise chain, no signal vector), the plant and controller coefficients as scalars,
the state of many runs as structure-of-arrays with the batch loop innermost (inside the
time loop), blocks of runs spread over the cores.

This file deliberately restates the plant, the law and the integrator: it is a benchmark
yardstick, not part of proxsmc.  ``benchmarks/run.py`` checks that its metrics agree with
``proxsmc.sweep`` on the same runs, so the two compute the same thing.
"""

from __future__ import annotations

import math

import numba
import numpy as np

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
B11 = A11 * A11 + A12 * A21 + A13 * A31
B12 = A11 * A12 + A12 * A22 + A13 * A32
B13 = A11 * A13 + A12 * A23 + A13 * A33
B21 = A21 * A11 + A22 * A21 + A23 * A31
B22 = A21 * A12 + A22 * A22 + A23 * A32
B23 = A21 * A13 + A22 * A23 + A23 * A33
B31 = A31 * A11 + A32 * A21 + A33 * A31
B32 = A31 * A12 + A32 * A22 + A33 * A32
B33 = A31 * A13 + A32 * A23 + A33 * A33

N_OUT = 8  # rmse, max_abs_error, iae, tv_u_per_s, saturated_fraction, peak_coupling,
#            max_abs_u, integrator_failures
OUT_NAMES = ("rmse", "max_abs_error", "iae", "tv_u_per_s", "saturated_fraction",
             "peak_coupling", "max_abs_u", "integrator_failures")

jit = numba.njit(cache=True, error_model="numpy", inline="always")


@jit
def acc(q, v, mode, u, d, m, g, K0, K1, F0, F1, B0i, B1i, B0d, B1d):
    if mode == 1:
        b0 = B0i
        b1 = B1i
    else:
        b0 = B0d
        b1 = B1d
    return (F0 - m * g - b0 * v - K0 * q) / m + (F1 - b1 * v - K1 * q) / m * u + d


@jit
def radau(q0, v0, h, mode, u, d, m, g, K0, K1, F0, F1, B0i, B1i, B0d, B1d):
    a0 = acc(q0, v0, mode, u, d, m, g, K0, K1, F0, F1, B0i, B1i, B0d, B1d)
    dq = 1.5e-8 * (1.0 + abs(q0))
    dv = 1.5e-8 * (1.0 + abs(v0))
    jq = (acc(q0 + dq, v0, mode, u, d, m, g, K0, K1, F0, F1, B0i, B1i, B0d, B1d) - a0) / dq
    jv = (acc(q0, v0 + dv, mode, u, d, m, g, K0, K1, F0, F1, B0i, B1i, B0d, B1d) - a0) / dv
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
    ok = False
    prev = math.inf
    for it in range(30):
        Q1 = q0 + h * (A11 * V1 + A12 * V2 + A13 * V3)
        Q2 = q0 + h * (A21 * V1 + A22 * V2 + A23 * V3)
        Q3 = q0 + h * (A31 * V1 + A32 * V2 + A33 * V3)
        g1 = acc(Q1, V1, mode, u, d, m, g, K0, K1, F0, F1, B0i, B1i, B0d, B1d)
        g2 = acc(Q2, V2, mode, u, d, m, g, K0, K1, F0, F1, B0i, B1i, B0d, B1d)
        g3 = acc(Q3, V3, mode, u, d, m, g, K0, K1, F0, F1, B0i, B1i, B0d, B1d)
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
        tol = 1e-14 * scale
        if err <= tol:
            ok = True
            break
        if not math.isfinite(err):
            break
        if it >= 1:
            theta = err / prev
            if theta < 1.0 and theta / (1.0 - theta) * err <= tol:
                ok = True
                break
            if it >= 2 and theta >= 1.0 and err <= 1e-10 * scale:
                ok = True
                break
        prev = err
    return q0 + h * (A31 * V1 + A32 * V2 + A33 * V3), V3, ok


@jit
def advance(q, v, t, h, u, d, m, g, K0, K1, F0, F1, B0i, B1i, B0d, B1d):
    """One substep with the damping switch at v = 0 located by Illinois iteration."""
    left = h
    ok = True
    for _ in range(8):
        s0 = v
        mode = 1 if s0 >= 0.0 else 0
        q1, v1, c = radau(q, v, left, mode, u, d, m, g, K0, K1, F0, F1, B0i, B1i, B0d, B1d)
        ok = ok and c
        s1 = v1
        if (1 if s1 >= 0.0 else 0) == mode:
            return q1, v1, ok
        if s0 == 0.0:
            q2, v2, c = radau(q, v, left, 1 - mode, u, d, m, g, K0, K1, F0, F1, B0i, B1i,
                              B0d, B1d)
            if (1 if v2 >= 0.0 else 0) != mode:
                return q2, v2, ok and c
            return q1, v1, ok
        lo, glo = 0.0, s0
        hi, ghi = 1.0, s1
        qh, vh = q1, v1
        side = 0
        for _ in range(60):
            th = (lo * ghi - hi * glo) / (ghi - glo)
            if not (lo < th < hi):
                th = 0.5 * (lo + hi)
            qt, vt, c = radau(q, v, th * left, mode, u, d, m, g, K0, K1, F0, F1, B0i, B1i,
                              B0d, B1d)
            gt = vt
            if (1 if gt >= 0.0 else 0) == mode:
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
        q, v = qh, vh
        t += hi * left
        left -= hi * left
        if left <= 0.0:
            return q, v, ok
    q1, v1, c = radau(q, v, left, 1 if v >= 0.0 else 0, u, d, m, g, K0, K1, F0, F1, B0i,
                      B1i, B0d, B1d)
    return q1, v1, ok and c


@numba.njit(cache=True, error_model="numpy", parallel=True)
def batch(mass, dist, nsub, q0, qd, qd_d, qd_dd, T, N, coef, mmass, gains, ulim, out,
          block=32):
    """Runs i = 0..B-1 with plant mass ``mass[i]``, disturbance ``dist[i]`` [m/s^2],
    ``nsub[i]`` substeps; reference arrays (N+1,); ``coef`` = (g, K0, K1, F0, F1, B0i, B1i,
    B0d, B1d), nominal model mass ``mmass``; gains = (KP, KD, H, Gamma, b_min);
    ulim = (u_min, u_max); writes ``out[i, :N_OUT]``."""
    B = mass.shape[0]
    g, K0, K1, F0, F1, B0i, B1i, B0d, B1d = coef
    kp, kd, hh, gam, bmin = gains
    u_min, u_max = ulim
    alpha = kp + kd / T
    nblocks = (B + block - 1) // block
    for bi in numba.prange(nblocks):
        lo = bi * block
        n = min(B, lo + block) - lo
        q = np.empty(n)
        v = np.zeros(n)
        P = np.empty(n)
        ulast = np.full(n, math.nan)
        uprev = np.zeros(n)
        sse = np.zeros(n)
        maxe = np.zeros(n)
        iae = np.zeros(n)
        tv = np.zeros(n)
        nsat = np.zeros(n)
        peakc = np.zeros(n)
        maxu = np.zeros(n)
        fails = np.zeros(n)
        for j in range(n):
            q[j] = q0
            P[j] = q0
        for k in range(N + 1):
            t = k * T
            r = qd[k]
            rd = qd_d[k]
            rdd = qd_dd[k]
            for j in range(n):
                i = lo + j
                qj = q[j]
                vj = v[j]
                # controller: measurement guard, nominal model, b guard, law (eq. 6-7), limits
                if math.isfinite(qj) and math.isfinite(vj) and 0.0 <= qj <= 0.06:
                    if vj >= 0.0:
                        b0 = B0i
                        b1 = B1i
                    else:
                        b0 = B0d
                        b1 = B1d
                    fh = (F0 - mmass * g - b0 * vj - K0 * qj) / mmass
                    bh = (F1 - b1 * vj - K1 * qj) / mmass
                    if bh < bmin:
                        bh = bmin
                    Pj = P[j]
                    p0 = (kp * qj + kd * Pj / T + kd * vj) / alpha
                    pstar = (rd + Pj / T + hh * r) / (1.0 / T + hh)
                    dd = pstar - p0
                    lim = gam / alpha
                    if dd > lim:
                        p = p0 + lim
                        cpl = gam
                    elif dd < -lim:
                        p = p0 - lim
                        cpl = -gam
                    else:
                        p = pstar
                        cpl = min(max(alpha * dd, -gam), gam)
                    u = (cpl - fh - hh * vj + hh * rd + rdd) / bh
                    if math.isfinite(u):
                        P[j] = p
                    else:
                        u = ulast[j] if not math.isnan(ulast[j]) else u_min
                else:
                    cpl = math.nan
                    u = ulast[j] if not math.isnan(ulast[j]) else u_min
                u = min(max(u, u_min), u_max)
                ulast[j] = u
                # metrics
                e = r - qj
                sse[j] += e * e
                maxe[j] = max(maxe[j], abs(e))
                iae[j] += abs(e) * T
                if k > 0:
                    tv[j] += abs(u - uprev[j])
                uprev[j] = u
                maxu[j] = max(maxu[j], abs(u))
                if u <= u_min or u >= u_max:
                    nsat[j] += 1.0
                if not math.isnan(cpl):
                    peakc[j] = max(peakc[j], abs(cpl))
                # plant over [t, t + T], input held
                if k < N:
                    m = mass[i]
                    d = dist[i]
                    ns = nsub[i]
                    h = T / ns
                    ok = True
                    for s in range(ns):
                        qj, vj, c = advance(qj, vj, t + s * h, h, u, d, m, g, K0, K1, F0, F1,
                                            B0i, B1i, B0d, B1d)
                        ok = ok and c
                    if not ok:
                        fails[j] += 1.0
                    q[j] = qj
                    v[j] = vj
        for j in range(n):
            i = lo + j
            out[i, 0] = math.sqrt(sse[j] / (N + 1))
            out[i, 1] = maxe[j]
            out[i, 2] = iae[j]
            out[i, 3] = tv[j] / (N * T)
            out[i, 4] = nsat[j] / (N + 1)
            out[i, 5] = peakc[j]
            out[i, 6] = maxu[j]
            out[i, 7] = fails[j]


def run(plant, model_mass, ctrl_gains, masses, dists, nsub, ref, q0, T, N):
    """Call :func:`batch` from Python objects: ``plant`` a proxsmc PMA (its coefficients),
    ``ctrl_gains`` (KP, KD, H, Gamma, b_min); returns the (B, N_OUT) metrics."""
    coef = (plant.g, plant.K0, plant.K1, plant.F0, plant.F1, plant.B0i, plant.B1i, plant.B0d,
            plant.B1d)
    out = np.empty((len(masses), N_OUT))
    batch(np.ascontiguousarray(masses, dtype=np.float64),
          np.ascontiguousarray(dists, dtype=np.float64),
          np.ascontiguousarray(nsub, dtype=np.int64), float(q0),
          np.ascontiguousarray(ref[0]), np.ascontiguousarray(ref[1]),
          np.ascontiguousarray(ref[2]), float(T), int(N), coef, float(model_mass),
          tuple(float(x) for x in ctrl_gains), (float(plant.u_min), float(plant.u_max)), out)
    return out
