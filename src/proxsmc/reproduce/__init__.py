"""``proxsmc reproduce``: the paper's experiments in simulation, and a report built from them.

:func:`reproduce` runs the five experiments of :mod:`.experiments`, draws the
figures of :mod:`.figures` and writes into the output folder:

- ``report.html`` (self-contained: figures embedded as base64 PNG) and ``report.md``;
- one PNG per figure;
- ``metrics.csv``: one row per (experiment, case, controller) with every metric;
- ``verify.json``: the full verify reports of experiment 4;
- ``summary.txt``: the findings and the summary table also printed on the terminal.

The report opens with the findings (:mod:`.findings`, generated from the rows of
``metrics.csv``) and an overview figure; the sections of the experiments follow, and every
metric of every run comes last, folded.
"""

from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import io
import json
import math
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .experiments import EXPERIMENTS, Experiment, run_all
from .findings import Finding, findings

__all__ = ["reproduce", "ReproduceResult", "EXPERIMENTS", "write_metrics_csv", "metric_rows",
           "findings", "Finding"]

FILES = ("report.html", "report.md", "metrics.csv", "verify.json", "summary.txt")


@dataclass
class ReproduceResult:
    """What ``reproduce`` produced: the experiments, the files written, the timings."""

    out: Path
    experiments: list[Experiment]
    files: list[Path] = field(default_factory=list)
    elapsed: float = 0.0
    summary: str = ""
    meta: dict[str, Any] = field(default_factory=dict)
    findings: list[Finding] = field(default_factory=list)

    def experiment(self, key: str) -> Experiment:
        for ex in self.experiments:
            if ex.key == key:
                return ex
        raise KeyError(key)


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _meta(quick: bool) -> dict[str, Any]:
    import numba
    import numpy
    import scipy

    from .. import __version__

    return {"generated (UTC)": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S"),
            "machine": f"{platform.node()} ({platform.platform()})",
            "processor": f"{_cpu_model()}, {os.cpu_count()} logical cores",
            "software": f"proxsmc {__version__}, Python {platform.python_version()}, numpy "
                        f"{numpy.__version__}, scipy {scipy.__version__}, numba "
                        f"{numba.__version__}",
            "mode": "quick (shortened runs, for the test suite)" if quick else "full"}


def _csv_value(v) -> str:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else repr(v))
    return str(v)


def metric_rows(experiments) -> list[dict[str, Any]]:
    """The rows of metrics.csv, one per run (:meth:`.RunRecord.row`)."""
    return [r.row() for ex in experiments for r in ex.records]


def write_metrics_csv(experiments, path: Path) -> None:
    """metrics.csv: one row per run, the union of the metric columns (empty where absent)."""
    rows = metric_rows(experiments)
    cols: list[str] = []
    for row in rows:
        cols += [k for k in row if k not in cols]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for row in rows:
        w.writerow([_csv_value(row[c]) if c in row else "" for c in cols])
    _write_text(path, buf.getvalue())


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def _figures(experiments, out: Path, say) -> dict[str, bytes]:
    from . import figures as F

    ex = {e.key: e for e in experiments}
    th = ex["theorems"].info
    todo = {
        "overview": lambda: F.fig_overview(experiments),
        "tracking-printed": lambda: F.fig_tracking(ex["tracking"], "printed"),
        "tracking-tuned": lambda: F.fig_tracking(ex["tracking"], "tuned"),
        "safety": lambda: F.fig_safety(ex["safety"]),
        "robustness": lambda: F.fig_robustness(ex["robustness"]),
        "theorem1-lyapunov": lambda: F.fig_lyapunov(th["theorem1"]["report"]),
        "theorem1-identity": lambda: F.fig_identity(th["theorem1"]["report"]),
        "theorem2-passivity": lambda: F.fig_passivity(th["theorem2"]["report"]),
        "modelfree": lambda: F.fig_modelfree(ex["modelfree"]),
    }
    if "robot" in ex:
        from .robot import fig_robot

        todo["robot"] = lambda: fig_robot(ex["robot"])
    png = {}
    for i, (name, make) in enumerate(todo.items(), start=1):
        say(f"[figures {i}/{len(todo)}] {name}.png")
        png[name] = F.save(make(), out / f"{name}.png")
    if "tuning" in ex and len(ex["tuning"].info["result"].trials):
        from ..tuning.figure import plot_pareto

        say("[figures] tuning-pareto.png")
        path = plot_pareto(ex["tuning"].info["result"], out / "tuning-pareto.png",
                           title="proxsmc tune: printed gains tuned over model load -20 %, +20 %",
                           original="printed gains")
        png["tuning-pareto"] = path.read_bytes()
    return png


