"""Reference pages generated from the code at build time (never typed).

On ``builder-inited`` this extension writes reStructuredText pages into
``docs/reference/generated/`` (ignored by git) from:

- the scenario tables: the registries of plants, controllers, references, disturbances
  and faults and the parameter metadata of :func:`proxsmc.params.param` (type, unit,
  default, range, description), the ``[simulation]`` keys (``proxsmc.scenario``) and the
  ``[input]`` keys (``proxsmc.openloop``);
- the command line: the argparse parsers of :func:`proxsmc.cli.build_parser`;
- the metrics (:data:`proxsmc.metricinfo.METRIC_INFO`) and exit codes
  (:data:`proxsmc.cli.exitcodes.EXIT_CODES`);
- the Python API: one page per public module, an autodoc entry for every name of its
  ``__all__`` (the API modules are listed in :data:`API_MODULES`).

The functions returning the page texts are importable (``tests/test_docs.py`` checks them
without building the site).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import inspect
import math
from pathlib import Path

# the public modules whose __all__ the API reference covers, in the order of its index;
# the engine's internals (proxsmc.engine, proxsmc._jit) are not public
API_MODULES = (
    "proxsmc",
    "proxsmc.plants",
    "proxsmc.controllers",
    "proxsmc.estimators",
    "proxsmc.references",
    "proxsmc.disturbances",
    "proxsmc.sensors",
    "proxsmc.faults",
    "proxsmc.scenario",
    "proxsmc.simulate",
    "proxsmc.engine.closedloop",
    "proxsmc.result",
    "proxsmc.engine.tier",
    "proxsmc.params",
    "proxsmc.metricinfo",
    "proxsmc.batch",
    "proxsmc.tuning",
    "proxsmc.identification",
    "proxsmc.analysis",
    "proxsmc.reproduce",
    "proxsmc.codegen",
    "proxsmc.openloop",
    "proxsmc.io",
    "proxsmc.plotting",
    "proxsmc.rig",
    "proxsmc.interop.control",
    "proxsmc.interop.gym",
    "proxsmc.cli.exitcodes",
)


# -- helpers -------------------------------------------------------------------------------
def _title(text: str, char: str = "=") -> str:
    return f"{text}\n{char * len(text)}\n"


def _cell(text) -> str:
    """One cell of an rst list-table (a single line; backslashes and stars kept literal)."""
    s = " ".join(str(text).split())
    return s.replace("\\", "\\\\").replace("*", "\\*").replace("|", "\\|").replace("_", "\\_") \
        if s else " "


def _lit(text) -> str:
    s = " ".join(str(text).split())
    return f"``{s}``" if s else " "


def _table(header: list[str], rows: list[list[str]], widths: str | None = None) -> str:
    out = [".. list-table::", "   :header-rows: 1"]
    if widths:
        out.append(f"   :widths: {widths}")
    out.append("")
    for row in [header] + rows:
        out.append(f"   * - {row[0]}")
        out.extend(f"     - {c}" for c in row[1:])
    return "\n".join(out) + "\n"


def _kind_name(meta: dict) -> str:
    kind = meta.get("kind", float)
    return {float: "float", int: "int", bool: "bool", str: "string"}.get(kind, kind.__name__)


def _range_text(meta: dict) -> str:
    if meta.get("choices"):
        return "one of " + ", ".join(f"``{c}``" for c in meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is None and hi is None:
        return "any finite" if meta.get("kind", float) in (float, int) else " "
    left = "any" if lo is None else (f"> {lo:g}" if meta.get("lo_open") else f">= {lo:g}")
    if hi is None:
        return left
    if lo is None:
        return f"<= {hi:g}"
    return f"{left}, <= {hi:g}"


def _default_text(meta: dict) -> str:
    if meta["required"]:
        return "**required**"
    d = meta["default"]
    if d is None:
        return "(none)"
    if isinstance(d, float) and math.isinf(d):
        return "``inf``" if d > 0 else "``-inf``"
    if isinstance(d, bool):
        return "``true``" if d else "``false``"
    if isinstance(d, str):
        return f'``"{d}"``'
    return f"``{d!r}``"


def param_rows(cls) -> list[list[str]]:
    """Rows key / type / unit / default / range / description of a parameter dataclass
    (the keys a scenario table accepts: the fields of :func:`proxsmc.params.param`)."""
    from proxsmc.params import field_specs

    rows = []
    types = {f.name: f.type for f in dataclasses.fields(cls)}
    for name, meta in field_specs(cls).items():
        if meta.get("internal"):
            continue
        if "unit" not in meta:  # a field not declared with param() (a list): say so
            kind = types[name] if isinstance(types[name], str) else types[name].__name__
            rows.append([_lit(name), "list" if kind in ("tuple", "list") else _cell(kind),
                         "not declared", _default_text(meta), " ",
                         "not declared with its unit: see the description above"])
            continue
        rows.append([_lit(name), _kind_name(meta), _lit(meta["unit"]), _default_text(meta),
                     _range_text(meta), _cell(meta["doc"])])
    return rows


PARAM_HEADER = ["key", "type", "unit", "default", "range", "description"]


def _component_section(table: str, registry: dict, char: str) -> str:
    out = []
    for type_name, cls in registry.items():
        out.append(_title(f"[{table}] type = \"{type_name}\"", char))
        doc = inspect.getdoc(cls) or ""
        first = doc.split("\n\n")[0]
        mod = cls.__module__
        if not mod.startswith("proxsmc.") or mod.startswith("proxsmc.faults"):
            ref = _cell(first)
        else:
            ref = f":class:`{cls.__module__}.{cls.__name__}`: {_cell(first)}"
        out.append(ref + "\n")
        rows = param_rows(cls)
        out.append(_table(PARAM_HEADER, rows, "14 7 10 12 14 43") if rows else
                   "No keys besides ``type``.\n")
    return "\n".join(out)


def scenario_page() -> str:
    """Every scenario table and key, from the registries and the parameter metadata."""
    from proxsmc import faults as F
    from proxsmc.controllers import CONTROLLERS
    from proxsmc.disturbances import DISTURBANCES
    from proxsmc.openloop import INPUT_KEYS
    from proxsmc.plants import PLANTS, PMA_PRESETS
    from proxsmc.references import REFERENCES
    from proxsmc.scenario import REQUIRED, SIMULATION_KEYS, TABLES
    from proxsmc.sensors import Sensor

    out = [".. This page is generated by docs/_ext/proxsmc_docs.py from the code.\n",
           _title("Scenario keys"),
           "A scenario is a TOML file of tables. Each table maps one-to-one onto the "
           "parameters of a class; this page is generated from their declarations "
           "(:func:`proxsmc.params.param`), so it lists exactly what the loader accepts. "
           "An unknown key, a wrong type or a value out of its range is refused with a "
           "message naming the table and key (exit status 2 on the command line). "
           "*q-unit* is the plant's position unit (m for the PMA), *u-unit* its input unit "
           "(kPa for the PMA).\n",
           "Tables: " + ", ".join(f"``[{t}]``" for t in TABLES) + "; required: "
           + ", ".join(f"``[{t}]``" for t in REQUIRED) + " (an open-loop scenario has "
           "``[input]`` in place of ``[controller]`` and ``[reference]``).\n"]

    out.append(_title("[plant] and [model]", "-"))
    out.append("``type`` chooses the plant; ``[model]`` is the controller's nominal model: "
               "its keys override those of ``[plant]`` (or, with another ``type``, it is a "
               "plant of its own). The PMA also takes ``preset``, one of "
               + ", ".join(f"``{p}``" for p in PMA_PRESETS) + ", whose values the table's "
               "keys override.\n")
    for name, values in PMA_PRESETS.items():
        out.append(f"Preset ``{name}``: " + ", ".join(f"``{k} = {v:g}``"
                                                        for k, v in values.items()) + ".\n")
    out.append(_component_section("plant", PLANTS, "~"))

    out.append(_title("[controller]", "-"))
    out.append("``type`` chooses the control law; every controller also takes the sample "
               "period ``T``.\n")
    out.append(_component_section("controller", CONTROLLERS, "~"))

    out.append(_title("[reference]", "-"))
    out.append(_component_section("reference", REFERENCES, "~"))

    out.append(_title("[disturbance]", "-"))
    out.append("Optional; ``type`` defaults to ``none``. The disturbance ``d(t)`` is an "
               "acceleration added to the plant (q-unit/s^2).\n")
    out.append(_component_section("disturbance", DISTURBANCES, "~"))

    out.append(_title("[sensor]", "-"))
    out.append(f":class:`proxsmc.sensors.Sensor`: "
               f"{_cell((inspect.getdoc(Sensor) or '').split(chr(10) * 2)[0])}\n")
    out.append(_table(PARAM_HEADER, param_rows(Sensor), "14 7 10 12 14 43"))

    out.append(_title("[simulation]", "-"))
    out.append("Declared in ``proxsmc.scenario.SIMULATION_KEYS`` (the description gives the "
               "unit).\n")
    out.append(_table(["key", "required", "description"],
                      [[_lit(k), "**yes**" if req else "no", _cell(doc)]
                       for k, (doc, req) in SIMULATION_KEYS.items()], "15 10 75"))

    out.append(_title("[faults]", "-"))
    out.append("Optional. Each fault is a sub-table ``[faults.KIND]`` active from ``start`` "
               "for ``duration`` seconds; ``seed`` (a non-negative integer, default 0) seeds "
               "the random faults; ``[faults.load_change]`` takes ``start``, ``duration`` and "
               "any ``[plant]`` key, the plant's new value during the window.\n")
    kinds = {name: cls for name, cls in F._KINDS.items()}
    for name, cls in kinds.items():
        out.append(_title(f"[faults.{name}]", "~"))
        out.append(_cell((inspect.getdoc(cls) or "").split("\n\n")[0]) + "\n")
        out.append(_table(PARAM_HEADER, param_rows(cls), "14 7 10 12 14 43"))
    out.append(_title("[faults.load_change]", "~"))
    out.append(_table(PARAM_HEADER, param_rows(F.Window), "14 7 10 12 14 43"))

    out.append(_title("[input] (open loop)", "-"))
    out.append("Declared in ``proxsmc.openloop.INPUT_KEYS``: an open-loop run plays a "
               "recorded input into the plant.\n")
    out.append(_table(["key", "description"], [[_lit(k), _cell(v)]
                                              for k, v in INPUT_KEYS.items()], "20 80"))
    return "\n".join(out)


# -- command line --------------------------------------------------------------------------
def _subcommands(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                yield name, sub, helps.get(name, "")


def _flag_rows(parser: argparse.ArgumentParser) -> list[list[str]]:
    rows = []
    for a in parser._actions:
        if isinstance(a, argparse._HelpAction | argparse._SubParsersAction):
            continue
        if a.option_strings:
            meta = a.metavar or (a.dest.upper() if a.nargs != 0 else "")
            if isinstance(meta, tuple):
                meta = " ".join(meta)
            names = ", ".join(f"``{o}{' ' + meta if meta else ''}``" for o in a.option_strings)
        else:
            names = f"``{a.metavar or a.dest}``"
        extra = []
        if a.choices is not None and not isinstance(a, argparse._SubParsersAction):
            extra.append("choices: " + ", ".join(f"``{c}``" for c in a.choices))
        if a.required:
            extra.append("required")
        if isinstance(a, argparse._AppendAction):
            extra.append("repeatable")
        default = a.default
        if a.option_strings and default not in (None, False, argparse.SUPPRESS) \
                and not isinstance(a, argparse._VersionAction):
            extra.append(f"default: ``{default}``")
        help_text = (a.help or "") % {"default": default, "prog": parser.prog} \
            if a.help and "%(" in a.help else (a.help or "")
        rows.append([names, _cell(help_text) + ("; " + "; ".join(extra) if extra else "")])
    return rows


def _usage(parser: argparse.ArgumentParser) -> str:
    fmt = argparse.HelpFormatter(parser.prog, width=88)
    fmt.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    return fmt.format_help().strip()


def _block(text: str) -> str:
    return "::\n\n" + "\n".join(("   " + line) if line.strip() else "" for line in
                                text.rstrip().splitlines()) + "\n"


def cli_page() -> str:
    """Every command and flag of ``proxsmc``, from the argparse parsers."""
    from proxsmc.cli import build_parser

    parser = build_parser()
    out = [".. This page is generated by docs/_ext/proxsmc_docs.py from the code.\n",
           _title("Command line"),
           "Generated from the argparse parsers of ``proxsmc.cli``: the same text as "
           "``proxsmc COMMAND --help``. Exit statuses: :doc:`exit-codes`.\n",
           _block(_usage(parser))]
    out.append(_table(["command", "what it does"],
                      [[f":ref:`proxsmc {n} <cli-{n}>`", _cell(h)]
                       for n, _, h in _subcommands(parser)], "25 75"))
    for name, sub, _ in _subcommands(parser):
        out.append(f".. _cli-{name}:\n")
        out.append(_title(f"proxsmc {name}", "-"))
        out.append(_block(_usage(sub)))
        if sub.description:
            out.append(_block(sub.description))
        out.append(_table(["argument", "meaning"], _flag_rows(sub), "35 65"))
        if sub.epilog:
            out.append(_block(sub.epilog))
    return "\n".join(out)


# -- metrics, exit codes -----------------------------------------------------------------
def metrics_page() -> str:
    from proxsmc.metricinfo import METRIC_INFO

    doc = inspect.getdoc(importlib.import_module("proxsmc.metricinfo")) or ""
    notation = doc.split("\n\n")[1] if "\n\n" in doc else ""
    rows = [[_lit(name), _lit(unit), _cell(text)] for name, (unit, text) in METRIC_INFO.items()]
    return "\n".join([
        ".. This page is generated by docs/_ext/proxsmc_docs.py from the code.\n",
        _title("Metrics"),
        "Every run (``proxsmc.simulate``, each row of a sweep, ``metrics.json``) reports "
        "these metrics, computed by one function for every path. Generated from "
        ":data:`proxsmc.metricinfo.METRIC_INFO`.\n",
        " ".join(notation.split()).replace("``", "``") + "\n",
        _table(["metric", "unit", "definition"], rows, "20 12 68")])


def exit_codes_page() -> str:
    from proxsmc.cli.exitcodes import EXIT_CODES

    rows = [[f"``{code}``", _cell(text), ", ".join(f"``{c}``" for c in cmds)]
            for code, (text, cmds) in EXIT_CODES.items()]
    return "\n".join([
        ".. This page is generated by docs/_ext/proxsmc_docs.py from the code.\n",
        _title("Exit codes"),
        "The statuses ``proxsmc`` exits with (:data:`proxsmc.cli.exitcodes.EXIT_CODES`). "
        "A user error never prints a traceback: one line on stderr names the input.\n",
        _table(["status", "meaning", "commands"], rows, "10 70 20")])


# -- API -----------------------------------------------------------------------------------
def _entry(modname: str, name: str, obj) -> str:
    target = f"{modname}.{name}"
    if inspect.isclass(obj):
        text = f".. autoclass:: {target}\n   :members:\n   :show-inheritance:\n"
        rows = param_rows(obj) if dataclasses.is_dataclass(obj) else []
        if rows:  # the declared parameters, as on the scenario-key page, instead of bare fields
            names = ", ".join(f.name for f in dataclasses.fields(obj))
            table = _table(PARAM_HEADER, rows, "14 7 10 12 14 43")
            text += (f"   :exclude-members: {names}\n\n   **Parameters** (keyword arguments; "
                     "the keys of its scenario table):\n\n"
                     + "\n".join(("   " + line) if line else "" for line in table.splitlines())
                     + "\n")
        return text
    if inspect.isfunction(obj) or inspect.isbuiltin(obj) or callable(obj) and \
            not isinstance(obj, dict | tuple | list):
        return f".. autofunction:: {target}\n"
    return f".. autodata:: {target}\n   :no-value:\n"


def api_names(modname: str) -> list[str]:
    mod = importlib.import_module(modname)
    return list(getattr(mod, "__all__", []))


def api_page(modname: str) -> str:
    """One module's page: its summary and an autodoc entry for every name of its __all__."""
    mod = importlib.import_module(modname)
    doc = inspect.getdoc(mod) or ""
    out = [".. This page is generated by docs/_ext/proxsmc_docs.py from the code.\n",
           _title(modname), f".. automodule:: {modname}\n" if doc else ""]
    for name in api_names(modname):
        out.append(_entry(modname, name, getattr(mod, name)))
    return "\n".join(out)


