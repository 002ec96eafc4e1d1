"""The yardstick: the fastest honest hand-written kernel of one closed loop.

The pneumatic muscle (Reynolds model, eq. 24-26, stable form) with a hanging mass under the
extended PSMC with a massless proxy (eq. 2-7, backward Euler, closed form), its input
saturated and held over each sample period T, a sine acceleration disturbance
``d = A sin(2 pi f t + phase) + offset`` whose amplitude ``A`` varies per run.  Metrics only.

Written the way one writes such a kernel for speed (``../shared/REFERENCE.md`` section 6),
not the way proxsmc is written:

- explicit RK4, a fixed number of substeps per period for the whole sweep (chosen from the
  accuracy table of ``benchmarks/run.py``: the fewest that keep every position within 1e-8
  of its range of a tight scipy Radau reference for the heaviest and lightest load);
- structure-of-arrays state of a chunk of runs, the batch loop innermost inside each
  substep, so that LLVM vectorizes it;
- the inflation/deflation damping picked by arithmetic on ``(v >= 0)``, not a branch;
- every constant a scalar (registers), the disturbance's sine evaluated once per stage time
  for the whole chunk (it is the same for every run: only the amplitude varies);
- the runs split over the cores in a few large chunks (``numba.prange``).

This file deliberately restates the plant and the law: it is the benchmark yardstick (the
one allowed restatement, see TEAM rules), not part of proxsmc.  ``benchmarks/run.py``
checks it against a closed-loop scipy Radau reference built on proxsmc's own plant and
controller (:func:`radau_closed_loop`), and its metrics against ``proxsmc.sweep`` on the
same runs.  The measurement guard of proxsmc's controller is not computed (the true state
is measured, it never leaves the range): the kernel counts the samples that would have
needed it (``out_of_range_samples``), which must be 0 for the comparison to hold.
"""

from __future__ import annotations

import math

import numba
import numpy as np

OUT_NAMES = ("rmse", "max_abs_error", "iae", "tv_u_per_s", "saturated_fraction",
             "peak_coupling", "max_abs_u", "out_of_range_samples")
N_OUT = len(OUT_NAMES)
# metrics compared with proxsmc.sweep (the last one is the yardstick's own check)
COMPARED = OUT_NAMES[:-1]


FINE = 64  # RK4 steps that replace a substep in which the damping switched


@numba.njit(cache=True, inline="always", error_model="numpy")
def _rk4(x, y, h, a0, kq, bd, db, d0, d1, d2):
    """One RK4 step of q'' = a0 + d(t) - kq q - (bd + db [q' >= 0]) q' (input held);
    d0, d1, d2 the disturbance at the step's start, middle and end."""
    h2 = 0.5 * h
    k1v = a0 + d0 - kq * x - (bd + db * (1.0 if y >= 0.0 else 0.0)) * y
    y2 = y + h2 * k1v
    x2 = x + h2 * y
    k2v = a0 + d1 - kq * x2 - (bd + db * (1.0 if y2 >= 0.0 else 0.0)) * y2
    y3 = y + h2 * k2v
    x3 = x + h2 * y2
    k3v = a0 + d1 - kq * x3 - (bd + db * (1.0 if y3 >= 0.0 else 0.0)) * y3
    y4 = y + h * k3v
    x4 = x + h * y3
    k4v = a0 + d2 - kq * x4 - (bd + db * (1.0 if y4 >= 0.0 else 0.0)) * y4
    h6 = h / 6.0
    return (x + h6 * (y + 2.0 * y2 + 2.0 * y3 + y4),
            y + h6 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))


