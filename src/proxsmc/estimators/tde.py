"""Time-delay estimation of ``f + d`` (docs/model-free.md): its descriptor and its compiled
estimate."""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit
from ..engine import controllers as L
from ..engine.controllers import C_T, ST_FEST, ST_TPREV, ST_ULAST, ST_VPREV, X_CUT, _b_bar
from ..params import ParameterError
from .base import Estimator


@jit(inline=True)
def tde_estimate(t, v, fh, bb, c, s):
    """Time-delay estimate of f + d: ``a_hat_{k-1} - b_bar u_{k-1}``, a_hat the backward
    difference of the measured velocity, through a first-order low-pass (cutoff X_CUT Hz,
    0: none).  Without the samples k-1 (the first sample, or the last valid sample is not the
    previous one: after a refused sample): the held estimate ST_FEST, or the model's f before
    any.  (controller_step stores the result in ST_FEST.)"""
    T = c[C_T]
    held = s[ST_FEST]
    raw = (v - s[ST_VPREV]) / T - bb * s[ST_ULAST]
    if not abs(t - s[ST_TPREV] - T) <= 0.5 * T:
        raw = math.nan
    if not math.isfinite(raw):
        f = held if math.isfinite(held) else fh
    elif c[X_CUT] > 0.0 and math.isfinite(held):
        f = held - math.expm1(-2.0 * math.pi * c[X_CUT] * T) * (raw - held)
    else:
        f = raw
    return f


@jit(inline=True)
def tde_law(ctype, t, q, v, qd, qd_d, fh, bh, c, s, sig):
    """The time-delay estimator in the estimators' signature: (f_hat + d_hat, b_bar)."""
    return tde_estimate(t, v, fh, _b_bar(c, bh), c, s), _b_bar(c, bh)


class TimeDelayEstimator(Estimator):
    """Time-delay estimation: ``a_hat_{k-1} - b_bar u_{k-1}``, optionally low-passed."""

    name = "tde"
    code = L.EST_TDE
    keys = ("b_bar", "tde_cutoff")
    law = tde_law

    @classmethod
    def check(cls, ctrl) -> None:
        if ctrl.tde_cutoff is not None and not ctrl.tde_cutoff < 0.5 / ctrl.T:
            raise ParameterError(f"tde_cutoff ({ctrl.tde_cutoff:g} Hz) must be below the "
                                 f"Nyquist frequency 1 / (2 T) = {0.5 / ctrl.T:g} Hz of T = "
                                 f"{ctrl.T:g} s")
        if ctrl.model is not None and ctrl.b_bar is not None:
            lo, hi = ctrl.model.operating_range()
            if math.isfinite(lo) and math.isfinite(hi):
                qs = np.linspace(lo, hi, 21)
                ctrl.check_tde_condition(ctrl.model, qs, np.zeros(1), "the nominal model")

    @classmethod
    def fill(cls, ctrl, c: np.ndarray) -> None:
        c[L.X_CUT] = 0.0 if ctrl.tde_cutoff is None else ctrl.tde_cutoff
