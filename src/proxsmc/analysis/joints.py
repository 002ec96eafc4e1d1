"""Theorems 1 and 2 on an n-joint robot's trajectories (``verify`` of a robot scenario).

With an exact model the model term makes each joint a double integrator driven by its
law, ``q_i'' = a_i + (M^-1 d)_i`` (:mod:`proxsmc.engine.joints`), so the paper's proof runs
joint by joint and the Lyapunov function of the robot is the sum of the joints'

    V = sum_i [ m_p sigma_p,i^2 / 2 + sigma_q,i^2 / 2 + (K_P,i + H K_D,i)(p_i - q_i)^2 / 2 ],

with the rate (eq. 20 summed, plus the supply of eq. 23)

    V' = -S - sum_i K_D,i (p_i' - q_i')^2 - sum_i H K_P,i (p_i - q_i)^2 + y . d_tilde,

``y = -sigma_q``, ``d_tilde = M(q)^-1 d`` the disturbance as the joints' accelerations, and
the switching term ``S = sum_i Gamma_i |sigma_p,i|`` for the box proxy or
``S = Gamma ||sigma_p||`` for the ball (the set-valued force ``Gamma Sgn(sigma_p)`` with
the vector ``Sgn``: ``sigma_p . Gamma Sgn(sigma_p) = Gamma ||sigma_p||``).  The checks and
their tolerances are those of :mod:`.certificate` (V non-increasing, the identity's defect
vanishing with T, the storage balance), and so are the continuous-time checks: the robot's
continuous closed loop (:func:`continuous_joints`: each joint's law (11), the ball's as the
projection of the same argument onto the unit ball) is the limit the sampled loop converges
to, and along it the identity holds pointwise with the exact rate of V.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from ..controllers import EPSMC
from .checks import (
    _TITLES,
    CONTINUOUS_NEEDS,
    FAIL,
    MIN_ORDER,
    NA,
    PASS,
    TOL_POINTWISE,
    Check,
    VerifyReport,
    _broken,
    _check_identity,
    _check_increase,
    _check_passivity,
    _fmt,
    _reference_jumps,
    _shrinks,
)
from .lyapunov import Gains, Terms, identity_defect, lyapunov_terms, passivity_balance

__all__ = ["verify_joints", "joint_terms", "continuous_joints"]


def _joint_data(res, i: int, dtil: np.ndarray) -> dict[str, np.ndarray]:
    k = f"_{i + 1}"
    d = res.data
    return {"t": d["t"], "sigma_p": d["sigma_p" + k], "sigma_q": d["sigma_q" + k],
            "p": d["p" + k], "q": d["q" + k], "p_dot": d["p_dot" + k], "qdot": d["qdot" + k],
            "d": dtil[:, i]}


def joint_terms(res, run) -> Terms:
    """The robot's V and the terms of its rate, summed over the joints (see the module)."""
    D = res["d"]
    if np.any(D != 0.0):
        Q = res["q"]
        dtil = np.array([np.linalg.solve(run.plant.mass(Q[k]), D[k]) for k in range(len(Q))])
    else:
        dtil = np.zeros_like(D)
    parts = [lyapunov_terms(_joint_data(res, i, dtil), Gains.of(c))
             for i, c in enumerate(run.controllers)]
    switching = sum(p.switching for p in parts)
    if run.proxy == "ball":
        sp = res["sigma_p"]
        switching = run.controllers[0].Gamma * np.sqrt(np.sum(sp * sp, axis=1))
    return Terms(t=parts[0].t, V1=sum(p.V1 for p in parts), V2=sum(p.V2 for p in parts),
                 V3=sum(p.V3 for p in parts), switching=switching,
                 damping=sum(p.damping for p in parts),
                 stiffness=sum(p.stiffness for p in parts),
                 supply=sum(p.supply for p in parts))


