"""The model-based sliding mode controllers the paper is judged against: SMC with sgn and
with a boundary layer (sat), their descriptors and their one compiled law."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .._jit import jit
from ..engine import controllers as L
from ..engine.controllers import N_HEADER, SIG_SIGMA_Q
from ..params import param
from .base import ModelBased

S_H, S_GAMMA, S_PHI = range(N_HEADER, N_HEADER + 3)


@jit(inline=True)
def smc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig, boundary):
    """Model-based SMC; ``boundary`` uses sat(sigma_q / phi) instead of sgn(sigma_q)."""
    h = c[S_H]
    sq = qd_d - v + h * (qd - q)
    if boundary:
        sw = min(max(sq / c[S_PHI], -1.0), 1.0)
    else:
        sw = 1.0 if sq > 0.0 else (-1.0 if sq < 0.0 else 0.0)
    sig[SIG_SIGMA_Q] = sq
    return (qd_dd - fh + h * (qd_d - v) + c[S_GAMMA] * sw) / bh


@jit(inline=True)
def smc_plain_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """SMC with sgn (:func:`smc_law` without the boundary layer)."""
    return smc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig, False)


@jit(inline=True)
def smc_bl_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """SMC with the boundary layer (:func:`smc_law`)."""
    return smc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig, True)


@dataclass(frozen=True, kw_only=True, eq=False)
class SMC(ModelBased):
    """Model-based SMC: ``u = (qd'' - f_hat + H (qd' - q') + Gamma sgn(sigma_q)) / b_hat``."""

    type_name: ClassVar[str] = "smc"
    ctype: ClassVar[int] = L.SMC
    gains: ClassVar[dict[str, int]] = {"H": S_H, "Gamma": S_GAMMA}
    law = smc_plain_law
    sliding = (S_H, False)
    default_gains = {"pma": {"H": 5.0, "Gamma": 20.0}, "pendulum": {"H": 10.0, "Gamma": 20.0},
                     "arm2": {"H": 20.0, "Gamma": 20.0},
                     "maglev": {"H": 10.0, "Gamma": 5.0}, "msd": {"H": 10.0, "Gamma": 20.0}}
    c_export = {"templates": ("law_smc.c",),
                "call": "${P}_smc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, par, s, sig, 0)"}

    @staticmethod
    def tuning_rule(b, controller):
        return {"H": (b.h_slope, b.w_ref / 5.0, b.w_hi,
                      "H = 2 w_ref (reference RMS frequency), up to the coupling range"),
                "Gamma": b.decade(b.accel, "Gamma = |b_hat| (u_max - u_min) / 2")}

    H: float = param("1/s", "sliding-surface slope H", lo=0.0, lo_open=True)
    Gamma: float = param("q-unit/s^2", "switching gain", lo=0.0)


@dataclass(frozen=True, kw_only=True, eq=False)
class SMCBoundaryLayer(ModelBased):
    """SMC with a boundary layer: ``sgn(sigma_q)`` replaced by ``sat(sigma_q / phi)``."""

    type_name: ClassVar[str] = "smc-bl"
    ctype: ClassVar[int] = L.SMC_BL
    gains: ClassVar[dict[str, int]] = {"H": S_H, "Gamma": S_GAMMA, "phi": S_PHI}
    law = smc_bl_law
    sliding = (S_H, False)
    default_gains = {"pma": {"H": 5.0, "Gamma": 20.0, "phi": 0.01},
                     "pendulum": {"H": 10.0, "Gamma": 20.0, "phi": 0.1},
                     "maglev": {"H": 10.0, "Gamma": 5.0, "phi": 0.01},
                     "msd": {"H": 10.0, "Gamma": 20.0, "phi": 0.1},
                     "arm2": {"H": 20.0, "Gamma": 20.0, "phi": 0.5}}
    c_export = {"templates": ("law_smc.c",),
                "call": "${P}_smc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, par, s, sig, 1)"}

    @staticmethod
    def tuning_rule(b, controller):
        out = SMC.tuning_rule(b, controller)
        out["phi"] = b.decade(b.accel / b.w_c, "phi = Gamma / w_c (linear gain of the layer w_c)")
        return out

    H: float = param("1/s", "sliding-surface slope H", lo=0.0, lo_open=True)
    Gamma: float = param("q-unit/s^2", "switching gain", lo=0.0)
    phi: float = param("q-unit/s", "boundary-layer thickness", lo=0.0, lo_open=True)
