"""The Lyapunov function of Theorem 1 and the storage balance of Theorem 2, on trajectories.

``V = V1 + V2 + V3`` (eq. 12) with ``V1 = m_p sigma_p^2 / 2`` (13),
``V2 = sigma_q^2 / 2`` (14), ``V3 = (K_P + H K_D)(p - q)^2 / 2`` (15).  Along
exact-model trajectories its rate is (eq. 20)::

    V' = -Gamma |sigma_p| - K_D (p' - q')^2 - H K_P (p - q)^2

and with a disturbance and the output ``y = -sigma_q``, ``V' = (20) + y d``
(eq. 23), whence ``V(t) - V(0) <= integral_0^t y d``.

On a *sampled* run (samples ``t_k``) the identity is checked in its
integrated form over each interval: the finite-difference rate
``(V_{k+1} - V_k) / T`` against the trapezoidal average of the right-hand
side.  The difference (the *defect*) is a discretisation error of the
sampled-data loop (backward-Euler proxy, input held over the interval); it
vanishes as ``T -> 0`` when the identity holds.  Every figure is reported
relative to the size of the terms of the identity.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["Gains", "Terms", "lyapunov_terms", "identity_defect", "passivity_balance",
           "fit_order", "trapezoid_cumulative"]


@dataclass(frozen=True)
class Gains:
    """Gains of the extended PSMC that enter V and its rate.

    Attributes
    ----------
    KP : float
        Virtual-coupling stiffness K_P [1/s^2].
    KD : float
        Virtual-coupling damping K_D [1/s].
    H : float
        Sliding-surface slope H [1/s].
    Gamma : float
        Switching gain Gamma [q-unit/s^2].
    m_p : float
        Proxy mass [-] (0: massless proxy).
    """

    KP: float
    KD: float
    H: float
    Gamma: float
    m_p: float = 0.0

    @classmethod
    def of(cls, controller) -> Gains:
        """The gains of an :class:`proxsmc.EPSMC` controller."""
        return cls(KP=float(controller.KP), KD=float(controller.KD), H=float(controller.H),
                   Gamma=float(controller.Gamma), m_p=float(controller.m_p))


@dataclass(frozen=True)
class Terms:
    """V, its parts and the terms of its rate (eq. 20, 23), one value per sample."""

    t: np.ndarray
    V1: np.ndarray
    V2: np.ndarray
    V3: np.ndarray
    switching: np.ndarray  # Gamma |sigma_p|
    damping: np.ndarray  # K_D (p' - q')^2
    stiffness: np.ndarray  # H K_P (p - q)^2
    supply: np.ndarray  # y d, y = -sigma_q

    @property
    def V(self) -> np.ndarray:
        return self.V1 + self.V2 + self.V3

    @property
    def rate(self) -> np.ndarray:
        """Right-hand side of eq. (20) (d = 0)."""
        return -(self.switching + self.damping + self.stiffness)

    @property
    def size(self) -> np.ndarray:
        """Sum of the magnitudes of the terms of eq. (23) at each sample."""
        return self.switching + self.damping + self.stiffness + np.abs(self.supply)


def lyapunov_terms(data: Mapping[str, np.ndarray], gains: Gains) -> Terms:
    """V and the terms of its rate from a logged trajectory (``proxsmc.COLUMNS`` names).

    Uses the true state ``q``, ``qdot``, the proxy ``p``, ``p_dot``, the
    sliding variables ``sigma_p``, ``sigma_q`` and the disturbance ``d``.
    """
    g = gains
    sp = np.asarray(data["sigma_p"], dtype=float)
    sq = np.asarray(data["sigma_q"], dtype=float)
    gap = np.asarray(data["p"], dtype=float) - np.asarray(data["q"], dtype=float)
    gap_rate = np.asarray(data["p_dot"], dtype=float) - np.asarray(data["qdot"], dtype=float)
    d = np.asarray(data["d"], dtype=float)
    return Terms(
        t=np.asarray(data["t"], dtype=float),
        V1=0.5 * g.m_p * sp**2,  # eq. (13)
        V2=0.5 * sq**2,  # eq. (14)
        V3=0.5 * (g.KP + g.H * g.KD) * gap**2,  # eq. (15)
        switching=g.Gamma * np.abs(sp),  # eq. (20), first term
        damping=g.KD * gap_rate**2,  # eq. (20), second term
        stiffness=g.H * g.KP * gap**2,  # eq. (20), third term
        supply=-sq * d,  # y d of eq. (23)
    )


def trapezoid_cumulative(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``integral_0^{t_k} y`` by the trapezoid rule, one value per sample (0 at k = 0)."""
    out = np.zeros_like(y, dtype=float)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


