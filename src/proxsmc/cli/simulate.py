"""``proxsmc simulate``: run one scenario, write its trajectory, metrics and resolved scenario."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from . import UserError

HELP = "simulate one scenario; write trajectory, metrics, resolved scenario, figure"
DESCRIPTION = """\
Simulate one scenario (a TOML file, or the name of a shipped example: see
'proxsmc examples') and report its metrics.

With --out DIR it writes
  DIR/trajectory.csv   one column per signal, a header row (or .npz/.mat/.json, see --format)
  DIR/metrics.json     the metrics (NaN written as null)
  DIR/scenario.toml    the full resolved scenario, every default filled in: it loads back
                       and simulates to the same numbers
  DIR/trajectory.png   with --plot: position & reference, error, input, proxy
Every file is written atomically (temporary file, then rename).
Without --out and --json it prints a table of the metrics."""
EPILOG = """\
examples:
  proxsmc simulate pma-tracking
  proxsmc simulate pma-step --out runs/step --plot
  proxsmc simulate my-scenario.toml --out runs/a --format mat
  proxsmc simulate pma-tracking --json | python -m json.tool"""

FORMAT_HELP = ("trajectory file format (default csv): csv (header + columns), npz (numpy, one "
               "array per signal), mat (MATLAB/Octave: one variable per signal, struct "
               "'metrics'), json (signals, metrics and scenario)")


def add_parser(subparsers) -> argparse.ArgumentParser:
    from ..io import FORMATS

    p = subparsers.add_parser("simulate", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario TOML file, or the name of a shipped example")
    p.add_argument("--out", metavar="DIR",
                   help="folder to write the files into (created if missing)")
    p.add_argument("--plot", action="store_true",
                   help="also draw DIR/trajectory.png (needs --out)")
    p.add_argument("--json", action="store_true",
                   help="print the metrics as JSON on stdout (NaN as null) instead of a table")
    p.add_argument("--format", choices=tuple(FORMATS), default="csv", help=FORMAT_HELP)
    return p


# -- helpers shared with the other subcommands --------------------------------------------
def output_dir(path: str | None, flag: str = "--out") -> Path | None:
    """Create the output folder (and its parents) or raise a UserError saying why not."""
    if path is None:
        return None
    if not str(path).strip():
        raise UserError(f"{flag}: empty folder name (give a folder, e.g. {flag} runs/a; "
                        f"{flag} . for the current folder)")
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise UserError(f"{flag}: '{path}' exists and is not a folder") from None
    except NotADirectoryError:
        raise UserError(f"{flag}: '{path}': a part of the path is a file, not a folder") from None
    except OSError as exc:
        raise UserError(f"{flag}: cannot create '{path}': {exc.strerror}") from None
    if not out.is_dir():
        raise UserError(f"{flag}: '{path}' is not a folder")
    if not os.access(out, os.W_OK | os.X_OK):
        raise UserError(f"{flag}: '{path}' is not writable")
    return out


# the commands besides simulate that take n-joint robots
JOINT_COMMANDS = ("compare", "sweep", "verify", "export-c", "rig", "run")


def closed_loop_scenario(name, command: str):
    """Load a scenario for a command that needs a controller; an open-loop scenario (an
    ``[input]`` file instead of ``[controller]`` and ``[reference]``) is a UserError."""
    from ..scenario import load_scenario

    scenario = load_scenario(name)
    if scenario.joints and command not in JOINT_COMMANDS:
        raise UserError(f"'{name}' is an n-joint robot ({scenario.plant.type_name}); proxsmc "
                        f"{command} does not take robots yet (proxsmc "
                        f"{', '.join(JOINT_COMMANDS)} and simulate do)")
    if scenario.controller is None:
        raise UserError(f"'{name}' is an open-loop scenario ([input] file); proxsmc {command} "
                        f"needs a [controller] and a [reference] (proxsmc simulate runs it)")
    return scenario


def writing(path: Path, write) -> Path:
    """Run ``write(path)``; an OS error (disk full, permissions) becomes a UserError."""
    try:
        write(path)
    except OSError as exc:
        raise UserError(f"cannot write '{path}': {exc.strerror or exc}") from None
    return path


def format_value(v: float) -> str:
    if isinstance(v, float) and math.isnan(v):
        return "-"
    if float(v).is_integer() and abs(v) < 1e6:
        return f"{int(v)}"
    return f"{v:.6g}"


def metrics_table(metrics: dict[str, float]) -> str:
    width = max(len(k) for k in metrics)
    return "\n".join(f"{k:<{width}}  {format_value(v)}" for k, v in metrics.items())


def warn_about(result, label: str = "") -> None:
    """One stderr line per alarming metric (divergence, integrator failures)."""
    m = result.metrics
    who = f"{label}: " if label else ""
    if m.get("diverged", 0.0) == 1.0:
        print(f"warning: {who}the run diverged (non-finite state); later samples are NaN",
              file=sys.stderr)
    fails = m.get("integrator_failures", 0.0)
    if fails and fails > 0:
        print(f"warning: {who}the integrator did not converge on {int(fails)} sample "
              f"interval(s); consider more [simulation] substeps", file=sys.stderr)


def scenario_text(scenario) -> str:
    from .. import __version__

    return (f"# resolved scenario written by proxsmc {__version__} from {scenario.source}\n"
            f"# (every default filled in; load it with proxsmc.load_scenario)\n"
            + scenario.to_toml())


# -- the command --------------------------------------------------------------------------
def run(args) -> int:
    from ..io import SUFFIXES, write_trajectory
    from ..scenario import load_scenario
    from ..simulate import atomic_write, simulate

    if args.out is None and args.plot:
        raise UserError("--plot needs --out DIR (the folder to write trajectory.png into)")
    if args.out is None and args.format != "csv":
        raise UserError(f"--format {args.format} needs --out DIR (the folder to write into)")
    scenario = load_scenario(args.scenario)
    out = output_dir(args.out)
    if sys.stderr.isatty():  # the wait (about a second, more for a robot) on a progress line
        n = getattr(scenario.run(), "N", None)
        print(f"proxsmc: simulating {_title(scenario)}"
              + (f", {n + 1} samples" if n is not None else "") + "...", file=sys.stderr,
              flush=True)
    result = simulate(scenario)
    warn_about(result)
    written = []
    if out is not None:
        traj = out / f"trajectory{SUFFIXES[args.format]}"
        written.append(writing(traj, lambda p: write_trajectory(result, p, args.format)))
        text = result.metrics_json() + "\n"
        written.append(writing(out / "metrics.json",
                               lambda p: atomic_write(p, lambda fh: fh.write(text))))
        toml = scenario_text(scenario)
        written.append(writing(out / "scenario.toml",
                               lambda p: atomic_write(p, lambda fh: fh.write(toml))))
        if args.plot:
            written.append(writing(out / "trajectory.png",
                                   lambda p: result.plot(p, title=_title(scenario))))
    if args.json:
        print(result.metrics_json())
    elif out is None:
        print(metrics_table(result.metrics))
    else:
        print(f"wrote {', '.join(p.name for p in written)} in {out}")
    return 0


def _title(scenario) -> str:
    ctrl = scenario.controller.type_name if scenario.controller is not None else "open loop"
    return f"{Path(scenario.source).stem}: {ctrl} on {scenario.plant.type_name}"
