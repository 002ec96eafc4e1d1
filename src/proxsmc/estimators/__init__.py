"""Estimators of ``f + d`` for the model-based laws (docs/model-free.md), a module each
holding its descriptor (an :class:`~proxsmc.estimators.base.Estimator` subclass) beside its
compiled estimate: the nominal model's own (the paper's, :mod:`~proxsmc.estimators.base`),
time-delay estimation (:mod:`~proxsmc.estimators.tde`) and an online RBF network
(:mod:`~proxsmc.estimators.rbf`).  The ``estimator`` key's choices, the keys each owns and
the compiled table are built from :data:`ESTIMATOR_CLASSES`."""

from __future__ import annotations

from ..engine import controllers as L
from .base import Estimator, EstimatorWarning, ModelEstimator
from .rbf import RBFEstimator
from .tde import TimeDelayEstimator

__all__ = ["Estimator", "EstimatorWarning", "ModelEstimator", "TimeDelayEstimator",
           "RBFEstimator", "ESTIMATOR_CLASSES", "ESTIMATORS", "ESTIMATOR_KEYS"]

ESTIMATOR_CLASSES: dict[str, type[Estimator]] = {
    c.name: c for c in (ModelEstimator, TimeDelayEstimator, RBFEstimator)}
ESTIMATORS = {name: c.code for name, c in ESTIMATOR_CLASSES.items()}  # name -> X_EST code
# the keys owned by each estimator (refused with the others)
ESTIMATOR_KEYS = {name: c.keys for name, c in ESTIMATOR_CLASSES.items() if c.keys}
L.install_estimators([(c.code, c.law) for c in ESTIMATOR_CLASSES.values()])