@numba.njit(cache=True, error_model="numpy")
def _rk4_fine(x, y, t0, h, a0, kq, bd, db, amp, w, phase):
    """The substep [t0, t0 + h] in FINE RK4 steps (the disturbance's sine evaluated)."""
    hf = h / FINE
    for i in range(FINE):
        t = t0 + i * hf
        x, y = _rk4(x, y, hf, a0, kq, bd, db, amp * math.sin(w * t + phase),
                    amp * math.sin(w * (t + 0.5 * hf) + phase),
                    amp * math.sin(w * (t + hf) + phase))
    return x, y


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _chunk(lo, hi, mass, amp, dsin, ns, q0, v0, qd, qd_d, qd_dd, T, N, coef, ctrl, out,
           traj):
    """Runs ``lo..hi-1``: the whole closed loop, metrics into ``out[lo:hi]``.

    ``dsin[k, i]`` = sin(2 pi f (t_k + i h/2) + phase) for i = 0..2 ns (the stage times of
    the RK4 substeps of period k); ``coef`` = (g, K0, K1, F0, F1, B0i, B1i, B0d, B1d,
    offset, 2 pi f, phase); ``ctrl`` = (KP, KD, H, Gamma, b_min, model mass, u_min, u_max,
    q_lo, q_hi).
    The first ``traj.shape[0]`` runs of the batch also get their trajectory
    ``traj[i] = (q, qdot, u)`` at t_0..t_N (an empty ``traj`` for the benchmark).
    """
    g, K0, K1, F0, F1, B0i, B1i, B0d, B1d, off, w, phase = coef
    kp, kd, hh, gam, bmin, mm, u_min, u_max, q_lo, q_hi = ctrl
    n = hi - lo
    h = T / ns
    inv_mm = 1.0 / mm
    alpha = kp + kd / T
    lim = gam / alpha
    inv_T = 1.0 / T
    den = 1.0 / (inv_T + hh)
    dB0 = B0i - B0d
    dB1 = B1i - B1d
    mg = mm * g
    # structure of arrays: state, per-run constants, metric accumulators
    W = np.zeros((18, n))  # one block: the loops index one base pointer (no alias checks)
    q = W[0]
    v = W[1]
    P = W[2]
    u = W[3]
    uprev = W[4]
    im = W[5]
    am = W[6]
    sse = W[7]
    maxe = W[8]
    sae = W[9]
    tv = W[10]
    nsat = W[11]
    peakc = W[12]
    maxu = W[13]
    nout = W[14]
    cp = W[15]
    qn = W[16]
    vn = W[17]
    q[:] = q0
    v[:] = v0
    P[:] = q0  # proxy p_{-1} = the first measured position
    for j in range(n):
        im[j] = 1.0 / mass[lo + j]
        am[j] = amp[lo + j]
    for k in range(N + 1):
        r = qd[k]
        rd = qd_d[k]
        rdd = qd_dd[k]
        first = 1.0 if k > 0 else 0.0
        # the controller at t_k, batch innermost: nominal model, b guard, proxy, limits
        for j in range(n):
            qj = q[j]
            vj = v[j]
            up = 1.0 if vj >= 0.0 else 0.0
            fh = (F0 - mg - (B0d + dB0 * up) * vj - K0 * qj) * inv_mm
            bh = max((F1 - (B1d + dB1 * up) * vj - K1 * qj) * inv_mm, bmin)
            Pj = P[j]
            p0 = (kp * qj + kd * (Pj * inv_T + vj)) / alpha
            ps = (rd + Pj * inv_T + hh * r) * den
            dd = min(max(ps - p0, -lim), lim)
            cpl = min(max(alpha * dd, -gam), gam)
            P[j] = p0 + dd
            u[j] = min(max((cpl - fh - hh * vj + hh * rd + rdd) / bh, u_min), u_max)
            cp[j] = cpl
        # the metrics of sample k (a loop of its own: fewer arrays, so it vectorizes too)
        for j in range(n):
            qj = q[j]
            uj = u[j]
            cpl = cp[j]
            e = r - qj
            ae = abs(e)
            sse[j] += e * e
            maxe[j] = max(maxe[j], ae)
            sae[j] += ae
            tv[j] += first * abs(uj - uprev[j])
            uprev[j] = uj
            maxu[j] = max(maxu[j], abs(uj))
            nsat[j] += (1.0 if uj <= u_min else 0.0) + (1.0 if uj >= u_max else 0.0)
            peakc[j] = max(peakc[j], abs(cpl))
            nout[j] += (1.0 if qj < q_lo else 0.0) + (1.0 if qj > q_hi else 0.0)
        for j in range(max(0, min(n, traj.shape[0] - lo))):
            traj[lo + j, 0, k] = q[j]
            traj[lo + j, 1, k] = v[j]
            traj[lo + j, 2, k] = u[j]
        if k == N:
            break
        # the plant over [t_k, t_k + T], input held: RK4, batch innermost in each substep;
        # the new state goes to the other buffer, so a substep can be redone from the old
        for s in range(ns):
            s0 = dsin[k, 2 * s]
            s1 = dsin[k, 2 * s + 1]
            s2 = dsin[k, 2 * s + 2]
            crossed = 0
            for j in range(n):
                uj = u[j]
                mj = im[j]
                a0 = (F0 + F1 * uj) * mj - g + off
                kq = (K0 + K1 * uj) * mj
                bd = (B0d + B1d * uj) * mj
                db = (dB0 + dB1 * uj) * mj
                aj = am[j]
                y = v[j]
                x1, y1 = _rk4(q[j], y, h, a0, kq, bd, db, aj * s0, aj * s1, aj * s2)
                qn[j] = x1
                vn[j] = y1
                crossed += 1 if (y >= 0.0) != (y1 >= 0.0) else 0  # an integer sum vectorizes
            if crossed > 0:
                # the damping switched inside this substep (rare): redo those runs in
                # FINE steps, so that RK4's error at the kink stays far below 1e-8
                t0 = k * T + s * h
                for j in range(n):
                    if (v[j] >= 0.0) != (vn[j] >= 0.0):
                        uj = u[j]
                        mj = im[j]
                        qn[j], vn[j] = _rk4_fine(
                            q[j], v[j], t0, h, (F0 + F1 * uj) * mj - g + off,
                            (K0 + K1 * uj) * mj, (B0d + B1d * uj) * mj,
                            (dB0 + dB1 * uj) * mj, am[j], w, phase)
            q, qn = qn, q
            v, vn = vn, v
    n1 = N + 1.0
    for j in range(n):
        i = lo + j
        out[i, 0] = math.sqrt(sse[j] / n1)
        out[i, 1] = maxe[j]
        out[i, 2] = sae[j] * T
        out[i, 3] = tv[j] / (N * T)
        out[i, 4] = nsat[j] / n1
        out[i, 5] = peakc[j]
        out[i, 6] = maxu[j]
        out[i, 7] = nout[j]


