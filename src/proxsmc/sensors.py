"""The measurement model (:class:`Sensor`) and one descriptor per velocity estimator.

A velocity estimator turns the measured position into the velocity the controller reads
(``[sensor] velocity``).  Its descriptor (a :class:`VelocityEstimator` subclass) declares
its name, its code in the compiled laws (``VEL_*`` of :mod:`proxsmc.engine.sensors`, where
its compiled update is), the sensor keys it owns (declared with their units on
:class:`Sensor`; refused with another estimator), those it requires, their defaults, its
parameter vector and its lag.  :data:`VELOCITY_ESTIMATORS`, the choices of
``[sensor] velocity`` and the ownership checks are built from the descriptors.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .engine import sensors as S
from .params import ParameterError, check_fields, param

__all__ = ["Sensor", "VelocityEstimator", "VELOCITY_ESTIMATORS"]


class VelocityEstimator:
    """A velocity estimator's descriptor (see the module docstring)."""

    name: ClassVar[str] = ""
    code: ClassVar[int] = -1
    keys: ClassVar[tuple[str, ...]] = ()
    required: ClassVar[dict[str, str]] = {}  # key -> why it is needed
    defaults: ClassVar[dict[str, Any]] = {}

    @classmethod
    def vector(cls, sensor: Sensor, T: float) -> np.ndarray:
        """The parameter vector ``sp`` at sample period ``T`` [s]."""
        return np.zeros(S.N_SPARAM)

    @classmethod
    def lag(cls, T: float, sp: np.ndarray) -> float:
        """Low-frequency lag [s] of the estimate behind q' (a ramp in velocity)."""
        return S.estimator_lag(cls.code, T, sp)

    @classmethod
    def check(cls, sensor: Sensor, T: float) -> None:
        """Refuse what the estimator cannot do at sample period ``T``."""

    @classmethod
    def describe(cls, sensor: Sensor) -> str:
        """Its parameters in words (the C export's header)."""
        return ""


class TrueVelocity(VelocityEstimator):
    """A velocity sensor: q' itself (plus ``noise_qdot``)."""

    name = "true"
    code = S.VEL_TRUE


class BackwardDifference(VelocityEstimator):
    """The backward difference of the measured position."""

    name = "difference"
    code = S.VEL_DIFF


class FilteredDifference(VelocityEstimator):
    """The backward difference through a Butterworth low-pass (Tustin, prewarped)."""

    name = "filtered"
    code = S.VEL_FILTERED
    keys = ("cutoff", "order")
    required = {"cutoff": "the low-pass cutoff [Hz]"}
    defaults = {"order": 2}

    @classmethod
    def vector(cls, sensor: Sensor, T: float) -> np.ndarray:
        return S.sensor_vector(cls.code, T, cutoff=sensor.cutoff, order=sensor.order)

    @classmethod
    def check(cls, sensor: Sensor, T: float) -> None:
        if not sensor.cutoff < 0.5 / T:
            raise ParameterError(f"sensor.cutoff ({sensor.cutoff!r} Hz) must be below the "
                                 f"Nyquist frequency 1 / (2 T) = {0.5 / T:g} Hz of T = {T!r} s")

    @classmethod
    def describe(cls, sensor: Sensor) -> str:
        return f" (order {sensor.order}, cutoff {sensor.cutoff:g} Hz)"


class Levant(VelocityEstimator):
    """Levant's robust exact differentiator, implicit Euler."""

    name = "levant"
    code = S.VEL_LEVANT
    keys = ("L",)
    required = {"L": "a bound of |q''| [q-unit/s^2] (the differentiator's Lipschitz "
                     "constant)"}

    @classmethod
    def vector(cls, sensor: Sensor, T: float) -> np.ndarray:
        return S.sensor_vector(cls.code, T, L=sensor.L)

    @classmethod
    def describe(cls, sensor: Sensor) -> str:
        return f" (L = {sensor.L:g})"


VELOCITY_ESTIMATORS: dict[str, type[VelocityEstimator]] = {
    c.name: c for c in (TrueVelocity, BackwardDifference, FilteredDifference, Levant)}
