"""``proxsmc compare``: one scenario under several controllers, one figure, one table."""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import tomllib
from collections.abc import Mapping

from . import UserError
from .simulate import closed_loop_scenario, format_value, output_dir, warn_about, writing


class _DefaultGains(Mapping):
    """Plant type -> controller type -> default gains, read from the registered controllers
    (each class's ``default_gains``, proxsmc.controllers): gains for a controller that the
    scenario's [controller] table does not hold.  Units are those of the controller classes;
    the sample period T (and b_min, if set) always come from the scenario's own controller."""

    def _table(self) -> dict:
        from ..controllers import CONTROLLERS

        out: dict = {}
        for name, cls in CONTROLLERS.items():
            for plant, gains in cls.default_gains.items():
                out.setdefault(plant, {})[name] = dict(gains)
        return out

    def __getitem__(self, plant):
        return self._table()[plant]

    def __iter__(self):
        return iter(self._table())

    def __len__(self):
        return len(self._table())


DEFAULT_GAINS = _DefaultGains()


def all_controllers() -> tuple[str, ...]:
    """Every type a scenario's [controller] may name (the registered controllers)."""
    from ..controllers import CONTROLLERS

    return tuple(CONTROLLERS)


CARRIED = ("T", "b_min")  # taken from the scenario's controller for every other controller

HELP = "run one scenario under several controllers; overlay figure and metrics table"
DESCRIPTION = """\
Run the same scenario (plant, nominal model, reference, disturbance, sensor)
under several controllers and compare them.

A controller of the scenario's own [controller] type uses that table's gains;
any other uses the documented default gains for the plant type
(proxsmc.cli.compare.DEFAULT_GAINS) with the scenario's sample period T.
--gains overrides single gains of one controller.

With --out DIR it writes
  DIR/compare.png   position & reference, error, input; one labelled line per controller
  DIR/metrics.csv   one row per controller, one column per metric (NaN as an empty field)
  DIR/metrics.md    the same table in Markdown, and the gains each controller used
It always prints the Markdown table (or, with --json, the metrics as JSON)."""
EPILOG = """\
examples:
  proxsmc compare pma-tracking --controllers epsmc,smc --out runs/cmp
  proxsmc compare pma-step --out runs/step
  proxsmc compare pma-tracking --controllers epsmc,smc-bl --gains smc-bl:phi=0.02,Gamma=30
  proxsmc compare msd-tracking --controllers pid,epsmc --gains pid:KP=4000 --json"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("compare", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario TOML file, or the name of a shipped example")
    p.add_argument("--controllers", metavar="LIST", default=None,
                   help="comma-separated controller types, in the order to draw them "
                        f"(default: all with gains for the plant: {','.join(all_controllers())})")
    p.add_argument("--gains", metavar="CTRL:KEY=VALUE,...", action="append", default=[],
                   help="override gains of one controller, e.g. 'psmc:F=30,KI=0' "
                        "(repeatable; values are TOML numbers, strings may be bare)")
    p.add_argument("--out", metavar="DIR", help="folder for compare.png, metrics.csv and "
                   "metrics.md (created if missing)")
    p.add_argument("--title", metavar="TEXT", default=None, help="figure title")
    p.add_argument("--json", action="store_true",
                   help="print {controller: metrics} as JSON (NaN as null) instead of the table")
    return p


# -- argument parsing ---------------------------------------------------------------------
def _known(name: str, flag: str) -> str:
    from ..params import suggest

    known = all_controllers()
    if name not in known:
        raise UserError(f"{flag}: unknown controller '{name}'" + suggest(name, known)
                        + f"; known: {', '.join(known)}")
    return name


def parse_controllers(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",")]
    if any(not n for n in names):
        raise UserError(f"--controllers: empty name in '{text}' (give e.g. 'epsmc,smc')")
    seen = set()
    for n in names:
        _known(n, "--controllers")
        if n in seen:
            raise UserError(f"--controllers: '{n}' is listed twice")
        seen.add(n)
    return names


def _value(text: str):
    """A TOML value (number, boolean, quoted string), else the bare text as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_gains(items: list[str]) -> dict[str, dict]:
    """``["smc-bl:phi=0.02,Gamma=30", ...]`` -> ``{"smc-bl": {"phi": 0.02, "Gamma": 30}}``."""
    out: dict[str, dict] = {}
    for item in items:
        name, sep, rest = item.partition(":")
        if not sep or not rest.strip():
            raise UserError(f"--gains: '{item}' is not CTRL:KEY=VALUE[,KEY=VALUE...]")
        name = _known(name.strip(), "--gains")
        for pair in rest.split(","):
            key, eq, value = pair.partition("=")
            key, value = key.strip(), value.strip()
            if not eq or not key or not value:
                raise UserError(f"--gains: '{pair}' in '{item}' is not KEY=VALUE")
            if key == "type":
                raise UserError(f"--gains: '{item}': the controller type is the part before ':'")
            out.setdefault(name, {})[key] = _value(value)
    return out


