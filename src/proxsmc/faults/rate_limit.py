"""An actuator rate limit: its descriptor and its compiled step at the actuator."""

from __future__ import annotations

from dataclasses import dataclass

from .._jit import jit
from ..engine import record as E
from ..engine.record import F_RATE, FP_RATE, FS_UPREV
from ..params import param
from .base import Window


@jit(inline=True)
def rate_limit_step(fp, T, k, mask, u, fs):
    """Inside the window (after the first sample) the input moves at most ``rate T`` from the
    last one held."""
    if k > 0 and mask & (1 << F_RATE):
        du = fp[FP_RATE] * T
        u = min(max(u, fs[FS_UPREV] - du), fs[FS_UPREV] + du)
    return u


@dataclass(frozen=True, kw_only=True)
class RateLimit(Window):
    """The actuator input changes by at most ``rate`` per second."""

    name = "rate_limit"
    stage = "actuator"
    law = rate_limit_step
    index = E.F_RATE
    slot = ("rate", E.FP_RATE)

    rate: float = param("u-unit/s", "largest input rate", lo=0.0, lo_open=True)
