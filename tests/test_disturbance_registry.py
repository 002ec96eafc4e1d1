"""A disturbance kind declared in one file: its class is its whole declaration (the
descriptor), and once registered it is a scenario's ``[disturbance] type``, compiled into
kernels of its own.

The throwaway kind here is a ramp, declared in this test file and nowhere else:
``d(t) = start + rate t``."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import proxsmc
from proxsmc._jit import jit
from proxsmc.cli import main
from proxsmc.disturbances import (
    DISTURBANCES,
    Disturbance,
    register_disturbance,
    unregister_disturbance,
)
from proxsmc.engine import tier
from proxsmc.engine.disturbance import D_A0, D_A1
from proxsmc.params import param


@jit(inline=True)
def _ramp_d(t, dp):
    return dp[D_A0] + dp[D_A1] * t


@dataclass(frozen=True, kw_only=True)
class Ramp(Disturbance):
    """d = start + rate t: a throwaway disturbance of this test."""

    type_name = "ramp-test"
    layout = ("start", "rate")
    law = _ramp_d
    exact = False
    start: float = param("q-unit/s^2", "value at t = 0", 0.0)
    rate: float = param("q-unit/s^3", "slope")


SCENARIO = {
    "plant": {"type": "msd", "m": 1.0, "c": 2.0, "k": 20.0},
    "controller": {"type": "epsmc", "T": 1e-3, "KP": 400.0, "KD": 40.0, "H": 5.0,
                   "Gamma": 20.0},
    "reference": {"type": "sine", "amplitude": 0.1, "frequency": 0.5},
    "disturbance": {"type": "ramp-test", "start": 1.0, "rate": 10.0},
    "simulation": {"duration": 0.4},
}


@pytest.fixture
def ramp():
    register_disturbance(Ramp)
    try:
        yield Ramp
    finally:
        unregister_disturbance(Ramp.type_name)


def test_a_disturbance_declared_in_one_file_runs_compiled_and_interpreted_alike(
        ramp, monkeypatch):
    sc = proxsmc.Scenario(SCENARIO)
    run = sc.run()
    assert isinstance(run.disturbance, Ramp) and run.disturbance(0.5) == 6.0
    assert run.integrator != "exact"  # no closed-form forced response: RK4 or Radau
    runs = {}
    for mode in ("compiled", "python"):
        monkeypatch.setattr(tier, "MODE", mode)
        runs[mode] = proxsmc.simulate(sc)
    for col in ("q", "qdot", "u", "d", "p"):
        assert np.array_equal(runs["compiled"][col], runs["python"][col], equal_nan=True), col
    res = runs["compiled"]
    t, q, v, u = res["t"], res["q"], res["qdot"], res["u"]
    assert np.array_equal(res["d"], 1.0 + 10.0 * t)
    # the plant under the ramp against scipy (an independent oracle): each sample period
    # from the recorded state under the recorded (held) input, Radau at rtol 1e-11

    def rhs(s, x, uk):
        return [x[1], -20.0 * x[0] - 2.0 * x[1] + uk + 1.0 + 10.0 * s]

    for k in range(0, len(t) - 1, 37):
        sol = solve_ivp(rhs, (t[k], t[k + 1]), [q[k], v[k]], args=(u[k],), method="Radau",
                        rtol=1e-11, atol=1e-14)
        assert abs(sol.y[0, -1] - q[k + 1]) <= 1e-9 * 0.2, k
        assert abs(sol.y[1, -1] - v[k + 1]) <= 1e-8 * 1.0, k
    # a broken law (the slope's sign flipped) is caught by the same oracle
    assert abs(solve_ivp(lambda s, x, uk: [x[1], -20 * x[0] - 2 * x[1] + uk + 1 - 10 * s],
                         (t[0], t[200]), [q[0], v[0]], args=(u[0],)).y[0, -1] - q[200]) > 1e-6


def test_a_registered_disturbance_is_reachable_from_the_commands(ramp, tmp_path, capsys):
    path = tmp_path / "ramp.toml"
    path.write_text(proxsmc.Scenario(SCENARIO).to_toml())
    assert main(["simulate", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["diverged"] == 0.0
    assert main(["sweep", str(path), "--vary", "disturbance.rate=uniform:0:20", "--samples",
                 "3", "--seed", "0", "--no-figures", "--quiet", "--out",
                 str(tmp_path / "sw")]) == 0
    assert (tmp_path / "sw" / "runs.parquet").exists()


def test_wrong_disturbance_descriptors_are_refused(tmp_path, capsys):
    @dataclass(frozen=True, kw_only=True)
    class NoLaw(Disturbance):
        type_name = "no-law"
        exact = False

    with pytest.raises(proxsmc.ParameterError, match="no compiled law"):
        register_disturbance(NoLaw)

    @dataclass(frozen=True, kw_only=True)
    class Exact(Disturbance):
        type_name = "claims-exact"
        law = _ramp_d

    with pytest.raises(proxsmc.ParameterError, match="exact = True"):
        register_disturbance(Exact)

    @dataclass(frozen=True, kw_only=True)
    class Clash(Disturbance):
        type_name = "sine"
        law = _ramp_d
        exact = False

    with pytest.raises(proxsmc.ParameterError, match="already registered"):
        register_disturbance(Clash)
    with pytest.raises(proxsmc.ParameterError, match="proxsmc's own"):
        unregister_disturbance("step")
    assert list(DISTURBANCES) == ["none", "constant", "sine", "step"]
    # unregistered, the kind is an unknown disturbance type to a scenario: exit 2
    path = tmp_path / "ramp.toml"
    path.write_text(proxsmc.Scenario({k: v for k, v in SCENARIO.items()
                                      if k != "disturbance"}).to_toml()
                    + '\n[disturbance]\ntype = "ramp-test"\nrate = 1.0\n')
    assert main(["simulate", str(path), "--json"]) == 2
    assert "[disturbance] type: unknown 'ramp-test'" in capsys.readouterr().err
