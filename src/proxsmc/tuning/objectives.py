"""Objectives and constraints by metric name: ``rmse:q95``, ``saturated_fraction:max<=0.01``.

A *target* is a metric of :data:`proxsmc.METRICS`, a statistic over the runs of the
uncertain set (``mean``, ``max``, ``min``, ``median`` or a quantile ``qNN``, e.g. ``q95``),
optionally restricted to one scenario (``rmse:q95@pma-tracking``; without ``@`` the runs
of every scenario are pooled), and for a constraint a bound (``<=`` or ``>=`` a number).
Every metric is "worse when larger", so objectives are minimized.

NaN values (a metric that does not apply to a run, e.g. the overshoot of a sine) are left
out of the statistic, except ``settling_time``, where NaN means "never settled" and counts
as infinite; infinite values (a diverged run) count as infinite.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..engine.record import METRICS
from ..metricinfo import JOINT_METRICS, is_joint_metric
from ..params import ParameterError, suggest

__all__ = ["Target", "parse_objective", "parse_constraint", "check_constraints", "STATS",
           "aggregate", "metric_unit"]

STATS = ("mean", "max", "min", "median", "qNN")
# metrics bounded above by 1 (fractions, flags); every metric is >= 0
UNIT_BOUNDED = ("saturated_fraction", "b_clamped_fraction", "diverged")
NAN_IS_INF = ("settling_time",)
_BIG = np.finfo(np.float64).max
_HUGE = 1e300  # aggregates above this came from infinite values
_TEXT = re.compile(r"^\s*([A-Za-z_][\w]*)\s*:\s*([\w.]+)\s*(?:@\s*([^<>=]+?))?\s*"
                   r"(?:(<=|>=)\s*(\S+))?\s*$")


def metric_unit(metric: str, units: dict | None = None) -> str:
    """The unit of a metric for an axis label; ``units`` the plant's ``{"q": ..., "u": ...}``
    (default q-unit, u-unit)."""
    units = units or {}
    q, u = units.get("q", "q-unit"), units.get("u", "u-unit")
    return {"rmse": q, "max_abs_error": q, "iae": f"{q} s", "tv_u_per_s": f"{u}/s",
            "saturated_fraction": "share of samples", "overshoot": "share of the step",
            "settling_time": "s", "peak_coupling": "coupling unit", "max_abs_u": u,
            "b_clamped_fraction": "share of samples", "invalid_samples": "samples",
            "integrator_failures": "sample periods", "diverged": "share of runs"
            }.get(metric, "-")


def _stat_fn(stat: str, where: str):
    fixed = {"mean": np.mean, "max": np.max, "min": np.min, "median": np.median}
    if stat in fixed:
        return fixed[stat]
    m = re.fullmatch(r"q(\d+(?:\.\d+)?)", stat)
    if m and 0.0 <= float(m.group(1)) <= 100.0:
        q = float(m.group(1)) / 100.0
        return lambda x: np.quantile(x, q)
    raise ParameterError(f"{where}: unknown statistic '{stat}'" + suggest(stat, STATS[:-1])
                         + "; use mean, max, min, median or a quantile qNN (q0..q100, e.g. q95)")


def aggregate(x: np.ndarray, metric: str, stat: str) -> float:
    """The statistic of one metric over runs (see the module docstring for NaN and inf)."""
    x = np.asarray(x, dtype=np.float64)
    if metric in NAN_IS_INF:
        x = np.where(np.isnan(x), np.inf, x)
    x = x[~np.isnan(x)]
    if not x.size:
        return math.nan
    if stat == "mean":
        return float(np.mean(x))
    # inf as the largest float (a quantile between inf and a number interpolates to inf)
    v = float(_stat_fn(stat, stat)(np.minimum(x, _BIG)))
    return math.inf if v >= _HUGE else v


@dataclass(frozen=True)
class Target:
    """A metric aggregated over the uncertain set; a constraint if ``op`` is set."""

    metric: str
    stat: str
    scenario: str | None = None
    op: str | None = None
    bound: float = math.nan

    @property
    def label(self) -> str:
        at = f"@{self.scenario}" if self.scenario else ""
        return f"{self.metric}:{self.stat}{at}"

    @property
    def text(self) -> str:
        return self.label + (f"{self.op}{self.bound:g}" if self.op else "")

    def value(self, tables: dict) -> float:
        """The aggregate over ``tables`` ({scenario label: per-run DataFrame})."""
        chosen = [df for lab, df in tables.items() if self.scenario in (None, lab)]
        x = np.concatenate([df[self.metric].to_numpy(dtype=np.float64) for df in chosen])
        return aggregate(x, self.metric, self.stat)

    def violation(self, value: float) -> float:
        """<= 0 when the constraint holds (optuna's convention); inf for NaN."""
        if math.isnan(value):
            return math.inf
        return value - self.bound if self.op == "<=" else self.bound - value


def _parse(text: str, labels, flag: str, constraint: bool) -> Target:
    m = _TEXT.match(text) if isinstance(text, str) else None
    form = "METRIC:STAT[@SCENARIO]" + ("<=VALUE or >=VALUE" if constraint else "")
    if not m:
        raise ParameterError(f"{flag}: expected {form} (e.g. "
                             + ("saturated_fraction:max<=0.01" if constraint else "rmse:q95")
                             + f"), got {text!r}")
    metric, stat, scen, op, bound = m.groups()
    if metric not in METRICS and not is_joint_metric(metric):
        raise ParameterError(f"{flag} {text!r}: unknown metric '{metric}'"
                             + suggest(metric, METRICS) + f"; known: {', '.join(METRICS)} "
                             f"(of a robot: {', '.join(JOINT_METRICS)}, and each with _i for "
                             "joint i)")
    _stat_fn(stat, f"{flag} {text!r}")
    if scen is not None and scen not in labels:
        raise ParameterError(f"{flag} {text!r}: no scenario '{scen}' in this study"
                             + suggest(scen, labels) + f"; scenarios: {', '.join(labels)}")
    if constraint and op is None:
        raise ParameterError(f"{flag} {text!r}: a constraint needs a bound, e.g. "
                             f"{metric}:{stat}<=0.01")
    if not constraint and op is not None:
        raise ParameterError(f"{flag} {text!r}: an objective is minimized and takes no bound; "
                             "use --constraint for a bound")
    value = math.nan
    if op is not None:
        try:
            value = float(bound)
        except ValueError:
            raise ParameterError(f"{flag} {text!r}: bound '{bound}' is not a number") from None
        if not math.isfinite(value):
            raise ParameterError(f"{flag} {text!r}: the bound must be finite")
    return Target(metric, stat, scen, op, value)


def parse_objective(text: str, labels=()) -> Target:
    """``METRIC:STAT[@SCENARIO]`` -> Target (raises ParameterError naming the problem)."""
    return _parse(text, tuple(labels), "objective", constraint=False)


def parse_constraint(text: str, labels=()) -> Target:
    """``METRIC:STAT[@SCENARIO]<=VALUE`` (or ``>=``) -> Target."""
    return _parse(text, tuple(labels), "constraint", constraint=True)


def check_constraints(constraints) -> None:
    """Refuse constraints that do not constrain or that no run can meet: a bound outside
    the metric's range (every metric is >= 0, fractions <= 1: ``saturated_fraction:max<=2``
    always holds, ``...<=-1`` never), or two bounds on one aggregate that exclude each other."""
    lo_hi: dict[str, list[float]] = {}
    for c in constraints:
        top = 1.0 if c.metric in UNIT_BOUNDED else math.inf
        rng = f"[0, {top:g}]" if c.metric in UNIT_BOUNDED else ">= 0"
        if (c.op == "<=" and c.bound > top) or (c.op == ">=" and c.bound < 0.0):
            raise ParameterError(f"constraint {c.text!r} always holds: {c.metric} is {rng}, "
                                 f"the bound {c.bound:g} is outside that range; give a bound "
                                 "inside it")
        lo, hi = lo_hi.setdefault(c.label, [0.0, top])
        if c.op == "<=":
            hi = min(hi, c.bound)
        else:
            lo = max(lo, c.bound)
        if lo > hi:
            raise ParameterError(f"constraint {c.text!r} cannot be met: {c.metric} is {rng}"
                                 + (" and the other bounds on it exclude it"
                                    if len([d for d in constraints if d.label == c.label]) > 1
                                    else ""))
        lo_hi[c.label] = [lo, hi]