def identity_defect(terms: Terms, with_supply: bool) -> dict:
    """Defect of the rate identity (20) (or (23) ``with_supply``) along a sampled run.

    Returns the per-interval defect ``residual`` (``(V_{k+1}-V_k)/T`` minus the
    trapezoidal mean of the right-hand side), and the figures:

    - ``residual_l1``: ``integral |defect| / integral (sum of |terms|)``;
    - ``residual_max``: ``max |defect| / max (sum of |terms|)``;
    - ``worst_increase``: ``max (V_{k+1}-V_k)^+ / T``, over ``max (sum of |terms|)``
      (the worst rate of increase of V, as a fraction of the peak dissipation);
    - ``scale_l1``, ``scale_max``: the two normalising sizes (V-unit, V-unit/s).
    """
    t = terms.t
    dt = np.diff(t)
    V = terms.V
    rhs = terms.rate + (terms.supply if with_supply else 0.0)
    dV = np.diff(V) / dt
    mean_rhs = 0.5 * (rhs[1:] + rhs[:-1])
    residual = dV - mean_rhs
    size = terms.size if with_supply else terms.size - np.abs(terms.supply)
    scale_l1 = float(np.sum(0.5 * (size[1:] + size[:-1]) * dt))
    scale_max = float(np.max(size)) if size.size else 0.0
    if not (np.all(np.isfinite(residual)) and math.isfinite(scale_l1)):
        l1 = mx = inc = math.inf  # a diverged run
    elif scale_l1 <= 0.0:
        l1 = mx = inc = math.nan  # nothing to compare with: every term is zero
    else:
        l1 = float(np.sum(np.abs(residual) * dt)) / scale_l1
        mx = float(np.max(np.abs(residual))) / scale_max
        inc = float(max(np.max(dV), 0.0)) / scale_max
    return dict(residual=residual, dV=dV, mean_rhs=mean_rhs, residual_l1=l1, residual_max=mx,
                worst_increase=inc, scale_l1=scale_l1, scale_max=scale_max)


def passivity_balance(terms: Terms, stride: int = 1) -> dict:
    """Storage balance of Theorem 2: ``margin_k = integral_0^{t_k} y d - (V_k - V_0)``.

    The theorem says ``margin_k >= 0`` at every sample.  Returns the arrays
    ``stored`` (``V_k - V_0``), ``supplied`` (trapezoid integral of ``y d``)
    and ``margin``, and ``min_margin`` (the smallest margin relative to the
    integrated size of the terms, ``scale_l1``, over the samples ``stride, 2 stride,
    ...``: the first one is 0 by definition; a common ``stride`` grid compares runs
    at different T at the same times) and ``final_margin`` (likewise, at the end).
    """
    V = terms.V
    stored = V - V[0]
    supplied = trapezoid_cumulative(terms.t, terms.supply)
    margin = supplied - stored
    size = terms.size
    scale_l1 = float(np.sum(0.5 * (size[1:] + size[:-1]) * np.diff(terms.t)))
    if not (np.all(np.isfinite(margin)) and math.isfinite(scale_l1)):
        mn = fin = -math.inf
    elif scale_l1 <= 0.0:
        mn = fin = math.nan
    else:
        grid = margin[stride::stride]
        mn = float(np.min(grid)) / scale_l1 if grid.size else 0.0
        fin = float(margin[-1]) / scale_l1
    return dict(stored=stored, supplied=supplied, margin=margin, min_margin=mn,
                final_margin=fin, scale_l1=scale_l1)


def fit_order(periods, errors) -> float:
    """Least-squares slope of ``log(error)`` against ``log(T)``: the convergence order.

    Only finite positive errors count; NaN when fewer than two remain.
    """
    T = np.asarray(periods, dtype=float)
    e = np.asarray(errors, dtype=float)
    ok = np.isfinite(e) & (e > 0.0) & np.isfinite(T) & (T > 0.0)
    if ok.sum() < 2:
        return math.nan
    slope, _ = np.polyfit(np.log(T[ok]), np.log(e[ok]), 1)
    return float(slope)
