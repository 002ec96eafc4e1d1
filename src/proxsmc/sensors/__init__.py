"""The measurement model (:class:`Sensor`) and one descriptor per velocity estimator.

A velocity estimator turns the measured position into the velocity the controller reads
(``[sensor] velocity``).  Its descriptor (a :class:`VelocityEstimator` subclass) declares
its name, its code in the compiled laws (``VEL_*`` of :mod:`proxsmc.engine.sensors`), its
compiled step (a module each: :mod:`~proxsmc.sensors.filtered`,
:mod:`~proxsmc.sensors.levant`; the velocity channel and the plain difference are the
measurement chain's own, :mod:`~proxsmc.sensors.base`), the sensor keys it owns
(declared with their units on :class:`Sensor`; refused with another estimator), those it
requires, their defaults, its parameter vector and its lag.  :data:`VELOCITY_ESTIMATORS`,
the choices of ``[sensor] velocity`` and the ownership checks are built from the
descriptors (:mod:`~proxsmc.sensors.sensor`).
"""

from __future__ import annotations

from .base import VelocityEstimator
from .sensor import VELOCITY_ESTIMATORS, Sensor

__all__ = ["Sensor", "VelocityEstimator", "VELOCITY_ESTIMATORS"]
