"""An online RBF network estimate of ``f + d`` with projection (docs/model-free.md): its
descriptor and its compiled estimate."""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit
from ..engine import controllers as L
from ..engine.controllers import (
    C_T,
    SIG_WNORM,
    ST_RBF,
    X_GW,
    X_NQ,
    X_NV,
    X_PRIOR,
    X_QHI,
    X_QLO,
    X_VMAX,
    X_WIDTH,
    X_WMAX,
    _b_bar,
    adapt_sliding,
)
from ..params import ParameterError
from .base import Estimator


@jit(inline=True)
def rbf_basis(i, j, q, v, c):
    """Gaussian basis function (i, j) of the grid over [X_QLO, X_QHI] x [-X_VMAX, X_VMAX]."""
    nq = int(c[X_NQ])
    nv = int(c[X_NV])
    span_q = c[X_QHI] - c[X_QLO]
    span_v = 2.0 * c[X_VMAX]
    if nq > 1:
        wq = c[X_WIDTH] * span_q / (nq - 1)
        cq = c[X_QLO] + i * span_q / (nq - 1)
    else:
        wq = c[X_WIDTH] * span_q
        cq = c[X_QLO] + 0.5 * span_q
    if nv > 1:
        wv = c[X_WIDTH] * span_v / (nv - 1)
        cv = -c[X_VMAX] + j * span_v / (nv - 1)
    else:
        wv = c[X_WIDTH] * span_v
        cv = 0.0
    dq = (q - cq) / wq
    dv = (v - cv) / wv
    return math.exp(-0.5 * (dq * dq + dv * dv))


@jit(inline=True)
def rbf_estimate(ctype, q, v, qd, qd_d, fh, c, s, sig):
    """Online RBF network ``f_hat = [f_model +] W' phi(q, q')``; the weights first take the
    explicit Euler step of ``W' = -Gamma_w phi sigma`` (sigma: :func:`adapt_sliding`), then the
    projection onto ``||W|| <= X_WMAX`` (docs/model-free.md derives the law)."""
    T = c[C_T]
    nq = int(c[X_NQ])
    nv = int(c[X_NV])
    inc = -T * c[X_GW] * adapt_sliding(ctype, q, v, qd, qd_d, c)
    if not math.isfinite(inc):
        inc = 0.0
    dot = 0.0
    n2 = 0.0
    for i in range(nq):
        for j in range(nv):
            k = ST_RBF + i * nv + j
            phi = rbf_basis(i, j, q, v, c)
            wk = s[k] + inc * phi
            s[k] = wk
            dot += wk * phi
            n2 += wk * wk
    norm = math.sqrt(n2)
    if norm > c[X_WMAX]:
        scale = c[X_WMAX] / norm
        for k in range(ST_RBF, ST_RBF + nq * nv):
            s[k] = s[k] * scale
        dot = dot * scale
        norm = c[X_WMAX]
    sig[SIG_WNORM] = norm
    return (fh + dot) if c[X_PRIOR] != 0.0 else dot


@jit(inline=True)
def rbf_law(ctype, t, q, v, qd, qd_d, fh, bh, c, s, sig):
    """The RBF network in the estimators' signature: (f_hat + d_hat, b_bar)."""
    return rbf_estimate(ctype, q, v, qd, qd_d, fh, c, s, sig), _b_bar(c, bh)


class RBFEstimator(Estimator):
    """An online RBF network ``f_hat = [f_model +] W' phi(q, q')`` with projection."""

    name = "rbf"
    code = L.EST_RBF
    keys = ("b_bar", "rbf_nq", "rbf_nv", "rbf_q_min", "rbf_q_max", "rbf_v_max", "rbf_width",
            "rbf_gain", "rbf_w_max", "rbf_prior")
    required = ("rbf_v_max", "rbf_gain", "rbf_w_max")
    defaults = {"rbf_nq": 7, "rbf_nv": 7, "rbf_width": 1.0, "rbf_prior": "model"}
    law = rbf_law

    @classmethod
    def q_range(cls, ctrl) -> tuple[float, float]:
        lo, hi = ctrl.model.operating_range()
        return (lo if ctrl.rbf_q_min is None else ctrl.rbf_q_min,
                hi if ctrl.rbf_q_max is None else ctrl.rbf_q_max)

    @classmethod
    def check(cls, ctrl) -> None:
        nq, nv = cls.value(ctrl, "rbf_nq"), cls.value(ctrl, "rbf_nv")
        if nq * nv > L.N_RBF_MAX:
            raise ParameterError(f"rbf_nq * rbf_nv must be <= {L.N_RBF_MAX}, got {nq} * {nv}")
        if ctrl.model is not None:
            lo, hi = cls.q_range(ctrl)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ParameterError(f"rbf_q_min ({lo!r}) must be finite and below rbf_q_max "
                                     f"({hi!r}); set both for a model without a finite "
                                     "operating range")

    @classmethod
    def fill(cls, ctrl, c: np.ndarray) -> None:
        c[L.X_NQ] = cls.value(ctrl, "rbf_nq")
        c[L.X_NV] = cls.value(ctrl, "rbf_nv")
        c[L.X_QLO], c[L.X_QHI] = cls.q_range(ctrl)
        c[L.X_VMAX] = ctrl.rbf_v_max
        c[L.X_GW] = ctrl.rbf_gain
        c[L.X_WMAX] = ctrl.rbf_w_max
        c[L.X_PRIOR] = 1.0 if cls.value(ctrl, "rbf_prior") == "model" else 0.0
        c[L.X_WIDTH] = cls.value(ctrl, "rbf_width")
