"""Trajectory writers (csv, npz, mat, json) and the measured-trajectory reader."""

from __future__ import annotations

import json
import math
import os
import tomllib

import numpy as np
import pytest

import proxsmc
from proxsmc.io import FORMATS, DataFormatError, atomic_write_bytes, load_measured, write_trajectory


@pytest.fixture(scope="module")
def result():
    sc = proxsmc.load_scenario("pma-tracking").with_values({"simulation.duration": 0.2})
    return proxsmc.simulate(sc)


def _same(a, b):
    return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True)


def _no_temp_files(folder):
    return [p.name for p in folder.iterdir() if p.name.endswith(".tmp")] == []


# -- writers ------------------------------------------------------------------------------
def test_csv_header_and_exact_values(result, tmp_path):
    path = tmp_path / "t.csv"
    write_trajectory(result, path, "csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header == list(proxsmc.COLUMNS)
    arr = np.loadtxt(path, delimiter=",", skiprows=1)
    assert arr.shape == (len(result["t"]), len(proxsmc.COLUMNS))
    for i, name in enumerate(header):
        assert _same(arr[:, i], result[name]), name  # %.17g round-trips every double


def test_npz_signals_metrics_and_scenario(result, tmp_path):
    path = tmp_path / "t.npz"
    write_trajectory(result, path, "npz")
    with np.load(path) as z:  # no pickles: loads with allow_pickle=False
        for name in proxsmc.COLUMNS:
            assert _same(z[name], result[name]), name
        for name in proxsmc.METRICS:
            assert _same(z[f"metrics.{name}"], result.metrics[name]), name
        assert str(z["units.q"]) == "m" and str(z["units.u"]) == "kPa"
        doc = tomllib.loads(str(z["scenario_toml"]))
    assert doc["controller"] == result.scenario["controller"]
    assert doc["plant"] == result.scenario["plant"]


def test_mat_loads_with_scipy(result, tmp_path):
    from scipy.io import loadmat

    path = tmp_path / "t.mat"
    write_trajectory(result, path, "mat")
    m = loadmat(path, squeeze_me=False)
    for name in proxsmc.COLUMNS:
        assert m[name].shape == (len(result["t"]), 1), name  # column vectors
        assert _same(m[name][:, 0], result[name]), name
    metrics = m["metrics"][0, 0]
    assert set(metrics.dtype.names) == set(proxsmc.METRICS)
    for name in proxsmc.METRICS:
        assert _same(metrics[name][0, 0], result.metrics[name]), name
    assert str(m["units"][0, 0]["u"][0]) == "kPa"
    assert tomllib.loads(str(m["scenario_toml"][0]))["reference"]["type"] == "sine"


def test_json_nan_as_null(result, tmp_path):
    path = tmp_path / "t.json"
    write_trajectory(result, path, "json")
    doc = json.loads(path.read_text())  # strict JSON: no NaN tokens
    assert list(doc["signals"]) == list(proxsmc.COLUMNS)
    for name in proxsmc.METRICS:
        v = result.metrics[name]
        assert doc["metrics"][name] == (None if math.isnan(v) else v), name
    p = [math.nan if x is None else x for x in doc["signals"]["sigma_q"]]
    assert _same(p, result["sigma_q"])


def test_unknown_format_suggests(result, tmp_path):
    with pytest.raises(DataFormatError, match="did you mean 'npz'"):
        write_trajectory(result, tmp_path / "t.x", "npy")
    assert set(FORMATS) == {"csv", "npz", "mat", "json"}


def test_atomic_write_keeps_old_file_on_failure(tmp_path):
    path = tmp_path / "f.bin"
    atomic_write_bytes(path, lambda fh: fh.write(b"old"))
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask  # not mkstemp's 0600

    def broken(fh):
        fh.write(b"half of the new")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write_bytes(path, broken)
    assert path.read_bytes() == b"old"
    assert _no_temp_files(tmp_path)


# -- load_measured --------------------------------------------------------------------------
def test_load_measured_t_q_u(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("# bench run 3\nt, q, u\n0.0, 0.030, 300\n0.01, 0.031, 310.5\n"
                    "\n0.02, 0.0315, 320\n")
    m = load_measured(path)
    assert _same(m.t, [0.0, 0.01, 0.02])
    assert _same(m.q, [0.030, 0.031, 0.0315])
    assert _same(m.u, [300.0, 310.5, 320.0])
    assert len(m) == 3


def test_load_measured_without_u(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("q,t\n1.0,0.0\n2.0,0.5\n")  # column order does not matter
    m = load_measured(path)
    assert m.u is None
    assert _same(m.t, [0.0, 0.5]) and _same(m.q, [1.0, 2.0])


def test_load_measured_reads_a_simulated_trajectory(result, tmp_path):
    path = tmp_path / "trajectory.csv"
    write_trajectory(result, path, "csv")  # many extra columns: ignored
    m = load_measured(path)
    assert _same(m.t, result["t"]) and _same(m.q, result["q"]) and _same(m.u, result["u"])


@pytest.mark.parametrize("text, match", [
    ("", "empty"),
    ("# only a comment\n", "empty"),
    ("time,q\n0,1\n1,2\n", r"no column 't'"),
    ("t,pos\n0,1\n1,2\n", r"no column 'q' in the header \['t', 'pos'\]"),
    ("t,q\n0,1\n1,abc\n", r"line 3, column 'q': not a number"),
    ("t,q\n0,1\n1,nan\n", r"line 3, column 'q': not finite"),
    ("t,q\n0,1\n", "at least 2 data rows"),
    ("t,q\n0,1\n1,2\n1,3\n", r"line 4, column 't': times must be strictly increasing"),
    ("t,q\n0,1\n1,2,3\n", r"line 3: 3 fields, the header has 2"),
    ("t,q,q\n0,1,1\n1,2,2\n", "column 'q' appears twice"),
])
def test_load_measured_errors(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(DataFormatError, match=match):
        load_measured(path)


def test_load_measured_missing_file_and_binary(tmp_path):
    with pytest.raises(DataFormatError, match="no such"):
        load_measured(tmp_path / "nope.csv")
    path = tmp_path / "bin.csv"
    path.write_bytes(b"t,q\n\xff\xfe\x00\n")
    with pytest.raises(DataFormatError, match="not UTF-8"):
        load_measured(path)
    assert issubclass(DataFormatError, proxsmc.ParameterError)  # CLI: exit 2, one line
