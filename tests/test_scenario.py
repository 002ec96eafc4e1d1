"""Scenario files: every malformed input is refused with a ScenarioError naming the table
and the key; valid files load and round-trip through ``resolved()`` / ``to_toml()``."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

import proxsmc
from proxsmc import ScenarioError, load_scenario, simulate
from proxsmc.scenario import example_names

BASE = {
    "plant": {"type": "pma", "preset": "reynolds2003", "mass": 10.0},
    "model": {"mass": 8.0},
    "controller": {"type": "epsmc", "T": 0.001, "KP": 40000.0, "KD": 400.0, "H": 5.0,
                   "Gamma": 20.0},
    "reference": {"type": "sine", "amplitude": 0.003, "frequency": 0.5, "offset": 0.034},
    "simulation": {"duration": 0.05, "q0": 0.034},
}


def _value(v):
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return repr(v)


def write_toml(path, doc):
    """Plain TOML text written here (not by the package's writer)."""
    lines = []
    for table, values in doc.items():
        lines.append(f"[{table}]")
        lines += [f"{k} = {_value(v)}" for k, v in values.items()]
        lines.append("")
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def variant(changes=(), drop=()):
    """BASE with ``{(table, key): value}`` set and ``(table, key)`` removed."""
    doc = copy.deepcopy(BASE)
    for (table, key), value in dict(changes).items():
        doc.setdefault(table, {})[key] = value
    for table, key in drop:
        if key is None:
            del doc[table]
        else:
            del doc[table][key]
    return doc


def test_scenario_error_is_a_value_error():
    assert issubclass(ScenarioError, ValueError)
    assert issubclass(ScenarioError, proxsmc.ParameterError)


def test_valid_file_loads_and_runs(tmp_path):
    sc = load_scenario(write_toml(tmp_path / "ok.toml", BASE))
    assert sc.plant.mass == 10.0 and sc.model.mass == 8.0
    assert sc.controller.Gamma == 20.0 and sc.controller.model.mass == 8.0
    r = simulate(sc)
    assert len(r["t"]) == 51


# (description, changes, dropped keys, words the message must contain)
BAD = [
    ("unknown-key", {("controller", "Gama"): 20.0}, [],
     ["[controller]", "Gama", "did you mean 'Gamma'"]),
    ("unknown-plant-key", {("plant", "mas"): 10.0}, [],
     ["[plant]", "mas", "did you mean 'mass'"]),
    ("unknown-simulation-key", {("simulation", "durations"): 1.0}, [],
     ["[simulation]", "durations", "did you mean 'duration'"]),
    ("unknown-table", {("controler", "KP"): 1.0}, [],
     ["controler", "did you mean 'controller'"]),
    ("wrong-type-gain", {("controller", "KP"): "big"}, [], ["[controller]", "KP", "number"]),
    ("wrong-type-duration", {("simulation", "duration"): "long"}, [],
     ["[simulation]", "duration"]),
    ("wrong-type-output", {("controller", "type"): "psmc", ("controller", "output"): 3.0,
                           ("controller", "F"): 20.0}, [("controller", "Gamma")],
     ["[controller]", "output"]),
    ("nan-gain", {("controller", "KD"): math.nan}, [], ["[controller]", "KD", "finite"]),
    ("inf-gain", {("controller", "Gamma"): math.inf}, [], ["[controller]", "Gamma", "finite"]),
    ("nan-duration", {("simulation", "duration"): math.nan}, [], ["[simulation]", "duration"]),
    ("inf-q0", {("simulation", "q0"): math.inf}, [], ["[simulation]", "q0"]),
    ("nan-plant", {("plant", "mass"): math.nan}, [], ["[plant]", "mass"]),
    ("zero-T", {("controller", "T"): 0.0}, [], ["[controller]", "T", "> 0"]),
    ("negative-T", {("controller", "T"): -0.001}, [], ["[controller]", "T"]),
    ("zero-duration", {("simulation", "duration"): 0.0}, [], ["[simulation]", "duration"]),
    ("negative-duration", {("simulation", "duration"): -1.0}, [],
     ["[simulation]", "duration"]),
    ("negative-KP", {("controller", "KP"): -1.0}, [], ["[controller]", "KP", ">= 0"]),
    ("negative-Gamma", {("controller", "Gamma"): -20.0}, [], ["[controller]", "Gamma"]),
    ("negative-H", {("controller", "H"): -5.0}, [], ["[controller]", "H"]),
    ("zero-mass", {("plant", "mass"): 0.0}, [], ["[plant]", "mass"]),
    ("u-limits-crossed", {("plant", "u_min"): 700.0}, [], ["[plant]", "u_min", "u_max"]),
    ("u-limits-equal", {("plant", "u_min"): 621.0}, [], ["[plant]", "u_min", "u_max"]),
    ("T-not-dividing-duration", {("simulation", "duration"): 0.0505}, [],
     ["[simulation]", "duration", "sample period"]),
    ("missing-mass", {}, [("plant", "mass")], ["[plant]", "mass", "missing"]),
    ("missing-gain", {}, [("controller", "KP")], ["[controller]", "KP", "missing"]),
    ("missing-T", {}, [("controller", "T")], ["[controller]", "T", "missing"]),
    ("missing-duration", {}, [("simulation", "duration")], ["[simulation]", "duration"]),
    ("missing-controller-type", {}, [("controller", "type")], ["[controller]", "type"]),
    ("missing-table", {}, [("reference", None)], ["[reference]", "missing"]),
    ("unknown-controller-type", {("controller", "type"): "epsm"}, [],
     ["[controller]", "epsm", "did you mean 'epsmc'"]),
    ("unknown-preset", {("plant", "preset"): "reynolds"}, [], ["[plant]", "preset", "reynolds"]),
    ("bad-substeps", {("simulation", "substeps"): 0}, [], ["[simulation]", "substeps"]),
    ("unknown-model-key", {("model", "masss"): 8.0}, [], ["[model]", "masss"]),
]


@pytest.mark.parametrize("changes,drop,words", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_scenario_is_refused_naming_table_and_key(tmp_path, changes, drop, words):
    path = write_toml(tmp_path / "bad.toml", variant(changes, drop))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    for word in words:
        assert word in msg, (word, msg)
    assert "\n" not in msg


def test_not_toml_is_refused(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[plant]\ntype = pma\nmass = = 10\n", encoding="utf-8")
    with pytest.raises(ScenarioError, match="TOML"):
        load_scenario(path)


def test_not_utf8_is_refused(tmp_path):
    path = tmp_path / "latin1.toml"
    text = write_toml(tmp_path / "ok.toml", BASE).read_text() + '# d\xe9j\xe0 vu\n'
    path.write_bytes(text.encode("latin-1"))
    with pytest.raises(ScenarioError, match="UTF-8"):
        load_scenario(path)


@pytest.mark.parametrize("content", [b"", b"  \n\n\t\n"], ids=["empty", "blank"])
def test_empty_file_is_refused(tmp_path, content):
    path = tmp_path / "empty.toml"
    path.write_bytes(content)
    with pytest.raises(ScenarioError, match="empty"):
        load_scenario(path)


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match="no such"):
        load_scenario(tmp_path / "absent.toml")


# ---------------------------------------------------------------------------------------
# round trips

def _roundtrip(sc, tmp_path):
    path = tmp_path / "resolved.toml"
    path.write_text(sc.to_toml(), encoding="utf-8")
    return load_scenario(path)


def test_resolved_fills_defaults_and_round_trips(tmp_path):
    sc = load_scenario(write_toml(tmp_path / "ok.toml", BASE))
    res = sc.resolved()
    assert res["controller"]["m_p"] == 0.0  # a default made explicit
    assert res["plant"]["K0"] == 5710.0  # the preset expanded
    assert res["model"] == {"mass": 8.0}
    assert res["simulation"]["substeps"] >= 1
    again = _roundtrip(sc, tmp_path)
    assert again.resolved() == res
    a, b = simulate(sc), simulate(again)
    for name in ("q", "u", "coupling"):
        np.testing.assert_array_equal(a[name], b[name])


@pytest.mark.filterwarnings("ignore:reference spans")
@pytest.mark.parametrize("name", example_names())
def test_shipped_example_round_trips(tmp_path, name):
    sc = load_scenario(name)
    again = _roundtrip(sc, tmp_path)
    assert again.resolved() == sc.resolved()


def test_with_values_validates_and_changes_one_value(tmp_path):
    sc = load_scenario(write_toml(tmp_path / "ok.toml", BASE))
    heavy = sc.with_values({"model.mass": 12.0})
    assert heavy.model.mass == 12.0 and sc.model.mass == 8.0
    with pytest.raises(ScenarioError, match="KP"):
        sc.with_values({"controller.KP": -1.0})
    with pytest.raises(ScenarioError, match="Gama"):
        sc.with_values({"controller.Gama": 1.0})
