"""Bad input is refused clearly; output files are written atomically.

- A table of bad scenarios (every kind the safety issue lists, in every table): the API
  raises a ``ScenarioError`` (a ``ValueError``) naming the table and the key, and
  ``proxsmc simulate`` exits with status 2 and that one message, no traceback, no files.
- Bad API arguments raise a ``ParameterError`` (a ``ValueError``) naming the argument.
- Fuzzing of the loader (random TOML documents, mutated shipped examples, random Python
  mappings): a scenario either loads or is refused with a ``ScenarioError``, nothing else;
  every refusal also exits 2 through the CLI.  Loaded ones are simulated when short.
- A crash or Ctrl-C while writing leaves neither a half-written file nor a temporary one.
"""

from __future__ import annotations

import contextlib
import copy
import datetime
import io
import json
import math
import os
import re
import tomllib
import traceback
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from reliability import FIGURES, examples, reliability_session  # noqa: F401

import proxsmc
from proxsmc import (
    EPSMC,
    PMA,
    PSMC,
    MagLev,
    ParameterError,
    Pendulum,
    ScenarioError,
    Sensor,
    Sine,
    load_scenario,
    simulate,
)
from proxsmc.cli import main
from proxsmc.controllers import CONTROLLERS, make_controller
from proxsmc.disturbances import DISTURBANCES
from proxsmc.faults import Faults
from proxsmc.params import field_specs
from proxsmc.plants import PLANTS, PMA_PRESETS, make_plant
from proxsmc.references import REFERENCES
from proxsmc.scenario import SIMULATION_KEYS, TABLES, example_names, example_path
from proxsmc.scenario import scenario_from_dict as from_dict

pytestmark = pytest.mark.filterwarnings("ignore::proxsmc.RangeWarning")

BASE = {
    "plant": {"type": "pma", "preset": "reynolds2003", "mass": 10.0},
    "model": {"mass": 8.0},
    "controller": {"type": "epsmc", "T": 0.001, "KP": 40000.0, "KD": 400.0, "H": 5.0,
                   "Gamma": 20.0},
    "reference": {"type": "sine", "amplitude": 0.003, "frequency": 0.5, "offset": 0.034},
    "simulation": {"duration": 0.05, "q0": 0.034},
}
PSMC_T = {"type": "psmc", "T": 0.001, "KP": 4e4, "KI": 2e5, "KD": 400.0, "H": 0.05, "F": 20.0}
MAX_SAMPLES_TRIED = 10**7  # see _too_big


# -- writing TOML (here, independent of the package's writer) ----------------------------
def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, datetime.date | datetime.time):
        return v.isoformat()
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k, ensure_ascii=False)


def toml_text(doc: dict) -> str:
    lines = []
    for table, values in doc.items():
        if not isinstance(values, dict):
            lines.insert(0, f"{toml_key(table)} = {toml_value(values)}")
            continue
        lines.append(f"[{toml_key(table)}]")
        lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in values.items()]
        lines.append("")
    return "\n".join(lines) + "\n"


