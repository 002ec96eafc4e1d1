"""What a study found: the trials as a DataFrame, the chosen point, the tuned scenarios."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

from ..batch.plan import scenario_with
from ..params import ParameterError
from ..scenario import Scenario
from .evaluate import Evaluator
from .guidelines import Suggestion
from .objectives import Target
from .space import Space
from .study import complete_trials, feasible

__all__ = ["Point", "TuneResult", "pick_form", "build_result"]


@dataclass
class Point:
    """A candidate and what the study's targets say about it."""

    params: dict[str, float]
    objectives: list[float]
    constraints: dict[str, float]
    violations: list[float]
    trial: int | None = None

    @property
    def feasible(self) -> bool:
        return all(v <= 0.0 for v in self.violations)

    def to_dict(self, objectives: list[Target]) -> dict:
        return {"trial": self.trial, "params": self.params, "feasible": self.feasible,
                "objectives": {t.label: v for t, v in zip(objectives, self.objectives,
                                                          strict=True)},
                "constraints": self.constraints}


@dataclass
class TuneResult:
    """What :func:`tune` found.

    ``study`` is the Optuna study; ``trials`` a DataFrame (one row per finished trial: its
    values, objectives, constraints, pooled mean and max of every metric, ``feasible``,
    ``pareto``); ``pareto`` the feasible non-dominated trials; ``chosen`` the chosen point
    (None when no trial is feasible); ``tuned`` the first scenario with the chosen values
    (``tuned_scenarios`` every scenario); ``start`` and ``original`` the guideline's starting
    point and the scenario's own values, evaluated the same way."""

    study: Any
    trials: Any
    pareto: Any
    chosen: Point | None
    tuned: Scenario | None
    tuned_scenarios: dict[str, Scenario]
    start: Point
    original: Point
    objectives: list[Target]
    constraints: list[Target]
    space: Space
    suggestion: Suggestion | None
    evaluator: Evaluator
    config: dict
    elapsed: float
    new_trials: int = 0
    warnings: list[str] = field(default_factory=list)  # of the evaluations (RangeWarning...)
    notes: list[str] = field(default_factory=list)  # on the result: start, range ends

    @property
    def feasible(self) -> bool:
        return self.chosen is not None

    def runs(self, params: dict | None = None) -> dict:
        """Per-run metrics ``{scenario: DataFrame}`` at ``params`` (default: the chosen)."""
        if params is None:
            if self.chosen is None:
                raise ParameterError("tune: no feasible trial, nothing was chosen")
            params = self.chosen.params
        return self.evaluator({**self.space.held, **params})

    def summary(self) -> dict:
        objs = self.objectives
        done = len(self.trials)
        return {
            "config": self.config, "trials": done,
            "feasible_trials": int(self.trials["feasible"].sum()) if done else 0,
            "seconds": self.elapsed, "new_trials": self.new_trials,
            "seconds_per_new_trial": self.elapsed / self.new_trials if self.new_trials
            else None,
            "chosen": self.chosen.to_dict(objs) if self.chosen else None,
            "start": self.start.to_dict(objs), "original": self.original.to_dict(objs),
            "pareto": [{"trial": int(r["trial"]),
                        "params": {k: float(r[k]) for k in self.space.keys},
                        "objectives": {t.label: float(r[t.label]) for t in objs}}
                       for _, r in self.pareto.iterrows()],
            "guideline": self.suggestion.to_dict() if self.suggestion else None,
            "warnings": self.warnings + self.notes,
        }