_OWNED = tuple(dict.fromkeys(k for c in VELOCITY_ESTIMATORS.values() for k in c.keys))


@dataclass(frozen=True, kw_only=True)
class Sensor:
    """Measurement model: white Gaussian noise (seeded) and how the velocity is measured.

    ``velocity = "true"`` measures q' directly (plus ``noise_qdot``);
    ``"difference"`` takes the backward difference of the measured position;
    ``"filtered"`` passes that difference through a Butterworth low-pass of ``order`` 1 or
    2 (default 2) with ``cutoff`` [Hz] (Tustin, prewarped);
    ``"levant"`` is Levant's robust exact differentiator with ``L`` [q-unit/s^2] a bound
    of ``|q''|`` (implicit Euler).  See :mod:`proxsmc.engine.sensors`.  ``cutoff`` and
    ``order`` belong to ``"filtered"`` only, ``L`` to ``"levant"`` only.
    """

    noise_q: float = param("q-unit", "standard deviation of the position noise", 0.0, lo=0.0)
    noise_qdot: float = param("q-unit/s", "standard deviation of the velocity noise", 0.0,
                              lo=0.0)
    velocity: str = param("-", "velocity measurement", "true", kind=str,
                          choices=tuple(VELOCITY_ESTIMATORS))
    cutoff: float | None = param("Hz", "cutoff of the velocity low-pass (velocity = "
                                 "'filtered')", None, lo=0.0, lo_open=True)
    order: int | None = param("-", "order of the velocity low-pass, 1 or 2 (velocity = "
                              "'filtered', default 2)", None, kind=int, lo=1, hi=2)
    L: float | None = param("q-unit/s^2", "bound of |q''| for Levant's differentiator "
                            "(velocity = 'levant')", None, lo=0.0, lo_open=True)
    seed: int = param("-", "noise seed", 0, kind=int, lo=0)

    def __post_init__(self):
        check_fields(self)
        est = self.estimator
        for key in _OWNED:
            if key not in est.keys and getattr(self, key) is not None:
                users = [c.name for c in VELOCITY_ESTIMATORS.values() if key in c.keys]
                raise ParameterError(f"{key} is a parameter of velocity = "
                                     f"'{users[0]}', not of velocity = '{self.velocity}'")
        for key, why in est.required.items():
            if getattr(self, key) is None:
                raise ParameterError(f"velocity = '{est.name}' needs {key}, {why}")
        for key, value in est.defaults.items():
            if getattr(self, key) is None:
                object.__setattr__(self, key, value)

    @property
    def estimator(self) -> type[VelocityEstimator]:
        """The descriptor of the velocity estimator."""
        return VELOCITY_ESTIMATORS[self.velocity]

    @property
    def mode(self) -> int:
        """The velocity mode of :mod:`proxsmc.engine.sensors` (``VEL_*``)."""
        return self.estimator.code

    def check_period(self, T: float) -> None:
        """Refuse what the velocity estimator cannot do at sample period ``T`` (a cutoff at or
        above the Nyquist frequency)."""
        self.estimator.check(self, T)

    def to_array(self, T: float) -> np.ndarray:
        """The velocity estimator's parameter vector ``sp`` at sample period ``T`` [s]."""
        self.check_period(T)
        return self.estimator.vector(self, T)

    def lag(self, T: float) -> float:
        """Low-frequency lag [s] of the velocity estimate behind q' (0 for ``"true"``)."""
        return self.estimator.lag(T, self.to_array(T))

    def noise(self, n: int, stream: int | None = None) -> np.ndarray:
        """(2, n) noise samples, or a (2, 0) array when there is no noise; ``stream``: an
        independent stream of the same seed (a robot's joint ``i`` draws stream ``i``)."""
        if self.noise_q == 0.0 and self.noise_qdot == 0.0:
            return np.zeros((2, 0))
        rng = np.random.default_rng(self.seed if stream is None else [self.seed, stream])
        return np.stack([rng.normal(0.0, self.noise_q, n), rng.normal(0.0, self.noise_qdot, n)])

    def to_dict(self):
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if getattr(self, f.name) is not None}
