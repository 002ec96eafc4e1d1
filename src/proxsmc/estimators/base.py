"""The estimators' base class: how a model-based law gets ``f + d`` (docs/model-free.md), and
the nominal model's own estimate, the paper's."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ..engine import controllers as L


class EstimatorWarning(UserWarning):
    """The time-delay estimator's condition ``0 < b / b_bar < 2`` fails somewhere in the
    operating range (docs/model-free.md): the estimation error may grow instead of decay."""


class Estimator:
    """An estimator's descriptor: how a model-based law gets ``f + d`` (docs/model-free.md).

    ``name`` (the controller key ``estimator``), ``code`` (``X_EST``), ``keys`` (the
    controller keys it owns, declared with their units on :class:`ModelBased`; refused with
    any other estimator), ``required`` (those it cannot do without), ``defaults`` (what the
    others default to), ``law`` (compiled: ``(f_hat + d_hat, b_hat) = law(ctype, t, q, v, qd,
    qd', f_model, b_model, c, s, sig)``, :data:`proxsmc.engine.controllers.EST_ARGS`; None for
    the nominal model itself), :meth:`check` (the checks of a controller with it) and
    :meth:`fill` (its entries of the parameter vector).  :data:`ESTIMATORS`,
    :data:`ESTIMATOR_KEYS`, the ``estimator`` key's choices and the compiled table are built
    from the descriptors (the C export's ``estimator.c`` restates the tde and rbf laws)."""

    name: ClassVar[str] = ""
    code: ClassVar[int] = -1
    keys: ClassVar[tuple[str, ...]] = ()
    required: ClassVar[tuple[str, ...]] = ()
    defaults: ClassVar[dict[str, Any]] = {}
    law: ClassVar[Any] = None

    @classmethod
    def value(cls, ctrl, key):
        """The controller's ``key``, or this estimator's default for it."""
        v = getattr(ctrl, key)
        return cls.defaults.get(key) if v is None else v

    @classmethod
    def check(cls, ctrl) -> None:
        """Refuse what this estimator cannot do with ``ctrl`` (its model may be None)."""

    @classmethod
    def fill(cls, ctrl, c: np.ndarray) -> None:
        """Write this estimator's entries of ``ctrl``'s parameter vector ``c``."""


class ModelEstimator(Estimator):
    """The nominal model's ``f_hat`` (the paper's law)."""

    name = "model"
    code = L.EST_MODEL
