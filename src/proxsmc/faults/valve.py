"""A first-order input lag (the valve's pressure dynamics): its descriptor and its compiled
step at the actuator."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .._jit import jit
from ..engine import record as E
from ..engine.record import F_VALVE, FS_UVALVE
from ..params import param
from .base import Window


@jit(inline=True)
def valve_step(fp, T, k, mask, u, fs):
    """The valve's state at t_k: the command itself outside the window (and at the start);
    inside, the state the plant's input lag reached (the lag itself is integrated with the
    plant: :mod:`proxsmc.engine.integrate`)."""
    if math.isnan(fs[FS_UVALVE]) or not mask & (1 << F_VALVE):
        fs[FS_UVALVE] = u
    return u


@dataclass(frozen=True, kw_only=True)
class Valve(Window):
    """The plant input follows the command through a first-order lag (pressure dynamics)."""

    name = "valve"
    stage = "actuator"
    law = valve_step
    index = E.F_VALVE
    slot = ("tau", E.FP_VALVE_TAU)

    tau: float = param("s", "time constant", lo=0.0, lo_open=True)
