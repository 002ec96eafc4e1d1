"""The velocity estimators' descriptor base class, and the two plain modes of the measurement
chain: the velocity channel itself and the backward difference (their law is the chain's
own, :func:`proxsmc.engine.sensors.velocity_update`)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ..engine import sensors as S


class VelocityEstimator:
    """A velocity estimator's descriptor: its name (``[sensor] velocity``), its code
    (``VEL_*`` of :mod:`proxsmc.engine.sensors`), the sensor keys it owns (declared with their
    units on :class:`~proxsmc.sensors.Sensor`; refused with another estimator), those it
    requires, their defaults, its parameter vector, its lag and, for a guarded estimator, its
    compiled ``step(qm, qlast, h, sp, ss)`` (:data:`proxsmc.engine.sensors.STEP_ARGS`)."""

    name: ClassVar[str] = ""
    code: ClassVar[int] = -1
    keys: ClassVar[tuple[str, ...]] = ()
    required: ClassVar[dict[str, str]] = {}  # key -> why it is needed
    defaults: ClassVar[dict[str, Any]] = {}
    step: ClassVar[Any] = None

    @classmethod
    def vector(cls, sensor, T: float) -> np.ndarray:
        """The parameter vector ``sp`` at sample period ``T`` [s]."""
        return np.zeros(S.N_SPARAM)

    @classmethod
    def lag(cls, T: float, sp: np.ndarray) -> float:
        """Low-frequency lag [s] of the estimate behind q' (a ramp in velocity)."""
        return 0.5 * T  # the backward difference (Levant on its sliding set is the same)

    @classmethod
    def check(cls, sensor, T: float) -> None:
        """Refuse what the estimator cannot do at sample period ``T``."""

    @classmethod
    def describe(cls, sensor) -> str:
        """Its parameters in words (the C export's header)."""
        return ""


class TrueVelocity(VelocityEstimator):
    """A velocity sensor: q' itself (plus ``noise_qdot``)."""

    name = "true"
    code = S.VEL_TRUE

    @classmethod
    def lag(cls, T: float, sp: np.ndarray) -> float:
        return 0.0


class BackwardDifference(VelocityEstimator):
    """The backward difference of the measured position."""

    name = "difference"
    code = S.VEL_DIFF
