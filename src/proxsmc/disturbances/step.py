"""A step disturbance, ``d = before`` until ``time``, ``after`` from then on: its descriptor
and its compiled law."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from .._jit import jit
from ..engine import disturbance as L
from ..engine.disturbance import D_A0, D_A1, D_A2
from ..params import param
from .base import Disturbance


@jit(inline=True)
def step_d(t, dp):
    """step: a1 before t = a0, a2 from then on."""
    return dp[D_A2] if t >= dp[D_A0] else dp[D_A1]


@dataclass(frozen=True, kw_only=True)
class StepDisturbance(Disturbance):
    """``d = before`` for t < time, ``after`` from then on."""

    type_name: ClassVar[str] = "step"
    dtype: ClassVar[int] = L.STEP
    layout: ClassVar[tuple[str, ...]] = ("time", "before", "after")
    law: ClassVar[Any] = step_d
    time: float = param("s", "switching time", lo=0.0)
    before: float = param("q-unit/s^2", "value before", 0.0)
    after: float = param("q-unit/s^2", "value after")
