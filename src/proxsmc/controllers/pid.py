"""The discrete PID baseline with conditional-integration anti-windup: its descriptor and
its compiled law."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .._jit import jit
from ..engine import controllers as L
from ..engine.controllers import C_BSIGN, C_T, C_UMAX, C_UMIN, N_HEADER, ST_A
from ..params import param
from .base import Controller

P_KP, P_KI, P_KD, P_U0, P_AW = range(N_HEADER, N_HEADER + 5)


@jit(inline=True)
def pid_law(t, q, v, qd, qd_d, qd_dd, c, s, sig):
    """Discrete PID ``u = u0 + sign(b) (KP e + KI a + KD (qd' - q'))``, D on the measured
    velocity, conditional-integration anti-windup (C P_AW != 0). sign(b) is the model's
    expected input direction (negative for the maglev), so the gains stay positive."""
    T = c[C_T]
    sgn = c[C_BSIGN]
    e = qd - q
    de = qd_d - v
    a_new = s[ST_A] + T * e
    u = c[P_U0] + sgn * (c[P_KP] * e + c[P_KI] * a_new + c[P_KD] * de)
    push = sgn * e  # > 0: integrating raises u
    if c[P_AW] != 0.0 and ((u > c[C_UMAX] and push > 0.0) or (u < c[C_UMIN] and push < 0.0)):
        # integrating would wind further into the limit: hold the integral
        u = c[P_U0] + sgn * (c[P_KP] * e + c[P_KI] * s[ST_A] + c[P_KD] * de)
    else:
        s[ST_A] = a_new
    return u


@jit(inline=True)
def pid_std_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """:func:`pid_law` in the laws' signature (it takes no model)."""
    return pid_law(t, q, v, qd, qd_d, qd_dd, c, s, sig)


@dataclass(frozen=True, kw_only=True, eq=False)
class PID(Controller):
    """Discrete PID ``u = u0 + s (KP e + KI sum(T e) + KD (qd' - q'))`` with conditional-
    integration anti-windup at the model's input limits; ``s`` is the model's ``b_sign``
    (the input's direction: -1 for the maglev), the only thing PID takes from the model."""

    type_name: ClassVar[str] = "pid"
    ctype: ClassVar[int] = L.PID
    gains: ClassVar[dict[str, int]] = {"KP": P_KP, "KI": P_KI, "KD": P_KD, "u0": P_U0,
                                       "anti_windup": P_AW}
    uses_model: ClassVar[bool] = False
    law = pid_std_law
    # force-type gains: kPa/m... on the PMA, N m/rad... on the pendulum, N/m... on the msd; no
    # maglev: b < 0 and PID gains are >= 0 with u = u0 + KP e + ..., which destabilises
    default_gains = {"pma": {"KP": 2e5, "KI": 1e6, "KD": 2000.0, "u0": 400.0},
                     "pendulum": {"KP": 400.0, "KI": 1000.0, "KD": 20.0, "u0": 0.0},
                     "msd": {"KP": 2000.0, "KI": 10000.0, "KD": 60.0, "u0": 0.0},
                     "arm2": {"KP": 400.0, "KI": 400.0, "KD": 20.0, "u0": 0.0}}  # N m/rad
    c_export = {"templates": ("law_pid.c",),
                "call": "${P}_pid_law(t, q, v, qd, qd_d, qd_dd, par, s, sig)",
                "adapt_sliding": "    (void)q;\n    (void)v;\n    (void)qd;\n    (void)qd_d;\n"
                                 "    (void)c;\n    return 0.0; /* pid has no estimator */"}

    @staticmethod
    def tuning_rule(b, controller):
        s = 1.0 / b.b_op
        return {
            "KP": b.band(lambda w: 3.0 * w * w * s, "K_P = 3 w_c^2 / |b_hat| (triple pole)"),
            "KI": b.band(lambda w: w ** 3 * s, "K_I = w_c^3 / |b_hat| (triple pole)"),
            "KD": b.band(lambda w: 3.0 * w * s, "K_D = 3 w_c / |b_hat| (triple pole)"),
        }

    KP: float = param("u/q-unit", "proportional gain", lo=0.0)
    KI: float = param("u/(q-unit s)", "integral gain", 0.0, lo=0.0)
    KD: float = param("u s/q-unit", "derivative gain", 0.0, lo=0.0)
    u0: float = param("u", "input offset (feed-forward bias)", 0.0)
    anti_windup: bool = param("-", "hold the integral while the output is at a limit and the "
                              "error pushes further (false: the plain PID that winds up)",
                              True, kind=bool)

    def _gain_value(self, name):
        if name == "anti_windup":
            return 1.0 if self.anti_windup else 0.0
        return getattr(self, name)
