"""``pareto.png``: the trials in the plane of the first two objectives."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["plot_pareto", "pareto_figure"]


def _log_ok(values) -> bool:
    v = np.asarray([x for x in values if math.isfinite(x)])
    return bool(v.size) and bool(np.all(v > 0)) and v.max() / v.min() > 20.0


def plot_pareto(result, path, title: str | None = None,
                original: str = "scenario's own values"):
    """:func:`pareto_figure` saved to ``path`` (PNG, atomically); returns ``path``."""
    from ..io import atomic_write_bytes

    fig = pareto_figure(result, title, original)
    atomic_write_bytes(path, lambda fh: fig.savefig(fh, format="png"))
    return path


def pareto_figure(result, title: str | None = None, original: str = "scenario's own values"):
    """Feasible and infeasible trials, the Pareto front, and the chosen point, the starting
    point and the scenario's original values (``original``) marked.  With one objective:
    the objective against the trial number.  The title says what is not drawn: trials with
    an infinite objective, objectives beyond the second (then the front, non-dominated in
    every objective, is not a curve in this plane: drawn as points).  Axes carry the
    metrics' units.  Drawn without pyplot (no backend change)."""
    from matplotlib.figure import Figure

    df, objs = result.trials, result.objectives
    fig = Figure(figsize=(6.4, 4.6), dpi=100)
    ax = fig.subplots()
    ok = df["feasible"].to_numpy(bool) if len(df) else np.zeros(0, bool)
    two = len(objs) >= 2
    xs = df[objs[0].label].to_numpy(float) if two else df["trial"].to_numpy(float)
    ys = df[objs[1].label if two else objs[0].label].to_numpy(float)
    ax.scatter(xs[~ok], ys[~ok], s=12, c="0.75", label="trial, infeasible")
    ax.scatter(xs[ok], ys[ok], s=14, c="tab:blue", alpha=0.6, label="trial, feasible")
    if two and len(result.pareto):
        p = result.pareto.sort_values(objs[0].label)
        if len(objs) == 2:
            ax.plot(p[objs[0].label], p[objs[1].label], "-o", c="tab:orange", ms=4,
                    label="Pareto front")
        else:  # a front in more dimensions: its points, no line through them
            ax.plot(p[objs[0].label], p[objs[1].label], "o", c="tab:orange", ms=4,
                    label=f"Pareto set ({len(objs)} objectives)")

    def mark(point, style, label):
        if point is None:
            return
        x = point.objectives[0] if two else (point.trial if point.trial is not None else -1)
        y = point.objectives[1] if two else point.objectives[0]
        if math.isfinite(x) and math.isfinite(y):
            ax.plot([x], [y], style, ms=11, mec="k", label=label)

    mark(result.original, "ks", original)
    mark(result.start, "g^", "starting point (guideline)")
    mark(result.chosen, "r*", f"chosen (trial {result.chosen.trial})" if result.chosen else "")
    allx = list(xs) + ([result.original.objectives[0], result.start.objectives[0]] if two else [])
    ally = list(ys) + ([result.original.objectives[1], result.start.objectives[1]] if two
                       else [result.original.objectives[0], result.start.objectives[0]])
    if two and _log_ok(allx):
        ax.set_xscale("log")
    if _log_ok(ally):
        ax.set_yscale("log")
    from .objectives import metric_unit

    first = next(iter(result.evaluator.scenarios.values()), None)
    units = first.plant.units if first is not None else {}

    def label(t):
        return f"{t.label} [{metric_unit(t.metric, units)}]"

    ax.set_xlabel(label(objs[0]) if two else "trial")
    ax.set_ylabel(label(objs[1]) if two else label(objs[0]))
    cons = ", ".join(c.text for c in result.constraints) or "none"
    hidden = ~(np.isfinite(xs) & np.isfinite(ys))
    notes = []
    if hidden.any():
        notes.append(f"{int(hidden.sum())} of the {len(df)} trials not drawn: an objective is "
                     "infinite (never settled, diverged)")
    if len(objs) > 2:
        rest = ", ".join(t.label for t in objs[2:])
        notes.append(f"{len(objs)} objectives: only the first two drawn, {rest} not shown; "
                     "the Pareto front is of all of them (trials.parquet)")
    head = title or f"{len(df)} trials; constraints: {cons}"
    ax.set_title("\n".join([head, *notes]), fontsize=9 if not notes else 7)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    notes = getattr(result, "notes", [])  # the start not working, values at a range end
    if notes:
        fig.text(0.01, 0.01, "\n".join(f"warning: {n}" for n in notes), fontsize=5.5,
                 color="tab:red", va="bottom", wrap=True)
    fig.tight_layout(rect=(0, 0.03 * min(len(notes), 4), 1, 1) if notes else None)
    return fig
