"""proxsmc verify: the Lyapunov identity (20), the passivity balance (23), applicability.

Guards: the identity holds to a tight tolerance on fine-T exact-model runs and its defect
falls at first order in T; the exact rate of V along the continuous loop is V's derivative
(checked against a finite difference of the Radau solution) and equals (23) up to rounding;
the passivity margin is non-negative; a controller with the coupling's sign flipped fails
every discrete check (the checks can fail); broken assumptions give 'not applicable', never
a pass; the CLI's exit status and JSON.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

import proxsmc
from proxsmc._jit import bound_name
from proxsmc.analysis import Gains, identity_defect, lyapunov_terms, passivity_balance, verify
from proxsmc.analysis.certificate import FAIL, NA, PASS
from proxsmc.analysis.continuous import continuous_closed_loop, pointwise_identity
from proxsmc.cli import main
from proxsmc.engine import pyloop

EPSMC_LAW = bound_name("law", proxsmc.EPSMC.ctype)  # what the laws' table calls for EPSMC

SIM = sys.modules["proxsmc.simulate"]
THEOREMS = ("theorem1.nonincreasing", "theorem1.identity", "theorem2.passivity")


@pytest.fixture(scope="module")
def default():
    return proxsmc.load_scenario("verify-default")


def _defect(sc, T, duration):
    r = proxsmc.simulate(sc.with_values({"controller.T": T, "simulation.duration": duration}))
    assert r.metrics["saturated_fraction"] == 0.0
    terms = lyapunov_terms(r.data, Gains.of(sc.run().controller))
    return identity_defect(terms, with_supply=False)


def test_identity_20_tight_on_fine_T_and_first_order(default):
    fine = _defect(default, 1e-5, 0.5)
    assert fine["residual_l1"] < 3e-3
    assert fine["worst_increase"] < 1e-6
    Ts = [4e-4, 2e-4, 1e-4, 5e-5]
    res = [_defect(default, T, 0.5)["residual_l1"] for T in Ts]
    order = np.polyfit(np.log(Ts), np.log(res), 1)[0]
    assert 0.8 < order < 1.3, res
    assert res[-1] > fine["residual_l1"]  # and keeps falling below T = 5e-5


def test_continuous_rate_is_the_derivative_of_V_and_equals_eq_23(default):
    run = default.run()
    gains = Gains.of(run.controller)
    t = np.linspace(0.0, 0.2, 4001)
    cont = continuous_closed_loop(run, t, rtol=1e-11, atol=1e-14)
    assert cont.ok and not np.any(cont.data["saturated"])
    V = lyapunov_terms(cont.data, gains).V
    # independent of the V_dot formula: central differences of V along the Radau solution,
    # away from the kinks of sat() at the start
    fd = np.gradient(V, t)
    sl = slice(400, -2)
    scale = np.max(np.abs(cont.data["V_dot"]))
    assert np.max(np.abs(fd[sl] - cont.data["V_dot"][sl])) < 1e-4 * scale
    assert pointwise_identity(cont, gains)["residual_max"] < 1e-12
    # the pointwise check can fail: a nominal model 20 % light breaks the algebra of (17)-(20)
    wrong = default.with_values({"model.mass": 8.0}).run()
    cw = continuous_closed_loop(wrong, t[:401])
    assert pointwise_identity(cw, gains)["residual_max"] > 1e-2


def test_default_scenario_passes_every_check(default):
    rep = verify(default, levels=4)
    assert rep.passed
    for name in THEOREMS[:2] + ("continuous.convergence", "continuous.identity"):
        assert rep.check(name).status == PASS, rep.check(name).reason
    conv = rep.check("continuous.convergence").values
    assert 0.8 < conv["order"] < 1.3
    ident = rep.check("theorem1.identity").values
    assert ident["residual_l1"][-1] < ident["residual_l1"][0] / 4


def test_passivity_margin_non_negative_with_disturbance():
    sc = proxsmc.load_scenario("verify-disturbance")
    rep = verify(sc, levels=3, continuous=False)
    c = rep.check("theorem2.passivity")
    assert c.status == PASS, c.reason
    assert min(c.values["min_margin"]) >= 0.0
    assert rep.check("theorem1.identity").status == NA
    assert "disturbance" in rep.check("theorem1.identity").reason
    # the margin at every sample of a fine run, straight from the balance
    r = proxsmc.simulate(sc.with_values({"controller.T": 1e-4}))
    bal = passivity_balance(lyapunov_terms(r.data, Gains.of(sc.run().controller)))
    assert np.all(bal["margin"][1:] >= 0.0)
    assert bal["final_margin"] > 0.1


def _broken_laws(orig):
    def laws(*args, **kwargs):
        ns = orig(*args, **kwargs)
        law, k = ns[EPSMC_LAW], ns["SIG_COUPLING"]

        def broken(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
            u = law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig)
            return u - 2.0 * sig[k] / bh  # the coupling enters eq. (6) with the wrong sign

        ns[EPSMC_LAW] = broken
        return ns

    return laws


@pytest.fixture
def broken_controller(monkeypatch):
    """Every simulation runs the pure-Python loop with a deliberately broken EPSMC."""
    monkeypatch.setattr(SIM.Run, "compiled", property(lambda self: False))
    monkeypatch.setattr(pyloop, "python_laws", _broken_laws(pyloop.python_laws))


BROKEN_SCENARIO = {
    "plant": {"type": "msd", "m": 1.0, "c": 2.0, "k": 20.0, "u_min": -1e9, "u_max": 1e9},
    "controller": {"type": "epsmc", "T": 1e-3, "KP": 400.0, "KD": 40.0, "H": 5.0,
                   "Gamma": 50.0},
    "reference": {"type": "sine", "amplitude": 0.01, "frequency": 1.0},
    "simulation": {"duration": 0.1, "q0": -0.005},
}


def test_wrong_coupling_sign_fails_verify(broken_controller, tmp_path, capsys):
    sc = proxsmc.Scenario(BROKEN_SCENARIO)
    rep = verify(sc, levels=3)
    assert all(a["holds"] for a in rep.assumptions.values())
    for name in THEOREMS + ("continuous.convergence",):
        assert rep.check(name).status == FAIL, name
    assert not rep.passed
    path = tmp_path / "broken.toml"
    path.write_text(sc.to_toml())
    assert main(["verify", str(path), "--json", "--levels", "2", "--no-continuous"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["pass"] is False


def test_same_scenario_with_the_real_controller_passes(tmp_path):
    rep = verify(proxsmc.Scenario(BROKEN_SCENARIO), levels=3)
    for name in THEOREMS + ("continuous.convergence",):
        assert rep.check(name).status == PASS, rep.check(name).reason


@pytest.mark.parametrize("change, word", [
    ({"model.mass": 8.0}, "model"),
    ({"controller.b_min": 1.0}, "clamped"),
    ({"sensor.noise_q": 1e-6}, "measures the true state"),
    ({"sensor.velocity": "filtered", "sensor.cutoff": 50.0}, "velocity = 'filtered'"),
    ({"sensor.velocity": "levant", "sensor.L": 1.0}, "velocity = 'levant'"),
    ({"controller.estimator": "tde"}, "estimator = 'tde'"),
    ({"controller.estimator": "rbf", "controller.rbf_v_max": 0.05, "controller.rbf_gain": 1e3,
      "controller.rbf_w_max": 10.0}, "estimator = 'rbf'"),
])
def test_broken_assumption_is_not_applicable(default, change, word):
    rep = verify(default.with_values(change | {"simulation.duration": 0.2}), levels=2,
                 continuous=False)
    for name in THEOREMS:
        c = rep.check(name)
        assert c.status == NA and word in c.reason, (name, c.reason)
    assert rep.passed  # nothing applicable failed: exit status 0


@pytest.mark.parametrize("discretization", ["implicit", "explicit"])
def test_super_twisting_is_not_applicable_and_says_why(default, discretization):
    sc = default.with_values({"simulation.duration": 0.2})
    sc = sc.with_controller("stsmc", T=sc.run().T, H=20.0, k1=20.0, k2=400.0,
                            discretization=discretization)
    rep = verify(sc, levels=2)
    assert rep.passed and rep.assumptions["controller"]["holds"] is False
    for c in rep.checks:
        assert c.status == NA and "super-twisting" in c.reason, c.reason


def test_cli_json_default_passes_saturated_does_not_apply(capsys):
    assert main(["verify", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["pass"] is True
    assert {c["name"]: c["status"] for c in doc["checks"]}["theorem1.identity"] == PASS
    assert main(["verify", "verify-saturated", "--json", "--levels", "2",
                 "--no-continuous"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for c in doc["checks"]:
        assert c["status"] == NA and c["pass"] is None
        assert "does not apply" in c["reason"] and "saturates" in c["reason"]
    assert doc["assumptions"]["no_saturation"]["holds"] is False


def test_cli_usage_errors(capsys):
    assert main(["verify", "no-such-scenario"]) == 2
    assert main(["verify", "--levels", "1"]) == 2
    err = capsys.readouterr().err
    assert "no-such-scenario" in err and "--levels" in err


def test_reference_jump_is_not_applicable_smooth_step_is(default):
    jump = {"type": "step", "initial": 0.033, "final": 0.035, "time": 0.2}
    smooth = dict(jump, rise_time=0.2)
    sc = proxsmc.Scenario({**default.tables, "reference": jump})
    rep = verify(sc, levels=2, continuous=False)
    for name in THEOREMS:
        assert rep.check(name).status == NA
        assert "twice differentiable" in rep.check(name).reason
    rep = verify(proxsmc.Scenario({**default.tables, "reference": smooth}), levels=3,
                 continuous=False)
    assert all(rep.check(n).status == PASS for n in THEOREMS)
