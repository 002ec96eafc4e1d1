"""``proxsmc identify``: fit a plant's parameters to measured records, or design an
excitation input to record them with."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from . import UserError

HELP = "fit a plant's parameters to measured t, q, u records (or design an excitation)"
DESCRIPTION = """\
Grey-box identification: fit the free parameters of a plant to measured records
(CSV files with columns t [s], q [q-unit] and u [u-unit], sampled at a constant
period; the input is taken as held over each sample, as the simulator does).

An equation-error estimate (where the plant is linear in the free parameters)
starts an output-error fit: the plant is simulated by proxsmc's own integrator
under the measured input and the position error minimized (scipy least_squares,
bounds on every unknown), each record's initial state estimated.

With --out DIR it writes
  DIR/identified.toml  a [plant] table with every parameter (usable as [plant] or [model])
  DIR/fit.json         values, standard errors, 95 % intervals, correlations, fit
                       percentages, residual whiteness, the data files' sha256
  DIR/fit.png          measured vs simulated position and residual per record
A fit that did not converge writes nothing and exits with status 2; so does a failed fit,
one that explains less than 50 % of a record (fit percentage), unless --force.  Records
whose sample period or positions do not fit the plant (times in ms, positions in mm, a
column that is not the position) are refused before the fit.

With --design TYPE it writes an excitation input instead (--out FILE.csv, columns t,u):
pressure steps alternating up and down plus a multisine, inside the plant's limits (its
defaults, or --fix u_min=...,u_max=...)."""
EPILOG = """\
examples:
  proxsmc identify --design pma --duration 30 --out exc.csv
  proxsmc identify run1.csv run2.csv --plant pma --fix mass=10.0 --validate run3.csv --out fit/
  proxsmc identify run1.csv --plant pma --fix mass=10.0 --free K0,K1,F0,F1 --out fit/
  proxsmc identify sim/trajectory.csv --q-column q_meas --plant pma --fix mass=10 --out fit/"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("identify", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", nargs="*", metavar="DATA.csv", help="estimation records")
    p.add_argument("--plant", default="pma", help="plant type (default pma)")
    p.add_argument("--preset", help="PMA preset for the starting values (default reynolds2003)")
    p.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                   help="a known parameter value, not fitted (repeatable; comma lists too)")
    p.add_argument("--free", metavar="A,B,...", help="parameters to fit (default: the "
                   "plant's model coefficients, e.g. the PMA's eight)")
    p.add_argument("--start", action="append", default=[], metavar="NAME=VALUE",
                   help="starting value of a free parameter (repeatable)")
    p.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI",
                   help="bounds of a free parameter (default: start +- 2x its magnitude)")
    p.add_argument("--x0", action="append", default=[], metavar="Q0,V0",
                   help="initial state of each DATA record, in order [q-unit, q-unit/s], or "
                        "'estimate' (default: every record's state estimated)")
    p.add_argument("--validate", action="append", default=[], metavar="VAL.csv",
                   help="validation record (repeatable)")
    p.add_argument("--q-column", default="q", help="column holding the position (default q)")
    p.add_argument("--loss", default="linear",
                   choices=("linear", "soft_l1", "huber", "cauchy", "arctan"),
                   help="least-squares loss (robust ones for outliers; default linear)")
    p.add_argument("--max-evaluations", type=int, default=60, metavar="N",
                   help="most residual evaluations of the optimizer (default 60)")
    p.add_argument("--out", metavar="DIR", help="folder for the results (--design: the CSV)")
    p.add_argument("--no-plot", action="store_true", help="do not draw fit.png")
    p.add_argument("--force", action="store_true", help="write the files of a failed fit "
                   "(below 50 %% on a record) too")
    p.add_argument("--quiet", action="store_true", help="no progress line on long fits")
    p.add_argument("--json", action="store_true", help="print fit.json on stdout (alone: "
                   "the summary goes to stderr)")
    g = p.add_argument_group("excitation design")
    g.add_argument("--design", metavar="TYPE", help="write an excitation for plant TYPE")
    g.add_argument("--duration", type=float, default=30.0, help="seconds (default 30)")
    g.add_argument("--period", type=float, default=1e-3, help="sample period [s] (1e-3)")
    g.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    return p


def _pairs(items, flag, sep="="):
    out = {}
    for item in items:
        for part in item.split(","):
            if not part.strip():
                continue
            name, eq, value = part.partition(sep)
            if not eq or not name.strip():
                raise UserError(f"{flag}: expected NAME{sep}VALUE, got '{part}'")
            out[name.strip()] = value.strip()
    return out


