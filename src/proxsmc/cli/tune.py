"""``proxsmc tune``: robust multi-objective gain tuning (Optuna) over an uncertain set."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from . import UserError
from .simulate import output_dir, writing


def first_missing(path: Path) -> Path | None:
    """The outermost folder of ``path`` that does not exist yet (what ``mkdir -p`` makes)."""
    path = Path(path).absolute()
    if path.exists():
        return None
    top = path
    while not top.parent.exists() and top.parent != top:
        top = top.parent
    return top


def remove_made(folder: Path, top: Path | None, lock: str | None = None) -> None:
    """Remove ``folder`` and its parents up to ``top`` (the folders a refused command made),
    each only if empty; ``lock``: a study lock file in ``folder`` that goes too."""
    if top is None:
        return
    folder = Path(folder).absolute()
    if lock is not None and folder.is_dir() and {p.name for p in folder.iterdir()} == {lock}:
        (folder / lock).unlink(missing_ok=True)
    while True:
        try:
            folder.rmdir()
        except OSError:
            return  # not empty (or gone): keep it and its parents
        if folder == top or folder.parent == folder:
            return
        folder = folder.parent


HELP = "tune a controller's gains: theory-derived start, robust multi-objective search"
DESCRIPTION = """\
Tune the gains of a scenario's controller (or any numeric scenario keys) against
objectives and constraints evaluated over an uncertain set, with Optuna
(pip install 'proxsmc[tune]').

--suggest prints the theory-derived starting point and search ranges of the controller's
gains (from the nominal model, the sample period and the reference; docs/tuning.md), runs
the scenario once at that start and says whether it is a working controller, and stops.
Without --param the study tunes those gains in those ranges; --param KEY=RANGE adds or
overrides one (uniform:LO:HI, log-uniform:LO:HI, choice:A,B,C).

--vary KEY=DIST and --samples N give the uncertain set as for 'proxsmc sweep'; it is
drawn once under --seed, so every trial runs on the same draws.  Objectives (minimized)
and constraints name a metric and a statistic over the runs: mean, max, min, median or
qNN (a quantile), e.g. --objective rmse:q95 --constraint saturated_fraction:max<=0.01;
@SCENARIO restricts one to a scenario (the file's stem), else the runs of every scenario
are pooled.  Several scenarios are tuned together with the same values.

Writes into DIR: study.db (the Optuna study: Ctrl-C, then the same command resumes;
more --trials continue it; another configuration is refused; a second tune on it while one
runs is refused: the lock study.db.lock), tuned.toml (runnable by
'proxsmc simulate'), trials.parquet, chosen_runs.parquet, pareto.png, summary.json.
The chosen point: the best first objective among the trials meeting the constraints,
unless --pick.  Exit status 1 when no trial meets the constraints (no tuned.toml)."""
EPILOG = """\
examples:
  proxsmc tune --suggest pma-tracking
  proxsmc tune pma-tracking --vary plant.mass=uniform:10:11 --samples 16 \\
      --objective rmse:q95 --objective tv_u_per_s:mean \\
      --constraint saturated_fraction:max<=0 --trials 300 --out runs/tuned
  proxsmc simulate runs/tuned/tuned.toml"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("tune", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenarios", metavar="SCENARIO", nargs="+",
                   help="scenario TOML file(s) or shipped example name(s)")
    p.add_argument("--suggest", action="store_true",
                   help="print the guideline's starting point and ranges, and stop")
    p.add_argument("--json", action="store_true", help="with --suggest: print JSON")
    p.add_argument("--param", metavar="KEY=RANGE", action="append", default=[],
                   help="a tuned key and its search range (repeatable)")
    p.add_argument("--no-default-params", action="store_true",
                   help="tune only the --param keys, not the guideline's gains")
    p.add_argument("--vary", metavar="KEY=DIST", action="append", default=[],
                   help="a key of the uncertain set and its distribution (repeatable)")
    p.add_argument("--samples", metavar="N", type=int, default=1,
                   help="draws of the uncertain set per scenario and trial (default 1)")
    p.add_argument("--objective", metavar="METRIC:STAT", action="append", default=[],
                   help="an objective to minimize (repeatable; default rmse:mean)")
    p.add_argument("--constraint", metavar="METRIC:STAT<=V", action="append", default=[],
                   help="a constraint (repeatable), <= or >= a number")
    p.add_argument("--trials", metavar="N", type=int, default=100,
                   help="finished trials the study should hold (default 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of the set and the sampler")
    p.add_argument("--sampler", default="tpe", help="tpe (default), nsga2 or random")
    p.add_argument("--pick", metavar="HOW",
                   help="the chosen point: objective:K (best K-th objective) or trial:N")
    p.add_argument("--out", metavar="DIR", help="folder for the study and the results")
    p.add_argument("--no-figure", action="store_true", help="do not draw pareto.png")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    return p


