"""Gain design: theory-derived starting gains, and robust multi-objective tuning.

- :func:`suggest_gains` -- the guideline's starting point and search ranges of a
  scenario's controller (from the plant's nominal model, the sample period, the reference);
- :func:`tune` -- an Optuna study over those ranges (or any numeric scenario keys), each
  trial evaluated by the batch engine over an uncertain set, objectives and constraints by
  metric name; returns a :class:`TuneResult` with the study, the Pareto set and the tuned
  scenario.

Needs Optuna (``pip install 'proxsmc[tune]'``).  Rules and sources: ``docs/tuning.md``.
"""

from .api import TuneResult, tune
from .guidelines import Suggestion, suggest_gains
from .objectives import Target, parse_constraint, parse_objective

__all__ = ["tune", "TuneResult", "suggest_gains", "Suggestion", "Target", "parse_objective",
           "parse_constraint"]
