"""Discrete-time controllers: the paper's EPSMC, Kikuuwe's PSMC, SMC, boundary-layer SMC,
super-twisting SMC, PID.

Each controller is a frozen dataclass of validated gains plus its own state.
``reset(q0, qdot0)`` before the first ``step``; ``step(t, q, qdot, qd, qd_dot,
qd_ddot)`` returns the input ``u`` (inside the model's limits) and updates
``signals`` (``p``, ``p_dot``, ``sigma_p``, ``sigma_q``, ``coupling``, ``u_cmd``,
``saturated``, ``b_clamped``, ``f_hat``, ``b_hat``).  Each law is a module of
this package holding its descriptor (the class, registered with
:func:`register_controller`) and its compiled law, shared with the simulator and the batch
engine; :mod:`proxsmc.engine.controllers` holds what every law's step shares (the parameter
and state layouts, the measurement guard, the limits: ``controller_step``).

The nominal model (``model``) is a plant object: the controller evaluates
``f_hat, b_hat`` from it at the measured state.  ``b_hat`` is clamped to the
model's expected sign and to magnitude ``b_min`` (default: the plant's
``b_min_default``); the clamp is flagged in ``signals["b_clamped"]``.

The model-based laws (all but PID) take ``estimator``: ``"model"`` (default) uses the
model's ``f_hat``; ``"tde"`` a time-delay estimate of ``f + d`` and ``"rbf"`` an online RBF
network (docs/model-free.md), both with ``b_hat = b_bar`` (:mod:`proxsmc.estimators`).
"""

from __future__ import annotations

from ..estimators import (  # noqa: F401  (importable here, as before)
    ESTIMATOR_CLASSES,
    ESTIMATOR_KEYS,
    Estimator,
    EstimatorWarning,
)
from .base import (
    CONTROLLERS,
    Controller,
    ModelBased,
    is_builtin,  # noqa: F401  (the engine keys a run by these)
    law_source_hash,  # noqa: F401
    make_controller,
    register_controller,
    unregister_controller,
)
from .epsmc import EPSMC
from .pid import PID
from .psmc import PSMC
from .smc import SMC, SMCBoundaryLayer
from .stsmc import STSMC

# (the estimators' names, imported here as before, are documented in proxsmc.estimators)
__all__ = ["Controller", "ModelBased", "EPSMC", "PSMC", "SMC", "SMCBoundaryLayer", "STSMC",
           "PID", "CONTROLLERS", "make_controller", "register_controller",
           "unregister_controller"]

for _cls in (EPSMC, PSMC, SMC, SMCBoundaryLayer, STSMC, PID):
    register_controller(_cls)
del _cls