def top_level_page() -> str:
    """``proxsmc``'s own names: a table linking each to its entry (where it is defined)."""
    import proxsmc

    rows = []
    for name in proxsmc.__all__:
        obj = getattr(proxsmc, name)
        home = getattr(obj, "__module__", None) if (inspect.isclass(obj) or
                                                    inspect.isfunction(obj)) else None
        if home and home in API_MODULES and name in api_names(home):
            target = f"{home}.{name}"
        elif home and name in api_names(_public_home(name)):
            target = f"{_public_home(name)}.{name}"
        else:
            target = f"proxsmc.{name}"
        role = "class" if inspect.isclass(obj) else ("func" if callable(obj) else "data")
        first = (inspect.getdoc(obj) or "").split("\n\n")[0] if role != "data" else ""
        rows.append([f":py:{role}:`~{target}`", _cell(first) if first else f"``{target}``"])
    return rows


def _public_home(name: str) -> str:
    for modname in API_MODULES[1:]:
        if name in api_names(modname):
            return modname
    return "proxsmc"


def api_index_page() -> str:
    out = [".. This page is generated by docs/_ext/proxsmc_docs.py from the code.\n",
           _title("Python API"),
           "Generated from the ``__all__`` of each public module: every public name has an "
           "entry (``tests/test_docs.py`` fails otherwise). The names of ``proxsmc`` itself "
           "are re-exports, documented in the module that defines them:\n",
           _table(["name", "summary"], top_level_page(), "25 75"),
           ".. toctree::\n   :maxdepth: 1\n   :caption: Modules\n\n"
           + "\n".join(f"   api-{m}" for m in API_MODULES) + "\n"]
    return "\n".join(out)