def reproduce(out="proxsmc-report", quick: bool = False, progress=None,
              tune_trials: int | None = None) -> ReproduceResult:
    """Run every experiment and write the report into ``out`` (created if missing).

    ``quick`` shortens the runs (the test suite); ``progress(line)`` receives progress
    lines; ``tune_trials`` is the trial budget of the tuning experiment (0 leaves it out,
    None its default: :data:`proxsmc.reproduce.tuning.TRIALS`).
    """
    from . import report as R
    from .document import Document, slug

    t0 = time.perf_counter()
    say = progress or (lambda line: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = _meta(quick)
    from ..engine import tier
    from ..engine.specialize import many_kinds

    # every law, sensor and estimator: one generic kernel for them all, compiled from the
    # start (the full runs interpreted take over a minute, the compile about 30 s); the
    # shortened runs of --quick within the interpreter's budget (proxsmc.engine.tier)
    with many_kinds(), (contextlib.nullcontext() if quick else tier.heavy()):
        experiments = run_all(quick=quick, progress=say, tune_trials=tune_trials)
    png = _figures(experiments, out, say)
    say("[report] report.md, report.html, metrics.csv, verify.json")
    ex = {e.key: e for e in experiments}
    elapsed = time.perf_counter() - t0
    meta["run time"] = (f"{elapsed:.1f} s in all (" + ", ".join(
        f"{e.key} {e.elapsed:.1f} s" for e in experiments) + "; the rest: start, figures)")
    rows = metric_rows(experiments)
    found = findings(rows)
    doc = Document("proxsmc reproduce: extended PSMC (Ding, Huang & Cao) in simulation")
    doc.p(f"Run {meta['generated (UTC)']} UTC, {elapsed:.1f} s, {meta['mode'].split(' ')[0]} "
          "mode: every number below comes from this run's simulations of scenario files "
          "shipped with proxsmc (`proxsmc simulate NAME` reruns one; every metric of every "
          f"run: [{R.SECTIONS['metrics'].lower()}](#{slug(R.SECTIONS['metrics'])})).")
    R.findings_section(doc, found, png.get("overview"))
    R.tracking_section(doc, ex["tracking"], png)
    R.safety_section(doc, ex["safety"], png)
    R.robustness_section(doc, ex["robustness"], png)
    R.theorems_section(doc, ex["theorems"], png)
    R.modelfree_section(doc, ex["modelfree"], png)
    from .tuning import left_out, tuning_section

    if "tuning" in ex:
        tuning_section(doc, ex["tuning"], png)
    else:
        doc.h(1, R.SECTIONS["tuning"])
        doc.p(f"This experiment was {left_out(tune_trials)}.")
    if "robot" in ex:
        from .robot import robot_section

        robot_section(doc, ex["robot"], png, R.SECTIONS["robot"])
    doc.h(1, "This run")
    doc.items(R.machine_lines(meta))
    doc.h(1, "Files")
    doc.items([f"`{f}`" for f in FILES] + [f"`{n}.png`" for n in png])
    R.metrics_section(doc, experiments)
    summary = R.summary_text(experiments, found)
    _write_text(out / "report.md", doc.to_markdown())
    _write_text(out / "report.html", doc.to_html())
    write_metrics_csv(experiments, out / "metrics.csv")
    from ..analysis.certificate import _jsonable

    reports = {info["scenario"]: info["report"].to_dict()
               for info in ex["theorems"].info.values()}
    _write_text(out / "verify.json", json.dumps(_jsonable(reports), indent=2,
                                                allow_nan=False))
    _write_text(out / "summary.txt", summary + "\n")
    files = [out / f for f in FILES] + [out / f"{n}.png" for n in png]
    return ReproduceResult(out=out, experiments=experiments, files=files,
                           elapsed=time.perf_counter() - t0, summary=summary, meta=meta,
                           findings=found)