# -- the CLI ----------------------------------------------------------------------------
def cli(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse errors
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


def assert_cli_refuses(path: Path, message: str, outdir: Path) -> None:
    """``proxsmc simulate PATH --out DIR``: status 2, the API's message on one line, no
    traceback, nothing written."""
    rc, out, err = cli("simulate", path, "--out", outdir)
    assert rc == 2, (rc, err)
    assert err == f"proxsmc simulate: error: {message}\n", err
    assert "Traceback" not in err and out == ""
    assert not outdir.exists() or not any(outdir.iterdir())


def variant(changes=None, drop=(), base=BASE) -> dict:
    """``base`` with dotted keys set (``"faults.dropout"``: a value) and removed."""
    doc = copy.deepcopy(base)
    for dotted, value in (changes or {}).items():
        if not isinstance(dotted, str):  # no TOML file has such a table name
            doc[dotted] = value
            continue
        table, _, key = dotted.partition(".")
        if not key:
            doc[table] = value
        else:
            doc.setdefault(table, {})[key] = value
    for dotted in drop:
        table, _, key = dotted.partition(".")
        if key:
            del doc[table][key]
        else:
            del doc[table]
    return doc


# -- the table of bad scenarios -----------------------------------------------------------
# id: (changes, dropped, table named, key named, words the message must also contain)
BAD = {
    # unknown keys, with a suggestion
    "unknown-plant-key": ({"plant.mas": 10.0}, (), "plant", "mas", "did you mean 'mass'"),
    "unknown-controller-key": ({"controller.Gama": 1.0}, (), "controller", "Gama",
                               "did you mean 'Gamma'"),
    "unknown-model-key": ({"model.mass_": 1.0}, (), "model", "mass_", "did you mean 'mass'"),
    "unknown-reference-key": ({"reference.amplitud": 1.0}, (), "reference", "amplitud",
                              "did you mean 'amplitude'"),
    "unknown-simulation-key": ({"simulation.duraton": 1.0}, (), "simulation", "duraton",
                               "did you mean 'duration'"),
    "unknown-sensor-key": ({"sensor.noise_qq": 1e-5}, (), "sensor", "noise_qq",
                           "did you mean 'noise_q'"),
    "unknown-disturbance-key": ({"disturbance": {"type": "constant", "valeu": 1.0}}, (),
                                "disturbance", "valeu", "did you mean 'value'"),
    "unknown-fault": ({"faults": {"dropuot": {"start": 0.0}}}, (), "faults", "dropuot",
                      "did you mean 'dropout'"),
    "unknown-fault-key": ({"faults": {"stuck": {"strat": 0.0}}}, (), "faults.stuck", "strat",
                          "did you mean 'start'"),
    "unknown-load-key": ({"faults": {"load_change": {"start": 0.0, "mas": 1.0}}}, (),
                         "faults.load_change", "mas", ""),
    "unknown-table": ({"refrence": {"type": "sine"}}, (), "refrence", None,
                      "did you mean 'reference'"),
    "unknown-plant-type": ({"plant.type": "pmaa"}, (), "plant", "type", "did you mean 'pma'"),
    "unknown-controller-type": ({"controller.type": "epsm"}, (), "controller", "type",
                                "did you mean 'epsmc'"),
    "unknown-reference-type": ({"reference.type": "sinus"}, (), "reference", "type",
                               "did you mean 'sine'"),
    "unknown-preset": ({"plant.preset": "reynolds2030"}, (), "plant", "preset",
                       "did you mean 'reynolds2003'"),
    # wrong types
    "string-gain": ({"controller.KP": "big"}, (), "controller", "KP", "number"),
    "string-duration": ({"simulation.duration": "10"}, (), "simulation", "duration", ""),
    "bool-period": ({"controller.T": True}, (), "controller", "T", ""),
    "int-policy": ({"controller.on_invalid": 3}, (), "controller", "on_invalid", ""),
    "bad-policy": ({"controller.on_invalid": "hld"}, (), "controller", "on_invalid",
                   "did you mean 'hold'"),
    "int-velocity": ({"sensor.velocity": 1}, (), "sensor", "velocity", ""),
    "list-mass": ({"plant.mass": [10.0]}, (), "plant", "mass", ""),
    "table-frequency": ({"reference.frequency": {"a": 1}}, (), "reference", "frequency", ""),
    "date-q0": ({"simulation.q0": datetime.date(2020, 1, 1)}, (), "simulation", "q0", ""),
    "string-probability": ({"faults": {"dropout": {"start": 0.0, "probability": "high"}}},
                           (), "faults.dropout", "probability", ""),
    "float-substeps": ({"simulation.substeps": 2.5}, (), "simulation", "substeps", ""),
    "float-delay": ({"faults": {"delay": {"start": 0.0, "samples": 2.5}}}, (), "faults.delay",
                    "samples", "integer"),
    "negative-seed": ({"faults": {"seed": -1}}, (), "faults", "seed", ""),
    "fault-not-table": ({"faults": {"stuck": 3}}, (), "faults", "stuck", "table"),
    "table-not-table": ({"plant": 3}, (), "plant", None, "table"),
    "type-not-string": ({"controller.type": 1}, (), "controller", "type", ""),
    # NaN and inf
    "nan-gain": ({"controller.KP": math.nan}, (), "controller", "KP", "finite"),
    "inf-mass": ({"plant.mass": math.inf}, (), "plant", "mass", "finite"),
    "nan-duration": ({"simulation.duration": math.nan}, (), "simulation", "duration", ""),
    "neg-inf-amplitude": ({"reference.amplitude": -math.inf}, (), "reference", "amplitude",
                          "finite"),
    "nan-fault-start": ({"faults": {"dropout": {"start": math.nan}}}, (), "faults.dropout",
                        "start", "finite"),
    "inf-q0": ({"simulation.q0": math.inf}, (), "simulation", "q0", ""),
    "nan-model-mass": ({"model.mass": math.nan}, (), "model", "mass", "finite"),
    "inf-noise": ({"sensor.noise_q": math.inf}, (), "sensor", "noise_q", "finite"),
    "nan-u-safe": ({"controller.u_safe": math.nan}, (), "controller", "u_safe", "finite"),
    # non-positive T and duration
    "zero-T": ({"controller.T": 0.0}, (), "controller", "T", "> 0"),
    "negative-T": ({"controller.T": -0.001}, (), "controller", "T", "> 0"),
    "zero-duration": ({"simulation.duration": 0.0}, (), "simulation", "duration", "> 0"),
    "negative-duration": ({"simulation.duration": -1.0}, (), "simulation", "duration", "> 0"),
    # negative gains
    "negative-KP": ({"controller.KP": -1.0}, (), "controller", "KP", ">= 0"),
    "negative-KD": ({"controller.KD": -1.0}, (), "controller", "KD", ">= 0"),
    "negative-Gamma": ({"controller.Gamma": -20.0}, (), "controller", "Gamma", ">= 0"),
    "negative-H": ({"controller.H": -5.0}, (), "controller", "H", "> 0"),
    "zero-H": ({"controller.H": 0.0}, (), "controller", "H", "> 0"),
    "negative-m_p": ({"controller.m_p": -0.1}, (), "controller", "m_p", ">= 0"),
    "negative-F": ({"controller": dict(PSMC_T, F=-1.0)}, (), "controller", "F", ">= 0"),
    "negative-KI": ({"controller": dict(PSMC_T, KI=-1.0)}, (), "controller", "KI", ">= 0"),
    "zero-phi": ({"controller": {"type": "smc-bl", "T": 0.001, "H": 5.0, "Gamma": 1.0,
                                 "phi": 0.0}}, (), "controller", "phi", "> 0"),
    "negative-pid-KP": ({"controller": {"type": "pid", "T": 0.001, "KP": -1.0}}, (),
                        "controller", "KP", ">= 0"),
    "zero-gains": ({"controller.KP": 0.0, "controller.KD": 0.0}, (), "controller", "KP", ""),
    "negative-noise": ({"sensor.noise_q": -1e-5}, (), "sensor", "noise_q", ">= 0"),
    "negative-rate": ({"faults": {"rate_limit": {"start": 0.0, "rate": -1.0}}}, (),
                      "faults.rate_limit", "rate", "> 0"),
    # input limits
    "u-limits-crossed": ({"plant.u_min": 700.0}, (), "plant", "u_min", "u_max"),
    "u-limits-equal": ({"plant.u_min": 621.0}, (), "plant", "u_min", "u_max"),
    "model-u-limits-crossed": ({"model.u_max": 100.0}, (), "model", "u_min", "u_max"),
    # T must divide the duration
    "T-not-dividing": ({"simulation.duration": 0.0105}, (), "simulation", "duration",
                       "sample period"),
    "T-longer-than-run": ({"controller.T": 0.1}, (), "simulation", "duration", ""),
    # missing required keys and tables
    "missing-Gamma": ({}, ("controller.Gamma",), "controller", "Gamma", "missing"),
    "missing-plant-type": ({}, ("plant.type",), "plant", "type", "missing"),
    "missing-mass": ({}, ("plant.mass",), "plant", "mass", "missing"),
    "missing-amplitude": ({}, ("reference.amplitude",), "reference", "amplitude", "missing"),
    "missing-duration": ({}, ("simulation.duration",), "simulation", "duration", "missing"),
    "missing-simulation": ({}, ("simulation",), "simulation", None, "missing"),
    "missing-controller": ({}, ("controller",), "controller", None, "missing"),
    "missing-fault-start": ({"faults": {"stuck": {"duration": 1.0}}}, (), "faults.stuck",
                            "start", "missing"),
    "missing-spike-rate": ({"faults": {"spikes": {"start": 0.0, "magnitude": 1e-3}}}, (),
                           "faults.spikes", "rate", "missing"),
    # impossible values
    "probability-above-1": ({"faults": {"dropout": {"start": 0.0, "probability": 1.5}}}, (),
                            "faults.dropout", "probability", "<= 1"),
    "zero-delay": ({"faults": {"delay": {"start": 0.0, "samples": 0}}}, (), "faults.delay",
                   "samples", ">= 1"),
    "empty-load-change": ({"faults": {"load_change": {"start": 0.0}}}, (),
                          "faults.load_change", None, "plant parameter"),
    "bad-load-mass": ({"faults": {"load_change": {"start": 0.0, "mass": -1.0}}}, (),
                      "faults.load_change", "mass", "> 0"),
    "negative-settle": ({"simulation.settle_band": -0.1}, (), "simulation", "settle_band", ""),
    "zero-substeps": ({"simulation.substeps": 0}, (), "simulation", "substeps", ""),
}
# bugs found by these tests and since fixed (regression cases)
BAD.update({
    "huge-int-gain": ({"controller.KP": 10**400}, (), "controller", "KP", "finite"),
    "huge-int-duration": ({"simulation.duration": 10**400}, (), "simulation", "duration", ""),
    "list-preset": ({"plant.preset": ["reynolds2003"]}, (), "plant", "preset", ""),
    "u-safe-outside-limits": ({"controller.u_safe": 1000.0}, (), "controller", "u_safe", ""),
    "duration-overflows-N": ({"simulation.duration": 1e308}, (), "simulation", "duration",
                             ""),
    "astronomic-N": ({"controller.T": 1e-300, "simulation.duration": 1.0}, (), "simulation",
                     "duration", ""),
    "newline-in-key": ({"plant.ma\nss": 1.0}, (), "plant", None, "unknown key"),
    "non-string-table": ({3: {}}, (), "3", None, "unknown table"),
})
@contextlib.contextmanager
def _counting_escapes(figure: str, allowed: type = ParameterError):
    """Count an exception other than ``allowed`` escaping the block (then re-raise)."""
    try:
        yield
    except allowed:
        raise
    except Exception:
        FIGURES.add(figure, escaped_exceptions=1)
        raise


def _check_refused(tmp_path, doc, table, key, words, figure="bad_scenarios"):
    """API and CLI refuse ``doc`` with the same one-line message naming table and key."""
    FIGURES.add(figure, cases=1)
    with _counting_escapes(figure, ScenarioError), pytest.raises(ScenarioError) as info:
        from_dict(doc)
    FIGURES.add(figure, refused_api=1)
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    assert f"[{table}]" in msg, msg
    if key is not None:
        assert re.search(rf"(?<![A-Za-z0-9_]){re.escape(key)}(?![A-Za-z0-9_])", msg), msg
    assert words in msg, msg
    assert "\n" not in msg
    if not all(isinstance(k, str) for k in doc):  # API only
        return
    path = tmp_path / "bad.toml"
    path.write_text(toml_text(doc), encoding="utf-8")
    with pytest.raises(ScenarioError) as info2:
        load_scenario(path)
    assert str(info2.value) == msg
    FIGURES.add(figure, refused_file=1)
    assert_cli_refuses(path, msg, tmp_path / "out")
    FIGURES.add(figure, cli_exit_2=1)


@pytest.mark.parametrize("case", list(BAD))
def test_bad_scenario_is_refused_naming_table_and_key(tmp_path, case):
    changes, drop, table, key, words = BAD[case]
    _check_refused(tmp_path, variant(changes, drop), table, key, words)


def test_good_base_loads_and_runs(tmp_path):
    """The base of the table is valid: each bad case differs from a good scenario only in
    its change."""
    path = tmp_path / "ok.toml"
    path.write_text(toml_text(BASE), encoding="utf-8")
    assert len(simulate(load_scenario(path))["t"]) == 51
    rc, out, err = cli("simulate", path, "--out", tmp_path / "o")
    assert rc == 0 and err == "", err
    assert (tmp_path / "o" / "trajectory.csv").is_file()


# -- files that are not scenarios ---------------------------------------------------------
LATIN1 = toml_text(BASE).replace("[plant]", "# caf\xe9\n[plant]").encode("latin-1")
BAD_FILES = {
    "not-toml": (b"[plant\ntype = 'pma'\n", "not valid TOML"),
    "double-equals": (b"[plant]\nmass = = 10\n", "not valid TOML"),
    "duplicate-key": (b"[plant]\nmass = 1.0\nmass = 2.0\n", "not valid TOML"),
    "duplicate-table": (toml_text(BASE).encode() + b"[plant]\nmass = 3.0\n", "not valid TOML"),
    "bare-string": (b"[plant]\ntype = pma\n", "not valid TOML"),
    "not-utf8-latin1": (LATIN1, "UTF-8"),
    "not-utf8-utf16": (toml_text(BASE).encode("utf-16"), "UTF-8"),
    "binary": (bytes(range(256)) * 4, "UTF-8"),
    "nul-bytes": (b"[plant]\x00\x00\n", "TOML"),
    "empty": (b"", "empty"),
    "blank": (b" \n\t\n\r\n", "empty"),
    "json": (json.dumps(BASE).encode(), "not valid TOML"),
    "toml-no-tables": (b"a = 1\n", "unknown table [a]"),
    "array-of-tables": (toml_text(BASE).replace("[plant]", "[[plant]]").encode(),
                        "[plant] must be a table"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_file_is_refused(tmp_path, case):
    content, words = BAD_FILES[case]
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    FIGURES.add("bad_files", cases=1)
    with _counting_escapes("bad_files", ScenarioError), pytest.raises(ScenarioError) as info:
        load_scenario(path)
    FIGURES.add("bad_files", refused_api=1)
    msg = str(info.value)
    assert words in msg and "\n" not in msg, msg
    assert_cli_refuses(path, msg, tmp_path / "out")
    FIGURES.add("bad_files", cli_exit_2=1)


@pytest.mark.parametrize("where", ["absent.toml", "folder", "no-such-example"])
def test_missing_file_is_refused(tmp_path, where):
    path = tmp_path / where
    if where == "folder":
        path.mkdir()
    target = where if where == "no-such-example" else path
    FIGURES.add("bad_files", cases=1)
    with _counting_escapes("bad_files", ScenarioError), pytest.raises(ScenarioError) as info:
        load_scenario(target)
    FIGURES.add("bad_files", refused_api=1)
    assert_cli_refuses(target, str(info.value), tmp_path / "out")
    FIGURES.add("bad_files", cli_exit_2=1)


# -- API arguments ------------------------------------------------------------------------
def _pma():
    return PMA.from_preset("reynolds2003", mass=10.0)


def _epsmc(**kw):
    return EPSMC(**{"T": 1e-3, "KP": 4e4, "KD": 400.0, "H": 5.0, "Gamma": 20.0, **kw})


def _sim(**kw):
    opts = {"duration": 0.05, "q0": 0.034, **kw}
    return simulate(_pma(), _epsmc(), Sine(amplitude=0.003, frequency=0.5, offset=0.034),
                    **opts)


# id: (call, words the message must contain)
BAD_API = {
    "duration-zero": (lambda: _sim(duration=0.0), "simulation.duration"),
    "duration-negative": (lambda: _sim(duration=-1.0), "simulation.duration"),
    "duration-nan": (lambda: _sim(duration=math.nan), "simulation.duration"),
    "duration-string": (lambda: _sim(duration="1"), "simulation.duration"),
    "duration-not-multiple": (lambda: _sim(duration=0.0105), "sample period"),
    "q0-nan": (lambda: _sim(q0=math.nan), "simulation.q0"),
    "q0-string": (lambda: _sim(q0="0.03"), "simulation.q0"),
    "qdot0-inf": (lambda: _sim(qdot0=math.inf), "simulation.qdot0"),
    "substeps-zero": (lambda: _sim(substeps=0), "simulation.substeps"),
    "substeps-float": (lambda: _sim(substeps=1.5), "simulation.substeps"),
    "settle-band": (lambda: _sim(settle_band=1.5), "simulation.settle_band"),
    "faults-not-faults": (lambda: _sim(faults={"dropout": {}}), "faults"),
    "plant-not-plant": (lambda: simulate(_pma(), "epsmc", Sine(amplitude=0.0, frequency=0.0),
                                         duration=0.05), "controller"),
    "T-zero": (lambda: _epsmc(T=0.0), "T"),
    "T-nan": (lambda: _epsmc(T=math.nan), "T"),
    "KP-negative": (lambda: _epsmc(KP=-1.0), "KP"),
    "KD-inf": (lambda: _epsmc(KD=math.inf), "KD"),
    "Gamma-string": (lambda: _epsmc(Gamma="20"), "Gamma"),
    "KP-KD-zero": (lambda: _epsmc(KP=0.0, KD=0.0), "KP"),
    "policy": (lambda: _epsmc(on_invalid="hld"), "did you mean 'hold'"),
    "u-safe-outside": (lambda: _epsmc(model=_pma(), u_safe=1000.0), "u_safe"),
    "b-min-zero": (lambda: _epsmc(b_min=0.0), "b_min"),
    "psmc-output": (lambda: PSMC(T=1e-3, KP=1.0, KD=1.0, H=1.0, F=1.0, output="forse"),
                    "did you mean 'force'"),
    "mass-negative": (lambda: PMA.from_preset("reynolds2003", mass=-1.0), "mass"),
    "u-limits-crossed": (lambda: PMA.from_preset("reynolds2003", mass=10.0, u_min=700.0),
                         "u_min"),
    "pendulum-length": (lambda: Pendulum(l=0.0), "l"),
    "maglev-current": (lambda: MagLev(u_min=-1.0), "u_min"),
    "sine-frequency": (lambda: Sine(amplitude=1.0, frequency=-1.0), "frequency"),
    "sensor-seed": (lambda: Sensor(seed=-1), "seed"),
    "sensor-velocity": (lambda: Sensor(velocity="measured"), "velocity"),
    "faults-window": (lambda: Faults.from_table({"dropout": {"start": -1.0}}, _pma()),
                      "[faults.dropout] start"),
    "make-plant": (lambda: make_plant("pmaa"), "did you mean 'pma'"),
    "make-controller": (lambda: make_controller("epsm"), "did you mean 'epsmc'"),
    "preset": (lambda: PMA.from_preset("reynolds"), "did you mean 'reynolds2003'"),
    "with-values-key": (lambda: load_scenario("pma-tracking").with_values(
        {"controller.Gama": 1.0}), "did you mean 'Gamma'"),
    "with-values-table": (lambda: load_scenario("pma-tracking").with_values(
        {"controler.KP": 1.0}), "did you mean 'controller'"),
    "with-values-value": (lambda: load_scenario("pma-tracking").with_values(
        {"controller.KP": -1.0}), "KP"),
    "with-controller": (lambda: load_scenario("pma-tracking").with_controller(
        "psmc", KP=1.0), "missing required key"),
    "simulate-extra": (lambda: simulate("pma-tracking", duration=1.0), "no other arguments"),
}
# bugs found by these tests and since fixed (regression cases)
BAD_API.update({
    "unknown-gain-keyword": (lambda: _epsmc(Kp=1.0), "did you mean 'KP'"),
    "missing-gain-keyword": (lambda: EPSMC(T=1e-3, KP=1.0, KD=1.0, H=1.0), "Gamma"),
    "unknown-plant-keyword": (lambda: PMA.from_preset("reynolds2003", mas=10.0),
                              "did you mean 'mass'"),
    "sensor-not-sensor": (lambda: _sim(sensor="noisy"), "sensor"),
    "disturbance-not-disturbance": (lambda: _sim(disturbance=1.0), "disturbance"),
    "step-with-none": (lambda: _ready().step(0.0, None, 0.0, 0.03), "q"),
    "step-with-string": (lambda: _ready().step(0.0, "0.03", 0.0, 0.03), "q"),
})
def _ready():
    c = _epsmc(model=_pma())
    c.reset(0.03, 0.0)
    return c


@pytest.mark.parametrize("case", list(BAD_API))
def test_bad_api_argument_is_refused(case):
    call, words = BAD_API[case]
    FIGURES.add("bad_api", cases=1)
    with _counting_escapes("bad_api"), pytest.raises(ParameterError) as info:
        call()
    FIGURES.add("bad_api", refused=1)
    assert isinstance(info.value, ValueError)
    assert words in str(info.value), str(info.value)


# found by the thorough profile (issue 10): an infinite spectral radius (a plant mass of
# 1e-300) reached int() in Plant.suggest_substeps: OverflowError traceback, exit status 1
TINY_MASS = {"msd-tracking": ("plant", "m"), "pma-tracking": ("plant", "mass")}


@pytest.mark.parametrize("example", list(TINY_MASS))
def test_tiny_plant_mass_is_refused_with_exit_2(tmp_path, example):
    """A plant mass of 1e-300 (kg): ``proxsmc simulate`` exits 2 with one line naming the
    key, no traceback, no files (not an OverflowError from the substep choice)."""
    table, key = TINY_MASS[example]
    doc = tomllib.loads(example_path(example).read_text())
    doc[table][key] = 1e-300
    path = tmp_path / "tiny.toml"
    path.write_text(toml_text(doc))
    FIGURES.add("bad_scenarios", cases=1)
    with _counting_escapes("bad_scenarios"):
        rc, out, err = cli("simulate", path, "--out", tmp_path / "out")
    assert "Traceback" not in err, err
    assert rc == 2, (rc, err)
    assert len(err.strip().splitlines()) == 1 and key in err, err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    FIGURES.add("bad_scenarios", refused_api=1, cli_exit_2=1)


def test_reference_outside_operating_range_warns_naming_it():
    """A reference that leaves the plant's operating range gets a RangeWarning naming the
    range (the PMA: its reachable band of static contractions); one inside does not."""
    plant = _pma()
    lo, hi = plant.reachable_band()
    ctrl = _epsmc()
    with pytest.warns(proxsmc.RangeWarning) as rec:
        simulate(plant, ctrl, Sine(amplitude=0.01, frequency=1.0, offset=hi), duration=0.5)
    msg = str(rec[0].message)
    assert f"{lo:.6g}" in msg and f"{hi:.6g}" in msg, msg
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", proxsmc.RangeWarning)
        simulate(plant, ctrl, Sine(amplitude=0.4 * (hi - lo), frequency=1.0,
                                   offset=0.5 * (lo + hi)), duration=0.5)
    FIGURES.add("bad_api", range_warnings=1)


# -- fuzzing the loader -------------------------------------------------------------------
def _too_big(doc) -> bool:
    """Scenarios whose sample count (duration / T) is too large to even try on a test
    machine: loading one allocates arrays of that size (see the report: no cap on N)."""
    try:
        T = doc["controller"]["T"]
        d = doc["simulation"]["duration"]
        ok = all(isinstance(x, int | float) and not isinstance(x, bool) for x in (T, d))
        return ok and T > 0 and d > 0 and math.isfinite(d / T) and d / T > MAX_SAMPLES_TRIED
    except (KeyError, TypeError, OverflowError, ZeroDivisionError):
        return False


# (file, function, exception) of a known, unfixed escape -> its description
KNOWN_ESCAPES: dict = {}  # all fixed; any escape now fails the fuzz tests


def _known_bug(exc: BaseException) -> str | None:
    """The known bug an escaped exception is, from the proxsmc frame that raised it."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if "/proxsmc/" in f.filename]
    if not frames:
        return None
    where = (Path(frames[-1].filename).name, frames[-1].name)
    for (file, func, kind), why in KNOWN_ESCAPES.items():
        if where == (file, func) and isinstance(exc, kind):
            return why
    return None


def try_load(figure: str, load, tmp_path: Path | None = None, path: Path | None = None):
    """Load; a refusal is checked through the CLI too; returns the scenario or None."""
    try:
        sc = load()
    except ScenarioError as exc:
        FIGURES.add(figure, inputs=1, refused=1)
        if path is not None:
            assert_cli_refuses(path, str(exc), tmp_path / "never")
            FIGURES.add(figure, cli_exit_2=1)
        return None
    except Exception as exc:
        why = _known_bug(exc)
        FIGURES.add(figure, inputs=1, **{"known_bug" if why else "escaped_exceptions": 1})
        if why:
            FIGURES.add(figure + "_known_bugs", **{why: 1})
            return None
        raise
    FIGURES.add(figure, inputs=1, loaded=1)
    run = sc.run()
    if run.N * run.substeps <= 50_000:
        res = simulate(sc)
        ok = np.isfinite(res["t"])
        u = res["u"][ok]
        assert np.all(np.isfinite(u)) and np.all((u >= sc.plant.u_min) & (u <= sc.plant.u_max))
        FIGURES.add(figure, simulated=1, samples=int(ok.sum()))
    return sc


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


def _fresh(fuzz_dir: Path) -> Path:
    d = fuzz_dir / f"case{next(_COUNTER)}"
    d.mkdir()
    return d


_COUNTER = iter(range(10**9))

# scalar values of every TOML type, with the awkward ones well represented
# (text without control characters: test_known_bad_scenario_bugs[newline-in-key])
TEXT = st.text(st.characters(exclude_categories=("Cc", "Cs")), max_size=8)
SCALARS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e3, 1e3),
    st.integers(-(2**63), 2**63 - 1),
    st.integers(-5, 10),
    st.booleans(),
    TEXT,
    st.sampled_from(list(PLANTS) + list(CONTROLLERS) + list(REFERENCES) + list(DISTURBANCES)
                    + list(PMA_PRESETS) + ["hold", "safe", "true", "difference", "force"]),
    st.dates(), st.times(), st.datetimes(),
)
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(TEXT, inner, max_size=3)), max_leaves=4)


@cache
def _known_keys(table: str) -> list[str]:
    if table == "simulation":
        return list(SIMULATION_KEYS)
    if table == "faults":
        return ["seed", "noise_burst", "spikes", "dropout", "stuck", "delay", "quantization",
                "rate_limit", "valve", "load_change", "start", "duration"]
    registry = {"plant": PLANTS, "model": PLANTS, "controller": CONTROLLERS,
                "reference": REFERENCES, "disturbance": DISTURBANCES}.get(table)
    if registry is None:
        return list(field_specs(Sensor))
    return ["type", "preset"] + sorted({k for cls in registry.values() for k in field_specs(cls)})


@st.composite
def documents(draw):
    """A random scenario-like mapping: known and unknown tables, keys and values."""
    names = draw(st.lists(st.one_of(st.sampled_from(TABLES), TEXT), max_size=9, unique=True))
    doc = {}
    for name in names:
        if draw(st.integers(0, 9)) == 0:
            doc[name] = draw(SCALARS)
            continue
        keys = st.one_of(st.sampled_from(_known_keys(name)), TEXT)
        doc[name] = draw(st.dictionaries(keys, VALUES, max_size=6))
    return doc


@st.composite
def near_valid_documents(draw):
    """A valid scenario with a few values replaced, keys dropped or added."""
    doc = copy.deepcopy(BASE)
    if draw(st.booleans()):
        doc["faults"] = {"dropout": {"start": 0.01, "duration": 0.01}}
    for _ in range(draw(st.integers(1, 4))):
        table = draw(st.sampled_from(sorted(doc)))
        op = draw(st.sampled_from(("set", "drop", "add")))
        keys = sorted(doc[table])
        if op == "set" and keys:
            doc[table][draw(st.sampled_from(keys))] = draw(VALUES)
        elif op == "drop" and keys:
            del doc[table][draw(st.sampled_from(keys))]
        else:
            doc[table][draw(st.sampled_from(_known_keys(table)))] = draw(VALUES)
    return doc


@examples(4.0)
@given(doc=st.one_of(documents(), near_valid_documents()))
def test_fuzz_random_toml_documents(fuzz_dir, doc):
    """Random TOML files (known and unknown tables and keys, values of every TOML type):
    each loads or is refused with a ScenarioError (and exit status 2), nothing else."""
    if _too_big(doc):
        FIGURES.add("fuzz_documents", skipped_too_big=1)
        return
    d = _fresh(fuzz_dir)
    path = d / "doc.toml"
    path.write_text(toml_text(doc), encoding="utf-8")
    try_load("fuzz_documents", lambda: load_scenario(path), d, path)


@examples(4.0)
@given(doc=st.one_of(documents(), near_valid_documents(),
                     st.dictionaries(st.one_of(TEXT, st.integers()),
                                     st.one_of(st.none(), VALUES), max_size=4)),
       extra=st.sampled_from([None, (), np.float64(1.0), np.int32(3), 1 + 2j, object(),
                              np.nan, [np.inf], {"type": None}]))
def test_fuzz_api_mappings(doc, extra):
    """``scenario_from_dict`` with Python values no TOML file can hold (None, complex,
    numpy scalars, objects, non-string keys): a Scenario or a ScenarioError."""
    doc = copy.deepcopy(doc)
    if isinstance(doc.get("controller"), dict):
        doc["controller"]["KD"] = extra
    if _too_big(doc):
        FIGURES.add("fuzz_api", skipped_too_big=1)
        return
    try_load("fuzz_api", lambda: from_dict(doc))


EXAMPLES = {name: example_path(name).read_bytes() for name in example_names()}
TOKENS = [b"=", b"[", b"]", b"[[", b"]]", b"{", b"}", b",", b'"', b"'", b"\n", b" ", b"#",
          b"nan", b"inf", b"-inf", b"true", b"1e400", b"-1", b"0", b"0.5", b"1e-300",
          b"1979-05-27", b"\xff", b"\xc3\x28", b"\x00", "\u00e9".encode(), b"type", b"mass",
          b"T", b"[faults]\nstuck = { start = 0.0 }\n", b"[sensor]\nnoise_q = 1e-5\n",
          b"duration", b"KP", b"preset"]
NUMBERS = [b"0", b"-0.0", b"-1", b"2", b"0.5", b"1e-3", b"1e-4", b"100", b"1e300", b"-1e300",
           b"1e-300", b"nan", b"+inf", b"-inf", b"1e400", b"9223372036854775807",
           b"0x10", b"1_000", b"true", b'"7"', b"[]", b"{}", b"1979-05-27"]


@st.composite
def mutated_examples(draw):
    """A shipped example with 1-4 random edits (delete, insert, replace a number, swap or
    duplicate lines, flip a key's letter)."""
    name = draw(st.sampled_from(sorted(EXAMPLES)))
    text = bytearray(EXAMPLES[name])
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(("delete", "insert", "number", "swap", "dup", "key")))
        n = len(text)
        if op == "delete" and n:
            i = draw(st.integers(0, n - 1))
            del text[i:i + draw(st.integers(1, 12))]
        elif op == "insert":
            i = draw(st.integers(0, n))
            text[i:i] = draw(st.one_of(st.sampled_from(TOKENS), st.binary(max_size=4)))
        elif op == "number":
            nums = [m.span() for m in re.finditer(rb"(?<![\w.])-?\d[\d.e+-]*", bytes(text))]
            if nums:
                a, b = draw(st.sampled_from(nums))
                text[a:b] = draw(st.sampled_from(NUMBERS))
        elif op in ("swap", "dup"):
            lines = bytes(text).split(b"\n")
            i, j = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
            if op == "swap":
                lines[i], lines[j] = lines[j], lines[i]
            else:
                lines.insert(j, lines[i])
            text = bytearray(b"\n".join(lines))
        else:
            keys = [m.span(1) for m in re.finditer(rb"(?m)^(\w+) =", bytes(text))]
            if keys:
                a, b = draw(st.sampled_from(keys))
                i = draw(st.integers(a, b - 1))
                text[i:i + 1] = draw(st.sampled_from([b"x", b"", b"_", b"A"]))
    return name, bytes(text)


@examples(6.0)
@given(case=mutated_examples())
def test_fuzz_mutated_examples(fuzz_dir, case):
    """Every shipped example, mutated: loads or is refused with a ScenarioError (exit 2)."""
    name, content = case
    try:
        doc = tomllib.loads(content.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError):
        doc = None
    if doc is not None and _too_big(doc):
        FIGURES.add("fuzz_mutations", skipped_too_big=1)
        return
    d = _fresh(fuzz_dir)
    path = d / f"{name}.toml"
    path.write_bytes(content)
    try_load("fuzz_mutations", lambda: load_scenario(path), d, path)


# -- atomic output files ------------------------------------------------------------------
class Crash(Exception):
    pass


def _half_then(exc):
    """A numpy writer replacement: writes a part of the output, then raises ``exc``."""
    def write(*args, **kwargs):
        fh = next(a for a in args if hasattr(a, "write"))
        fh.write(b"half a file" if "b" in getattr(fh, "mode", "") else "t,q\n0.0,")
        fh.flush()
        raise exc

    return write


def _listing(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in d.iterdir()} if d.exists() else {}


def _record_atomic(folder: Path, before: dict) -> None:
    """Count files that differ from before the crash (half-written, temporary, changed)."""
    after = _listing(folder)
    changed = sum(after.get(k) != v for k, v in before.items()) + len(set(after) - set(before))
    FIGURES.add("atomic_writes", crash_cases=1, files_left_wrong=changed)
    assert after == before


@pytest.fixture(scope="module")
def short_result():
    return simulate(load_scenario("pma-tracking").with_values({"simulation.duration": 0.05}))


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), OSError(28, "No space left on device"),
                                 Crash("power cut")], ids=["ctrl-c", "disk-full", "crash"])
