"""Statistics of an output-error fit: covariance from the Jacobian, identifiability,
fit percentage, residual whiteness, excitation warnings (Ljung, System
Identification, 2nd ed., ch. 9 and 16)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = ["Uncertainty", "uncertainty", "fit_percent", "whiteness", "RANK_RTOL",
           "POOR_REL_WIDTH", "WHITENESS_LAGS", "WHITENESS_ALPHA"]

RANK_RTOL = 1e-7  # singular values below this share of the largest count as zero
NULL_SHARE = 0.05  # a parameter with this much weight in the null space is unidentifiable
POOR_REL_WIDTH = 1.0  # a 95 % half-width beyond 100 % of the value: not determined
WHITENESS_LAGS = 25
WHITENESS_ALPHA = 0.01


@dataclass
class Uncertainty:
    """Standard errors (inf: not determined), 95 % half-widths, correlations of the
    unknowns in their own units; the Jacobian's rank and the residual variance."""

    se: np.ndarray
    half_width: np.ndarray
    corr: np.ndarray
    rank: int
    n_unknowns: int
    sigma2: float
    dof: int
    null_weight: np.ndarray
    singular_values: np.ndarray


def uncertainty(J: np.ndarray, residual: np.ndarray, scale: np.ndarray) -> Uncertainty:
    """Covariance ``s^2 (J^T J)^-1`` with ``s^2 = RSS / (N - p)``, from the Jacobian in
    scaled unknowns (``x = z * scale``); unknowns in the Jacobian's null space get an
    infinite standard error."""
    n, p = J.shape
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    tol = RANK_RTOL * (sv[0] if sv.size and sv[0] > 0 else 1.0)
    rank = int(np.sum(sv > tol))
    dof = max(n - rank, 1)
    sigma2 = float(residual @ residual) / dof
    V = Vt.T
    null = V[:, rank:]
    null_weight = np.sqrt(np.sum(null ** 2, axis=1)) if null.size else np.zeros(p)
    Vr, sr = V[:, :rank], sv[:rank]
    cov_z = (Vr / sr ** 2) @ Vr.T * sigma2
    cov = cov_z * np.outer(scale, scale)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    se = np.where(null_weight > NULL_SHARE, np.inf, se)
    d = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr = cov / np.outer(d, d)
    corr[~np.isfinite(se), :] = np.nan
    corr[:, ~np.isfinite(se)] = np.nan
    tq = float(stats.t.ppf(0.975, dof))
    return Uncertainty(se=se, half_width=tq * se, corr=corr, rank=rank, n_unknowns=p,
                       sigma2=sigma2, dof=dof, null_weight=null_weight, singular_values=sv)


def fit_percent(q: np.ndarray, q_hat: np.ndarray) -> float:
    """``100 (1 - ||q - q_hat|| / ||q - mean(q)||)`` (MATLAB's ``compare``)."""
    den = np.linalg.norm(q - np.mean(q))
    if den == 0.0:
        return float("nan")
    return float(100.0 * (1.0 - np.linalg.norm(q - q_hat) / den))


def whiteness(e: np.ndarray, lags: int = WHITENESS_LAGS, alpha: float = WHITENESS_ALPHA,
              floor: float = 0.0) -> dict:
    """Ljung-Box test of the residual's autocorrelation at lags 1..``lags``.

    Returns ``Q``, its ``p_value`` (chi-square with ``lags`` degrees of freedom), the
    largest normalized autocorrelation ``max_abs_r`` beside its 99 % band
    ``2.58 / sqrt(N)``, and ``white``: True, False, or None when the residual is at
    the rounding floor (no noise to test)."""
    e = np.asarray(e, dtype=float) - np.mean(e)
    n = len(e)
    rms = float(np.sqrt(np.mean(e ** 2)))
    if rms <= floor or n <= lags + 1:
        return {"Q": None, "p_value": None, "max_abs_r": None, "band": None, "lags": lags,
                "white": None, "rms": rms}
    spec = np.fft.rfft(e, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[: lags + 1]
    r = acf[1:] / acf[0]
    k = np.arange(1, lags + 1)
    Q = float(n * (n + 2) * np.sum(r ** 2 / (n - k)))
    pv = float(stats.chi2.sf(Q, lags))
    return {"Q": Q, "p_value": pv, "max_abs_r": float(np.max(np.abs(r))),
            "band": float(2.58 / np.sqrt(n)), "lags": lags, "white": bool(pv >= alpha),
            "rms": rms}
