"""A constant disturbance, ``d = value``: its descriptor and its compiled law."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from .._jit import jit
from ..engine import disturbance as L
from ..engine.disturbance import D_A0
from ..params import param
from .base import Disturbance


@jit(inline=True)
def constant_d(t, dp):
    """constant: a0."""
    return dp[D_A0]


@dataclass(frozen=True, kw_only=True)
class ConstantDisturbance(Disturbance):
    """``d = value``."""

    type_name: ClassVar[str] = "constant"
    dtype: ClassVar[int] = L.CONSTANT
    layout: ClassVar[tuple[str, ...]] = ("value",)
    law: ClassVar[Any] = constant_d
    value: float = param("q-unit/s^2", "constant acceleration disturbance")
