"""Super-twisting sliding mode control (Levant 1993), explicit or implicit (Brogliato,
Polyakov & Efimov 2020): its descriptor and its compiled law."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from .._jit import jit
from ..engine import controllers as L
from ..engine.controllers import (
    C_T,
    C_UMAX,
    C_UMIN,
    N_HEADER,
    SIG_SIGMA_Q,
    SIG_W,
    ST_A,
    ST_PDOT,
    ST_TPREV,
    ST_W,
)
from ..params import ParameterError, param
from .base import ModelBased

# stsmc (Levant 1993): slope H, gains k1, k2, 1 implicit / 0 explicit, anti-windup of w,
# low-pass cutoff of the implicit form's perturbation estimate [Hz] (0: none)
W_H, W_K1, W_K2, W_IMPL, W_AW, W_PCUT = range(N_HEADER, N_HEADER + 6)


@jit(inline=True)
def sta_implicit_solve(xi, a, c):
    """Unique ``y`` of ``y + a |y|^(1/2) sgn(y) + c Sgn(y) ∋ xi`` (a, c >= 0) and the selection
    ``g`` of ``Sgn(y)`` that solves it: the implicit super-twisting step in closed form.

    The left side is strictly increasing in ``y`` with a jump of ``2 c`` at 0: ``y = 0`` with
    ``g = xi / c`` when ``|xi| <= c``; otherwise ``y = sgn(xi) r^2`` with ``r > 0`` the root of
    ``r^2 + a r - (|xi| - c) = 0``, written without cancellation.
    """
    m = abs(xi)
    if m <= c:
        return 0.0, (xi / c if c > 0.0 else 0.0)
    g = 1.0 if xi > 0.0 else -1.0
    d = m - c
    r = 2.0 * d / (a + math.sqrt(a * a + 4.0 * d))
    return g * r * r, g


@jit(inline=True)
def stsmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """Super-twisting SMC on s = sigma_q of eq. (3):
    ``u = (qd'' - f_hat + H (qd' - q') + k1 |s|^(1/2) sgn(s) + w) / b_hat``, ``w' = k2 sgn(s)``.

    With ``v_k`` the switching term held over the period and ``p`` the perturbation the model
    leaves, the sampled loop is ``s_{k+1} = s_k + T (p - v_k)``.

    Explicit: ``v_k = k1 |s_k|^(1/2) sgn(s_k) + w_k``, then ``w_{k+1} = w_k + T k2 sgn(s_k)``.

    Implicit (Brogliato, Polyakov & Efimov 2020): both set-valued terms at the new sample
    ``y = s_{k+1}``, with the super-twisting state ``x2 = p - w`` at sample k:
    ``y + T k1 |y|^(1/2) sgn(y) + T^2 k2 Sgn(y) ∋ s_k + T (p_hat_k - w_k)``, solved in closed
    form (:func:`sta_implicit_solve`); ``w_{k+1} = w_k + T k2 g``, ``v_k = k1 |y|^(1/2) sgn(y)
    + w_{k+1}``.  ``p`` is not measured: ``p_hat_k = p_hat_{k-1} + lam (s_k - pi_{k-1}) / T``
    is the perturbation the last period showed, ``pi_{k-1} = s_{k-1} + T (p_hat_{k-1} -
    v_out)`` the s_k predicted with the switching term actually output (after the limits),
    ``lam = 1`` (W_PCUT = 0) or ``1 - exp(-2 pi W_PCUT T)`` (a first-order low-pass); updated
    only when the last valid sample is the previous one (as the TDE), held otherwise.  State:
    p_hat in ST_A, pi in ST_PDOT.  Under a constant p (lam = 1) p_hat = p from the second
    sample on and the step is the paper's exactly: fixed point ``s = 0``, ``w = p``.
    Anti-windup: when the command is beyond an input limit and the new w pushes further into
    it, w is held.
    """
    T = c[C_T]
    h = c[W_H]
    k1 = c[W_K1]
    k2 = c[W_K2]
    implicit = c[W_IMPL] != 0.0
    sq = qd_d - v + h * (qd - q)
    w = s[ST_W]
    ph = s[ST_A]
    if implicit:
        if abs(t - s[ST_TPREV] - T) <= 0.5 * T:
            inno = (sq - s[ST_PDOT]) / T  # p - p_hat over the last period
            if c[W_PCUT] > 0.0:
                ph = ph - math.expm1(-2.0 * math.pi * c[W_PCUT] * T) * inno
            else:
                ph = ph + inno
        y, g = sta_implicit_solve(sq + T * (ph - w), T * k1, T * T * k2)
        w_new = w + T * k2 * g
        root = k1 * math.sqrt(abs(y))
        sw = (root if y > 0.0 else (-root if y < 0.0 else 0.0)) + w_new
    else:
        root = k1 * math.sqrt(abs(sq))
        sgn = 1.0 if sq > 0.0 else (-1.0 if sq < 0.0 else 0.0)
        sw = root * sgn + w
        w_new = w + T * k2 * sgn
    nominal = qd_dd - fh + h * (qd_d - v)
    u = (nominal + sw) / bh
    if c[W_AW] != 0.0:
        push = (w_new - w) * (1.0 if bh > 0.0 else -1.0)  # > 0: the new w raises u
        if (u > c[C_UMAX] and push > 0.0) or (u < c[C_UMIN] and push < 0.0):
            if implicit:
                sw = sw - (w_new - w)
            w_new = w
            u = (nominal + sw) / bh
    if implicit:
        # the s_{k+1} this command predicts, with the limits controller_step applies
        sw_out = sw
        if u > c[C_UMAX]:
            sw_out = bh * c[C_UMAX] - nominal
        elif u < c[C_UMIN]:
            sw_out = bh * c[C_UMIN] - nominal
        s[ST_A] = ph
        s[ST_PDOT] = sq + T * (ph - sw_out)
    s[ST_W] = w_new
    sig[SIG_SIGMA_Q] = sq
    sig[SIG_W] = w_new
    return u


@dataclass(frozen=True, kw_only=True, eq=False)
class STSMC(ModelBased):
    """Super-twisting SMC (Levant 1993) on the sliding variable s = sigma_q of eq. (3):
    ``u = (qd'' - f_hat + H (qd' - q') + k1 |s|^(1/2) sgn(s) + w) / b_hat``, ``w' = k2 sgn(s)``.

    ``discretization = "implicit"`` (Brogliato, Polyakov & Efimov 2020: the set-valued terms at
    the new sample, closed form, with the perturbation the last period showed; no steady
    offset, docs/model-free.md) or ``"explicit"`` (Euler); ``p_cutoff`` low-passes the implicit
    form's perturbation estimate (for a noisy velocity); ``anti_windup`` holds w while the
    command is beyond an input limit and w would push it further.  w and the estimate start at
    0 on ``reset`` and are held on a refused sample.
    """

    type_name: ClassVar[str] = "stsmc"
    ctype: ClassVar[int] = L.STSMC
    gains: ClassVar[dict[str, int]] = {"H": W_H, "k1": W_K1, "k2": W_K2,
                                       "discretization": W_IMPL, "anti_windup": W_AW,
                                       "p_cutoff": W_PCUT}
    law = stsmc_law
    sliding = (W_H, False)
    # docs/model-free.md's gains on the PMA (H 1/s, k1 (m/s)^(1/2)/s, k2 m/s^3)
    default_gains = {"pma": {"H": 20.0, "k1": 20.0, "k2": 400.0}}
    c_export = {"templates": ("law_stsmc.c",),
                "call": "${P}_stsmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, par, s, sig)"}
    verify_detail = ("super-twisting SMC: no proxy, and V of eq. (12)-(15) is not its "
                     "Lyapunov function (Moreno & Osorio's is)")

    @staticmethod
    def tuning_rule(b, controller):
        lr = b.perturbation_rate
        text = "L = |b_hat| (u_max - u_min) / 2 w_ref (model error at mid input, at w_ref)"
        return {"H": (b.h_slope, b.w_ref / 5.0, b.w_hi,
                      "H = 2 w_ref (reference RMS frequency), up to the coupling range"),
                "k1": b.decade(1.5 * math.sqrt(lr), f"k1 = 1.5 sqrt(L) (Levant), {text}"),
                "k2": b.decade(1.1 * lr, "k2 = 1.1 L (k2 > L is necessary; Levant)")}

    H: float = param("1/s", "sliding-surface slope H", lo=0.0, lo_open=True)
    k1: float = param("(q-unit/s)^(1/2)/s", "gain of the |s|^(1/2) sgn(s) term (k1 > 0: "
                      "without it the law is no super-twisting)", lo=0.0, lo_open=True)
    k2: float = param("q-unit/s^3", "gain of the integral term, w' = k2 sgn(s) (k2 > L, the "
                      "perturbation's rate, is necessary)", lo=0.0, lo_open=True)
    discretization: str = param("-", "'implicit' (closed-form backward Euler of the switching "
                                "terms) or 'explicit' (forward Euler)", "implicit", kind=str,
                                choices=("implicit", "explicit"))
    anti_windup: bool = param("-", "hold w while the command is beyond an input limit and w "
                              "pushes further", True, kind=bool)
    p_cutoff: float = param("Hz", "implicit: first-order low-pass cutoff of the perturbation "
                            "estimate (0: none, the exact one-step estimate)", 0.0, lo=0.0)

    def _check(self):
        super()._check()
        if self.discretization == "explicit" and self.p_cutoff != 0.0:
            raise ParameterError("p_cutoff is a parameter of discretization = 'implicit', not "
                                 "of discretization = 'explicit'")

    def _gain_value(self, name):
        if name == "discretization":
            return 1.0 if self.discretization == "implicit" else 0.0
        if name == "anti_windup":
            return 1.0 if self.anti_windup else 0.0
        return getattr(self, name)