@numba.njit(cache=True, parallel=True)
def batch(mass, amp, dsin, ns, q0, v0, qd, qd_d, qd_dd, T, N, coef, ctrl, out, traj, chunks):
    """All runs, split into ``chunks`` contiguous chunks spread over the cores."""
    B = mass.shape[0]
    size = (B + chunks - 1) // chunks
    for c in numba.prange(chunks):
        lo = c * size
        hi = min(B, lo + size)
        if lo < hi:
            _chunk(lo, hi, mass, amp, dsin, ns, q0, v0, qd, qd_d, qd_dd, T, N, coef, ctrl,
                   out, traj)


def stage_sines(T, N, ns, frequency, phase):
    """``sin(2 pi f t + phase)`` at every RK4 stage time: shape (N, 2 ns + 1)."""
    k = np.arange(N)[:, None]
    i = np.arange(2 * ns + 1)[None, :]
    t = k * T + i * (T / (2 * ns))
    return np.ascontiguousarray(np.sin(2.0 * math.pi * frequency * t + phase))


def run(plant, model_mass, gains, masses, amplitudes, ref, q0, T, N, substeps, *,
        frequency, phase=0.0, offset=0.0, v0=0.0, chunks=None, record=0):
    """Call :func:`batch` from Python objects; returns the (B, N_OUT) metrics, and with
    ``record`` > 0 also the (record, 3, N + 1) trajectories (q, qdot, u) of the first runs.

    ``plant``: a proxsmc PMA (its coefficients and limits are read, nothing else);
    ``gains`` = (KP, KD, H, Gamma, b_min); ``masses`` [kg] and ``amplitudes`` [m/s^2]
    per run; ``ref`` the (3, N + 1) reference qd, qd', qd''; ``substeps`` RK4 substeps per
    period, the same for every run; ``frequency`` [Hz], ``phase`` [rad] and ``offset``
    [m/s^2] of the sine disturbance, the same for every run.
    """
    coef = tuple(float(x) for x in (plant.g, plant.K0, plant.K1, plant.F0, plant.F1,
                                    plant.B0i, plant.B1i, plant.B0d, plant.B1d, offset,
                                    2.0 * math.pi * frequency, phase))
    q_lo, q_hi = plant.q_range
    ctrl = tuple(float(x) for x in (*gains, model_mass, plant.u_min, plant.u_max, q_lo, q_hi))
    masses = np.ascontiguousarray(masses, dtype=np.float64)
    out = np.empty((len(masses), N_OUT))
    traj = np.empty((int(record), 3, N + 1))
    if chunks is None:
        chunks = default_chunks(len(masses))
    batch(masses, np.ascontiguousarray(amplitudes, dtype=np.float64),
          stage_sines(T, N, int(substeps), frequency, phase), int(substeps), float(q0),
          float(v0), np.ascontiguousarray(ref[0]), np.ascontiguousarray(ref[1]),
          np.ascontiguousarray(ref[2]), float(T), int(N), coef, ctrl, out, traj, int(chunks))
    return (out, traj) if record else out