def _assumptions(sc, results) -> dict[str, dict[str, Any]]:
    run = sc.run()
    out: dict[str, dict[str, Any]] = {}

    def put(name, holds, detail=""):
        out[name] = {"holds": bool(holds), "detail": detail}

    c = run.controllers[0]
    put("controller", isinstance(c, EPSMC),
        "" if isinstance(c, EPSMC) else f"controller is '{c.type_name}'")
    est = getattr(c, "estimator", "model")
    put("model_based", est == "model",
        "" if est == "model" else f"estimator = '{est}': f + d is estimated online")
    same = (type(run.plant) is type(run.model) and run.plant.to_dict() == run.model.to_dict())
    diff = [k for k, v in run.model.to_dict().items() if run.plant.to_dict().get(k) != v]
    put("exact_model", same, "" if same else "model differs from plant in " + ", ".join(diff))
    sat = sum(int(np.count_nonzero(r["saturated"])) for r in results)
    put("no_saturation", sat == 0, f"{sat} saturated joint samples in {len(results)} runs"
        if sat else "")
    put("b_not_clamped", True, "")  # (each joint's model is b_hat = 1: never clamped)
    meas = sum(int(np.count_nonzero(~((r["q_meas"] == r["q"]) & (r["qdot_meas"] == r["qdot"]))))
               for r in results)
    put("exact_state", meas == 0, f"{meas} joint samples where the measured state differs "
        "from the true one" if meas else "")
    vel = sorted({s.velocity for s in run.sensors} - {"true"})
    put("velocity_measured", not vel, "" if not vel else
        f"sensor velocity = '{vel[0]}': each joint's law reads an estimate of q' that lags it "
        f"by about {max(s.lag(run.T) for s in run.sensors):.3g} s")
    inv = sum(int(np.count_nonzero(r["invalid"])) for r in results)
    hit = sum(int(np.count_nonzero(r["faults"])) for r in results)
    parts = [f"{n_} joint samples {what}" for n_, what in
             ((hit, "with an injected fault"), (inv, "with a refused measurement")) if n_]
    put("no_faults", not parts, "; ".join(parts))
    fin = all(np.all(np.isfinite(r["q"])) for r in results)
    put("finite", fin, "" if fin else "a run diverged")
    d0 = results[0].data
    jumps = sum(_reference_jumps({"t": d0["t"], "qd": d0[f"qd_{i + 1}"],
                                  "qd_dot": d0[f"qd_dot_{i + 1}"],
                                  "qd_ddot": np.gradient(d0[f"qd_dot_{i + 1}"], d0["t"])})
                for i in range(run.n))
    put("smooth_reference", jumps == 0,
        f"{jumps} sample intervals where a joint's qd or qd' jumps" if jumps else "")
    dmax = max(float(np.max(np.abs(r["d"]))) for r in results)
    put("d_zero", dmax == 0.0, f"max |d| = {dmax:.3g} N m" if dmax else "")
    return out