def _trials_frame(study, space, objs, cons):
    import pandas as pd

    rows = []
    pareto = {t.number for t in study.best_trials}
    for t in complete_trials(study):
        row = {"trial": t.number, **{k: t.params[k] for k in space.keys}}
        row.update({o.label: v for o, v in zip(objs, t.user_attrs["objectives"], strict=True)})
        for c in cons:
            row.setdefault(c.label, t.user_attrs["constraints"][c.text])
        for k, v in t.user_attrs["metrics"].items():
            row.setdefault(k, v)
        row["feasible"] = feasible(t)
        row["pareto"] = t.number in pareto and feasible(t)
        row["duration_s"] = t.duration.total_seconds() if t.duration else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def pick_form(pick: str | None, n_obj: int) -> tuple[str, int]:
    """``(kind, number)`` of a pick, or ParameterError naming the accepted forms."""
    kind, _, arg = (pick or "objective:1").partition(":")
    try:
        n = int(arg)
    except ValueError:
        n = -1
    if (kind == "trial" and n >= 0) or (kind == "objective" and 1 <= n <= n_obj):
        return kind, n
    raise ParameterError(f"pick: expected objective:K (K = 1..{n_obj}) or trial:N, "
                         f"got {pick!r}")


def _choose(df, objs, pick: str | None):
    kind, n = pick_form(pick, len(objs))
    if kind == "trial":
        hit = df[df["trial"] == n]
        if hit.empty:
            raise ParameterError(f"pick: the study has no finished trial {n}")
        if not bool(hit["feasible"].iat[0]):
            raise ParameterError(f"pick: trial {n} violates the constraints")
        return hit.iloc[0]
    ok = df[df["feasible"]]
    if ok.empty:
        return None
    order = [objs[n - 1].label] + [o.label for o in objs if o is not objs[n - 1]]
    return ok.sort_values(order + ["trial"], kind="stable").iloc[0]


EDGE_SHARE = 0.02  # a chosen value this close to an end of its range (share of the range)


def edge_warnings(space: Space, params: dict) -> list[str]:
    """A warning per chosen value within :data:`EDGE_SHARE` of an end of its continuous
    search range (on the log scale for a log-uniform range): the best value may lie
    outside the range."""
    out = []
    for key, d in space.dists.items():
        if d.kind not in ("uniform", "log-uniform") or key not in params:
            continue
        lo, hi = d.args
        v = float(params[key])
        log = d.kind == "log-uniform"
        a, b, x = (math.log(lo), math.log(hi), math.log(v)) if log and v > 0 else (lo, hi, v)
        share = (x - a) / (b - a) if b > a else 0.5
        if min(share, 1.0 - share) <= EDGE_SHARE:
            end = "upper" if share > 0.5 else "lower"
            out.append(f"{key} = {v:.4g} is at {100 * share:.1f} % of its search range "
                       f"[{lo:.4g}, {hi:.4g}]{' (log scale)' if log else ''}, next to its "
                       f"{end} end: the best value may lie outside; widen the range with "
                       f"--param {key}={d.kind}:LO:HI")
    return out


def build_result(study, pb, config, start, original, pick, elapsed, new) -> TuneResult:
    space, objs, cons, scenarios = pb.space, pb.objs, pb.cons, pb.scenarios
    df = _trials_frame(study, space, objs, cons)
    row = _choose(df, objs, pick) if len(df) else None
    chosen = tuned = None
    tuned_all = {}
    if row is not None:
        t = study.trials[int(row["trial"])]
        chosen = Point(params={k: t.params[k] for k in space.keys},
                       objectives=list(t.user_attrs["objectives"]),
                       constraints=dict(t.user_attrs["constraints"]),
                       violations=list(t.user_attrs["violations"]), trial=t.number)
        values = {**space.held, **chosen.params}
        tuned_all = {lab: scenario_with(sc, values) for lab, sc in scenarios.items()}
        tuned = next(iter(tuned_all.values()))
    pareto = df[df["pareto"]].sort_values(objs[0].label) if len(df) else df
    warns = [f"{cat.__name__}: {msg} ({n}x)" for (cat, msg), n in pb.evaluator.warned.items()]
    notes = edge_warnings(space, chosen.params) if chosen is not None else []
    return TuneResult(study=study, trials=df, pareto=pareto, chosen=chosen, tuned=tuned,
                      tuned_scenarios=tuned_all, start=start, original=original,
                      objectives=objs, constraints=cons, space=space,
                      suggestion=pb.suggestion, evaluator=pb.evaluator,
                      config=json.loads(json.dumps(config)),
                      elapsed=elapsed, new_trials=new, warnings=warns, notes=notes)
