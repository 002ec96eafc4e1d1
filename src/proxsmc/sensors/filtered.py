"""The filtered difference: the backward difference of the measured position through a
Butterworth low-pass of order 1 or 2 (the bilinear rule, the cutoff prewarped, so the
discrete filter is -3 dB at exactly the cutoff): its descriptor and its compiled step."""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit
from ..engine import sensors as S
from ..engine.sensors import SP_A1, SP_A2, SP_B0, SP_B1, SP_B2, SS_D1, SS_D2, SS_Y1, SS_Y2
from ..params import ParameterError
from .base import VelocityEstimator


def butterworth_tustin(order: int, cutoff: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the Butterworth low-pass of ``order`` (1 or 2), ``cutoff`` [Hz], by the
    bilinear rule prewarped at the cutoff (sample period ``T`` [s]); ``a[0] = 1``, unit
    gain at DC.  Needs ``0 < cutoff < 1 / (2 T)``."""
    w = math.tan(math.pi * cutoff * T)  # prewarped omega_c T / 2
    if order == 1:
        g = w / (1.0 + w)
        return np.array([g, g, 0.0]), np.array([1.0, (w - 1.0) / (w + 1.0), 0.0])
    if order == 2:
        r2 = math.sqrt(2.0)
        den = 1.0 + r2 * w + w * w
        g = w * w / den
        return (np.array([g, 2.0 * g, g]),
                np.array([1.0, 2.0 * (w * w - 1.0) / den, (1.0 - r2 * w + w * w) / den]))
    raise ValueError(f"order must be 1 or 2, got {order!r}")


def dc_group_delay(b, a) -> float:
    """Group delay at zero frequency [samples] of ``b(z^-1) / a(z^-1)``: the lag of the
    steady response to a ramp (``sum k b_k / sum b_k - sum k a_k / sum a_k``)."""
    k = np.arange(len(b))
    return float(np.dot(k, b) / np.sum(b) - np.dot(np.arange(len(a)), a) / np.sum(a))


@jit(inline=True)
def filtered_update(d, sp, ss):
    """One sample of the low-pass on the difference ``d``; returns the new estimate."""
    y = (sp[SP_B0] * d + sp[SP_B1] * ss[SS_D1] + sp[SP_B2] * ss[SS_D2]
         - sp[SP_A1] * ss[SS_Y1] - sp[SP_A2] * ss[SS_Y2])
    ss[SS_D2] = ss[SS_D1]
    ss[SS_D1] = d
    ss[SS_Y2] = ss[SS_Y1]
    ss[SS_Y1] = y
    return y


@jit(inline=True)
def filtered_step(qm, qlast, h, sp, ss):
    """:func:`filtered_update` on the difference over ``h`` (the step of the table)."""
    return filtered_update((qm - qlast) / h, sp, ss)


class FilteredDifference(VelocityEstimator):
    """The backward difference through a Butterworth low-pass (Tustin, prewarped)."""

    name = "filtered"
    code = S.VEL_FILTERED
    step = filtered_step
    keys = ("cutoff", "order")
    required = {"cutoff": "the low-pass cutoff [Hz]"}
    defaults = {"order": 2}

    @classmethod
    def vector(cls, sensor, T: float) -> np.ndarray:
        sp = np.zeros(S.N_SPARAM)
        b, a = butterworth_tustin(int(sensor.order), float(sensor.cutoff), float(T))
        sp[S.SP_B0:S.SP_B2 + 1] = b
        sp[S.SP_A1] = a[1]
        sp[S.SP_A2] = a[2]
        return sp

    @classmethod
    def lag(cls, T: float, sp: np.ndarray) -> float:
        b = [sp[S.SP_B0], sp[S.SP_B1], sp[S.SP_B2]]
        a = [1.0, sp[S.SP_A1], sp[S.SP_A2]]
        return T * (0.5 + dc_group_delay(b, a))

    @classmethod
    def check(cls, sensor, T: float) -> None:
        if not sensor.cutoff < 0.5 / T:
            raise ParameterError(f"sensor.cutoff ({sensor.cutoff!r} Hz) must be below the "
                                 f"Nyquist frequency 1 / (2 T) = {0.5 / T:g} Hz of T = {T!r} s")

    @classmethod
    def describe(cls, sensor) -> str:
        return f" (order {sensor.order}, cutoff {sensor.cutoff:g} Hz)"
