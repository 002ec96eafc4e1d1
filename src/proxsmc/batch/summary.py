"""What a sweep's table says: quantiles of every metric and the worst runs with their values.

Every metric of :data:`proxsmc.METRICS` is "worse when larger" (errors, input variation,
saturation, coupling, failures, divergence).  Quantiles are taken over the finite values;
NaN (a metric that does not apply, e.g. overshoot of a sine reference, or a run that
never settled) and infinite values (a diverged run's errors) are counted apart.  Worst
cases rank infinite values first.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..engine.record import METRICS

__all__ = ["summarize", "QUANTILES"]

QUANTILES = (0.0, 0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99, 1.0)


def _num(v) -> Any:
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def summarize(df, keys, worst: int = 5, extra: dict | None = None) -> dict[str, Any]:
    """A JSON-ready summary of a sweep table (``keys``: the varied columns)."""
    keys = list(keys)
    n = len(df)
    metrics = {}
    worst_cases = {}
    # proxsmc's metrics in their order, then any other metric column (a robot's per joint)
    names = [m for m in METRICS if m in df.columns]
    names += [c for c in df.columns if c not in names and c != "run" and c not in keys]
    for name in names:
        x = df[name].to_numpy(dtype=np.float64)
        fin = np.isfinite(x)
        entry: dict[str, Any] = {"finite": int(fin.sum()), "nan": int(np.isnan(x).sum()),
                                 "inf": int(np.isinf(x).sum())}
        if fin.any():
            xf = x[fin]
            entry["mean"] = float(xf.mean())
            entry["std"] = float(xf.std())
            qs = np.quantile(xf, QUANTILES)
            entry["quantiles"] = {f"{q:g}": float(v) for q, v in zip(QUANTILES, qs, strict=True)}
        else:
            entry["mean"] = entry["std"] = None
            entry["quantiles"] = {f"{q:g}": None for q in QUANTILES}
        metrics[name] = entry
        ranked = np.where(np.isnan(x), -np.inf, np.where(np.isinf(x), np.inf, x))
        valid = np.flatnonzero(~np.isnan(x))
        if valid.size:
            order = valid[np.argsort(-ranked[valid], kind="stable")][:worst]
            worst_cases[name] = [
                {"run": int(df["run"].iat[i]), "value": _num(x[i]),
                 **({"non_finite": "inf"} if np.isinf(x[i]) else {}),
                 "values": {k: _num(df[k].iat[i]) for k in keys}}
                for i in order]
        else:
            worst_cases[name] = []
    diverged = int((df["diverged"] == 1.0).sum()) if "diverged" in df.columns else 0
    out: dict[str, Any] = {"runs": n, "diverged": diverged}
    if extra:
        out.update(extra)
    out["varied"] = {k: _describe(df[k]) for k in keys}
    out["metrics"] = metrics
    out["worst"] = worst_cases
    return out


def _describe(col) -> dict[str, Any]:
    x = col.to_numpy()
    if x.dtype.kind in "fiu":
        return {"min": _num(x.min()), "max": _num(x.max()), "distinct": int(len(np.unique(x)))}
    values = sorted({str(v) for v in x})
    return {"distinct": len(values), "values": values[:50]}
