"""``proxsmc.tune``: robust multi-objective gain tuning over an uncertain set."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..batch.distributions import parse_distribution
from ..engine.record import METRICS
from ..params import ParameterError
from ..scenario import Scenario
from .evaluate import Evaluator
from .guidelines import Suggestion, closed_loop, start_note, suggest_gains
from .objectives import Target, check_constraints, parse_constraint, parse_objective
from .result import Point, TuneResult, build_result, pick_form
from .space import Space, make_space
from .study import complete_trials, open_study, optimize

__all__ = ["tune", "TuneResult", "Point", "scenario_labels", "BIG"]

BIG = 1e300  # what the sampler sees for an infinite or undefined objective


def scenario_labels(scenarios) -> dict[str, Scenario]:
    """``{label: Scenario}`` from one scenario, a list of them or a dict of labels."""
    if isinstance(scenarios, dict) and not all(isinstance(v, dict) for v in scenarios.values()):
        items = list(scenarios.items())
    else:
        if isinstance(scenarios, str | Path | Scenario | dict):
            scenarios = [scenarios]
        items = []
        for s in scenarios:
            sc = closed_loop(s)
            items.append((Path(sc.source).stem if sc.source != "<dict>" else "scenario", sc))
    out: dict[str, Scenario] = {}
    for i, (label, s) in enumerate(items, start=1):
        label = str(label) if str(label) not in out else f"{label}-{i}"
        out[label] = closed_loop(s)
    if not out:
        raise ParameterError("tune: give at least one scenario")
    return out


_UNSET = object()


def _value_at(sc: Scenario, key: str):
    """The scenario's own value of a dotted key; ``_UNSET`` for an optional key it leaves
    unset (``controller.tde_cutoff``...)."""
    node: Any = sc.resolved()
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node or node[part] is None:
            return _UNSET
        node = node[part]
    return node


def _targets(objectives, constraints, labels):
    if isinstance(objectives, str):
        objectives = [objectives]
    if isinstance(constraints, str):
        constraints = [constraints]
    objs = [o if isinstance(o, Target) else parse_objective(o, labels) for o in objectives]
    if not objs:
        raise ParameterError("tune: give at least one objective, e.g. rmse:q95")
    cons = [c if isinstance(c, Target) else parse_constraint(c, labels) for c in constraints]
    check_constraints(cons)
    seen = [t.label for t in objs]
    if len(set(seen)) != len(seen):
        raise ParameterError(f"tune: an objective is given twice ({', '.join(seen)})")
    return objs, cons


def _point(tables, objs, cons, params, trial=None) -> Point:
    cv = {c.text: c.value(tables) for c in cons}
    return Point(params=dict(params), objectives=[t.value(tables) for t in objs],
                 constraints=cv, violations=[c.violation(cv[c.text]) for c in cons],
                 trial=trial)


def _check_defined(tables, objs, cons) -> None:
    for t in objs + cons:
        for label, df in tables.items():
            if t.metric not in df.columns:
                have = [c for c in df.columns if c.rpartition("_")[0] == t.metric.rpartition(
                    "_")[0]] or [c for c in df.columns if c != "run"]
                raise ParameterError(f"tune: {t.label}: the runs of {label} have no metric "
                                     f"'{t.metric}' (they have {', '.join(have)})")
        if math.isnan(t.value(tables)):
            where = f"scenario {t.scenario}" if t.scenario else "any scenario"
            raise ParameterError(f"tune: {t.label} is undefined (NaN) on every run of {where}"
                                 f" (e.g. overshoot of a sine reference); choose another "
                                 f"metric or add a scenario where it applies")


def _pooled(tables) -> dict[str, float]:
    import numpy as np

    out = {}
    first = next(iter(tables.values()))
    names = [m for m in METRICS if m in first.columns] or [  # (a robot's: its own)
        c for c in first.columns if c != "run" and first[c].dtype.kind == "f"]
    for m in names:
        x = np.concatenate([df[m].to_numpy(dtype=np.float64) for df in tables.values()])
        x = x[~np.isnan(x)]
        out[f"{m}:mean"] = float(x.mean()) if x.size else math.nan
        out[f"{m}:max"] = float(x.max()) if x.size else math.nan
    return out


def tune(scenario, params: dict | None = None, vary: dict | None = None,
         objectives=("rmse:mean",), constraints=(), trials: int = 100, seed: int = 0,
         samples: int = 1, *, storage=None, sampler: str = "tpe", default_params: bool = True,
         pick: str | None = None, progress=False) -> TuneResult:
    """Tune a scenario's gains against objectives and constraints over an uncertain set.

    Parameters
    ----------
    scenario : str, Path, Scenario, list or dict
        The scenario (a file, a shipped example's name, a loaded one) or several (a list,
        or ``{label: scenario}``); every scenario is run with the same tuned values.
    params : dict, optional
        Dotted key -> search range, in the sweep's syntax (``"log-uniform:1e3:1e6"`` or
        ``("uniform", 1, 10)``); adds to or overrides the guideline's ranges of the
        controller's gains (:func:`proxsmc.tuning.suggest_gains`).
    vary : dict, optional
        The uncertain set, as for :func:`proxsmc.sweep` (``{"plant.mass": ("uniform", 10,
        11)}``); drawn once under ``seed``: every trial runs on the same draws.
    objectives : list of str
        ``METRIC:STAT[@SCENARIO]`` to minimize, e.g. ``["rmse:q95", "tv_u_per_s:mean"]``.
    constraints : list of str
        ``METRIC:STAT[@SCENARIO]<=VALUE`` (or ``>=``), e.g. ``"saturated_fraction:max<=0"``.
    trials : int
        Finished trials the study should hold (a stored study continues up to this many).
    seed : int
        Seed of the uncertain set and of the sampler: the same seed, the same trials.
    samples : int
        Draws of the uncertain set (runs per scenario and trial).
    storage : path, optional
        SQLite file of the study (resumable); None keeps it in memory.
    sampler : {"tpe", "nsga2", "random"}
        Optuna's multi-objective TPE (default), NSGA-II, or random search.
    default_params : bool
        False: tune only the keys of ``params``.
    pick : str, optional
        The chosen point: ``objective:K`` (best K-th objective among the feasible trials,
        default ``objective:1``) or ``trial:N``.
    progress : bool or callable
        True: a progress line on stderr; a callable gets ``(done, feasible, best)``.

    Returns
    -------
    TuneResult
    """
    from .study import check_sampler, check_storage, require_optuna, study_lock

    t0 = time.perf_counter()
    require_optuna()  # before any run: without Optuna, say so at once
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ParameterError(f"trials must be an integer >= 1, got {trials!r}")
    check_sampler(sampler)
    check_storage(storage)  # before any run: a file that is no study is refused at once
    with study_lock(storage):
        return _tune(scenario, params, vary, objectives, constraints, trials, seed, samples,
                     storage, sampler, default_params, pick, progress, t0)


def _tune(scenario, params, vary, objectives, constraints, trials, seed, samples, storage,
          sampler, default_params, pick, progress, t0) -> TuneResult:
    from .study import ProgressLine

    pb = _problem(scenario, params, vary, objectives, constraints, samples, seed,
                  default_params)
    pick_form(pick, len(pb.objs))
    start, original = _endpoints(pb)
    config = {"scenarios": {lab: _digest(sc) for lab, sc in pb.scenarios.items()},
              **pb.space.to_json(), "vary": {k: d.to_json() for k, d in pb.vary.items()},
              "samples": samples, "seed": seed, "objectives": [t.label for t in pb.objs],
              "constraints": [c.text for c in pb.cons], "sampler": sampler}
    study, _ = open_study(storage, config, len(pb.objs), sampler, seed)
    before = len(complete_trials(study))
    report = progress if callable(progress) else (
        ProgressLine(trials, before, pb.objs[0].label) if progress else None)
    optimize(study, _objective(pb), trials, progress=report, enqueue=[start.params])
    result = build_result(study, pb, config, start, original, pick, time.perf_counter() - t0,
                          len(complete_trials(study)) - before)
    result.notes[:0] = pb.notes
    pb.evaluator.emit_warnings()
    return result


@dataclass
class _Problem:
    scenarios: dict[str, Scenario]
    suggestion: Suggestion | None
    space: Space
    vary: dict
    objs: list[Target]
    cons: list[Target]
    evaluator: Evaluator
    notes: list[str] = field(default_factory=list)  # what the result must say (start...)


def _problem(scenario, params, vary, objectives, constraints, samples, seed,
             default_params) -> _Problem:
    """Everything a study needs, validated: scenarios, ranges, uncertain set, targets."""
    scenarios = scenario_labels(scenario)
    first = next(iter(scenarios.values()))
    suggestion = suggest_gains(first) if default_params else None
    space = make_space(suggestion, params, defaults=default_params)
    for sc in scenarios.values():
        space.validate(sc)
    vary = {k: parse_distribution(d, k) for k, d in (vary or {}).items()}
    both = sorted(set(vary) & set(space.keys))
    if both:
        raise ParameterError(f"tune: {', '.join(both)} is both tuned (--param) and uncertain "
                             "(--vary)")
    # a key the guideline holds (m_p = 0) but the uncertain set varies is not held
    space = Space(space.dists, {k: v for k, v in space.held.items() if k not in vary})
    objs, cons = _targets(objectives, constraints, list(scenarios))
    evaluator = Evaluator(scenarios, vary, samples=samples, seed=seed)
    return _Problem(scenarios, suggestion, space, vary, objs, cons, evaluator)


def _endpoints(pb: _Problem) -> tuple[Point, Point]:
    """The guideline's starting point (clipped into the ranges; a held key that --param
    tunes starts at its held value; the middle of a range the guideline does not give) and
    the first scenario's own values, evaluated."""
    given = {**pb.suggestion.held, **pb.suggestion.start} if pb.suggestion else {}
    start_params = pb.space.clip({k: given[k] if k in given else _mid(d)
                                  for k, d in pb.space.dists.items()})
    tables = pb.evaluator({**pb.space.held, **start_params})
    _check_defined(tables, pb.objs, pb.cons)
    start = _point(tables, pb.objs, pb.cons, start_params)
    note = start_note(_pooled(tables))
    if note:
        pb.notes.append(f"the starting point {note}")
    first = next(iter(pb.scenarios.values()))
    orig = {k: v for k in pb.space.keys if (v := _value_at(first, k)) is not _UNSET}
    return start, _point(pb.evaluator(dict(orig)), pb.objs, pb.cons, orig)




def _objective(pb: _Problem):
    """Optuna's objective: the trial's values over the uncertain set -> objective values;
    constraints, their violations and the pooled metrics stored on the trial."""
    def objective(trial):
        values = pb.space.sample(trial)
        tables = pb.evaluator(values)
        p = _point(tables, pb.objs, pb.cons, {k: values[k] for k in pb.space.keys})
        trial.set_user_attr("objectives", p.objectives)
        trial.set_user_attr("constraints", p.constraints)
        trial.set_user_attr("violations", p.violations)
        trial.set_user_attr("metrics", _pooled(tables))
        for c, v in zip(pb.cons, p.violations, strict=True):
            trial.set_constraint(c.text, min(v, BIG))
        return [BIG if math.isnan(v) else min(v, BIG) for v in p.objectives]

    return objective


def _mid(d):
    if d.kind == "uniform":
        return 0.5 * (d.args[0] + d.args[1])
    if d.kind == "log-uniform":
        return math.sqrt(d.args[0] * d.args[1])
    return d.values[0]


def _digest(sc: Scenario) -> str:
    import hashlib

    return hashlib.sha256(sc.to_toml().encode()).hexdigest()
