"""A measurement delay of a whole number of sample periods: its descriptor and its compiled
step in the measurement chain."""

from __future__ import annotations

from dataclasses import dataclass

from .._jit import jit
from ..engine import record as E
from ..engine.record import F_DELAY
from ..params import param
from .base import Window


@jit(inline=True)
def delay_step(fp, T, k, mask, qm, vm, fs, buf_q, buf_v):
    """Every sample enters the delay line ``buf_q``, ``buf_v`` (its length: the delay + 1);
    inside the window the controller reads the oldest (the first sample's before the line
    is full)."""
    nbuf = buf_q.shape[0]
    slot = k % nbuf
    buf_q[slot] = qm
    buf_v[slot] = vm
    if mask & (1 << F_DELAY) and nbuf > 1:
        old = (k - (nbuf - 1)) % nbuf
        if k >= nbuf - 1:
            qm = buf_q[old]
            vm = buf_v[old]
        else:
            qm = buf_q[0]
            vm = buf_v[0]
    return qm, vm


@dataclass(frozen=True, kw_only=True)
class Delay(Window):
    """The controller sees the measurement of ``samples`` periods ago."""

    name = "delay"
    stage = "measurement"
    law = delay_step
    index = E.F_DELAY
    slot = ("samples", E.FP_DELAY_N)

    samples: int = param("-", "delay in sample periods", kind=int, lo=1, hi=E.MAX_DELAY)
