"""``verify``: the paper's Theorems 1 and 2 checked on trajectories, with numbers.

A scenario is simulated at its sample period ``T`` and at ``T/2, T/4, ...``
(the *ladder*).  On each run:

- Theorem 1 (d = 0): V of eq. (12)-(15) must not increase between samples,
  and its finite-difference rate must match eq. (20); the defect is a
  discretisation error of the sampled-data loop and must vanish as T shrinks;
- Theorem 2: the storage balance ``V(t_k) - V(0) <= integral_0^{t_k} y d``,
  ``y = -sigma_q``, at every sample;
- the discrete controller must converge to the continuous law (11)
  (:mod:`.continuous`), and along that continuous loop the identity (23) must
  hold pointwise with the exact rate of V.

The theorems assume the paper's controller, an exact model (f and b known),
an unsaturated input, exact state measurement and, for Theorem 1, d = 0.
Where a run breaks an assumption, the check is *not applicable*, with the
reason; it is never reported as a pass.

Pass criteria and why (all figures relative to the size of the terms):

- ``V non-increasing``: the worst rate of increase of V between samples at the
  scenario's own T is at most ``TOL_INCREASE`` (1 %) of the peak dissipation
  rate.  A loop that violates (20) makes V grow at a rate comparable to the
  terms themselves.
- ``identity (20)`` / ``(23)``: at the finest T the integrated defect is at most
  ``TOL_IDENTITY`` (5 %) of the integrated terms, *and* it falls with T at a
  fitted order of at least ``MIN_ORDER`` (0.5).  The sampled-data loop is
  first-order consistent with the continuous one (measured order ~1), so a
  correct loop passes both; a wrong law leaves an O(1) defect that does not fall.
- ``passivity``: the smallest margin at the finest T is at least ``-tol``, with
  ``tol`` the a-posteriori discretisation error of that margin, estimated as
  the change of the margin between the two finest periods (Richardson: for a
  first-order quantity the error at T/2 is about the change from T to T/2);
  and the defect of (23) passes as above.
- ``convergence to (11)``: the largest position difference to the continuous
  loop falls with T at a fitted order of at least ``MIN_ORDER``.
- ``continuous identity``: along the continuous loop the pointwise residual of
  (23) with the exact rate of V is at most ``TOL_POINTWISE`` (1e-9, rounding).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from ..controllers import EPSMC
from ..params import ParameterError
from .checks import (  # noqa: F401  (re-exported: the names callers import from here)
    _TITLES,
    ASSUMPTIONS,
    CONTINUOUS_NEEDS,
    FAIL,
    MIN_ORDER,
    NA,
    PASS,
    THEOREM1_NEEDS,
    THEOREM2_NEEDS,
    TOL_IDENTITY,
    TOL_INCREASE,
    TOL_POINTWISE,
    Check,
    VerifyReport,
    _broken,
    _check_identity,
    _check_increase,
    _check_passivity,
    _fmt,
    _jsonable,
    _reference_jumps,
    _shrinks,
)
from .continuous import continuous_closed_loop, pointwise_identity
from .lyapunov import Gains, fit_order, identity_defect, lyapunov_terms, passivity_balance

__all__ = ["verify", "VerifyReport", "Check", "assumptions_of", "PASS", "FAIL", "NA",
           "TOL_INCREASE", "TOL_IDENTITY", "MIN_ORDER", "TOL_POINTWISE"]


# ---------------------------------------------------------------------------------------
def _any(data, name) -> int:
    col = data.get(name)
    if col is None:
        return 0
    col = np.asarray(col, dtype=float)
    return int(np.count_nonzero(np.nan_to_num(col, nan=0.0)))


def assumptions_of(scenario, results) -> dict[str, dict[str, Any]]:
    """Which assumptions of the theorems hold, over every run of the ladder (with details)."""
    run = scenario.run()
    out: dict[str, dict[str, Any]] = {}

    def put(name, holds, detail=""):
        out[name] = {"holds": bool(holds), "detail": detail}

    c = run.controller
    law = "" if isinstance(c, EPSMC) else f"controller is '{c.type_name}'"
    if type(c).verify_detail:  # what the law lacks for the theorems (its class says)
        law += f" ({type(c).verify_detail})"
    put("controller", isinstance(c, EPSMC), law)
    est = getattr(c, "estimator", "model")
    put("model_based", est == "model",
        "" if est == "model" else f"estimator = '{est}': f + d is estimated online, so the "
        "exact-model cancellation of eq. (6) that eq. (17)-(20) use does not hold")
    same = (type(run.plant) is type(run.model)
            and np.array_equal(run.plant.to_array(), run.model.to_array())
            and run.plant.compiled and run.model.compiled
            and (run.plant.u_min, run.plant.u_max) == (run.model.u_min, run.model.u_max))
    detail = ""
    if not same:
        diff = [k for k, v in run.model.to_dict().items() if run.plant.to_dict().get(k) != v]
        detail = ("model differs from plant in " + ", ".join(diff)) if diff else \
            "model is not known to equal the plant"
    load = getattr(getattr(run, "faults", None), "load_change", None)
    if load is not None:
        same, detail = False, "a load change alters the plant during the run"
    put("exact_model", same, detail)
    n = len(results)
    totals = {k: sum(_any(r.data, k) for r in results) for k in
              ("saturated", "b_clamped", "faults", "invalid")}
    put("no_saturation", totals["saturated"] == 0,
        f"{totals['saturated']} saturated samples in {n} runs" if totals["saturated"] else "")
    put("b_not_clamped", totals["b_clamped"] == 0,
        f"{totals['b_clamped']} clamped samples" if totals["b_clamped"] else "")
    meas = 0
    for r in results:
        d = r.data
        if "q_meas" in d:
            meas += int(np.count_nonzero(~((d["q_meas"] == d["q"])
                                           & (d["qdot_meas"] == d["qdot"]))))
    put("exact_state", meas == 0,
        f"{meas} samples where the measured state differs from the true one" if meas else "")
    vel = run.sensor.velocity
    put("velocity_measured", vel == "true",
        "" if vel == "true" else f"sensor velocity = '{vel}': the law reads an estimate of q' "
        f"that lags it by about {run.sensor.lag(run.T):.3g} s")
    lag = 0
    for r in results:
        if "u_plant" in r.data:
            lag += int(np.count_nonzero(r.data["u_plant"] != r.data["u"]))
    parts = [f"{n_} samples {what}" for n_, what in
             ((totals["faults"], "with an injected fault"),
              (totals["invalid"], "with a refused measurement"),
              (lag, "where the plant's input lags the command")) if n_]
    put("no_faults", not parts, "; ".join(parts))
    fin = all(np.all(np.isfinite(r.data["q"])) for r in results)
    put("finite", fin, "" if fin else "a run diverged")
    jumps = _reference_jumps(results[0].data)
    put("smooth_reference", jumps == 0,
        f"{jumps} sample intervals where qd or qd' jumps" if jumps else "")
    dmax = max(float(np.max(np.abs(r.data["d"]))) for r in results)
    put("d_zero", dmax == 0.0, f"max |d| = {dmax:.3g}" if dmax else "")
    return out


def verify(scenario, levels: int = 4, continuous: bool = True,
           runner: Callable | None = None, keep_series: bool = False) -> VerifyReport:
    """Check Theorems 1 and 2 on a scenario (a loaded :class:`proxsmc.Scenario`, a path
    or a shipped example name), at its T and ``levels - 1`` halvings of it.

    ``runner(scenario) -> SimulationResult`` simulates (default :func:`proxsmc.simulate`).
    ``keep_series`` keeps the per-sample series (V, defect, margin...) in ``report.series``
    for figures.
    """
    from ..scenario import load_scenario
    from ..simulate import simulate

    if isinstance(levels, bool) or not isinstance(levels, int) or levels < 2:
        raise ParameterError(f"levels must be an integer >= 2 (T and at least one halving), "
                             f"got {levels!r}")
    sc = load_scenario(scenario)
    if sc.joints:  # an n-joint robot: the sum of the joints' V (proxsmc.analysis.joints)
        from .joints import verify_joints

        return verify_joints(sc, levels, runner=runner, keep_series=keep_series,
                             continuous=continuous)
    runner = runner or simulate
    run = sc.run()
    ctrl = run.controller
    T0 = float(ctrl.T)
    periods = [T0 / 2**j for j in range(levels)]
    name = str(getattr(sc, "source", scenario))
    if not isinstance(ctrl, EPSMC):
        a = assumptions_of(sc, [runner(sc)])
        reason = _broken(a, ("controller", "model_based", "velocity_measured"))
        checks = [Check(n, t, NA, reason) for n, t in _TITLES.items()]
        return VerifyReport(name, ctrl.type_name, periods[:1], a, checks)
    results = [runner(sc if j == 0 else sc.with_values({"controller.T": T}))
               for j, T in enumerate(periods)]
    a = assumptions_of(sc, results)
    gains = Gains.of(ctrl)
    terms = [lyapunov_terms(r.data, gains) for r in results]
    d20 = [identity_defect(tm, with_supply=False) for tm in terms]
    d23 = [identity_defect(tm, with_supply=True) for tm in terms]
    bal = [passivity_balance(tm, stride=2**j) for j, tm in enumerate(terms)]
    checks = [_check_increase(a, periods, d20), _check_identity(a, periods, d20),
              _check_passivity(a, periods, d23, bal)]
    series: dict[str, Any] = {}
    if continuous:
        checks.extend(_check_continuous(a, run, gains, periods, results, series))
    if keep_series:
        series.update(periods=periods, gains=gains, terms=terms, defect20=d20, defect23=d23,
                      balance=bal, results=results)
    return VerifyReport(name, ctrl.type_name, periods, a, checks, series)


def _check_continuous(a, run, gains, periods, results, series) -> list[Check]:
    names = ("continuous.convergence", "continuous.identity")
    why = _broken(a, CONTINUOUS_NEEDS)
    if not why and gains.m_p != 0.0:
        why = "the continuous law (11) is for a massless proxy; m_p > 0"
    if not why and not gains.KD > 0.0:
        why = "the continuous law (11) divides by K_D; K_D = 0"
    if why:
        return [Check(n, _TITLES[n], NA, why) for n in names]
    t0 = results[0].data["t"]
    cont = continuous_closed_loop(run, t0)
    series["continuous"] = cont
    if not cont.info["ok"]:
        reason = f"the Radau integration of the continuous loop failed: {cont.message}"
        return [Check(n, _TITLES[n], FAIL, reason) for n in names]
    errs_q, errs_p = [], []
    for j, r in enumerate(results):
        step = 2**j
        q = r.data["q"][::step]
        p = r.data["p"][::step]
        errs_q.append(float(np.max(np.abs(q - cont.data["q"]))))
        errs_p.append(float(np.max(np.abs(p - cont.data["p"]))))
    order, shrinks = _shrinks(errs_q, periods)
    ok = shrinks and errs_q[-1] < errs_q[0]
    conv = Check(names[0], _TITLES[names[0]], PASS if ok else FAIL,
                 f"max |q_T - q_cont| = {_fmt(errs_q[0])} at T = {periods[0]:g} s, "
                 f"{_fmt(errs_q[-1])} at T = {periods[-1]:g} s (q-unit); fitted order "
                 f"{_fmt(order)} (at least {MIN_ORDER:g})",
                 {"max_error_q": errs_q, "max_error_p": errs_p, "order": order,
                  "order_p": fit_order(periods, errs_p), "nfev": cont.nfev,
                  "radau_rtol": cont.info["rtol"], "radau_atol": cont.info["atol"]})
    sat = int(np.count_nonzero(cont.data["saturated"])) + int(
        np.count_nonzero(cont.data["b_clamped"]))
    why2 = _broken(a, ("exact_model",))
    if not why2 and sat:
        why2 = (f"the certificate does not apply: the continuous loop saturates or clamps "
                f"b_hat at {sat} of its output times")
    pw = pointwise_identity(cont, gains)
    vals = {"residual_max": pw["residual_max"], "tolerance": TOL_POINTWISE}
    if why2:
        ident = Check(names[1], _TITLES[names[1]], NA, why2, vals)
    else:
        ok2 = math.isfinite(pw["residual_max"]) and pw["residual_max"] <= TOL_POINTWISE
        ident = Check(names[1], _TITLES[names[1]], PASS if ok2 else FAIL,
                      f"max |V' - rhs of (23)| along the continuous loop, relative to the "
                      f"terms: {_fmt(pw['residual_max'])} (tolerance {TOL_POINTWISE:g})", vals)
    return [conv, ident]
