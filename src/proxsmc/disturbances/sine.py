"""A sine disturbance, ``d = amplitude sin(2 pi frequency t + phase) + offset``: its descriptor
and its compiled law (the phase is the engine's, shared by the runs of one frequency and
phase: :func:`proxsmc.engine.disturbance.sine_phase`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from .._jit import jit
from ..engine import disturbance as L
from ..engine.disturbance import sine_phase, sine_value
from ..params import param
from .base import Disturbance


@jit(inline=True)
def sine_d(t, dp):
    """sine: a0 sin(2 pi a1 t + a2) + a3."""
    return sine_value(math.sin(sine_phase(t, dp)), dp)


@dataclass(frozen=True, kw_only=True)
class SineDisturbance(Disturbance):
    """``d = amplitude sin(2 pi frequency t + phase) + offset``."""

    type_name: ClassVar[str] = "sine"
    dtype: ClassVar[int] = L.SINE
    layout: ClassVar[tuple[str, ...]] = ("amplitude", "frequency", "phase", "offset")
    law: ClassVar[Any] = sine_d
    amplitude: float = param("q-unit/s^2", "amplitude")
    frequency: float = param("Hz", "frequency", lo=0.0)
    phase: float = param("rad", "phase", 0.0)
    offset: float = param("q-unit/s^2", "offset", 0.0)
