"""Open-loop scenarios: an ``[input]`` file drives the plant through ``proxsmc simulate``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from proxsmc import COLUMNS, PMA, ScenarioError, load_scenario, simulate
from proxsmc.cli import main
from proxsmc.engine.openloop import open_loop

PMA_TABLE = {"type": "pma", "preset": "reynolds2003", "mass": 10.0}


def write_input(path, t, u):
    with open(path, "w") as fh:
        fh.write("t,u\n")
        np.savetxt(fh, np.column_stack([t, u]), delimiter=",", fmt="%.17g")
    return path


def test_msd_step_response_matches_the_analytic_solution(tmp_path):
    m, c, k, F = 2.0, 3.0, 50.0, 10.0
    t = np.arange(1001) * 1e-3
    write_input(tmp_path / "u.csv", t, np.full(len(t), F))
    sc = load_scenario({"plant": {"type": "msd", "m": m, "c": c, "k": k},
                        "input": {"file": str(tmp_path / "u.csv")},
                        "simulation": {"q0": 0.0}})
    res = simulate(sc)
    wn = math.sqrt(k / m)
    z = c / (2 * math.sqrt(k * m))
    wd = wn * math.sqrt(1 - z * z)
    want = F / k * (1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z)
                                                 * np.sin(wd * t)))
    np.testing.assert_allclose(res["q"], want, rtol=0, atol=1e-9 * F / k)
    assert tuple(res.data) == COLUMNS
    assert np.all(np.isnan(res["qd"])) and math.isnan(res.metrics["rmse"])
    assert res.metrics["integrator_failures"] == 0.0


def test_input_is_held_over_each_sample(tmp_path):
    """A step at sample 500 acts from t = 0.5 s on, not before: q leaves rest only there."""
    t = np.arange(1001) * 1e-3
    u = np.where(np.arange(1001) >= 500, 400.0, 300.0)
    write_input(tmp_path / "u.csv", t, u)
    res = simulate({"plant": PMA_TABLE, "input": {"file": str(tmp_path / "u.csv")}})
    q = res["q"]
    q_eq = PMA.from_preset(mass=10.0).static_contraction(300.0)
    assert np.max(np.abs(q[:501] - q_eq)) < 1e-12
    assert q[502] > q[501] + 1e-7


def test_valve_lag_matches_a_tight_scipy_integration(tmp_path):
    plant = PMA.from_preset(mass=10.0)
    T, tau = 1e-3, 0.005
    n = 300
    u = np.where(np.arange(n) >= 50, 500.0, 300.0)
    q0 = plant.static_contraction(300.0)
    q = np.empty(n + 1)
    v = np.empty(n + 1)
    open_loop(plant.ptype, plant.to_array(), q0, 0.0, T, 8, u, tau, 10, np.zeros(5), q, v)

    def rhs(t, y):  # lagged pressure p' = (u - p)/tau, the PMA with pressure p
        x, xd, p = y
        k = min(int(t / T + 1e-9), n - 1)
        f, b = plant.fb(x, xd)
        return [xd, f + b * p, (u[k] - p) / tau]

    y = [q0, 0.0, 300.0]
    ref = [q0]
    for k in range(n):
        s = solve_ivp(rhs, (k * T, (k + 1) * T), y, method="DOP853", rtol=1e-11, atol=1e-14)
        y = s.y[:, -1]
        ref.append(y[0])
    # 10 held parts per sample approximate the lag to about 1e-4 of the motion
    assert np.max(np.abs(q - ref)) < 1e-4 * np.ptp(ref)
    assert np.max(np.abs(q - ref)) > 0.0


def test_cli_open_loop_scenario_with_noise_and_valve(tmp_path, capsys):
    t = np.arange(2001) * 1e-3
    write_input(tmp_path / "exc.csv", t, 400 + 100 * np.sin(2 * np.pi * t))
    (tmp_path / "s.toml").write_text(
        '[plant]\ntype = "pma"\npreset = "reynolds2003"\nmass = 10.0\n\n'
        '[input]\nfile = "exc.csv"\n\n[sensor]\nnoise_q = 2e-6\nseed = 3\n\n'
        '[faults]\nvalve = { start = 0.0, tau = 0.005 }\n')
    rc = main(["simulate", str(tmp_path / "s.toml"), "--out", str(tmp_path / "run")])
    assert rc == 0, capsys.readouterr().err
    import pandas as pd

    df = pd.read_csv(tmp_path / "run" / "trajectory.csv")
    assert np.std(df["q_meas"] - df["q"]) == pytest.approx(2e-6, rel=0.1)
    assert df["u_plant"].iloc[10] != df["u"].iloc[10]  # behind the valve
    again = simulate(load_scenario(tmp_path / "run" / "scenario.toml"))
    np.testing.assert_array_equal(again["q"], df["q"].to_numpy())


@pytest.mark.parametrize("tables, message", [
    ({"input": {"file": "u.csv", "colum": "u"}}, "unknown key 'colum'"),
    ({"input": {}}, "missing required key 'file'"),
    ({"input": {"file": "nope.csv"}}, "no such file"),
    ({"input": {"file": "u.csv"}, "controller": {"type": "epsmc"}}, "does not go with [input]"),
    ({"input": {"file": "u.csv"}, "simulation": {"duraton": 1.0}}, "unknown key 'duraton'"),
    ({"input": {"file": "u.csv"}, "simulation": {"duration": 5.0}}, "at most its span"),
    ({"input": {"file": "u.csv"}, "faults": {"delay": {"start": 0.0, "samples": 2}}},
     "only 'valve'"),
    ({"input": {"file": "high.csv"}}, "leaves the plant's limits"),
])
def test_open_loop_scenario_errors(tmp_path, tables, message):
    t = np.arange(101) * 1e-3
    write_input(tmp_path / "u.csv", t, np.full(101, 400.0))
    write_input(tmp_path / "high.csv", t, np.full(101, 700.0))
    doc = {"plant": PMA_TABLE, **tables}
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
        _load(doc, tmp_path)


def _load(doc, base):
    from proxsmc.scenario import scenario_from_dict

    return scenario_from_dict(doc, base_dir=base)


@pytest.mark.parametrize("command", [["sweep", "--samples", "2", "--vary",
                                      "plant.mass=uniform:8:12"], ["compare"], ["verify"],
                                     ["export-c"]])
def test_commands_needing_a_controller_refuse_open_loop(tmp_path, capsys, command):
    t = np.arange(101) * 1e-3
    write_input(tmp_path / "u.csv", t, np.full(101, 400.0))
    (tmp_path / "s.toml").write_text('[plant]\ntype = "pma"\npreset = "reynolds2003"\n'
                                     'mass = 10.0\n\n[input]\nfile = "u.csv"\n')
    rc = main([command[0], str(tmp_path / "s.toml"), *command[1:], "--out",
               str(tmp_path / "o")] if command[0] != "verify" else
              [command[0], str(tmp_path / "s.toml")])
    assert rc == 2
    assert "open-loop scenario" in capsys.readouterr().err


@pytest.mark.parametrize("sensor", [
    {"velocity": "difference"},
    {"velocity": "filtered", "cutoff": 20.0, "order": 2},
    {"velocity": "levant", "L": 0.05},
])
def test_open_loop_measures_velocity_as_the_closed_loop_sensor_does(tmp_path, sensor):
    """Every ``[sensor] velocity`` mode of an open-loop scenario goes through the closed
    loop's estimator: its ``qdot_meas`` equals the estimator run over the measured positions
    (``velocity_series``, tested against its own oracles in test_sensors.py), and a filter
    or Levant's differentiator smooths the noisy difference (it was silently the raw
    difference before)."""
    from proxsmc.engine import sensors as S

    t = np.arange(2001) * 1e-3
    write_input(tmp_path / "u.csv", t, 400.0 + 100.0 * np.sin(2 * np.pi * t))
    table = {"plant": PMA_TABLE, "input": {"file": str(tmp_path / "u.csv")},
             "sensor": dict(noise_q=2e-6, seed=3, **sensor)}
    sc = load_scenario(table)
    res = simulate(sc)
    qm = res["q_meas"]
    want = S.velocity_series(sc.run().sensor.mode, qm, res["qdot_meas"][0], 1e-3,
                             sc.run().sensor.to_array(1e-3))
    np.testing.assert_array_equal(res["qdot_meas"], want)
    raw = np.diff(qm) / 1e-3
    if sensor["velocity"] == "difference":
        np.testing.assert_array_equal(res["qdot_meas"][1:], raw)
    else:  # smoother: far less sample-to-sample variation than the raw difference
        assert (np.abs(np.diff(res["qdot_meas"][100:])).sum()
                < 0.2 * np.abs(np.diff(raw[99:])).sum())


def test_open_loop_refuses_a_filter_cutoff_above_nyquist(tmp_path, capsys):
    t = np.arange(101) * 1e-3
    write_input(tmp_path / "u.csv", t, np.full(len(t), 400.0))
    path = tmp_path / "s.toml"
    path.write_text(f'[plant]\ntype = "pma"\npreset = "reynolds2003"\nmass = 10.0\n[input]\nfile = '
                    f'"{tmp_path / "u.csv"}"\n[sensor]\nvelocity = "filtered"\ncutoff = 600.0\n')
    assert main(["simulate", str(path)]) == 2
    assert "cutoff" in capsys.readouterr().err
