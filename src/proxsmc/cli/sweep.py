"""``proxsmc sweep``: a Monte Carlo / grid sweep of one scenario, resumable."""

from __future__ import annotations

import argparse
import json
import sys
import warnings

from . import UserError
from .simulate import closed_loop_scenario, output_dir, writing

HELP = "run a scenario over varied parameters (Monte Carlo, grids); resumable"
DESCRIPTION = """\
Simulate a scenario many times over varied parameters, side by side on all cores,
and summarise the metrics.

--vary KEY=KIND:ARGS sets the distribution of one dotted scenario key (repeat it):
  uniform:LO:HI   normal:MEAN:STD   log-uniform:LO:HI   choice:A,B,C   grid:A,B,C
Grids combine as a product; for every grid point --samples runs draw the random ones
(the same draws at every grid point).  The same --seed gives the same numbers.

It writes into DIR
  runs.parquet    one row per run: run index, the varied values, every metric
  runs.csv        the same as CSV (with --csv)
  summary.json    quantiles of every metric, the worst runs with their values
  histograms.png  the metrics' histograms; scatter.png: metrics against the varied keys
  trajectories/   with --keep: the chosen runs' trajectories (run-NNNNNN.csv)
  sweep.json, chunks/   the sweep's identity and its finished chunks
Ctrl-C stops after the chunk in hand; the same command again resumes, computing only
what is missing.  A folder holding another sweep is refused.

--scheduler sends the chunks to Dask workers (pip install 'proxsmc[dask]'): local:N
starts N local worker processes, tcp://HOST:PORT uses a running scheduler.  The rows
are the same as without it; a worker lost mid-sweep only costs its chunks again."""
EPILOG = """\
examples:
  proxsmc sweep pma-tracking --samples 1000 --vary plant.mass=uniform:8:12 --out runs/mass
  proxsmc sweep pma-tracking --samples 200 --vary plant.mass=uniform:8:12 \\
      --vary controller.KP=grid:1e4,2e4,4e4 --seed 0 --out runs/kp --csv --keep worst:3
  proxsmc sweep pma-tracking --samples 100000 --vary plant.mass=uniform:8:12 \\
      --out runs/big --scheduler tcp://10.0.0.5:8786"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("sweep", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario TOML file, or the name of a shipped example")
    p.add_argument("--vary", metavar="KEY=KIND:ARGS", action="append", default=[],
                   help="distribution of a dotted scenario key (repeatable)")
    p.add_argument("--samples", metavar="N", type=int, default=1,
                   help="draws of the random distributions per grid point (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="folder for the results (created; rerun to resume)")
    p.add_argument("--csv", action="store_true", help="also write DIR/runs.csv")
    p.add_argument("--chunk-size", metavar="N", type=int, default=None,
                   help="runs per chunk, the unit of resuming (default: from the run length)")
    p.add_argument("--keep", metavar="RUNS",
                   help="save the trajectories of these runs: run indices '0,17,42' and/or "
                        "'worst:K' (the K worst runs by rmse)")
    p.add_argument("--scheduler", metavar="SCHED",
                   help="compute the chunks on Dask: tcp://HOST:PORT (a running scheduler) "
                        "or local:N (N local worker processes); needs proxsmc[dask]")
    p.add_argument("--no-figures", action="store_true", help="do not draw the figures")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    return p


def _vary(args) -> dict:
    from ..batch.distributions import parse_vary_args

    if not args.vary:
        raise UserError("give at least one --vary KEY=KIND:ARGS (e.g. "
                        "--vary plant.mass=uniform:8:12)")
    return parse_vary_args(args.vary)


def _keep(text: str | None, df) -> list[int]:
    if not text:
        return []
    runs: list[int] = []
    for tok in text.split(","):
        tok = tok.strip()
        if tok.startswith("worst"):
            _, _, k = tok.partition(":")
            try:
                n = int(k) if k else 1
            except ValueError:
                raise UserError(f"--keep: bad '{tok}' (use worst:K)") from None
            ranked = df.sort_values("rmse", ascending=False, kind="stable", na_position="last")
            runs.extend(int(r) for r in ranked["run"].iloc[:n])
        else:
            try:
                r = int(tok)
            except ValueError:
                raise UserError(f"--keep: '{tok}' is not a run index or worst:K") from None
            if not 0 <= r < len(df):
                raise UserError(f"--keep: run {r} is not in this sweep (0..{len(df) - 1})")
            runs.append(r)
    return list(dict.fromkeys(runs))


def _print_warnings(caught) -> None:
    for w in caught:
        print(f"warning: {w.category.__name__}: {w.message}", file=sys.stderr)


def run(args) -> int:
    from ..batch import make_spec, run_sweep, summarize
    from ..simulate import atomic_write

    vary = _vary(args)
    if args.scheduler is not None:
        from ..batch.distributed import check_scheduler

        check_scheduler(args.scheduler)
    if args.samples < 1:
        raise UserError(f"--samples must be >= 1, got {args.samples}")
    if args.chunk_size is not None and args.chunk_size < 1:
        raise UserError(f"--chunk-size must be >= 1, got {args.chunk_size}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scenario = closed_loop_scenario(args.scenario, "sweep")
        spec = make_spec(scenario, vary, samples=args.samples, seed=args.seed,
                         chunk_size=args.chunk_size)
    _print_warnings(caught)
    out = output_dir(args.out)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if args.scheduler is None:
                df = run_sweep(spec, out=out, progress=not args.quiet)
            else:
                from ..batch.distributed import dask_executor

                with dask_executor(args.scheduler,
                                   announce=None if args.quiet else sys.stderr) as ex:
                    df = run_sweep(spec, out=out, progress=not args.quiet, executor=ex)
        _print_warnings(caught)
    except KeyboardInterrupt:
        from ..batch.store import SweepStore

        n = len(SweepStore(out, spec).done_chunks())
        print(f"proxsmc sweep: interrupted with {n} of {spec.n_chunks} chunks done in {out}; "
              "run the same command again to resume", file=sys.stderr)
        return 130
    written = ["runs.parquet"]
    if args.csv:
        writing(out / "runs.csv",
                lambda p: atomic_write(p, lambda fh: df.to_csv(fh, index=False,
                                                               float_format="%.17g")))
        written.append("runs.csv")
    extra = {"scenario": scenario.source, "samples": spec.samples, "seed": spec.seed,
             "vary": {k: d.describe() for k, d in spec.vary.items()}}
    summary = summarize(df, spec.keys, extra=extra)
    text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
    writing(out / "summary.json", lambda p: atomic_write(p, lambda fh: fh.write(text)))
    written.append("summary.json")
    if not args.no_figures:
        from ..batch.figures import plot_histograms, plot_scatter

        title = f"{scenario.source}: {len(df)} runs"
        writing(out / "histograms.png", lambda p: plot_histograms(df, p, title=title))
        writing(out / "scatter.png", lambda p: plot_scatter(df, spec.keys, p, title=title))
        written += ["histograms.png", "scatter.png"]
    keep = _keep(args.keep, df)
    if keep:
        for r, res in spec.trajectories(keep).items():
            writing(out / "trajectories" / f"run-{r:06d}.csv", res.to_csv)
        written.append(f"trajectories/ ({len(keep)} runs)")
    div = summary["diverged"]
    if div:
        print(f"warning: {div} of {len(df)} runs diverged (see summary.json, worst)",
              file=sys.stderr)
    info = df.attrs.get("sweep", {})
    reused = len(info.get("reused_chunks", []))
    resumed = f" ({reused} of {spec.n_chunks} chunks read back)" if reused else ""
    print(f"{len(df)} runs{resumed}; wrote {', '.join(written)} in {out}")
    return 0