def _suggest(args) -> int:
    from ..tuning import suggest_gains
    from ..tuning.guidelines import check_start

    for name in args.scenarios:
        s = suggest_gains(name)
        check = check_start(name, s)
        if args.json:
            print(json.dumps({"scenario": name, **s.to_dict(), "start_check": check},
                             indent=2, allow_nan=False))
        else:
            print(f"{name}:\n{s.to_text()}\n{check['text']}")
    return 0


def _checked(args) -> tuple[dict, dict]:
    """The command's own checks (before anything runs); returns (params, vary)."""
    from ..batch.distributions import parse_vary_args

    if args.json:
        raise UserError("--json goes with --suggest (a study writes DIR/summary.json)")
    if args.out is None:
        raise UserError("--out DIR is required (the study and the results are kept there)")
    if args.trials < 1:
        raise UserError(f"--trials must be >= 1, got {args.trials}")
    if args.samples < 1:
        raise UserError(f"--samples must be >= 1, got {args.samples}")
    return parse_vary_args(args.param, "--param"), parse_vary_args(args.vary)


def _study(args, out, params, vary):
    """The study (None after a Ctrl-C, said on stderr); its warnings once each on stderr."""
    from ..tuning import tune

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            return tune(args.scenarios, params=params, vary=vary,
                        objectives=args.objective or ["rmse:mean"], constraints=args.constraint,
                        trials=args.trials, seed=args.seed, samples=args.samples,
                        storage=out / "study.db", sampler=args.sampler,
                        default_params=not args.no_default_params, pick=args.pick,
                        progress=not args.quiet)
        except KeyboardInterrupt:
            print(f"proxsmc tune: interrupted; the finished trials are in {out / 'study.db'}: "
                  "run the same command again to resume", file=sys.stderr)
            return None
        finally:
            for w in dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught):
                print(f"warning: {w}", file=sys.stderr)


def _report(res, out, written) -> int:
    n, ok = len(res.trials), int(res.trials["feasible"].sum())
    if res.chosen is None:
        cons = ", ".join(c.text for c in res.constraints)
        print(f"proxsmc tune: error: none of the {n} trials meets the constraints ({cons}); "
              f"no tuned.toml written (see {out / 'summary.json'}); relax a constraint, widen "
              "the ranges or run more trials", file=sys.stderr)
        return 1
    c = res.chosen
    vals = ", ".join(f"{k} = {v:.6g}" for k, v in c.params.items())
    objs = ", ".join(f"{t.label} = {v:.4g} (start {s:.4g}, original {o:.4g})"
                     for t, v, s, o in zip(res.objectives, c.objectives, res.start.objectives,
                                           res.original.objectives, strict=True))
    print(f"{n} trials ({ok} feasible, {res.new_trials} new, {res.elapsed:.1f} s); chosen "
          f"trial {c.trial}: {vals}\n  {objs}\nwrote {', '.join(written)} in {out}")
    for note in res.notes:
        print(f"warning: {note}")
    return 0


def run(args) -> int:
    if args.suggest:
        return _suggest(args)
    from ..simulate import atomic_write
    from ..tuning.outputs import write_outputs
    from ..tuning.study import require_optuna

    params, vary = _checked(args)
    require_optuna()  # before the --out folder is made
    made = first_missing(Path(args.out))
    out = output_dir(args.out)
    from ..tuning.study import lock_path, study_lock

    def write(path, fill, binary):
        writing(path, lambda p: atomic_write(p, fill, binary))

    held = False
    try:
        # the study's lock (tune takes it too) held until the files are written
        with study_lock(out / "study.db"):
            held = True
            res = _study(args, out, params, vary)
            if res is None:
                return 130
            return _report(res, out, write_outputs(res, out, write, figure=not args.no_figure))
    except BaseException:
        # a refused command leaves no empty folder behind (a study it began stays); the lock
        # file goes with it only if this command held the lock (else it is another's)
        remove_made(out, made, lock_path(out / "study.db").name if held else None)
        raise
