"""The measurement model :class:`Sensor` and the registry of the velocity estimators."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..engine import sensors as S
from ..params import ParameterError, check_fields, param
from .base import BackwardDifference, TrueVelocity, VelocityEstimator
from .filtered import FilteredDifference
from .levant import Levant

VELOCITY_ESTIMATORS: dict[str, type[VelocityEstimator]] = {
    c.name: c for c in (TrueVelocity, BackwardDifference, FilteredDifference, Levant)}
_OWNED = tuple(dict.fromkeys(k for c in VELOCITY_ESTIMATORS.values() for k in c.keys))
S.install_velocity_estimators([(c.code, c.step) for c in VELOCITY_ESTIMATORS.values()])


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