def _top_data_page() -> str:
    """The top-level names not documented elsewhere (lists such as METRICS, SIGNALS)."""
    import proxsmc

    out = [".. This page is generated by docs/_ext/proxsmc_docs.py from the code.\n",
           _title("proxsmc"), ".. currentmodule:: proxsmc\n",
           _cell((inspect.getdoc(proxsmc) or "").split("\n\n")[0]) + "\n"]
    for name in proxsmc.__all__:
        obj = getattr(proxsmc, name)
        home = getattr(obj, "__module__", None) if (inspect.isclass(obj) or
                                                    inspect.isfunction(obj)) else None
        if home and name in api_names(_public_home(name)) and _public_home(name) != "proxsmc":
            continue
        out.append(_entry("proxsmc", name, obj))
    return "\n".join(out)


def pages() -> dict[str, str]:
    """File name -> text of every generated page."""
    out = {"scenario-keys.rst": scenario_page(), "cli.rst": cli_page(),
           "metrics.rst": metrics_page(), "exit-codes.rst": exit_codes_page(),
           "api.rst": api_index_page(), "api-proxsmc.rst": _top_data_page()}
    for modname in API_MODULES[1:]:
        out[f"api-{modname}.rst"] = api_page(modname)
    return out


def write_pages(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in pages().items():
        path = folder / name
        if not path.is_file() or path.read_text() != text:  # unchanged: Sphinx keeps it
            path.write_text(text)


def _on_builder_inited(app):
    write_pages(Path(app.srcdir) / "reference" / "generated")


_CONTAINERS = (dict, tuple, list, set, frozenset, str, int, float)


def _value_summary(obj) -> str:
    """One line describing a constant (a registry, a list of names): its type and items."""
    kind = type(obj).__name__
    if isinstance(obj, dict | tuple | list | set | frozenset):
        items = list(obj)
        shown = ", ".join(f"``{getattr(i, '__name__', i)}``" for i in items[:24])
        more = f", ... ({len(items)} in all)" if len(items) > 24 else ""
        return f"A ``{kind}`` of {len(items)}: {shown}{more}." if items else f"An empty {kind}."
    return f"``{obj!r}``"


def _field_meta(name: str) -> dict | None:
    """The :func:`proxsmc.params.param` metadata of ``module.Class.field``, if it is one."""
    modname, _, rest = name.rpartition(".")
    modname, _, clsname = modname.rpartition(".")
    try:
        cls = getattr(importlib.import_module(modname), clsname)
    except (ImportError, AttributeError, ValueError):
        return None
    if not (inspect.isclass(cls) and dataclasses.is_dataclass(cls)):
        return None
    for f in dataclasses.fields(cls):
        if f.name == rest and "unit" in f.metadata:
            return dict(f.metadata, required=f.default is dataclasses.MISSING
                        and f.default_factory is dataclasses.MISSING,
                        default=None if f.default is dataclasses.MISSING else f.default)
    return None


def _process_docstring(app, what, name, obj, options, lines):
    """A parameter field gets its declared description, unit and range; a constant (a dict,
    a tuple...) has no docstring of its own: autodoc would show its type's (``dict()`` ->
    new empty dictionary...); show what it holds instead."""
    if what == "attribute":
        meta = _field_meta(name)
        if meta is not None:
            rng = _range_text(meta).strip()
            lines[:] = [f"{meta['doc']} [``{meta['unit']}``]" + (f"; {rng}" if rng else "")
                        + ("; required" if meta["required"] else "") + "."]
            return
    if what in ("data", "attribute") and isinstance(obj, _CONTAINERS) \
            and lines and type(obj).__doc__ and \
            " ".join(lines).split() == " ".join(type(obj).__doc__.splitlines()).split():
        lines[:] = [_value_summary(obj)]


def _process_signature(app, what, name, obj, options, signature, return_annotation):
    """The parameter dataclasses are built through a metaclass (proxsmc.params.Checked) whose
    ``__call__(*args, **kwargs)`` autodoc would show: show the dataclass's own signature."""
    if what == "class" and dataclasses.is_dataclass(obj) and signature == "(*args, **kwargs)":
        sig = inspect.signature(obj.__init__)
        params = [p.replace(annotation=inspect.Parameter.empty)
                  for p in list(sig.parameters.values())[1:]]
        return str(sig.replace(parameters=params,
                               return_annotation=inspect.Signature.empty)), None
    return None


def setup(app):
    app.connect("builder-inited", _on_builder_inited, priority=100)
    app.connect("autodoc-process-docstring", _process_docstring)
    app.connect("autodoc-process-signature", _process_signature)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}

