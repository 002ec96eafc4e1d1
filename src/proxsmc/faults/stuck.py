"""A stuck sensor, repeating the value it had when the fault began: its descriptor and its
compiled step in the measurement chain."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .._jit import jit
from ..engine import record as E
from ..engine.record import F_STUCK, FS_STUCK_Q, FS_STUCK_V
from .base import Window


@jit(inline=True)
def stuck_step(fp, T, k, mask, qm, vm, fs, buf_q, buf_v):
    """Inside the window the sensor repeats the values it had when the fault began (held in
    ``fs``); outside, the held values are cleared."""
    if mask & (1 << F_STUCK):
        if math.isnan(fs[FS_STUCK_Q]):
            fs[FS_STUCK_Q] = qm
            fs[FS_STUCK_V] = vm
        qm = fs[FS_STUCK_Q]
        vm = fs[FS_STUCK_V]
    else:
        fs[FS_STUCK_Q] = math.nan
    return qm, vm


@dataclass(frozen=True, kw_only=True)
class Stuck(Window):
    """The sensor repeats the value it had when the fault began."""

    name = "stuck"
    stage = "measurement"
    law = stuck_step
    index = E.F_STUCK