def continuous_joints(run, t_eval, rtol: float = 1e-8, atol: float = 1e-11,
                      max_step: float | None = None):
    """The robot's continuous closed loop at the times ``t_eval``, integrated by Radau: each
    joint's massless proxy by law (11), ``p' = -Xw + Y s`` with ``Xw = (K_P (p - q) - K_D q')
    / K_D``, ``Y = Gamma / K_D``, ``s = sat((z + Xw) / Y)`` (box) or the projection of the
    vector ``(z + Xw) / Y`` onto the unit ball (ball: the solution of ``f in Gamma
    Sgn(sigma_p)`` with the vector Sgn, as :func:`proxsmc.engine.controllers.ball_sgn_solve`),
    ``z = qd' + H (qd - p)``; the commands ``a = Gamma s - H q' + H qd' + qd''`` (eq. 6 on
    each joint's double integrator) through the model term, the torque limits, and the
    robot.  Returns ``(result, V_dot, ok)``: a :class:`proxsmc.robot.JointResult` with the
    columns :func:`joint_terms` reads, the exact rate of V from the vector field, and
    whether the integration succeeded."""
    from ..robot import JointResult

    n = run.n
    cs = run.controllers
    KP, KD, H, G = (np.array([float(getattr(c, k)) for c in cs])
                    for k in ("KP", "KD", "H", "Gamma"))
    Y = G / KD
    lo, hi = run.plant.limits
    ball = run.proxy == "ball"

    def law(t, x):
        q, v, p = x[:n], x[n:2 * n], x[2 * n:]
        R = np.array([[float(a[0]) for a in r.evaluate(np.array([t]))]
                      for r in run.references])
        qd, qd1, qd2 = R[:, 0], R[:, 1], R[:, 2]
        xw = (KP * (p - q) - KD * v) / KD  # eq. (9)
        w = (qd1 + H * (qd - p) + xw) / Y
        if ball:
            s = w / max(1.0, float(np.sqrt(w @ w)))
        else:
            s = np.clip(w, -1.0, 1.0)
        pdot = -xw + Y * s  # eq. (11)
        a = G * s - H * v + H * qd1 + qd2  # eq. (6), f_hat = 0, b_hat = 1
        u_cmd = run.model.torque(q, v, a)
        u = np.clip(u_cmd, lo, hi)
        d = np.array([float(dist(t)) for dist in run.disturbances])
        qdd = run.plant.accel(q, v, u + d)
        return dict(qd=qd, qd_dot=qd1, qd_ddot=qd2, p_dot=pdot, coupling=G * s, u=u, d=d,
                    qddot=qdd, saturated=(u != u_cmd).astype(float))

    def rhs(t, x):
        w = law(t, x)
        return np.concatenate([x[n:2 * n], w["qddot"], w["p_dot"]])

    t_eval = np.asarray(t_eval, dtype=float)
    t_end = float(t_eval[-1])
    sol = solve_ivp(rhs, (0.0, t_end), np.concatenate([run.q0, run.qdot0, run.q0]),
                    method="Radau", rtol=rtol, atol=atol, t_eval=t_eval,
                    max_step=max_step or t_end / 200.0)
    m = sol.y.shape[1]
    ok = bool(sol.status == 0 and m == len(t_eval) and np.all(np.isfinite(sol.y)))
    rows = [law(sol.t[k], sol.y[:, k]) for k in range(m)]
    data: dict[str, np.ndarray] = {"t": sol.t}
    vdot = np.zeros(m)
    for i in range(n):
        col = {key: np.array([r[key][i] for r in rows]) for key in rows[0]}
        q, v, p = sol.y[i], sol.y[n + i], sol.y[2 * n + i]
        k = f"_{i + 1}"
        data.update({"q" + k: q, "qdot" + k: v, "p" + k: p, "p_dot" + k: col["p_dot"],
                     "qd" + k: col["qd"], "qd_dot" + k: col["qd_dot"], "u" + k: col["u"],
                     "coupling" + k: col["coupling"], "d" + k: col["d"],
                     "saturated" + k: col["saturated"]})
        data["sigma_p" + k] = col["qd_dot"] - col["p_dot"] + H[i] * (col["qd"] - p)  # (2)
        data["sigma_q" + k] = col["qd_dot"] - v + H[i] * (col["qd"] - q)  # (3)
        sq_rate = col["qd_ddot"] - col["qddot"] + H[i] * (col["qd_dot"] - v)
        vdot += data["sigma_q" + k] * sq_rate + (KP[i] + H[i] * KD[i]) * (p - q) * (
            col["p_dot"] - v)
    return JointResult(data=data, metrics={}, n=n), vdot, ok


