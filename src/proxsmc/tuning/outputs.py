"""The files of ``proxsmc tune --out DIR``.

- ``tuned.toml``: the (first) scenario with the chosen values, every default filled in,
  runnable by ``proxsmc simulate`` (``tuned-LABEL.toml`` for every further scenario);
- ``trials.parquet``: one row per finished trial (values, objectives, constraints, pooled
  mean and max of every metric, feasible, pareto);
- ``chosen_runs.parquet``: the chosen point's metrics on every run of the uncertain set;
- ``pareto.png``: the trials in the plane of the first two objectives;
- ``summary.json``: configuration, chosen point, starting point, original values, front.
The study itself is ``study.db`` (written while it runs).  Without a feasible trial no
``tuned*.toml`` and no ``chosen_runs.parquet`` are written.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

__all__ = ["write_outputs", "tuned_text"]


def _clean(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def tuned_text(result, label: str) -> str:
    from .. import __version__

    sc = result.tuned_scenarios[label]
    c = result.chosen
    vals = ", ".join(f"{k} = {v!r}" for k, v in c.params.items())
    objs = ", ".join(f"{t.label} = {v:.6g}" for t, v in zip(result.objectives, c.objectives,
                                                            strict=True))
    return (f"# tuned by proxsmc {__version__} tune (trial {c.trial}) from {sc.source}\n"
            f"# {vals}\n# {objs}\n# (every default filled in; run it with proxsmc simulate)\n"
            + sc.to_toml())


def write_outputs(result, out: Path, write_text, figure: bool = True) -> list[str]:
    """Write the files into ``out``; ``write_text(path, text)`` writes one atomically."""
    import pandas as pd

    out = Path(out)
    written = []
    if result.chosen is not None:
        for i, label in enumerate(result.tuned_scenarios):
            name = "tuned.toml" if i == 0 else f"tuned-{label}.toml"
            write_text(out / name, tuned_text(result, label))
            written.append(name)
        runs = result.runs()
        frames = [df.assign(scenario=label) for label, df in runs.items()]
        pd.concat(frames, ignore_index=True).to_parquet(out / "chosen_runs.parquet")
        written.append("chosen_runs.parquet")
    result.trials.to_parquet(out / "trials.parquet")
    written.append("trials.parquet")
    if figure and len(result.trials):
        from .figure import plot_pareto

        plot_pareto(result, out / "pareto.png")
        written.append("pareto.png")
    text = json.dumps(_clean(result.summary()), indent=2, allow_nan=False) + "\n"
    write_text(out / "summary.json", text)
    written.append("summary.json")
    return written