@pytest.mark.parametrize("existing", [False, True], ids=["new", "replace"])
@pytest.mark.parametrize("what", ["csv", "json", "npz"])
def test_crash_while_writing_leaves_no_partial_file(tmp_path, monkeypatch, short_result,
                                                    what, existing, exc):
    """A crash in the middle of writing trajectory.csv / .json / .npz: the file is either
    absent or still the old complete one, and no temporary file is left behind."""
    from proxsmc import io as pio

    path = tmp_path / f"trajectory.{what}"
    if existing:
        pio.write_trajectory(short_result, path, what)
    before = _listing(tmp_path)
    target = {"csv": (np, "savetxt"), "json": (json, "dump"), "npz": (np, "savez")}[what]
    monkeypatch.setattr(*target, _half_then(exc))
    with pytest.raises(type(exc)):
        pio.write_trajectory(short_result, path, what)
    _record_atomic(tmp_path, before)


def test_crash_before_rename_leaves_no_metrics_json(tmp_path, monkeypatch, short_result):
    """Ctrl-C between writing metrics.json's temporary file and renaming it: no file."""
    from proxsmc.simulate import atomic_write

    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic_write(tmp_path / "metrics.json", lambda fh: fh.write(short_result.metrics_json()))
    _record_atomic(tmp_path, {})


@pytest.mark.parametrize("exc, rc", [(KeyboardInterrupt(), 130), (OSError(28, "No space"), 2)],
                         ids=["ctrl-c", "disk-full"])
def test_cli_crash_while_writing(tmp_path, monkeypatch, exc, rc):
    """``proxsmc simulate --out DIR`` interrupted while writing trajectory.csv: status 130
    (Ctrl-C) or 2 (disk full, one line), DIR holds only complete files from an earlier run."""
    sc = tmp_path / "short.toml"
    sc.write_text(load_scenario("pma-tracking").with_values({"simulation.duration": 0.05})
                  .to_toml())
    out = tmp_path / "out"
    assert cli("simulate", sc, "--out", out)[0] == 0
    before = _listing(out)
    assert {"trajectory.csv", "metrics.json", "scenario.toml"} <= set(before)
    monkeypatch.setattr(np, "savetxt", _half_then(exc))
    code, stdout, err = cli("simulate", sc, "--out", out)
    assert code == rc and "Traceback" not in err
    assert len(err.strip().split("\n")) == 1, err
    _record_atomic(out, before)
