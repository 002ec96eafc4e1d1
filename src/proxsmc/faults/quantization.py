"""Quantization of the position measurement: its descriptor and its compiled step in the
measurement chain."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .._jit import jit
from ..engine import record as E
from ..engine.record import F_QUANT, FP_QUANT_STEP
from ..params import param
from .base import Window


@jit(inline=True)
def quantization_step(fp, T, k, mask, qm, vm, fs, buf_q, buf_v):
    """Inside the window a finite position is rounded to the nearest multiple of the step."""
    if mask & (1 << F_QUANT) and fp[FP_QUANT_STEP] > 0.0 and math.isfinite(qm):
        qm = fp[FP_QUANT_STEP] * math.floor(qm / fp[FP_QUANT_STEP] + 0.5)
    return qm, vm


@dataclass(frozen=True, kw_only=True)
class Quantization(Window):
    """The position measurement is rounded to a multiple of ``step``."""

    name = "quantization"
    stage = "measurement"
    law = quantization_step
    index = E.F_QUANT
    slot = ("step", E.FP_QUANT_STEP)

    step: float = param("q-unit", "quantization step", lo=0.0, lo_open=True)
