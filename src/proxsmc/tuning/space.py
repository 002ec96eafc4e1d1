"""What a study tunes: dotted scenario keys with a search range each.

Ranges use the sweep's distribution syntax (:mod:`proxsmc.batch.distributions`):
``uniform:LO:HI`` and ``log-uniform:LO:HI`` are searched continuously, ``choice:A,B,C``
(or ``grid:``) over the listed numbers.  A ``normal`` distribution is no search range.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from ..batch.distributions import Distribution, parse_distribution
from ..batch.plan import scenario_with
from ..params import ParameterError, ScenarioError

__all__ = ["Space", "make_space", "MAX_CORNERS"]

MAX_CORNERS = 64
SEARCHABLE = ("uniform", "log-uniform", "choice", "grid")


def _checked(key: str, dist) -> Distribution:
    if not isinstance(key, str) or key.count(".") < 1 or not all(key.split(".")):
        raise ParameterError(f"param '{key}': not a dotted scenario key such as controller.KP")
    d = parse_distribution(dist, key, flag="param")
    if d.kind not in SEARCHABLE:
        raise ParameterError(f"param {key}: a search range is uniform:LO:HI, log-uniform:LO:HI "
                             f"or choice:A,B,...; '{d.kind}' is not one")
    for v in d.values:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ParameterError(f"param {key}: tuned values must be numbers, got {v!r}")
    return d


@dataclass(frozen=True)
class Space:
    """Tuned keys with their ranges, and keys held at a value in every trial."""

    dists: dict[str, Distribution]
    held: dict[str, float]

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self.dists)

    def sample(self, trial) -> dict[str, float]:
        """The trial's values (optuna ``suggest_*``), held keys included."""
        out = dict(self.held)
        for key, d in self.dists.items():
            if d.kind in ("uniform", "log-uniform"):
                out[key] = trial.suggest_float(key, *d.args, log=d.kind == "log-uniform")
            else:
                out[key] = trial.suggest_categorical(key, list(d.values))
        return out

    def clip(self, values: dict) -> dict[str, float]:
        """``values`` moved into the ranges (the nearest listed value for a choice)."""
        out = {}
        for key, d in self.dists.items():
            v = float(values[key])
            if d.kind in ("uniform", "log-uniform"):
                out[key] = min(max(v, d.args[0]), d.args[1])
            else:
                out[key] = min(d.values, key=lambda x, v=v: abs(x - v))
        return out

    def corners(self) -> list[dict]:
        ends = [list(d.args) if d.kind in ("uniform", "log-uniform") else
                [min(d.values), max(d.values)] for d in self.dists.values()]
        keys = self.keys
        if math.prod(len(e) for e in ends) <= MAX_CORNERS:
            return [dict(zip(keys, c, strict=True)) for c in itertools.product(*ends)]
        first = {k: e[0] for k, e in zip(keys, ends, strict=True)}
        return [first] + [{**first, k: e[1]} for k, e in zip(keys, ends, strict=True)]

    def validate(self, scenario) -> None:
        """Build the scenario at the corners of the ranges: unknown keys and impossible
        values are refused up front, with the scenario's message and the key."""
        for corner in self.corners():
            try:
                scenario_with(scenario, {**self.held, **corner})
            except ScenarioError as exc:
                at = ", ".join(f"{k}={v:g}" for k, v in corner.items())
                raise ParameterError(f"param: the scenario {scenario.source} is invalid at "
                                     f"{at}: {exc}") from None

    def to_json(self) -> dict:
        return {"params": {k: d.to_json() for k, d in self.dists.items()},
                "held": dict(self.held)}


def make_space(suggestion, params: dict | None, defaults: bool = True) -> Space:
    """The guideline's ranges (if ``defaults``), overridden and extended by ``params``
    (``{"controller.KP": "log-uniform:1e3:1e6", ...}``)."""
    dists: dict[str, Distribution] = {}
    held: dict[str, float] = {}
    if defaults and suggestion is not None:
        dists.update(suggestion.ranges)
        held.update(suggestion.held)
    for key, dist in (params or {}).items():
        dists[key] = _checked(key, dist)
        held.pop(key, None)
    if not dists:
        raise ParameterError("tune: nothing to tune; give --param KEY=RANGE (e.g. "
                             "controller.KP=log-uniform:1e3:1e6)")
    return Space(dists=dists, held=held)
