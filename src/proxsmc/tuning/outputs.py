"""The files of ``proxsmc tune --out DIR``.

- ``tuned.toml``: the (first) scenario with the chosen values, every default filled in,
  runnable by ``proxsmc simulate`` (``tuned-LABEL.toml`` for every further scenario);
- ``trials.parquet``: one row per finished trial (values, objectives, constraints, pooled
  mean and max of every metric, feasible, pareto);
- ``chosen_runs.parquet``: the chosen point's metrics on every run of the uncertain set;
- ``pareto.png``: the trials in the plane of the first two objectives;
- ``summary.json``: configuration, chosen point, starting point, original values, front.
The study itself is ``study.db`` (written while it runs), beside it ``study.db.lock`` (an
empty file: the lock that keeps a second ``tune`` off the study while one runs; it stays,
deleting a lock file that another process may be opening is not safe).  Without a feasible trial no
``tuned*.toml`` and no ``chosen_runs.parquet`` are written (those of an earlier study
there are removed).  Every file is written atomically (temporary file, then rename).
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


def _parquet(df):
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    return lambda fh: pq.write_table(table, fh)


def write_outputs(result, out: Path, write=None, figure: bool = True) -> list[str]:
    """Write the files into ``out``, each atomically: ``write(path, fill, binary)`` (default
    :func:`proxsmc.simulate.atomic_write`) writes one through ``fill(fileobj)``.  Without a
    chosen point, the ``tuned*.toml`` and ``chosen_runs.parquet`` of an earlier study in
    ``out`` are removed: no file there then names gains."""
    import pandas as pd

    from ..simulate import atomic_write

    write = write or atomic_write
    out = Path(out)
    written = []
    if result.chosen is None:
        for stale in [*out.glob("tuned*.toml"), out / "chosen_runs.parquet"]:
            stale.unlink(missing_ok=True)
    else:
        for i, label in enumerate(result.tuned_scenarios):
            name = "tuned.toml" if i == 0 else f"tuned-{label}.toml"
            text = tuned_text(result, label)
            write(out / name, lambda fh, text=text: fh.write(text), False)
            written.append(name)
        runs = pd.concat([df.assign(scenario=label) for label, df in result.runs().items()],
                         ignore_index=True)
        write(out / "chosen_runs.parquet", _parquet(runs), True)
        written.append("chosen_runs.parquet")
    write(out / "trials.parquet", _parquet(result.trials), True)
    written.append("trials.parquet")
    if figure and len(result.trials):
        from .figure import pareto_figure

        fig = pareto_figure(result)
        write(out / "pareto.png", lambda fh: fig.savefig(fh, format="png"), True)
        written.append("pareto.png")
    text = json.dumps(_clean(result.summary()), indent=2, allow_nan=False) + "\n"
    write(out / "summary.json", lambda fh: fh.write(text), False)
    written.append("summary.json")
    return written
