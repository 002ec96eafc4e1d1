"""Disturbances ``d(t)`` of eq. (1) (an acceleration, q-unit/s^2) and the sensor model."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .laws import disturbance as L
from .params import ParameterError, check_fields, param

__all__ = ["Disturbance", "ConstantDisturbance", "SineDisturbance", "StepDisturbance",
           "CallableDisturbance", "Sensor", "DISTURBANCES", "make_disturbance"]


@dataclass(frozen=True, kw_only=True)
class Disturbance:
    type_name: ClassVar[str] = ""
    dtype: ClassVar[int] = L.NONE
    layout: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self):
        check_fields(self)

    @property
    def compiled(self) -> bool:
        return True

    def to_array(self) -> np.ndarray:
        d = np.zeros(L.N_DPARAM)
        d[L.D_TYPE] = self.dtype
        for i, name in enumerate(self.layout):
            d[L.D_A0 + i] = getattr(self, name)
        return d

    def __call__(self, t: float) -> float:
        return float(L.disturbance(float(t), self.to_array()))

    def to_dict(self) -> dict[str, Any]:
        out = {"type": self.type_name}
        out.update({f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        return out


@dataclass(frozen=True, kw_only=True)
class NoDisturbance(Disturbance):
    type_name: ClassVar[str] = "none"


@dataclass(frozen=True, kw_only=True)
class ConstantDisturbance(Disturbance):
    """``d = value``."""

    type_name: ClassVar[str] = "constant"
    dtype: ClassVar[int] = L.CONSTANT
    layout: ClassVar[tuple[str, ...]] = ("value",)
    value: float = param("q-unit/s^2", "constant acceleration disturbance")


@dataclass(frozen=True, kw_only=True)
class SineDisturbance(Disturbance):
    """``d = amplitude sin(2 pi frequency t + phase) + offset``."""

    type_name: ClassVar[str] = "sine"
    dtype: ClassVar[int] = L.SINE
    layout: ClassVar[tuple[str, ...]] = ("amplitude", "frequency", "phase", "offset")
    amplitude: float = param("q-unit/s^2", "amplitude")
    frequency: float = param("Hz", "frequency", lo=0.0)
    phase: float = param("rad", "phase", 0.0)
    offset: float = param("q-unit/s^2", "offset", 0.0)


@dataclass(frozen=True, kw_only=True)
class StepDisturbance(Disturbance):
    """``d = before`` for t < time, ``after`` from then on."""

    type_name: ClassVar[str] = "step"
    dtype: ClassVar[int] = L.STEP
    layout: ClassVar[tuple[str, ...]] = ("time", "before", "after")
    time: float = param("s", "switching time", lo=0.0)
    before: float = param("q-unit/s^2", "value before", 0.0)
    after: float = param("q-unit/s^2", "value after")


@dataclass(frozen=True, kw_only=True)
class CallableDisturbance(Disturbance):
    """A user function ``d(t)``; runs on the pure-Python path."""

    type_name: ClassVar[str] = "callable"
    func: Callable = dataclasses.field(default=None, metadata={"internal": True})

    def __post_init__(self):
        if not callable(self.func):
            raise ParameterError("CallableDisturbance needs a callable func(t)")

    @property
    def compiled(self) -> bool:
        return False

    def to_array(self) -> np.ndarray:
        d = np.zeros(L.N_DPARAM)
        d[L.D_TYPE] = -1.0
        return d

    def __call__(self, t):
        return float(self.func(t))


DISTURBANCES = {c.type_name: c for c in (NoDisturbance, ConstantDisturbance, SineDisturbance,
                                         StepDisturbance)}


def make_disturbance(type_name: str, **values) -> Disturbance:
    if type_name not in DISTURBANCES:
        from .params import suggest

        raise ParameterError(f"unknown disturbance type '{type_name}'"
                             + suggest(type_name, DISTURBANCES)
                             + f"; known: {', '.join(DISTURBANCES)}")
    return DISTURBANCES[type_name](**values)


@dataclass(frozen=True, kw_only=True)
class Sensor:
    """Measurement model: white Gaussian noise (seeded) and how the velocity is measured.

    ``velocity = "true"`` measures q' directly (plus ``noise_qdot``);
    ``"difference"`` takes the backward difference of the measured position.
    """

    noise_q: float = param("q-unit", "standard deviation of the position noise", 0.0, lo=0.0)
    noise_qdot: float = param("q-unit/s", "standard deviation of the velocity noise", 0.0,
                              lo=0.0)
    velocity: str = param("-", "velocity measurement", "true", kind=str,
                          choices=("true", "difference"))
    seed: int = param("-", "noise seed", 0, kind=int, lo=0)

    def __post_init__(self):
        check_fields(self)

    def noise(self, n: int) -> np.ndarray:
        """(2, n) noise samples, or a (2, 0) array when there is no noise."""
        if self.noise_q == 0.0 and self.noise_qdot == 0.0:
            return np.zeros((2, 0))
        rng = np.random.default_rng(self.seed)
        return np.stack([rng.normal(0.0, self.noise_q, n), rng.normal(0.0, self.noise_qdot, n)])

    def to_dict(self):
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
