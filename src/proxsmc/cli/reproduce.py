"""``proxsmc reproduce``: the paper's experiments in simulation, written up as a report."""

from __future__ import annotations

import argparse
import sys
import time

HELP = "run the paper's experiments in simulation and write a report (html, md, csv, png)"
DESCRIPTION = """\
Run, in simulation, the experiments of the paper and its claims:
  1. tracking on the PMA model (Sect. 4), printed and tuned gains, EPSMC against SMC;
  2. safety: recovery from a large error, EPSMC, Kikuuwe's PSMC, SMC, boundary-layer
     SMC and PID;
  3. robustness: model load off by -20 % / +20 %, a sinusoidal disturbance;
  4. Theorems 1 and 2 checked on trajectories (as proxsmc verify);
  5. the paper's scenario tuned by proxsmc tune over the model-error cases of 3, next to
     the printed and the hand-tuned gains (needs proxsmc[tune]; --tune-trials N).
Each experiment is a scenario file shipped with proxsmc (reproduce-*.toml, verify-*.toml;
see 'proxsmc examples'), to rerun and edit with 'proxsmc simulate'.

Writes into DIR: report.html (self-contained, figures embedded), report.md, the PNG
figures, metrics.csv (one row per experiment, case and controller), verify.json and
summary.txt. Progress goes to stderr, the summary table to stdout."""
EPILOG = """\
examples:
  proxsmc reproduce
  proxsmc reproduce --out results/report
  proxsmc reproduce --quick --out /tmp/check"""

DEFAULT_OUT = "proxsmc-report"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("reproduce", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", metavar="DIR", default=DEFAULT_OUT,
                   help=f"folder for the report (created if missing; default ./{DEFAULT_OUT}/)")
    p.add_argument("--quick", action="store_true",
                   help="shortened runs (a smoke test; the numbers differ from a full run)")
    p.add_argument("--tune-trials", metavar="N", type=int, default=None,
                   help="trials of the tuning experiment (default 40, 12 with --quick; 0 "
                        "leaves it out)")
    return p


def run(args) -> int:
    from . import UserError
    from .simulate import output_dir

    if args.tune_trials is not None and args.tune_trials < 0:
        raise UserError(f"--tune-trials must be >= 0, got {args.tune_trials}")
    out = output_dir(args.out)
    t0 = time.perf_counter()

    def progress(line):
        print(f"{time.perf_counter() - t0:5.1f}s {line}", file=sys.stderr, flush=True)

    from ..reproduce import reproduce

    try:
        res = reproduce(out, quick=args.quick, progress=progress, tune_trials=args.tune_trials)
    except OSError as exc:
        raise UserError(f"cannot write the report into '{out}': {exc}") from None
    print(res.summary)
    print(f"\nreport: {out / 'report.html'} (also report.md, metrics.csv, "
          f"{sum(1 for f in res.files if f.suffix == '.png')} figures) in "
          f"{res.elapsed:.1f} s")
    return 0
