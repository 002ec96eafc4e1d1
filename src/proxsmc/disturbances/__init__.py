"""Disturbances ``d(t)`` of eq. (1) (an acceleration, q-unit/s^2), a module per kind holding
its descriptor (a registered :class:`Disturbance` subclass) beside its compiled law:
:mod:`~proxsmc.disturbances.constant`, :mod:`~proxsmc.disturbances.sine`,
:mod:`~proxsmc.disturbances.step`; the base class, the zero and the Python-callable kinds and
the registry in :mod:`~proxsmc.disturbances.base`.

(:class:`Sensor`, the measurement model, lives in :mod:`proxsmc.sensors`; it is imported
here too, where it was declared before.)"""

from __future__ import annotations

from ..sensors import Sensor  # noqa: F401  (its former home)
from .base import (
    DISTURBANCES,
    CallableDisturbance,
    Disturbance,
    NoDisturbance,
    disturbance_source_hash,  # noqa: F401  (closedloop keys a run by it)
    make_disturbance,
    register_disturbance,
    unregister_disturbance,
)
from .constant import ConstantDisturbance
from .sine import SineDisturbance
from .step import StepDisturbance

__all__ = ["Disturbance", "ConstantDisturbance", "SineDisturbance", "StepDisturbance",
           "CallableDisturbance", "DISTURBANCES", "make_disturbance",
           "register_disturbance", "unregister_disturbance"]

for _cls in (NoDisturbance, ConstantDisturbance, SineDisturbance, StepDisturbance):
    register_disturbance(_cls)
del _cls
