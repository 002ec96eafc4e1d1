"""A plant declared in one file: its class is its whole declaration (the descriptor), and
once registered it is reachable from every command, compiled in kernels of its own.

The throwaway plant here is a hardening Duffing oscillator, declared in this test file and
nowhere else: ``m q'' + c q' + k q + k3 q^3 = u``."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import proxsmc
from proxsmc._jit import jit
from proxsmc.cli import main
from proxsmc.engine import tier
from proxsmc.params import param
from proxsmc.plants import Plant, register_plant, unregister_plant

DUF_M, DUF_C, DUF_K, DUF_K3 = range(4)


@jit(inline=True)
def _duffing_fb(q, v, p):
    """q'' = (-k q - k3 q^3 - c q' + u) / m."""
    m = p[DUF_M]
    return (-p[DUF_K] * q - p[DUF_K3] * q * q * q - p[DUF_C] * v) / m, 1.0 / m


@dataclass(frozen=True, kw_only=True)
class Duffing(Plant):
    """A hardening spring: a throwaway plant of this test."""

    type_name = "duffing-test"
    layout = ("m", "c", "k", "k3")
    units = {"q": "m", "u": "N"}
    fb_law = _duffing_fb
    fb_args = "q, v, p"

    m: float = param("kg", "mass", 1.0, lo=0.0, lo_open=True)
    c: float = param("N s/m", "damping", 2.0, lo=0.0)
    k: float = param("N/m", "linear stiffness", 20.0, lo=0.0)
    k3: float = param("N/m^3", "cubic stiffness", 2000.0, lo=0.0)
    u_min: float = param("N", "lowest force", -100.0)
    u_max: float = param("N", "highest force", 100.0)


SCENARIO = {
    "plant": {"type": "duffing-test", "m": 1.0, "c": 2.0, "k": 20.0, "k3": 2000.0},
    "model": {"m": 1.1, "k3": 1800.0},
    "controller": {"type": "epsmc", "T": 1e-3, "KP": 10000.0, "KD": 200.0, "H": 10.0,
                   "Gamma": 20.0},
    "reference": {"type": "sine", "amplitude": 0.1, "frequency": 0.5},
    "simulation": {"duration": 0.4},
}


@pytest.fixture
def duffing():
    register_plant(Duffing)
    try:
        yield Duffing
    finally:
        unregister_plant(Duffing.type_name)


def test_a_plant_declared_in_one_file_runs_compiled_and_interpreted_alike(duffing,
                                                                          monkeypatch):
    sc = proxsmc.Scenario(SCENARIO)
    run = sc.run()
    assert isinstance(run.plant, Duffing) and run.plant.compiled and run.model.k3 == 1800.0
    assert run.integrator in ("rk4", "radau")  # not affine: no exact step
    assert not run.plant.affine
    # the compiled equations against the formula
    f, b = run.plant.fb(0.05, -0.3)
    assert f == pytest.approx(-(20.0 * 0.05 + 2000.0 * 0.05 ** 3 + 2.0 * -0.3))
    assert b == 1.0
    runs = {}
    for mode in ("compiled", "python"):
        monkeypatch.setattr(tier, "MODE", mode)
        runs[mode] = proxsmc.simulate(sc)
    for col in ("q", "qdot", "u", "p", "f_hat"):
        assert np.array_equal(runs["compiled"][col], runs["python"][col], equal_nan=True), col
    res = runs["compiled"]
    # the plant's integration against scipy (an independent oracle): each sample period
    # from the recorded state under the recorded (held) input, Radau at rtol 1e-11
    t, q, v, u = res["t"], res["q"], res["qdot"], res["u"]

    def rhs(_, x, uk):
        return [x[1], (-20.0 * x[0] - 2000.0 * x[0] ** 3 - 2.0 * x[1] + uk) / 1.0]

    for k in range(0, len(t) - 1, 37):
        sol = solve_ivp(rhs, (t[k], t[k + 1]), [q[k], v[k]], args=(u[k],), method="Radau",
                        rtol=1e-11, atol=1e-14)
        assert abs(sol.y[0, -1] - q[k + 1]) <= 1e-9 * 0.2, k
        assert abs(sol.y[1, -1] - v[k + 1]) <= 1e-8 * 1.0, k
    # and the law tracks it (the model is off by 10 % in mass, 10 % in k3)
    assert math.sqrt(np.mean((q - res["qd"])[100:] ** 2)) < 0.01 * np.ptp(res["qd"])


def test_a_registered_plant_is_reachable_from_the_commands(duffing, tmp_path, capsys):
    path = tmp_path / "duffing.toml"
    path.write_text(proxsmc.Scenario(SCENARIO).to_toml())
    assert main(["simulate", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["diverged"] == 0.0
    assert main(["sweep", str(path), "--vary", "plant.k3=uniform:1500:2500", "--samples", "3",
                 "--seed", "0", "--no-figures", "--quiet", "--out", str(tmp_path / "sw")]) == 0
    assert (tmp_path / "sw" / "runs.parquet").exists()
    # compare: the scenario's own law, and another one with the gains given
    assert main(["compare", str(path), "--controllers", "epsmc,smc", "--gains",
                 "smc:H=10,Gamma=20", "--out", str(tmp_path / "cmp")]) == 0
    assert "smc" in capsys.readouterr().out
    assert main(["tune", str(path), "--suggest"]) == 0
    assert "controller.KP" in capsys.readouterr().out
    assert main(["export-c", str(path), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "duffing-test" in err and "no C model" in err and "Traceback" not in err
    # a controller's step from Python runs (interpreted: the compiled step's tables know
    # proxsmc's plants only) and agrees with the closed loop's first output
    sc = proxsmc.Scenario(SCENARIO)
    ctrl = sc.run().controller
    ctrl.reset(0.0, 0.0)
    u0 = ctrl.step(0.0, 0.0, 0.0, 0.0, 2 * math.pi * 0.5 * 0.1)
    assert u0 == proxsmc.simulate(sc)["u"][0]


def test_wrong_plant_descriptors_are_refused():
    @dataclass(frozen=True, kw_only=True)
    class NoLaw(Plant):
        type_name = "no-law"
        layout = ("u_min",)

    with pytest.raises(proxsmc.ParameterError, match="no compiled equations"):
        register_plant(NoLaw)

    @dataclass(frozen=True, kw_only=True)
    class BadArgs(Plant):
        type_name = "bad-args"
        layout = ("u_min",)
        fb_law = _duffing_fb
        fb_args = "q, v, x"

    with pytest.raises(proxsmc.ParameterError, match="fb_args"):
        register_plant(BadArgs)

    @dataclass(frozen=True, kw_only=True)
    class Clash(Plant):
        type_name = "pma"
        layout = ("u_min",)
        fb_law = _duffing_fb

    with pytest.raises(proxsmc.ParameterError, match="already registered"):
        register_plant(Clash)
    with pytest.raises(proxsmc.ParameterError, match="stays registered"):
        unregister_plant("msd")
    assert sorted(proxsmc.PLANTS) == ["maglev", "msd", "pendulum", "pma"]
