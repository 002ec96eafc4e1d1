"""Figures of a sweep (matplotlib, Agg, imported only here): a histogram of every metric,
and every metric against every varied parameter.

Metrics that are the same in every run (or never finite) are left out; scatter plots show
at most :data:`MAX_POINTS` runs (every k-th run), so a million-run sweep draws quickly.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..engine.record import METRICS

__all__ = ["plot_histograms", "plot_scatter", "informative_metrics", "MAX_POINTS"]

MAX_POINTS = 20000


def _figure(rows: int, cols: int, w: float = 3.0, h: float = 2.3):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w * cols + 0.5, h * rows + 0.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def _save(fig, path) -> None:
    from ..io import atomic_write_bytes

    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.07, top=0.93, hspace=0.45, wspace=0.3)

    fmt = Path(path).suffix[1:].lower() or "png"
    atomic_write_bytes(path, lambda fh: fig.savefig(fh, format=fmt, dpi=100))


def informative_metrics(df) -> list[str]:
    """Metrics with at least two distinct finite values."""
    out = []
    for name in METRICS:
        if name in df.columns:
            x = df[name].to_numpy(dtype=np.float64)
            x = x[np.isfinite(x)]
            if x.size and x.min() != x.max():
                out.append(name)
    return out


def plot_histograms(df, path, title: str | None = None):
    """One histogram per informative metric (finite values); returns the Figure."""
    names = informative_metrics(df) or [m for m in METRICS if m in df.columns][:1]
    cols = min(4, len(names))
    rows = math.ceil(len(names) / cols)
    fig, axes = _figure(rows, cols)
    for ax, name in zip(axes.flat, names, strict=False):
        x = df[name].to_numpy(dtype=np.float64)
        x = x[np.isfinite(x)]
        if x.size:
            ax.hist(x, bins=min(60, max(5, int(np.sqrt(x.size)))), color="tab:blue")
        ax.set_title(name, fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    fig.suptitle(title or f"{len(df)} runs")
    _save(fig, path)
    return fig


def _numeric(col) -> tuple[np.ndarray, list[str] | None]:
    x = col.to_numpy()
    if x.dtype.kind in "fiub":
        return x.astype(np.float64), None
    labels = sorted({str(v) for v in x})
    codes = {v: i for i, v in enumerate(labels)}
    return np.array([codes[str(v)] for v in x], dtype=np.float64), labels


def plot_scatter(df, keys, path, title: str | None = None):
    """Every informative metric (rows) against every varied key (columns)."""
    keys = list(keys)
    names = informative_metrics(df) or [m for m in METRICS if m in df.columns][:1]
    step = max(1, math.ceil(len(df) / MAX_POINTS))
    sub = df.iloc[::step]
    fig, axes = _figure(len(names), len(keys), w=2.8, h=1.9)
    for j, key in enumerate(keys):
        xv, labels = _numeric(sub[key])
        for i, name in enumerate(names):
            ax = axes[i, j]
            y = sub[name].to_numpy(dtype=np.float64)
            ok = np.isfinite(y)
            ax.scatter(xv[ok], y[ok], s=2, alpha=0.4, color="tab:blue", rasterized=True,
                       linewidths=0)
            if labels is not None:
                ax.set_xticks(range(len(labels)), labels, fontsize=6)
            ax.tick_params(labelsize=6)
            if j == 0:
                ax.set_ylabel(name, fontsize=7)
            if i == len(names) - 1:
                ax.set_xlabel(key, fontsize=8)
    shown = f" (every {step}th run shown)" if step > 1 else ""
    fig.suptitle((title or f"{len(df)} runs") + shown)
    _save(fig, path)
    return fig
