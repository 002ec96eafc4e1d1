"""The paper's extended model-based PSMC (EPSMC), eq. (2)-(7): its descriptor and its
compiled law (the backward-Euler proxy in closed form)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .._jit import jit
from ..engine import controllers as L
from ..engine.controllers import (
    C_T,
    N_HEADER,
    SIG_COUPLING,
    SIG_P,
    SIG_PDOT,
    SIG_SIGMA_P,
    SIG_SIGMA_Q,
    ST_P,
    ST_PDOT,
    implicit_sgn_solve,
)
from ..params import ParameterError, param
from .base import ModelBased

E_KP, E_KD, E_H, E_GAMMA, E_MP = range(N_HEADER, N_HEADER + 5)


@jit(inline=True)
def epsmc_gap(q, v, qd, qd_d, qd_dd, c, s):
    """The implicit step of :func:`epsmc_law` as ``alpha (x - x0) in Gamma Sgn(xstar - x)``:
    returns ``(x0, xstar, alpha)``, ``x`` the proxy position ``p_k`` (``m_p = 0``) or its
    rate ``p'_k`` (``m_p > 0``).  Written once: the scalar law solves it with
    :func:`implicit_sgn_solve`, the n-joint "ball" proxy couples the joints' gaps
    (:mod:`proxsmc.engine.joints`)."""
    T = c[C_T]
    kp = c[E_KP]
    kd = c[E_KD]
    h = c[E_H]
    mp = c[E_MP]
    P = s[ST_P]
    if mp == 0.0:
        # K_P (p-q) + K_D ((p-P)/T - v) in Gamma Sgn(qd' - (p-P)/T + H (qd - p)), eq. (7), m_p = 0
        alpha = kp + kd / T
        p0 = (kp * q + kd * P / T + kd * v) / alpha
        pstar = (qd_d + P / T + h * qd) / (1.0 / T + h)
        return p0, pstar, alpha
    # eq. (7) with m_p > 0: backward Euler on p' and p, unknown w = p'_k
    W = s[ST_PDOT]
    a = mp / T + mp * h + kp * T + kd
    w0 = (mp * W / T - kp * (P - q) + kd * v + mp * qd_dd + mp * h * qd_d) / a
    wstar = (qd_d + h * (qd - P)) / (1.0 + h * T)
    return w0, wstar, a


@jit(inline=True)
def epsmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """Extended model-based PSMC, eq. (2)-(7), backward Euler, exact closed form."""
    T = c[C_T]
    kp = c[E_KP]
    kd = c[E_KD]
    h = c[E_H]
    gam = c[E_GAMMA]
    mp = c[E_MP]
    P = s[ST_P]
    x0, xstar, alpha = epsmc_gap(q, v, qd, qd_d, qd_dd, c, s)
    if mp == 0.0:
        p, coupling = implicit_sgn_solve(x0, xstar, alpha, gam)
        pdot = (p - P) / T
    else:
        pdot, _ = implicit_sgn_solve(x0, xstar, alpha, gam)
        p = P + T * pdot
        coupling = kp * (p - q) + kd * (pdot - v)
    s[ST_P] = p
    s[ST_PDOT] = pdot
    sig[SIG_P] = p
    sig[SIG_PDOT] = pdot
    sig[SIG_SIGMA_P] = qd_d - pdot + h * (qd - p)  # eq. (2)
    sig[SIG_SIGMA_Q] = qd_d - v + h * (qd - q)  # eq. (3)
    sig[SIG_COUPLING] = coupling
    return (coupling - fh - h * v + h * qd_d + qd_dd) / bh  # eq. (6)


@dataclass(frozen=True, kw_only=True, eq=False)
class EPSMC(ModelBased):
    """Extended model-based PSMC of the paper, eq. (2)-(7), backward-Euler proxy.

    The coupling ``K_P (p-q) + K_D (p'-q')`` is bounded by ``Gamma`` at every
    sample (``m_p = 0``): the safety property.
    """

    type_name: ClassVar[str] = "epsmc"
    ctype: ClassVar[int] = L.EPSMC
    gains: ClassVar[dict[str, int]] = {"KP": E_KP, "KD": E_KD, "H": E_H,
                                       "Gamma": E_GAMMA, "m_p": E_MP}
    is_proxy: ClassVar[bool] = True
    law = epsmc_law
    gap = epsmc_gap
    proxy_bound = E_GAMMA
    sliding = (E_H, False)
    default_gains = {
        "pma": {"KP": 40000.0, "KD": 400.0, "H": 5.0, "Gamma": 20.0},
        "arm2": {"KP": 2500.0, "KD": 100.0, "H": 5.0, "Gamma": 60.0},  # per joint, rad/s^2
        "pendulum": {"KP": 10000.0, "KD": 200.0, "H": 10.0, "Gamma": 20.0},
        "maglev": {"KP": 40000.0, "KD": 400.0, "H": 10.0, "Gamma": 5.0},
        "msd": {"KP": 10000.0, "KD": 200.0, "H": 10.0, "Gamma": 20.0},
    }
    c_export = {"templates": ("proxy.c", "law_epsmc.c"),
                "call": "${P}_epsmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, par, s, sig)",
                "gap": """    double T = c->par.T;
    double kp = c->par.KP;
    double kd = c->par.KD;
    double h = c->par.H;
    double mp = c->par.m_p;
    double P = c->state.p;
    double W, a;
    if (mp == 0.0) {
        *alpha = kp + kd / T;
        *x0 = (kp * q + kd * P / T + kd * v) / *alpha;
        *xstar = (qd_d + P / T + h * qd) / (1.0 / T + h);
        return;
    }
    W = c->state.p_dot;
    a = mp / T + mp * h + kp * T + kd;
    *x0 = (mp * W / T - kp * (P - q) + kd * v + mp * qd_dd + mp * h * qd_d) / a;
    *xstar = (qd_d + h * (qd - P)) / (1.0 + h * T);
    *alpha = a;"""}

    @staticmethod
    def tuning_rule(b, controller):
        h = b.h_slope
        return {
            "KP": b.band(lambda w: w * w, "K_P = w_c^2 (coupling bandwidth pi/(10 T))"),
            "KD": (2.0 * b.w_c - h, b.w_lo, 4.0 * b.w_hi,
                   "K_D = 2 sqrt(K_P) - H (damping ratio (K_D + H) / (2 sqrt(K_P)) = 1)"),
            "H": (h, b.w_ref / 5.0, 10.0 * b.w_ref, "H = 2 w_ref (reference RMS frequency)"),
            "Gamma": b.decade(b.accel, "Gamma = |b_hat| (u_max - u_min) / 2 (model at mid "
                            "input)"),
        }

    @staticmethod
    def tuning_held(b, controller):
        return {"m_p": 0.0}

    KP: float = param("1/s^2", "virtual-coupling stiffness K_P", lo=0.0)
    KD: float = param("1/s", "virtual-coupling damping K_D", lo=0.0)
    H: float = param("1/s", "sliding-surface slope H (1/H: time constant of the slow recovery)",
                     lo=0.0, lo_open=True)
    Gamma: float = param("q-unit/s^2", "switching gain: bound of the coupling acceleration",
                         lo=0.0)
    m_p: float = param("-", "proxy mass (0: massless proxy)", 0.0, lo=0.0)

    def _check(self):
        if self.KP + self.KD / self.T <= 0.0:
            raise ParameterError("KP and KD cannot both be 0")
