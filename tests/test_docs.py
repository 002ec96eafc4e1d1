"""The documentation site's generated reference (docs/_ext/proxsmc_docs.py) and its sources.

Every public name has an API entry; the scenario-key page lists every key the loader
accepts, with its unit; the CLI page every command and flag of the parsers; the metric
table defines every metric, and the definitions recompute the metrics of a run; the exit
code table covers every status the commands return.  The site itself is built by
``.ci/run`` (``python -m sphinx -W``); when that build is present, its inventory is checked
too.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import math
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs" / "_ext"))

import proxsmc_docs as D  # noqa: E402

SUBPACKAGES = ("analysis", "batch", "codegen", "identification", "reproduce", "tuning")


# -- API -----------------------------------------------------------------------------------
def _documented(pages: dict[str, str]) -> set[str]:
    """Targets of the autodoc directives of the generated API pages."""
    out = set()
    for name, text in pages.items():
        if not name.startswith("api-"):
            continue
        for line in text.splitlines():
            for d in (".. autoclass:: ", ".. autofunction:: ", ".. autodata:: "):
                if line.startswith(d):
                    out.add(line[len(d):].strip())
    return out


def _has_entry(name: str, documented: set[str]) -> bool:
    return name in documented


def test_every_public_name_has_an_api_entry():
    pages = D.pages()
    documented = _documented(pages)
    import proxsmc

    missing = []
    for name in proxsmc.__all__:
        home = D._public_home(name)
        if f"{home}.{name}" not in documented:
            missing.append(f"proxsmc.{name}")
    for sub in SUBPACKAGES:
        mod = importlib.import_module(f"proxsmc.{sub}")
        assert f"proxsmc.{sub}" in D.API_MODULES, sub
        for name in mod.__all__:
            if f"proxsmc.{sub}.{name}" not in documented:
                missing.append(f"proxsmc.{sub}.{name}")
    for modname in D.API_MODULES[1:]:
        for name in importlib.import_module(modname).__all__:
            if f"{modname}.{name}" not in documented:
                missing.append(f"{modname}.{name}")
    assert not missing, f"no API entry: {missing}"


def test_every_subpackage_with_a_public_api_is_listed():
    """A new subpackage of proxsmc with an ``__all__`` must join the API reference."""
    import pkgutil

    import proxsmc

    private = {"engine", "cli"}  # the compiled engine; the CLI has its own generated page
    for info in pkgutil.iter_modules(proxsmc.__path__):
        if not info.ispkg or info.name in private:
            continue
        mod = importlib.import_module(f"proxsmc.{info.name}")
        if hasattr(mod, "__all__"):
            assert f"proxsmc.{info.name}" in D.API_MODULES, info.name


def test_the_api_check_fails_on_a_missing_entry():
    """The check above can fail: drop one entry and it is reported."""
    pages = D.pages()
    text = pages["api-proxsmc.batch.rst"]
    pages["api-proxsmc.batch.rst"] = "\n".join(
        line for line in text.splitlines() if not line.endswith("proxsmc.batch.sweep"))
    documented = _documented(pages)
    assert "proxsmc.batch.sweep" not in documented
    assert "proxsmc.batch.make_spec" in documented


# -- scenario keys ---------------------------------------------------------------------------
def test_scenario_page_lists_every_key_with_its_unit():
    from proxsmc import faults as F
    from proxsmc.controllers import CONTROLLERS
    from proxsmc.disturbances import DISTURBANCES
    from proxsmc.openloop import INPUT_KEYS
    from proxsmc.params import field_specs
    from proxsmc.plants import PLANTS
    from proxsmc.references import REFERENCES
    from proxsmc.scenario import SIMULATION_KEYS, TABLES
    from proxsmc.sensors import Sensor

    page = D.scenario_page()
    for table in TABLES:
        assert f"[{table}]" in page, table
    classes = [*PLANTS.values(), *CONTROLLERS.values(), *REFERENCES.values(),
               *DISTURBANCES.values(), Sensor, *F._KINDS.values()]
    for registry, table in ((PLANTS, "plant"), (CONTROLLERS, "controller"),
                            (REFERENCES, "reference"), (DISTURBANCES, "disturbance")):
        for type_name in registry:
            assert f'[{table}] type = "{type_name}"' in page
    for cls in classes:
        rows = {r[0]: r for r in D.param_rows(cls)}
        for name, meta in field_specs(cls).items():
            if meta.get("internal"):
                continue
            assert f"``{name}``" in rows, (cls.__name__, name)
            unit = meta.get("unit")
            assert rows[f"``{name}``"][2] == (f"``{' '.join(unit.split())}``" if unit
                                              else "not declared"), (cls.__name__, name)
    for key in (*SIMULATION_KEYS, *INPUT_KEYS):
        assert f"``{key}``" in page


def test_scenario_rows_carry_default_and_range():
    from proxsmc.controllers import EPSMC
    from proxsmc.plants import PMA

    rows = {r[0]: r for r in D.param_rows(EPSMC)}
    assert rows["``KP``"][3] == "**required**"
    assert rows["``KP``"][4] == ">= 0"
    assert rows["``T``"][4] == "> 0"
    assert rows["``m_p``"][3] == "``0.0``"
    rows = {r[0]: r for r in D.param_rows(PMA)}
    assert rows["``mass``"][1] == "float"
    assert "kg" in rows["``mass``"][2]


def test_scenario_keys_on_the_page_are_accepted_by_the_loader():
    """The page is what the loader accepts: a documented key with a value in its stated
    range loads; an undocumented one is refused."""
    from proxsmc import load_scenario
    from proxsmc.params import ScenarioError

    sc = load_scenario("pma-tracking")
    rows = {r[0].strip("`"): r for r in D.param_rows(type(sc.controller))}
    tables = {k: dict(v) for k, v in sc.tables.items()}
    tables["controller"]["m_p"] = 0.001
    assert "m_p" in rows
    type(sc)(tables)
    tables["controller"]["not_a_key"] = 1.0
    with pytest.raises(ScenarioError):
        type(sc)(tables)


# -- command line ------------------------------------------------------------------------------
def test_cli_page_lists_every_command_and_flag():
    from proxsmc.cli import build_parser

    page = D.cli_page()
    parser = build_parser()
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert subs and subs[0].choices
    for name, sub in subs[0].choices.items():
        assert f"proxsmc {name}\n" in page, name
        for action in sub._actions:
            for opt in action.option_strings:
                if opt in ("-h", "--help"):
                    continue
                assert f"``{opt}" in page, (name, opt)
            if not action.option_strings:
                assert f"``{action.metavar or action.dest}``" in page, (name, action.dest)


# -- metrics ------------------------------------------------------------------------------
def test_metric_table_names_every_metric():
    from proxsmc import METRICS
    from proxsmc.metricinfo import METRIC_INFO

    assert tuple(METRIC_INFO) == METRICS
    page = D.metrics_page()
    for name in METRICS:
        assert f"``{name}``" in page


def test_metric_definitions_recompute_the_metrics_of_a_run():
    """The definitions of proxsmc.metricinfo, applied to a recorded trajectory, give the
    metrics the loop computed (an independent recomputation in numpy)."""
    import proxsmc

    sc = proxsmc.load_scenario("pma-tracking").with_values({"simulation.duration": 1.0})
    r = proxsmc.simulate(sc)
    df = r.to_pandas()
    T = sc.controller.T
    N = len(df) - 1
    e = (df.qd - df.q).to_numpy()
    u = df.u.to_numpy()
    plant = sc.plant
    ours = {
        "rmse": math.sqrt(np.sum(e ** 2) / (N + 1)),
        "max_abs_error": np.max(np.abs(e)),
        "iae": np.sum(np.abs(e)) * T,
        "tv_u_per_s": np.sum(np.abs(np.diff(u))) / (N * T),
        "saturated_fraction": np.mean((u <= plant.u_min) | (u >= plant.u_max)),
        "peak_coupling": np.max(np.abs(df.coupling.to_numpy())),
        "max_abs_u": np.max(np.abs(u)),
    }
    for key, value in ours.items():
        assert r.metrics[key] == pytest.approx(value, rel=1e-9, abs=1e-15), key
    assert math.isnan(r.metrics["overshoot"])  # a sine, not a step


def test_step_metrics_follow_their_definitions():
    import proxsmc

    sc = proxsmc.load_scenario("pma-step")
    r = proxsmc.simulate(sc)
    df = r.to_pandas()
    q = df.q.to_numpy()
    target = float(df.qd.iloc[-1])
    s = target - q[0]
    over = max(0.0, np.max(np.sign(s) * (q - target))) / abs(s)
    assert r.metrics["overshoot"] == pytest.approx(over, rel=1e-9, abs=1e-15)
    band = sc.simulation.get("settle_band", 0.02) * abs(s)
    outside = np.nonzero(np.abs(q - target) > band)[0]
    T = sc.controller.T
    if len(outside) == 0:
        assert r.metrics["settling_time"] == 0.0
    elif outside[-1] == len(q) - 1:
        assert math.isnan(r.metrics["settling_time"])
    else:
        assert r.metrics["settling_time"] == pytest.approx((outside[-1] + 1) * T, rel=1e-12)


# -- exit codes ---------------------------------------------------------------------------
def _returned_statuses() -> dict[int, set[str]]:
    """Integer literals returned (``return N``, ``SystemExit(N)``) by each CLI module."""
    out: dict[int, set[str]] = {}
    for path in sorted((ROOT / "src" / "proxsmc" / "cli").glob("*.py")):
        tree = ast.parse(path.read_text())
        # names imported from other modules (``from ..rig.loop import EXIT_LOST``): their value
        named = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = "proxsmc.cli" if node.level == 1 else "proxsmc"
                mod = importlib.import_module(f"{base}.{node.module}" if node.module else base)
                for a in node.names:
                    value = getattr(mod, a.name, None)
                    if isinstance(value, int) and not isinstance(value, bool):
                        named[a.asname or a.name] = value
        for node in ast.walk(tree):
            exprs = []
            if isinstance(node, ast.Return) and node.value is not None:
                exprs = [node.value]
            elif isinstance(node, ast.Call) and getattr(node.func, "id", "") == "SystemExit" \
                    and node.args:
                exprs = [node.args[0]]
            while exprs:
                e = exprs.pop()
                if isinstance(e, ast.IfExp):  # return 0 if ok else 1
                    exprs += [e.body, e.orelse]
                elif isinstance(e, ast.Constant) and isinstance(e.value, int) \
                        and not isinstance(e.value, bool):
                    out.setdefault(e.value, set()).add(path.stem)
                elif isinstance(e, ast.Name) and e.id in named:
                    out.setdefault(named[e.id], set()).add(path.stem)
    return out


def test_exit_code_table_covers_every_status_the_commands_return():
    from proxsmc.cli.exitcodes import EXIT_CODES

    found = _returned_statuses()
    assert {0, 1, 2, 130} <= set(found)
    for status, modules in found.items():
        assert status in EXIT_CODES, (status, modules)
        cmds = EXIT_CODES[status][1]
        if "all" not in cmds:
            for m in modules:
                assert m.replace("_", "-") in cmds, (status, m)
    for status, (_, cmds) in EXIT_CODES.items():
        assert status in found, status
        for c in cmds:
            if c != "all":
                assert c.replace("-", "_") in found[status], (status, c)
    page = D.exit_codes_page()
    for status in EXIT_CODES:
        assert f"``{status}``" in page


# -- the built site (when .ci/run has built it) ----------------------------------------------
def _inventory_names(path: Path) -> set[str]:
    data = path.read_bytes()
    lines = data.split(b"\n", 4)
    body = zlib.decompress(lines[4]).decode()
    return {line.split(" ", 1)[0] for line in body.splitlines() if " py:" in line}


def test_built_site_has_an_entry_for_every_public_name():
    inv = ROOT / "docs" / "_build" / "html" / "objects.inv"
    if not inv.is_file():
        pytest.skip("the site is not built here (.ci/run builds it before the tests)")
    names = _inventory_names(inv)
    documented = _documented(D.pages())
    missing = sorted(n for n in documented if n not in names)
    assert not missing, f"in the generated pages but not in the built site: {missing[:10]}"