CHUNK_RUNS = 1024  # runs per chunk: state of a chunk stays in the L2 cache


def default_chunks(B: int) -> int:
    """A few large chunks: at least one per core, about CHUNK_RUNS runs each."""
    return max(numba.get_num_threads(), (B + CHUNK_RUNS - 1) // CHUNK_RUNS)


# -- the accuracy reference (scipy, proxsmc's own plant and controller) ------------------
def radau_closed_loop(plant, controller, ref, q0, T, N, *, amplitude, frequency, phase=0.0,
                      offset=0.0, v0=0.0, rtol=1e-10, atol=1e-12):
    """The same sampled-data loop with scipy's Radau (rtol 1e-10, atol 1e-12) per period.

    The controller is proxsmc's ``Controller.step`` (the compiled law), the plant's
    right-hand side proxsmc's ``plant.fb`` with the damping mode taken from the state at
    each evaluation, plus the sine disturbance: an independent integration of the same
    loop.  Returns (q, qdot, u) at t_0..t_N.
    """
    from scipy.integrate import solve_ivp

    c = controller.replace()
    c.reset(q0, v0)
    w = 2.0 * math.pi * frequency
    x = np.array([q0, v0], dtype=float)
    out = np.empty((3, N + 1))
    for k in range(N + 1):
        t = k * T
        uk = min(max(c.step(t, x[0], x[1], ref[0, k], ref[1, k], ref[2, k]), plant.u_min),
                 plant.u_max)
        out[:, k] = x[0], x[1], uk
        if k == N:
            break

        def rhs(s, y, uk=uk):
            f, b = plant.fb(y[0], y[1], s)
            return [y[1], f + b * uk + amplitude * math.sin(w * s + phase) + offset]

        x = solve_ivp(rhs, (t, t + T), x, method="Radau", rtol=rtol, atol=atol).y[:, -1]
    return out


def radau_replay(plant, u, q0, T, *, amplitude, frequency, phase=0.0, offset=0.0, v0=0.0,
                 rtol=1e-10, atol=1e-12):
    """The plant alone on the held inputs ``u[0..N-1]`` of a run, with scipy's Radau per
    period (the integrator's accuracy contract, as ``tests/oracle.py`` checks proxsmc's):
    returns (q, qdot) at t_0..t_N."""
    from scipy.integrate import solve_ivp

    w = 2.0 * math.pi * frequency
    x = np.array([q0, v0], dtype=float)
    out = np.empty((2, len(u)))
    out[:, 0] = x
    for k in range(len(u) - 1):
        uk = float(u[k])

        def rhs(s, y, uk=uk):
            f, b = plant.fb(y[0], y[1], s)
            return [y[1], f + b * uk + amplitude * math.sin(w * s + phase) + offset]

        x = solve_ivp(rhs, (k * T, (k + 1) * T), x, method="Radau", rtol=rtol,
                      atol=atol).y[:, -1]
        out[:, k + 1] = x
    return out
