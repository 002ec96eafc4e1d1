"""``proxsmc.identify`` (the function): grey-box fit of a plant's parameters to measured records."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from ..params import ParameterError, suggest
from ..plants import PLANTS, Plant, make_plant
from .data import Experiment, IdentificationError, experiment_from_arrays, load_experiment
from .diagnostics import check_input_varies, check_plausible, warnings_of
from .equation_error import derivatives, equation_error
from .model import Model, fittable_names
from .output_error import FitProgress, Problem, fit_output_error
from .result import FitResult, RecordFit
from .stats import fit_percent, uncertainty, whiteness

__all__ = ["identify", "build_plant", "BOUND_WIDTH"]

BOUND_WIDTH = 2.0  # default bounds: start value +- this many times its magnitude


def build_plant(plant, preset: str | None = None, fix: dict | None = None) -> Plant:
    """The starting plant: a Plant, or a type name with a preset (PMA: default
    ``reynolds2003``) and fixed values ``fix``."""
    fix = dict(fix or {})
    if isinstance(plant, Plant):
        if preset is not None:
            raise IdentificationError("preset: give a plant type name, not a Plant object")
        try:
            return plant.replace(**fix) if fix else plant
        except ParameterError as exc:
            raise IdentificationError(f"--fix: {exc}") from None
    if not isinstance(plant, str) or plant not in PLANTS:
        raise IdentificationError(f"--plant: unknown plant type '{plant}'"
                                  + suggest(str(plant), PLANTS) + f"; known: {', '.join(PLANTS)}")
    if plant == "pma" and preset is None:
        preset = "reynolds2003"
    try:
        return make_plant(plant, **({"preset": preset} if preset else {}), **fix)
    except ParameterError as exc:
        msg = str(exc)
        if "missing required parameter" in msg:
            msg += " (give it with --fix NAME=VALUE, e.g. --fix mass=10.0)"
        raise IdentificationError(msg) from None


def _records(data, q_column="q") -> list[Experiment]:
    """Experiments from paths, Experiments or :class:`proxsmc.io.MeasuredTrajectory`."""
    from ..io import MeasuredTrajectory

    if isinstance(data, Experiment | MeasuredTrajectory | str | Path):
        data = [data]
    out = []
    for d in data:
        if isinstance(d, Experiment):
            out.append(d)
        elif isinstance(d, MeasuredTrajectory):
            out.append(experiment_from_arrays(d.t, d.q, d.u, source=d.source))
        else:
            out.append(load_experiment(d, q_column))
    return out


def identify(data, plant="pma", *, preset: str | None = None, fix: dict | None = None,
             free=None, start: dict | None = None, validate=(), x0=None, bounds: dict | None = None,
             loss: str = "linear", max_nfev: int | None = 60, equation_error_first=True,
             q_column: str = "q", progress=None) -> FitResult:
    """Fit the free parameters of a plant to measured records by output error.

    Parameters
    ----------
    data : path, Experiment, MeasuredTrajectory, or a list of them
        Estimation records (``t, q, u`` CSV files as read by :func:`proxsmc.io.load_measured`,
        or what it returned).
    plant : str or Plant
        Plant type name (``pma``, ``pendulum``, ``maglev``, ``msd``) or a Plant (also a
        :class:`proxsmc.UserPlant`) whose values are the starting point.
    preset : str, optional
        PMA preset for the starting values (default ``reynolds2003``).
    fix : dict, optional
        Values of parameters that are known (``{"mass": 10.0}``), not fitted.
    free : sequence of str, optional
        Parameters to fit (default: :data:`proxsmc.identification.model.DEFAULT_FREE`).
    start : dict, optional
        Starting values of free parameters (``{"mass": 9.0}``) where the plant or preset
        gives none or another.
    validate : path, Experiment, or a list of them
        Validation records: simulated with the fitted model (initial state estimated),
        fit percentage reported.
    x0 : list, optional
        Per estimation record, its initial state ``(q0 [q-unit], v0 [q-unit/s])``, or None
        to estimate it (default: estimate all).
    bounds : dict, optional
        ``{name: (lo, hi)}`` in the parameter's unit; default start +- BOUND_WIDTH times its
        magnitude, within the parameter's admissible range.
    loss : str
        ``least_squares`` loss (``linear``; ``soft_l1``, ``huber``... for outliers).
    max_nfev : int or None
        Most residual evaluations of the optimizer.
    equation_error_first : bool
        Start the output-error fit from the equation-error estimate where the plant is
        linear in the free parameters.
    q_column : str
        Column holding the position in the files.
    progress : callable, optional
        ``progress(kind, cost)`` after every evaluation of the optimizer (``True``: a
        :class:`~proxsmc.identification.output_error.FitProgress` line on stderr).

    Returns
    -------
    FitResult
    """
    t_start = time.perf_counter()
    model = _model(plant, preset, dict(fix or {}), _free_list(free), dict(start or {}))
    est = _records(data, q_column)
    val = _records(validate, q_column) if validate else []
    if not est:
        raise IdentificationError("no estimation data given")
    check_plausible(model.plant, est + val)
    x0s = _initial_states(est, x0)
    n_unknown = len(model.free) + 2 * sum(1 for s in x0s if s is True)
    total = sum(len(e) for e in est)
    if total < 10 * n_unknown:
        raise IdentificationError(f"too short: {total} samples for {n_unknown} unknowns "
                                  f"(at least 10 samples per unknown)")
    check_input_varies(model, est)
    ee = equation_error(model, est) if equation_error_first else None
    theta_start = model.theta0.copy()
    if ee is not None and ee.theta is not None and np.all(np.isfinite(ee.theta)):
        theta_start = ee.theta
    problem = _problem(model, est, x0s, theta_start, bounds or {})
    z0 = _start(problem, theta_start, est, x0s)
    if progress is True:
        progress = FitProgress(max_nfev)
    try:
        oe = fit_output_error(problem, z0, loss=loss, max_nfev=max_nfev, progress=progress or None)
    finally:
        if isinstance(progress, FitProgress):
            progress.close()
    return _result(model, problem, oe, ee, est, val, time.perf_counter() - t_start, loss)


def _model(plant, preset, fix, free, start) -> Model:
    """The model: the plant at its fixed and starting values, the free parameters named
    (each name checked against the option it came with)."""
    _check_start_names(plant, start)
    model = Model(build_plant(plant, preset, {**fix, **start}), free)
    for name in fix:
        if name in model.free:
            raise IdentificationError(f"'{name}' is both fixed (--fix) and free (--free); "
                                      f"give a free parameter's starting value with --start")
    for name in start:
        if name not in model.free:
            raise IdentificationError(f"--start: '{name}' is not a free parameter; free: "
                                      f"{', '.join(model.free)}")
    return model


def _check_start_names(plant, start):
    """``--start`` names must be fittable parameters of the plant type (said before the
    plant is built, so the message names the option)."""
    cls = plant if isinstance(plant, Plant) else PLANTS.get(plant)
    if cls is None:
        return  # an unknown type is refused by build_plant
    names = fittable_names(cls)
    for name in start:
        if name not in names:
            raise IdentificationError(f"--start: '{name}' is not a fittable parameter of "
                                      f"'{cls.type_name}'" + suggest(name, names)
                                      + f"; fittable: {', '.join(names)}")


def _free_list(free):
    if free is None:
        return None
    if isinstance(free, str):
        free = [s.strip() for s in free.split(",") if s.strip()]
    return tuple(free)


def _initial_states(est, x0):
    if x0 is None:
        return [True] * len(est)
    if len(x0) != len(est):
        raise IdentificationError(f"x0: {len(x0)} initial states for {len(est)} records")
    out = []
    for s in x0:
        if s is None:
            out.append(True)
        else:
            q0, v0 = (float(s[0]), float(s[1]))
            if not (math.isfinite(q0) and math.isfinite(v0)):
                raise IdentificationError(f"x0: not finite: {s!r}")
            out.append((q0, v0))
    return out


def _param_range(plant, name):
    import dataclasses

    f = {f.name: f for f in dataclasses.fields(plant)}[name]
    lo = f.metadata.get("lo")
    hi = f.metadata.get("hi")
    lo = -math.inf if lo is None else (lo + 1e-12 * max(1.0, abs(lo)) if
                                       f.metadata.get("lo_open") else lo)
    return lo, math.inf if hi is None else hi


def _problem(model, est, x0s, theta_start, user_bounds) -> Problem:
    names = model.free
    for name in user_bounds:
        if name not in names:
            raise IdentificationError(f"--bounds: '{name}' is not a free parameter"
                                      + suggest(name, names) + f"; free: {', '.join(names)}")
    lo, hi, scale = [], [], []
    for i, name in enumerate(names):
        s = max(abs(model.theta0[i]), abs(theta_start[i]))
        s = s if s > 0 else 1.0
        a, b = _param_range(model.plant, name)
        if name in user_bounds:
            ua, ub = (float(v) for v in user_bounds[name])
            if not ua < ub:
                raise IdentificationError(f"--bounds: {name}: lower {ua:.6g} must be < upper "
                                          f"{ub:.6g}")
            a, b = max(a, ua), min(b, ub)
        else:
            a, b = max(a, model.theta0[i] - BOUND_WIDTH * s), min(b, model.theta0[i]
                                                                  + BOUND_WIDTH * s)
        if not model.theta0[i] <= b or not model.theta0[i] >= a:
            raise IdentificationError(f"--bounds: {name}: the start value "
                                      f"{float(model.theta0[i]):.6g} is outside "
                                      f"[{float(a):.6g}, {float(b):.6g}]")
        lo.append(a)
        hi.append(b)
        scale.append(s)
    for e, s in zip(est, x0s, strict=True):
        if s is not True:
            continue
        span = max(np.ptp(e.q), abs(e.q[0]) * 1e-3, 1e-12)
        vs = max(span / max(e.duration, e.T), 1e-12)
        lo += [e.q[0] - span, -1e3 * vs]
        hi += [e.q[0] + span, 1e3 * vs]
        scale += [max(abs(e.q[0]), span), vs]
    scale = np.array(scale)
    return Problem(model=model, experiments=est, estimate_x0=x0s, nsub=model.substeps(est),
                   scale=scale, lower=np.array(lo) / scale, upper=np.array(hi) / scale)


def _start(problem, theta_start, est, x0s):
    x = list(theta_start)
    for e, s in zip(est, x0s, strict=True):
        if s is True:
            qs, v, _, _ = derivatives(e.q, e.T)
            x += [qs[0], v[0]]
    return np.array(x) / problem.scale


def _validation_fit(model, theta, e: Experiment, nsub):
    """Simulate a validation record with the fitted parameters, its initial state
    estimated (as MATLAB's ``compare`` does by default)."""
    qs, v, _, _ = derivatives(e.q, e.T)
    span = max(np.ptp(e.q), 1e-12)
    vs = max(span / max(e.duration, e.T), 1e-12)
    sc = np.array([max(abs(qs[0]), span), vs])

    def res(z):
        q, _, _ = model.simulate(theta, e, z * sc, nsub)
        return np.where(np.isfinite(q), q - e.q, 1e3 * span)

    z0 = np.array([qs[0], v[0]]) / sc
    lo = np.array([qs[0] - span, -1e3 * vs]) / sc
    hi = np.array([qs[0] + span, 1e3 * vs]) / sc
    r = least_squares(res, np.clip(z0, lo, hi), bounds=(lo, hi), x_scale=1.0, xtol=1e-12,
                      max_nfev=50)
    x0 = r.x * sc
    q, _, _ = model.simulate(theta, e, x0, nsub)
    return x0, q


def _result(model, problem, oe, ee, est, val, elapsed, loss) -> FitResult:
    p = problem.n_theta
    resid = np.concatenate(oe.residuals)
    unc = uncertainty(oe.jac, resid, problem.scale)
    theta, x0s = problem.split(oe.x)
    floor = 1e-9 * max(np.ptp(e.q) for e in est)
    records = []
    for e, r, s, x0 in zip(est, oe.residuals, oe.simulated, x0s, strict=True):
        records.append(RecordFit(source=e.source, sha256=e.sha256, n=len(e), T=e.T,
                                 x0=tuple(map(float, x0)), fit_percent=fit_percent(e.q, s),
                                 whiteness=whiteness(r, floor=floor), t=e.t, q=e.q, q_hat=s,
                                 role="estimation"))
    vrec = []
    for e in val:
        x0, s = _validation_fit(model, theta, e, problem.nsub)
        vrec.append(RecordFit(source=e.source, sha256=e.sha256, n=len(e), T=e.T,
                              x0=tuple(map(float, x0)), fit_percent=fit_percent(e.q, s),
                              whiteness=whiteness(e.q - s, floor=floor), t=e.t, q=e.q,
                              q_hat=s, role="validation"))
    try:
        fitted = model.plant_at(theta)
    except ParameterError as exc:
        raise IdentificationError(f"the fitted values are not a valid plant: {exc}") from None
    se, hw = unc.se[:p], unc.half_width[:p]
    res = FitResult(plant=fitted, free=model.free, values=np.array(theta), se=se,
                    half_width=hw, corr=unc.corr[:p, :p], rank=unc.rank,
                    n_unknowns=unc.n_unknowns, sigma=math.sqrt(unc.sigma2),
                    records=records, validation=vrec, converged=oe.converged,
                    message=oe.message, nfev=oe.nfev, elapsed_s=elapsed, loss=loss,
                    equation_error=None if ee is None or ee.theta is None
                    else dict(zip(model.free, map(float, ee.theta), strict=True)),
                    equation_error_note="" if ee is None else ee.reason,
                    lower=problem.lower[:p] * problem.scale[:p],
                    upper=problem.upper[:p] * problem.scale[:p], substeps=problem.nsub)
    states = [model.simulate(theta, e, x0, problem.nsub)[:2]
              for e, x0 in zip(est, x0s, strict=True)]
    res.warnings = warnings_of(res, model, est, states)
    return res
