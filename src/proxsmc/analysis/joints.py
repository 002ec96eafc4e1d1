"""Theorems 1 and 2 on an n-joint robot's trajectories (``verify`` of a robot scenario).

With an exact model the model term makes each joint a double integrator driven by its
law, ``q_i'' = a_i + (M^-1 d)_i`` (:mod:`proxsmc.laws.joints`), so the paper's proof runs
joint by joint and the Lyapunov function of the robot is the sum of the joints'

    V = sum_i [ m_p sigma_p,i^2 / 2 + sigma_q,i^2 / 2 + (K_P,i + H K_D,i)(p_i - q_i)^2 / 2 ],

with the rate (eq. 20 summed, plus the supply of eq. 23)

    V' = -S - sum_i K_D,i (p_i' - q_i')^2 - sum_i H K_P,i (p_i - q_i)^2 + y . d_tilde,

``y = -sigma_q``, ``d_tilde = M(q)^-1 d`` the disturbance as the joints' accelerations, and
the switching term ``S = sum_i Gamma_i |sigma_p,i|`` for the box proxy or
``S = Gamma ||sigma_p||`` for the ball (the set-valued force ``Gamma Sgn(sigma_p)`` with
the vector ``Sgn``: ``sigma_p . Gamma Sgn(sigma_p) = Gamma ||sigma_p||``).  The checks and
their tolerances are those of :mod:`.certificate` (V non-increasing, the identity's defect
vanishing with T, the storage balance); the continuous-time checks are not built for
robots (not applicable, said so).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..controllers import EPSMC
from .checks import (
    _TITLES,
    NA,
    Check,
    VerifyReport,
    _check_identity,
    _check_increase,
    _check_passivity,
    _reference_jumps,
)
from .lyapunov import Gains, Terms, identity_defect, lyapunov_terms, passivity_balance

__all__ = ["verify_joints", "joint_terms"]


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
    put("exact_state", True, "")  # (robots have no sensor model yet)
    put("velocity_measured", True, "")
    inv = sum(int(np.count_nonzero(r["invalid"])) for r in results)
    put("no_faults", inv == 0, f"{inv} joint samples with a refused measurement" if inv else "")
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


def verify_joints(sc, levels: int, runner=None, keep_series: bool = False) -> VerifyReport:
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
    why = "not built for n-joint robots yet (the continuous loop (11) of each joint)"
    checks += [Check(n, _TITLES[n], NA, why) for n in ("continuous.convergence",
                                                        "continuous.identity")]
    series: dict[str, Any] = {}
    if keep_series:
        series.update(periods=periods, terms=terms, defect20=d20, defect23=d23, balance=bal,
                      results=results)
    return VerifyReport(name, f"{ctrl.type_name} ({run.proxy} proxy)", periods, a, checks,
                        series)
