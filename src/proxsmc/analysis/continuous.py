"""The continuous-time closed loop of the paper: plant (1), actuator command (6), proxy law (11).

With a massless proxy the proxy rate is the algebraic saturated law (11)::

    p' = -Xw + Y sat((z + Xw) / Y),   Xw = (K_P (p - q) - K_D q') / K_D,
    Y = Gamma / K_D,                  z = qd' + H (qd - p)          (eq. 9)

so that the coupling ``K_P (p - q) + K_D (p' - q') = Gamma sat(...)`` is the
proxy's sliding-mode force, bounded by Gamma.  The state ``(q, q', p)`` is
integrated with scipy's Radau (stiff: ``K_P / K_D`` can be 3e5 1/s) using the
plant's and the nominal model's own ``fb`` and the same reference and
disturbance as the sampled run.  This is the limit the discrete controller
converges to as ``T -> 0``; along it the identity (20)/(23) can be checked
pointwise with the exact rate of V.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from ..controllers import EPSMC
from ..engine import controllers as LC
from ..engine import plants as LP
from ..params import ParameterError

__all__ = ["ContinuousRun", "continuous_closed_loop"]


@dataclass
class ContinuousRun:
    """The continuous closed loop at the requested times (signals named as ``proxsmc.COLUMNS``).

    ``data`` also holds ``V_dot``: the exact rate of V from the vector field
    (m_p = 0: ``sigma_q sigma_q' + (K_P + H K_D)(p - q)(p' - q')``).
    """

    data: dict[str, np.ndarray]
    nfev: int
    status: int
    message: str
    info: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == 0


def _fb(plant):
    """``(q, v, t) -> (f, b)`` of a plant; compiled plants bypass the per-call bookkeeping."""
    if not plant.compiled:
        return plant.fb
    pp = plant.to_array()
    ptype = plant.ptype

    def fb(q, v, t):
        mode = LP.mode_of(LP.plant_switch(ptype, q, v, pp))
        return LP.plant_fb(ptype, q, v, t, mode, pp)

    return fb


def continuous_closed_loop(run, t_eval, rtol: float = 1e-8, atol: float = 1e-11,
                           max_step: float | None = None) -> ContinuousRun:
    """Integrate the continuous closed loop of a prepared run (:class:`proxsmc.simulate.Run`).

    Parameters
    ----------
    run : Run
        A prepared run (``Scenario.run()``) whose controller is an EPSMC with ``m_p = 0``
        and ``K_D > 0``.  Its sample period is not used.
    t_eval : array
        Times [s] at which the solution is returned.
    rtol, atol : float
        Radau tolerances (atol in the state's units: q-unit, q-unit/s, q-unit).  The
        defaults put the PMA position within about 1e-11 m of a 1e-11/1e-14 solution,
        five orders below the discrete-to-continuous differences that verify measures.
    max_step : float, optional
        Largest Radau step [s] (default: duration / 200), so that no feature of the
        reference or disturbance is stepped over.
    """
    c = run.controller
    if not isinstance(c, EPSMC):
        raise ParameterError(f"the continuous law (11) is the extended PSMC's; controller is "
                             f"'{c.type_name}'")
    if c.m_p != 0.0:
        raise ParameterError("the continuous law (11) is for a massless proxy (m_p = 0)")
    if not c.KD > 0.0:
        raise ParameterError("the continuous law (11) needs K_D > 0 (it divides by K_D)")
    KP, KD, H, G = float(c.KP), float(c.KD), float(c.H), float(c.Gamma)
    carr = c.to_array()
    bsign, bmin = carr[LC.C_BSIGN], carr[LC.C_BMIN]
    u_lo = max(run.model.u_min, run.plant.u_min)
    u_hi = min(run.model.u_max, run.plant.u_max)
    plant_fb, model_fb = _fb(run.plant), _fb(run.model)
    ref, dist = run.reference, run.disturbance
    Y = G / KD

    def law(t, q, v, p):
        qd, qd1, qd2 = (float(a[0]) for a in ref.evaluate(np.array([t])))
        xw = (KP * (p - q) - KD * v) / KD  # eq. (9)
        z = qd1 + H * (qd - p)
        s = min(max((z + xw) / Y, -1.0), 1.0) if Y > 0.0 else 0.0
        pdot = -xw + Y * s  # eq. (11)
        fh, bh_raw = model_fb(q, v, t)
        bh, clamped = LC.guard_b(bh_raw, bsign, bmin)
        u_cmd = (G * s - fh - H * v + H * qd1 + qd2) / bh  # eq. (6)
        u = min(max(u_cmd, u_lo), u_hi)
        f, b = plant_fb(q, v, t)
        d = float(dist(t))
        qdd = f + b * u + d  # eq. (1)
        return dict(qd=qd, qd_dot=qd1, qd_ddot=qd2, p_dot=pdot, coupling=G * s, u=u, d=d,
                    qddot=qdd, saturated=float(u != u_cmd), b_clamped=float(clamped))

    def rhs(t, x):
        q, v, p = x
        w = law(t, q, v, p)
        return [v, w["qddot"], w["p_dot"]]

    t_eval = np.asarray(t_eval, dtype=float)
    t_end = float(t_eval[-1])
    sol = solve_ivp(rhs, (0.0, t_end), [run.q0, run.qdot0, run.q0], method="Radau", rtol=rtol,
                    atol=atol, t_eval=t_eval, max_step=max_step or t_end / 200.0)
    n = sol.y.shape[1]
    cols = ("qd", "qd_dot", "qd_ddot", "p_dot", "coupling", "u", "d", "qddot", "saturated",
            "b_clamped")
    data = {"t": sol.t, "q": sol.y[0], "qdot": sol.y[1], "p": sol.y[2]}
    data.update({k: np.empty(n) for k in cols})
    for i in range(n):
        w = law(sol.t[i], sol.y[0, i], sol.y[1, i], sol.y[2, i])
        for k in cols:
            data[k][i] = w[k]
    q, v, p = data["q"], data["qdot"], data["p"]
    data["e"] = data["qd"] - q
    data["sigma_p"] = data["qd_dot"] - data["p_dot"] + H * (data["qd"] - p)  # eq. (2)
    data["sigma_q"] = data["qd_dot"] - v + H * (data["qd"] - q)  # eq. (3)
    sq_rate = data["qd_ddot"] - data["qddot"] + H * (data["qd_dot"] - v)
    data["V_dot"] = data["sigma_q"] * sq_rate + (KP + H * KD) * (p - q) * (data["p_dot"] - v)
    return ContinuousRun(data=data, nfev=int(sol.nfev), status=int(sol.status),
                         message=str(sol.message),
                         info=dict(rtol=rtol, atol=atol, t_end=t_end,
                                   ok=bool(sol.status == 0 and n == len(t_eval)
                                           and np.all(np.isfinite(sol.y)))))


def pointwise_identity(cont: ContinuousRun, gains) -> dict:
    """Residual of (23) (which is (20) when d = 0) along the continuous solution, exact rate.

    ``residual_max = max |V' - rhs| / max (sum of |terms|)``.
    """
    from .lyapunov import lyapunov_terms

    terms = lyapunov_terms(cont.data, gains)
    rhs = terms.rate + terms.supply
    res = cont.data["V_dot"] - rhs
    scale = float(np.max(terms.size)) if terms.size.size else 0.0
    mx = float(np.max(np.abs(res))) / scale if scale > 0 else math.nan
    return dict(residual=res, residual_max=mx, scale_max=scale)
