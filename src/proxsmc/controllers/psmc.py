"""Kikuuwe et al.'s (2010) proxy-based sliding mode control (PSMC): its descriptor and its
compiled law (PID coupling, massless proxy, backward Euler in closed form)."""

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
    ST_A,
    ST_P,
    ST_PDOT,
    implicit_sgn_solve,
)
from ..params import ParameterError, param
from .base import ModelBased

K_KP, K_KI, K_KD, K_H, K_F, K_OUT, K_U0 = range(N_HEADER, N_HEADER + 7)


@jit(inline=True)
def psmc_gap(q, v, qd, qd_d, qd_dd, c, s):
    """The implicit step of :func:`psmc_law` as ``alpha (p - p0) in F Sgn(pstar - p)``:
    ``(p0, pstar, alpha)`` (see :func:`epsmc_gap`)."""
    T = c[C_T]
    kp = c[K_KP]
    ki = c[K_KI]
    kd = c[K_KD]
    h = c[K_H]
    P = s[ST_P]
    a_prev = s[ST_A]
    # tau = K_P (p-q) + K_I (a_prev + T (p-q)) + K_D ((p-P)/T - v)
    #     in F Sgn((qd-p) + H (qd' - (p-P)/T))
    alpha = kp + ki * T + kd / T
    p0 = (kp * q + ki * T * q - ki * a_prev + kd * P / T + kd * v) / alpha
    pstar = (qd + h * qd_d + h * P / T) / (1.0 + h / T)
    return p0, pstar, alpha


@jit(inline=True)
def psmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """Kikuuwe's PSMC: PID coupling, massless proxy, backward Euler, closed form."""
    T = c[C_T]
    h = c[K_H]
    P = s[ST_P]
    a_prev = s[ST_A]
    p0, pstar, alpha = psmc_gap(q, v, qd, qd_d, qd_dd, c, s)
    p, tau = implicit_sgn_solve(p0, pstar, alpha, c[K_F])
    pdot = (p - P) / T
    s[ST_P] = p
    s[ST_PDOT] = pdot
    s[ST_A] = a_prev + T * (p - q)
    sig[SIG_P] = p
    sig[SIG_PDOT] = pdot
    sig[SIG_SIGMA_P] = (qd - p) + h * (qd_d - pdot)
    sig[SIG_SIGMA_Q] = (qd - q) + h * (qd_d - v)
    sig[SIG_COUPLING] = tau
    if c[K_OUT] == 0.0:
        return (tau + qd_dd - fh) / bh  # acceleration command through the nominal model
    return c[K_U0] + tau  # force-input plant


@dataclass(frozen=True, kw_only=True, eq=False)
class PSMC(ModelBased):
    """Kikuuwe et al. (2010) PSMC: PID coupling, massless proxy, force limit F.

    ``tau = K_P (p-q) + K_I a + K_D (p'-q')``, ``tau in F Sgn((qd - p) + H (qd' - p'))``.
    ``output = "model"``: ``u = (tau + qd'' - f_hat) / b_hat`` (tau an acceleration);
    ``output = "force"``: ``u = u0 + tau`` (tau in the input unit).
    """

    type_name: ClassVar[str] = "psmc"
    ctype: ClassVar[int] = L.PSMC
    gains: ClassVar[dict[str, int]] = {"KP": K_KP, "KI": K_KI, "KD": K_KD, "H": K_H,
                                       "F": K_F, "output": K_OUT, "u0": K_U0}
    is_proxy: ClassVar[bool] = True
    law = psmc_law
    gap = psmc_gap
    proxy_bound = K_F
    sliding = (K_H, True)
    default_gains = {
        "pma": {"KP": 40000.0, "KI": 100000.0, "KD": 400.0, "H": 0.2, "F": 20.0,
                "output": "model"},
        "arm2": {"KP": 2700.0, "KI": 27000.0, "KD": 90.0, "H": 0.2, "F": 60.0,
                 "output": "model"},
        "pendulum": {"KP": 10000.0, "KI": 20000.0, "KD": 200.0, "H": 0.1, "F": 20.0,
                     "output": "model"},
        "maglev": {"KP": 40000.0, "KI": 100000.0, "KD": 400.0, "H": 0.1, "F": 5.0,
                   "output": "model"},
        "msd": {"KP": 10000.0, "KI": 20000.0, "KD": 200.0, "H": 0.1, "F": 20.0,
                "output": "model"},
    }
    c_export = {"templates": ("proxy.c", "law_psmc.c"),
                "call": "${P}_psmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, par, s, sig)",
                "adapt_sliding": "    return qd_d - v + (qd - q) / c->H;",
                "gap": """    double T = c->par.T;
    double kp = c->par.KP;
    double ki = c->par.KI;
    double kd = c->par.KD;
    double h = c->par.H;
    double P = c->state.p;
    double a_prev = c->state.a;
    (void)qd_dd;
    *alpha = kp + ki * T + kd / T;
    *x0 = (kp * q + ki * T * q - ki * a_prev + kd * P / T + kd * v) / *alpha;
    *xstar = (qd + h * qd_d + h * P / T) / (1.0 + h / T);"""}

    @staticmethod
    def tuning_rule(b, controller):
        force = getattr(controller, "output", "model") == "force"
        s = 1.0 / b.b_op if force else 1.0
        unit = " / |b_hat|" if force else ""
        return {
            "KP": b.band(lambda w: 3.0 * w * w * s, f"K_P = 3 w_c^2{unit} (triple pole at "
                       "-w_c)"),
            "KI": b.band(lambda w: w ** 3 * s, f"K_I = w_c^3{unit} (triple pole at -w_c)"),
            "KD": b.band(lambda w: 3.0 * w * s, f"K_D = 3 w_c{unit} (triple pole at -w_c)"),
            "H": b.decade(1.0 / b.h_slope, "H = 1 / (2 w_ref): time constant of the recovery"),
            "F": b.decade(b.u_half if force else b.accel,
                        "F = (u_max - u_min) / 2 (force output)" if force else
                        "F = |b_hat| (u_max - u_min) / 2 (model at mid input)"),
        }

    @staticmethod
    def tuning_held(b, controller):
        # u0 +- F spans the input range (only where the scenario leaves u0 at 0)
        return ({"u0": b.u_mid} if getattr(controller, "output", "model") == "force"
                and getattr(controller, "u0", 0.0) == 0.0 else {})

    KP: float = param("1/s^2 (model) or u/q-unit (force)", "PID proportional gain", lo=0.0)
    KI: float = param("1/s^3 (model) or u/(q-unit s) (force)", "PID integral gain", 0.0, lo=0.0)
    KD: float = param("1/s (model) or u s/q-unit (force)", "PID derivative gain", lo=0.0)
    H: float = param("s", "time constant of the overdamped recovery from large errors",
                     lo=0.0, lo_open=True)
    F: float = param("q-unit/s^2 (model) or u (force)", "bound of the coupling tau", lo=0.0)
    output: str = param("-", "how tau reaches the plant", "model", kind=str,
                        choices=("model", "force"))
    u0: float = param("u", "input offset in force mode", 0.0)

    def _gain_value(self, name):
        if name == "output":
            return 0.0 if self.output == "model" else 1.0
        return getattr(self, name)

    def _check(self):
        if self.KP + self.KI * self.T + self.KD / self.T <= 0.0:
            raise ParameterError("KP, KI and KD cannot all be 0")
        if self.output == "force" and self.estimator != "model":
            raise ParameterError(f"estimator = '{self.estimator}' needs output = 'model' (with "
                                 "output = 'force' the law uses no f_hat)")