def _float(text, flag):
    try:
        x = float(text)
    except ValueError:
        raise UserError(f"{flag}: not a number: '{text}'") from None
    if not math.isfinite(x):
        raise UserError(f"{flag}: not finite: '{text}'")
    return x


def _initial_states(items, n):
    if not items:
        return None
    if len(items) != n:
        raise UserError(f"--x0: {len(items)} initial states for {n} DATA records (give one "
                        f"per record, 'estimate' for those to estimate)")
    out = []
    for item in items:
        if item.strip() == "estimate":
            out.append(None)
            continue
        parts = item.split(",")
        if len(parts) != 2:
            raise UserError(f"--x0: expected Q0,V0 or 'estimate', got '{item}'")
        out.append(tuple(_float(x, "--x0") for x in parts))
    return out


def _design(args) -> int:
    from ..identification import design_excitation, write_excitation

    if args.data:
        raise UserError("--design writes an excitation and takes no DATA files")
    if args.out is None or not args.out.endswith(".csv"):
        raise UserError("--design needs --out FILE.csv")
    lim = {k: _float(v, f"--fix {k}") for k, v in _pairs(args.fix, "--fix").items()}
    bad = sorted(set(lim) - {"u_min", "u_max"})
    if bad:
        raise UserError(f"--design takes only --fix u_min=...,u_max=... (the input limits), "
                        f"not '{bad[0]}'")
    t, u = design_excitation(args.design, args.duration, args.period, args.seed, **lim)
    write_excitation(args.out, t, u)
    print(f"wrote {args.out}: {len(t)} samples, {t[-1]:.6g} s at T = {args.period:g} s, "
          f"u in [{u.min():.6g}, {u.max():.6g}]")
    return 0


def run(args) -> int:
    if args.design:
        return _design(args)
    from ..identification import identify
    from .simulate import output_dir

    if not args.data:
        raise UserError("give at least one DATA.csv record (or --design TYPE)")
    fix = {k: _float(v, f"--fix {k}") for k, v in _pairs(args.fix, "--fix").items()}
    start = {k: _float(v, f"--start {k}") for k, v in _pairs(args.start, "--start").items()}
    bounds = {}
    for k, v in _pairs(args.bounds, "--bounds").items():
        lo, colon, hi = v.partition(":")
        if not colon:
            raise UserError(f"--bounds: expected NAME=LO:HI, got '{k}={v}'")
        bounds[k] = (_float(lo, f"--bounds {k}"), _float(hi, f"--bounds {k}"))
    x0 = _initial_states(args.x0, len(args.data))
    if args.out is not None and not args.out.strip():
        raise UserError("--out: empty folder name (give a folder, e.g. --out fit; --out . "
                        "for the current folder)")  # before the fit
    if args.out is not None and Path(args.out).exists() and not Path(args.out).is_dir():
        raise UserError(f"--out: '{args.out}' exists and is not a folder")  # before the fit
    if args.max_evaluations < 1:
        raise UserError(f"--max-evaluations must be >= 1, got {args.max_evaluations}")
    res = identify(args.data, args.plant, preset=args.preset, fix=fix, free=args.free, start=start,
                   validate=args.validate, x0=x0, bounds=bounds, loss=args.loss,
                   max_nfev=args.max_evaluations, q_column=args.q_column,
                   progress=not args.quiet)
    # --json: stdout holds the JSON alone (as proxsmc simulate --json), the summary and
    # the list of files go to stderr
    talk = sys.stderr if args.json else sys.stdout
    print(res.summary(), file=talk)
    if args.json:
        print(res.to_json())
    if not res.converged:
        print("proxsmc identify: error: the fit did not converge; nothing written (raise "
              "--max-evaluations, or check the data and the bounds)", file=sys.stderr)
        return 2
    if res.failed_records and not args.force:
        print(f"proxsmc identify: error: {res.failed_text()}; nothing written (--force writes "
              "it anyway)", file=sys.stderr)
        return 2
    out = output_dir(args.out)
    if out is not None:
        try:
            written = res.write(out, figure=not args.no_plot, force=args.force)
        except OSError as exc:
            raise UserError(f"cannot write into '{out}': {exc.strerror or exc}") from None
        print(f"wrote {', '.join(p.name for p in written)} in {out}", file=talk)
    return 0