# -- building the runs ----------------------------------------------------------------------
def controller_table(scenario, name: str, overrides: dict) -> dict:
    """The [controller] table for controller type ``name`` on ``scenario``."""
    own = dict(scenario.tables["controller"])
    plant = scenario.plant.type_name
    if own.get("type") == name:
        table = {k: v for k, v in own.items() if k != "type"}
    elif name in DEFAULT_GAINS.get(plant, {}):
        table = {k: own[k] for k in CARRIED if k in own}
        table.update(DEFAULT_GAINS[plant][name])
    elif overrides:
        table = {k: own[k] for k in CARRIED if k in own}
    else:
        raise UserError(f"no default gains for '{name}' on plant '{plant}'; give them with "
                        f"--gains {name}:KEY=VALUE,... or put them in the scenario's "
                        f"[controller] table")
    table.update(overrides)
    return table


def default_controllers(scenario) -> list[str]:
    own = scenario.controller.type_name
    have = DEFAULT_GAINS.get(scenario.plant.type_name, {})
    return [c for c in all_controllers() if c == own or c in have]


def build_runs(scenario, names: list[str], gains: dict[str, dict]):
    """Controller name -> scenario with that controller (validated)."""
    from ..params import ParameterError

    missing = sorted(set(gains) - set(names))
    if missing:
        raise UserError(f"--gains for '{missing[0]}', which is not in --controllers "
                        f"({','.join(names)})")
    runs = {}
    for name in names:
        table = controller_table(scenario, name, gains.get(name, {}))
        try:
            runs[name] = scenario.with_controller(name, **table)
        except ParameterError as exc:
            raise UserError(f"controller '{name}': {exc}") from None
    return runs


# -- tables -------------------------------------------------------------------------------
def metrics_csv(results: dict) -> str:
    names = list(next(iter(results.values())).metrics)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["controller", *names])
    for label, r in results.items():
        w.writerow([label, *("" if math.isnan(r.metrics[n]) else repr(r.metrics[n])
                             for n in names)])
    return buf.getvalue()


def metrics_markdown(results: dict, title: str | None = None) -> str:
    names = list(next(iter(results.values())).metrics)
    lines = [f"## {title}", ""] if title else []
    lines.append("| controller | " + " | ".join(names) + " |")
    lines.append("|---|" + "---:|" * len(names))
    for label, r in results.items():
        lines.append(f"| {label} | " + " | ".join(format_value(r.metrics[n]) for n in names)
                     + " |")
    return "\n".join(lines) + "\n"


def gains_markdown(runs: dict) -> str:
    lines = ["", "### Controllers", ""]
    for label, sc in runs.items():
        table = sc.controller.to_dict()
        text = ", ".join(f"{k} = {v}" for k, v in table.items() if k != "type")
        lines.append(f"- **{label}**: {text}")
    return "\n".join(lines) + "\n"


# -- the command --------------------------------------------------------------------------
def run(args) -> int:
    from ..plotting import plot_compare
    from ..simulate import atomic_write, simulate

    names = parse_controllers(args.controllers) if args.controllers else None
    gains = parse_gains(args.gains)
    scenario = closed_loop_scenario(args.scenario, "compare")
    if names is None:
        names = default_controllers(scenario)
        names += [g for g in gains if g not in names]
    runs = build_runs(scenario, names, gains)  # refusals before the --out folder is made
    out = output_dir(args.out)
    results = {}
    from ..engine.specialize import many_kinds

    with many_kinds():  # a kernel key per law: one generic kernel for them all
        for name, sc in runs.items():
            results[name] = simulate(sc)
            warn_about(results[name], name)
    title = args.title or _title(scenario)
    table = metrics_markdown(results, title)
    if out is not None:
        writing(out / "compare.png", lambda p: plot_compare(results, p, title))
        text = metrics_csv(results)
        writing(out / "metrics.csv", lambda p: atomic_write(p, lambda fh: fh.write(text)))
        md = table + gains_markdown(runs)
        writing(out / "metrics.md", lambda p: atomic_write(p, lambda fh: fh.write(md)))
    if args.json:
        doc = {k: json.loads(r.metrics_json()) for k, r in results.items()}
        print(json.dumps(doc, indent=2, allow_nan=False))
    else:
        print(table, end="")
        if out is not None:
            print(f"wrote compare.png, metrics.csv, metrics.md in {out}")
    return 0


def _title(scenario) -> str:
    from pathlib import Path

    return f"{Path(scenario.source).stem}: {scenario.plant.type_name}"