def _check_continuous_joints(a, run, periods, results) -> list[Check]:
    names = ("continuous.convergence", "continuous.identity")
    why = _broken(a, CONTINUOUS_NEEDS)
    if not why and any(c.m_p != 0.0 for c in run.controllers):
        why = "the continuous law (11) is for a massless proxy; m_p > 0"
    if not why and not all(c.KD > 0.0 for c in run.controllers):
        why = "the continuous law (11) divides by K_D; K_D = 0"
    if why:
        return [Check(n, _TITLES[n], NA, why) for n in names]
    cont, vdot, ok = continuous_joints(run, results[0].time)
    if not ok:
        return [Check(n, _TITLES[n], FAIL, "the Radau integration of the continuous loop "
                      "failed") for n in names]
    errs = [float(np.max(np.abs(r["q"][::2**j] - cont["q"]))) for j, r in enumerate(results)]
    order, shrinks = _shrinks(errs, periods)
    conv = Check(names[0], _TITLES[names[0]], PASS if shrinks and errs[-1] < errs[0] else FAIL,
                 f"max |q_T - q_cont| over the joints = {_fmt(errs[0])} at T = "
                 f"{periods[0]:g} s, {_fmt(errs[-1])} at T = {periods[-1]:g} s (rad); fitted "
                 f"order {_fmt(order)} (at least {MIN_ORDER:g})",
                 {"max_error_q": errs, "order": order})
    sat = int(np.count_nonzero(cont["saturated"]))
    why2 = _broken(a, ("exact_model",))
    if not why2 and sat:
        why2 = (f"the certificate does not apply: the continuous loop's torque is at a limit "
                f"at {sat} of its joint samples")
    terms = joint_terms(cont, run)
    res = vdot - (terms.rate + terms.supply)
    scale = float(np.max(terms.size)) if terms.size.size else 0.0
    mx = float(np.max(np.abs(res))) / scale if scale > 0 else math.nan
    vals = {"residual_max": mx, "tolerance": TOL_POINTWISE}
    if why2:
        return [conv, Check(names[1], _TITLES[names[1]], NA, why2, vals)]
    good = math.isfinite(mx) and mx <= TOL_POINTWISE
    return [conv, Check(names[1], _TITLES[names[1]], PASS if good else FAIL,
                        f"max |V' - rhs of (23)| along the continuous loop, relative to the "
                        f"terms: {_fmt(mx)} (tolerance {TOL_POINTWISE:g})", vals)]


def verify_joints(sc, levels: int, runner=None, keep_series: bool = False,
                  continuous: bool = True) -> VerifyReport:
    """:func:`proxsmc.analysis.verify` of a robot scenario (see the module)."""
    run = sc.run()
    runner = runner or (lambda s: s.run().simulate())
    T0 = float(run.T)
    periods = [T0 / 2**j for j in range(levels)]
    name = str(sc.source)
    ctrl = run.controllers[0]
    results = [runner(sc if j == 0 else sc.with_values({"controller.T": T}))
               for j, T in enumerate(periods)]
    a = _assumptions(sc, results)
    if not isinstance(ctrl, EPSMC):
        reason = f"the certificate does not apply: the theorems are for epsmc, not " \
                 f"'{ctrl.type_name}'"
        checks = [Check(n, t, NA, reason) for n, t in _TITLES.items()]
        return VerifyReport(name, ctrl.type_name, periods[:1], a, checks)
    terms = [joint_terms(r, res_run) for r, res_run in
             zip(results, [run] + [sc.with_values({"controller.T": T}).run()
                                   for T in periods[1:]], strict=True)]
    d20 = [identity_defect(tm, with_supply=False) for tm in terms]
    d23 = [identity_defect(tm, with_supply=True) for tm in terms]
    bal = [passivity_balance(tm, stride=2**j) for j, tm in enumerate(terms)]
    checks = [_check_increase(a, periods, d20), _check_identity(a, periods, d20),
              _check_passivity(a, periods, d23, bal)]
    if continuous:
        checks += _check_continuous_joints(a, run, periods, results)
    series: dict[str, Any] = {}
    if keep_series:
        series.update(periods=periods, terms=terms, defect20=d20, defect23=d23, balance=bal,
                      results=results)
    return VerifyReport(name, f"{ctrl.type_name} ({run.proxy} proxy)", periods, a, checks,
                        series)
