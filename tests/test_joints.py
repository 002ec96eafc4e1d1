"""n-joint robots (issue 20): the closed loop of proxsmc.engine.joints against independent
oracles (a Radau closed loop with the law written out from the paper, the scalar engine on
each joint's double integrator, Pinocchio's dynamics of the same arm), the bound of the
ball proxy, the torque limits, both tiers bit for bit, and the refusals."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import proxsmc
from proxsmc.engine import controllers as L
from proxsmc.engine import joints as LJ
from proxsmc.engine.pyloop import python_laws
from proxsmc.params import ParameterError, ScenarioError
from proxsmc.plants.arm2 import Arm2Parameters, arm2_urdf
from proxsmc.scenario import load_scenario, scenario_from_dict


def _arm_tables(**changes):
    doc = {
        "plant": {"type": "arm2", "fv1": 0.05, "fv2": 0.05, "u_min": [-30.0, -15.0],
                  "u_max": [30.0, 15.0]},
        "controller": {"type": "epsmc", "T": 0.001, "KP": 2500.0, "KD": 100.0, "H": 2.0,
                       "Gamma": 60.0, "proxy": "ball"},
        "reference": {"type": "constant", "value": [0.3, 0.6]},
        "simulation": {"duration": 0.5, "q0": [-0.7, 1.6]},
    }
    for dotted, value in changes.items():
        table, _, key = dotted.partition("__")
        if value is None:
            doc[table].pop(key, None)
        else:
            doc.setdefault(table, {})[key] = value
    return doc


def _oracle(run, measure=None):
    """The closed loop written out independently: eq. (7) of the paper with m_p = 0 in
    closed form per joint (box) or as the projection onto the ball, eq. (6) on the joint's
    double integrator, the arm's model term, the torque limits, and the plant over each
    period by scipy's Radau (rtol 1e-10, atol 1e-12).  ``measure(k, q, v, qm_prev)``: the
    state the controller reads (default: the true one), the law and the model term at it."""
    c = run.controllers[0]
    KP, KD, H, G, T = c.KP, c.KD, c.H, c.Gamma, c.T
    lo, hi = run.plant.limits
    R = run.ref_array()
    q, v = run.q0.copy(), run.qdot0.copy()
    P = qm = None
    out_q, out_p = [], []
    alpha = KP + KD / T
    for k in range(run.N + 1):
        qd, qdd, qddd = R[0, :, k], R[1, :, k], R[2, :, k]
        qm_prev = qm
        qm, vm = (q, v) if measure is None else measure(k, q, v, qm_prev)
        P = qm.copy() if P is None else P
        p0 = (KP * qm + KD * P / T + KD * vm) / alpha
        pstar = (qdd + P / T + H * qd) / (1.0 / T + H)
        d = pstar - p0
        if run.proxy == "ball":
            norm = np.linalg.norm(d)
            p = pstar if alpha * norm <= G else p0 + (G / alpha) * d / norm
        else:
            p = p0 + np.clip(d, -G / alpha, G / alpha)
        fc = alpha * (p - p0)
        a = fc - H * vm + H * qdd + qddd
        u = np.clip(run.model.mass(qm) @ a + run.model.bias(qm, vm), lo, hi)
        out_q.append(q.copy())
        out_p.append(p.copy())
        P = p
        if k == run.N:
            break
        sol = solve_ivp(lambda t, x, u=u: np.concatenate([x[2:], run.plant.accel(x[:2], x[2:],
                                                                                  u)]),
                        (k * T, (k + 1) * T), np.concatenate([q, v]), method="Radau",
                        rtol=1e-10, atol=1e-12)
        q, v = sol.y[:2, -1].copy(), sol.y[2:, -1].copy()
    return np.array(out_q), np.array(out_p)


@pytest.mark.parametrize("proxy", ["ball", "box"])
def test_the_closed_loop_against_an_independent_radau_loop(proxy):
    """Recovery from 1 rad on each joint (the coupling saturates for about 0.1 s) with a
    20 % payload error in the model: q and the proxy agree with the oracle loop within 1e-8
    of each joint's range at every sample."""
    sc = scenario_from_dict(_arm_tables(controller__proxy=proxy, model__m2=1.2))
    res = proxsmc.simulate(sc)
    q_ref, p_ref = _oracle(sc.run())
    span = np.ptp(q_ref, axis=0)
    assert np.all(np.abs(res["q"] - q_ref) <= 1e-8 * span)
    assert np.all(np.abs(res["p"] - p_ref) <= 1e-8 * span)
    assert np.mean(np.linalg.norm(res["coupling"], axis=1) > 59.999) > 0.05  # it saturated


def test_a_broken_oracle_disagrees():
    """The comparison above can fail: the oracle with the ball's direction replaced by the
    box's saturation differs from the ball run by far more than the tolerance."""
    sc = scenario_from_dict(_arm_tables(simulation__q0=[-0.7, 0.9]))  # unequal errors
    ball = proxsmc.simulate(sc)
    box = sc.with_values({"controller.proxy": "box"})
    q_box, _ = _oracle(box.run())
    span = np.ptp(q_box, axis=0)
    assert np.max(np.abs(ball["q"] - q_box) / span) > 1e-3


def test_the_ball_bounds_the_coupling_norm_and_keeps_its_direction():
    sc = scenario_from_dict(_arm_tables(simulation__q0=[-0.7, 0.9], simulation__duration=1.0))
    res = proxsmc.simulate(sc)
    fc = res["coupling"]
    norm = np.linalg.norm(fc, axis=1)
    assert np.all(norm <= 60.0 * (1.0 + 4e-16 * 4))
    sat = norm > 60.0 * (1 - 1e-12)
    assert sat.sum() > 20
    # the saturated coupling points along xstar - x0, recomputed from the recorded samples
    # by the solve of laws.controllers (ball_sgn_solve) on the same gaps
    box = proxsmc.simulate(sc.with_values({"controller.proxy": "box"}))
    assert np.max(np.linalg.norm(box["coupling"], axis=1)) > 60.0 * 1.2  # the box does not
    x, force = np.zeros(2), np.zeros(2)
    c = sc.run().controllers[0]
    alpha = c.KP + c.KD / c.T
    p, q, v = res["p"], res["q"], res["qdot"]
    for k in np.nonzero(sat)[0][:50]:
        P = p[k - 1] if k else q[0]
        x0 = (c.KP * q[k] + c.KD * P / c.T + c.KD * v[k]) / alpha
        xstar = (res["qd_dot"][k] + P / c.T + c.H * res["qd"][k]) / (1.0 / c.T + c.H)
        assert L.ball_sgn_solve(x0, xstar, alpha, 60.0, x, force)
        assert np.allclose(fc[k], force, rtol=0, atol=1e-10)
        assert np.allclose(p[k], x, rtol=0, atol=1e-12)


def test_with_a_perfect_model_each_joint_accelerates_as_its_law_commands():
    """The model term decouples the joints: with an exact model and no limit reached, the
    arm's acceleration at each sample is the laws' command, q_k'' = a_k (1e-9), and each
    joint follows the scalar engine's run of the same law on the double integrator
    m = 1, c = k = 0 up to the drift of M and C q' + g within a period (a torque held
    over T: O(T), 5e-4 rad here)."""
    doc = _arm_tables(controller__proxy="box", plant__u_min=-1e3, plant__u_max=1e3,
                      reference__value=None, reference__type="sine",
                      reference__amplitude=[0.4, 0.3], reference__frequency=1.0,
                      reference__offset=[0.1, 0.2], simulation__q0=None,
                      simulation__duration=1.0)
    sc = scenario_from_dict(doc)
    res = proxsmc.simulate(sc)
    assert res.metrics["saturated_fraction"] == 0.0
    arm = sc.run().plant
    q, v, u, a = res["q"], res["qdot"], res["u"], res["a"]
    for k in range(0, 1001, 37):
        assert np.allclose(arm.accel(q[k], v[k], u[k]), a[k], rtol=1e-9, atol=1e-9)
    broken = scenario_from_dict({**doc, "model": {"m2": 1.2}}).run().model
    assert not np.allclose(broken.torque(q[500], v[500], a[500]), u[500], rtol=1e-6)
    for i in range(2):
        scalar = {"plant": {"type": "msd", "m": 1.0, "c": 0.0, "k": 0.0, "u_min": -1e6,
                            "u_max": 1e6},
                  "controller": {k: v for k, v in doc["controller"].items() if k != "proxy"},
                  "reference": {"type": "sine", "amplitude": [0.4, 0.3][i], "frequency": 1.0,
                                "offset": [0.1, 0.2][i]},
                  "simulation": {"duration": 1.0}}
        one = proxsmc.simulate(scenario_from_dict(scalar))
        assert np.max(np.abs(res[f"q_{i + 1}"] - one["q"])) < 5e-4


def test_torque_limits_hold_at_every_sample_and_are_flagged():
    sc = scenario_from_dict(_arm_tables(controller__type="pid", controller__proxy=None,
                                        controller__KP=400.0, controller__KI=400.0,
                                        controller__KD=20.0, controller__H=None,
                                        controller__Gamma=None))
    res = proxsmc.simulate(sc)
    u = res["u"]
    assert np.all(u >= [-30.0, -15.0]) and np.all(u <= [30.0, 15.0])
    at = np.isclose(np.abs(u), [30.0, 15.0], rtol=0, atol=0)
    assert at.any()
    assert np.array_equal(res["saturated"] > 0, at)


def _loop_args(sc):
    return list(sc.run().loop_args())


@pytest.mark.parametrize("changes", [{}, {"controller__proxy": "box"},
                                     {"controller__estimator": "tde", "controller__proxy": "box",
                                      "model__m2": 1.2},
                                     {"disturbance__type": "sine",
                                      "disturbance__amplitude": [2.0, -1.0],
                                      "disturbance__frequency": 2.0},
                                     {"sensor__velocity": "levant", "sensor__L": [300.0, 500.0],
                                      "sensor__noise_q": 1e-4, "sensor__noise_qdot": 1e-3}])
def test_compiled_and_interpreted_loops_give_the_same_bits(changes):
    sc = scenario_from_dict(_arm_tables(**changes))
    compiled = _loop_args(sc)
    interpreted = _loop_args(sc)
    assert LJ.joint_loop(*compiled) == python_laws()["joint_loop"](*interpreted) == 0
    a, b = compiled[-1], interpreted[-1]
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64))


@pytest.mark.parametrize("name", ["arm2-tracking", "arm2-recovery", "arm2-encoders"])
def test_the_shipped_arm_examples_give_the_same_bits_in_both_tiers(name):
    sc = load_scenario(name)
    compiled, interpreted = _loop_args(sc), _loop_args(sc)
    assert LJ.joint_loop(*compiled) == python_laws()["joint_loop"](*interpreted)
    assert np.array_equal(compiled[-1].view(np.uint64), interpreted[-1].view(np.uint64))


def test_energy_is_conserved_by_the_rk4_step_without_input_and_friction():
    arm = proxsmc.plants.Arm2()
    rk4 = python_laws()["rk4_joints"]
    q, v = np.array([0.4, -0.3]), np.array([1.0, -2.0])
    e0 = arm.energy(q, v)
    W = np.zeros((10, 2))
    for k in range(4000):
        rk4(LJ.ARM2, 0, arm.to_array(), np.zeros((2, 5)), q, v, np.zeros(2), k * 2.5e-4,
            2.5e-4, W)
    assert abs(arm.energy(q, v) - e0) < 1e-10 * abs(e0)
    # and against Radau
    sol = solve_ivp(lambda t, x: np.concatenate([x[2:], arm.accel(x[:2], x[2:], np.zeros(2))]),
                    (0.0, 1.0), [0.4, -0.3, 1.0, -2.0], method="Radau", rtol=1e-11, atol=1e-13)
    assert np.allclose(q, sol.y[:2, -1], rtol=0, atol=1e-9)


def test_a_urdf_robot_of_the_same_arm_runs_the_same_closed_loop(tmp_path):
    """type = "urdf" (Pinocchio) on the URDF of arm2 gives arm2's closed loop (1e-9 rad)."""
    pytest.importorskip("pinocchio")
    path = tmp_path / "arm2.urdf"
    path.write_text(arm2_urdf(Arm2Parameters()))
    doc = _arm_tables(model__m2=1.2)
    ref = proxsmc.simulate(scenario_from_dict(doc))
    # the same robot from its URDF: friction and gravity from the scenario (the model's 20 %
    # payload on link 2: a second URDF)
    heavy = tmp_path / "heavy.urdf"
    heavy.write_text(arm2_urdf(Arm2Parameters(m2=1.2)))
    udoc = _arm_tables()
    udoc["plant"] = {"type": "urdf", "file": str(path), "gravity": [0.0, -9.81, 0.0],
                     "fv": 0.05, "u_min": [-30.0, -15.0], "u_max": [30.0, 15.0]}
    udoc["model"] = {"file": str(heavy)}
    res = proxsmc.simulate(scenario_from_dict(udoc))
    assert np.max(np.abs(res["q"] - ref["q"])) < 1e-9
    assert np.max(np.abs(res["u"] - ref["u"])) < 1e-6


def test_the_shipped_urdf_robot():
    pytest.importorskip("pinocchio")
    res = proxsmc.simulate("urdf-planar3-tracking")
    assert res["q"].shape == (2001, 3)
    assert res.metrics["diverged"] == 0.0
    assert res.metrics["rmse"] < 2e-3
    assert res.metrics["peak_coupling_norm"] <= 60.0 * (1 + 1e-15 * 4)


def test_result_shapes_columns_and_the_resolved_scenario_round_trip(tmp_path):
    sc = load_scenario("arm2-tracking")
    res = proxsmc.simulate(sc)
    assert res["q"].shape == (4001, 2)
    cols = res.to_pandas().columns
    assert {"q_1", "q_2", "u_1", "u_2", "coupling_1", "x", "y"} <= set(cols)
    assert "q" not in cols
    path = tmp_path / "again.toml"
    path.write_text(sc.to_toml())
    again = proxsmc.simulate(load_scenario(path))
    assert json.dumps(again.metrics) == json.dumps(res.metrics)
    assert np.array_equal(again["q"], res["q"])


@pytest.mark.parametrize("law,extra", [
    ("epsmc", {}), ("psmc", {"output": "model"}), ("smc", {}), ("smc-bl", {}), ("pid", {}),
    ("psmc", {"output": "force", "KP": 400.0, "KI": 400.0, "KD": 20.0, "F": 30.0, "H": 0.2}),
    ("epsmc", {"estimator": "tde"}),
])
def test_every_law_tracks_the_arm_with_the_payload_error(law, extra):
    from proxsmc.controllers import CONTROLLERS

    sc = load_scenario("arm2-tracking")
    gains = dict(CONTROLLERS[law].default_gains["arm2"])
    gains.update(extra)
    res = proxsmc.simulate(sc.with_controller(law, T=0.001, **gains))
    m = res.metrics
    assert m["diverged"] == 0.0
    assert m["rmse"] < 0.015, m["rmse"]
    assert np.all(np.isfinite(res["u"]))


def test_recovery_psmc_without_overshoot_pid_with():
    """Kikuuwe's safety argument, measured (reproduce's robot experiment, quick)."""
    from proxsmc.reproduce.robot import run_robot

    ex = run_robot(True, lambda line: None)
    ep = ex.get("recovery", "epsmc").metrics
    pid = ex.get("recovery", "pid").metrics
    assert ep["overshoot"] == 0.0 and pid["overshoot"] > 0.05
    assert ep["peak_coupling_norm"] <= 60.0 * (1 + 1e-15 * 4)
    assert pid["saturated_fraction"] > ep["saturated_fraction"]


@pytest.mark.parametrize("changes,match", [
    ({"controller__KP": [1.0, 2.0, 3.0], "controller__proxy": "box"}, r"KP has 3 values"),
    ({"controller__proxy": "bal"}, r"proxy must be one of box, ball.*did you mean 'ball'"),
    ({"controller__KP": [2500.0, 2000.0]}, r"ball' takes scalar gains.*KP"),
    ({"controller__type": "smc", "controller__KP": None, "controller__KD": None,
      "controller__Gamma": 20.0}, r"proxy = 'ball' needs a proxy law"),
    ({"io__port": 9000}, r"\[io\] unknown key 'port'"),
    ({"input__path": "u.csv"}, r"does not go with \[input\]"),
    ({"faults__dropout": 0.1}, r"\[faults\] dropout must be a table"),
    ({"sensor__seed": [1, 2]}, r"\[sensor\] seed is one number"),
    ({"sensor__noise_q": [1e-3, 1e-3, 1e-3]}, r"\[sensor\] noise_q has 3 values"),
    ({"sensor__cutoff": 40.0}, r"cutoff is a parameter of velocity = 'filtered'.*joint 1"),
    ({"sensor__velocity": "filtered", "sensor__cutoff": [40.0, 600.0]},
     r"Nyquist.*\(joint 2\)"),
    ({"sensor__velocity": "levant"}, r"needs L.*joint 1"),
    ({"model__type": "pma"}, r"\[model\] type must be the plant's"),
    ({"plant__m3": 1.0}, r"\[plant\] unknown key 'm3'"),
    ({"plant__u_max": [30.0, 15.0, 1.0]}, r"u_max has 3 values"),
    ({"plant__u_min": [40.0, -15.0]}, r"joint 1: u_min \(40.0\) must be below u_max"),
    ({"plant__m1": -1.0}, r"m1 must be > 0"),
    ({"controller__estimator": "rbf"}, r"rbf' is not available for robots"),
    ({"simulation__integrator": "radau"}, r"robots step rk4"),
    ({"simulation__q0": [0.1, 0.2, 0.3]}, r"q0 has 3 values"),
    ({"simulation__duration": 0.0005}, r"whole number of sample periods"),
    ({"controller__KP": -1.0}, r"KP must be >= 0.*joint 1"),
])
def test_bad_robot_scenarios_are_refused_naming_the_key(changes, match):
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(_arm_tables(**changes))


def test_bad_urdf_input(tmp_path):
    pytest.importorskip("pinocchio")
    doc = _arm_tables()
    doc["plant"] = {"type": "urdf", "file": "nope.urdf"}
    with pytest.raises(ParameterError, match=r"no URDF file 'nope.urdf'.*planar3.urdf"):
        scenario_from_dict(doc)
    doc["plant"] = {"type": "urdf", "file": "planar3.urdf", "joints": ["shoulder", "knee"]}
    with pytest.raises(ParameterError, match=r"no joint 'knee'.*shoulder, elbow, wrist"):
        scenario_from_dict(doc)
    # a subset of joints: the others locked
    doc["plant"] = {"type": "urdf", "file": "planar3.urdf", "joints": ["shoulder", "elbow"],
                    "gravity": [0.0, -9.81, 0.0]}
    assert scenario_from_dict(doc).run().n == 2
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot")
    doc["plant"] = {"type": "urdf", "file": str(bad)}
    with pytest.raises(ParameterError, match="not a URDF"):
        scenario_from_dict(doc)


def _cli(*args):
    exe = Path(sys.executable).with_name("proxsmc")
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=300)


def test_cli_simulates_exports_and_tunes_a_robot_and_refuses_a_bad_one(tmp_path):
    out = tmp_path / "r"
    p = _cli("simulate", "arm2-recovery", "--out", str(out), "--plot")
    assert p.returncode == 0, p.stderr
    assert (out / "trajectory.png").stat().st_size > 10_000
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["t", "q_1", "q_2"]
    p = _cli("export-c", "arm2-tracking", "--out", str(tmp_path / "c"))
    assert p.returncode == 0 and "psmc_joint.c" in p.stdout, p.stderr
    p = _cli("tune", "arm2-tracking", "--suggest")
    assert p.returncode == 0 and "controller.Gamma" in p.stdout, p.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text('[plant]\ntype = "arm2"\n[controller]\ntype = "epsmc"\nT = 0.001\n'
                   'KP = [1.0, 2.0, 3.0]\nKD = 1.0\nH = 1.0\nGamma = 1.0\n'
                   '[reference]\ntype = "constant"\nvalue = 0.0\n[simulation]\nduration = 1.0\n')
    p = _cli("simulate", str(bad))
    assert p.returncode == 2 and "KP has 3 values" in p.stderr and "Traceback" not in p.stderr


def test_a_robot_sweep_gives_each_run_its_own_metrics_and_resumes(tmp_path):
    from proxsmc.batch import sweep

    sc = scenario_from_dict(_arm_tables(simulation__duration=0.3))
    grid = [0.8, 1.0, 1.4]
    df = sweep(sc, {"plant.m2": ("grid", grid)}, out=tmp_path / "s")
    assert list(df["plant.m2"]) == grid
    for i, m2 in enumerate(grid):
        one = proxsmc.simulate(sc.with_values({"plant.m2": m2}))
        for k, v in one.metrics.items():
            got = df[k].iat[i]
            assert got == v or (math.isnan(v) and math.isnan(got)), (m2, k)
    assert len(set(df["rmse"])) == 3  # the varied mass reached the runs
    again = sweep(sc, {"plant.m2": ("grid", grid)}, out=tmp_path / "s")
    assert again.attrs["sweep"]["reused_chunks"] == [0]
    assert again["rmse"].tolist() == df["rmse"].tolist()


def test_cli_sweeps_a_robot_with_trajectories(tmp_path):
    out = tmp_path / "sw"
    p = _cli("sweep", "arm2-recovery", "--vary", "plant.m2=uniform:0.8:1.6", "--samples", "6",
             "--out", str(out), "--keep", "0,3")
    assert p.returncode == 0, p.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 6 and "peak_coupling_norm" in summary["metrics"]
    header = (out / "trajectories" / "run-000003.csv").read_text().split("\n", 1)[0]
    assert header.startswith("t,q_1,q_2,")


def _verify_tables(proxy="ball", **changes):
    doc = {"plant": {"type": "arm2", "fv1": 0.05, "fv2": 0.05, "u_min": -100.0, "u_max": 100.0},
           "controller": {"type": "epsmc", "T": 0.002, "KP": 400.0, "KD": 40.0, "H": 5.0,
                          "Gamma": 20.0, "proxy": proxy},
           "reference": {"type": "sine", "amplitude": [0.5, 0.4], "offset": [0.3, 0.6],
                         "frequency": 0.5},
           "simulation": {"duration": 2.0, "q0": [0.0, 0.3]}}
    for dotted, value in changes.items():
        table, _, key = dotted.partition("__")
        doc.setdefault(table, {})[key] = value
    return doc


@pytest.mark.parametrize("proxy", ["ball", "box"])
def test_verify_checks_the_theorems_on_the_arm_with_the_coupling_saturated(proxy):
    from proxsmc.analysis import verify

    sc = scenario_from_dict(_verify_tables(proxy))
    res = proxsmc.simulate(sc)
    peak = res.metrics["peak_coupling_norm" if proxy == "ball" else "peak_coupling_1"]
    assert peak >= 20.0 * (1 - 1e-9)  # the switching term is active
    report = verify(sc, levels=3)
    assert report.passed
    for name in ("theorem1.nonincreasing", "theorem1.identity", "theorem2.passivity"):
        assert report.check(name).status == "pass", report.format()
    assert report.check("theorem1.identity").values["order"] > 0.8
    conv = report.check("continuous.convergence")
    assert conv.status == "pass" and conv.values["order"] > 0.8, report.format()
    ident = report.check("continuous.identity")
    assert ident.status == "pass" and ident.values["residual_max"] < 1e-12, report.format()


def test_the_continuous_robot_loop_against_its_identity_and_a_broken_switching_term():
    """Along the continuous loop (11) V' equals the rhs of (23) to rounding with the ball's
    switching term Gamma ||sigma_p||; the box's sum_i Gamma |sigma_p,i| in its place leaves
    a residual of the order of the terms."""
    import dataclasses

    from proxsmc.analysis.joints import continuous_joints, joint_terms

    sc = scenario_from_dict(_verify_tables("ball", simulation__q0=[-0.4, 0.9],
                                           simulation__duration=1.0))
    run = sc.run()
    cont, vdot, ok = continuous_joints(run, np.linspace(0.0, 1.0, 501))
    assert ok
    sp = cont["sigma_p"]
    assert np.max(np.linalg.norm(cont["coupling"], axis=1)) == pytest.approx(20.0)
    for r, bound in ((run, 1e-12), (dataclasses.replace(run, proxy="box"), None)):
        terms = joint_terms(cont, r)
        res = np.max(np.abs(vdot - terms.rate - terms.supply)) / np.max(terms.size)
        if bound is not None:
            assert res < bound
        else:
            assert res > 1e-3
    assert np.any(np.linalg.norm(sp, axis=1) > 0.0)


def test_verify_fails_with_the_box_switching_term_on_a_ball_run():
    """A broken V' (the box's switching sum_i Gamma |sigma_p,i| on a ball run, where
    Gamma ||sigma_p|| is right) leaves a defect that does not vanish with T."""
    import dataclasses

    from proxsmc.analysis.certificate import _check_identity
    from proxsmc.analysis.joints import _assumptions, joint_terms
    from proxsmc.analysis.lyapunov import identity_defect

    sc = scenario_from_dict(_verify_tables("ball", simulation__q0=[-0.4, 0.9]))
    periods = [0.002, 0.001, 0.0005]
    scs = [sc.with_values({"controller.T": T}) for T in periods]
    results = [s.run().simulate() for s in scs]
    a = _assumptions(sc, results)
    right = [identity_defect(joint_terms(r, s.run()), False) for r, s in zip(results, scs,
                                                                          strict=True)]
    wrong = [identity_defect(joint_terms(r, dataclasses.replace(s.run(), proxy="box")), False)
             for r, s in zip(results, scs, strict=True)]
    assert _check_identity(a, periods, right).status == "pass"
    assert _check_identity(a, periods, wrong).status == "fail"


def test_verify_of_a_robot_with_model_error_or_a_disturbance():
    from proxsmc.analysis import verify

    heavy = verify(scenario_from_dict(_verify_tables(model__m2=1.2)), levels=2)
    assert heavy.check("theorem1.identity").status == "not applicable"
    assert "m2" in heavy.check("theorem1.identity").reason
    dist = verify(scenario_from_dict(_verify_tables(
        disturbance__type="sine", disturbance__amplitude=[2.0, 1.0],
        disturbance__frequency=1.5)), levels=3)
    assert dist.check("theorem1.identity").status == "not applicable"
    assert dist.check("theorem2.passivity").status == "pass", dist.format()


@pytest.mark.parametrize("changes", [
    {},  # the ball, saturated
    {"controller__proxy": "box", "model__m2": 1.2},
    {"controller__type": "psmc", "controller__KP": 2700.0, "controller__KI": 27000.0,
     "controller__KD": 90.0, "controller__H": 0.2, "controller__F": 60.0,
     "controller__Gamma": None},
    {"controller__type": "pid", "controller__KP": 400.0, "controller__KI": 400.0,
     "controller__KD": 20.0, "controller__H": None, "controller__Gamma": None,
     "controller__proxy": None},
    {"controller__KP": [2500.0, 1600.0], "controller__proxy": "box",
     "controller__Gamma": [60.0, 30.0]},
    {"sensor__velocity": "difference", "sensor__noise_q": 1e-4},  # fed what the joints read
    {"controller__proxy": "box", "model__m2": 1.2,  # lost samples: the held state
     "faults__dropout": {"start": 0.05, "duration": 0.01, "probability": 0.5},
     "faults__quantization": {"start": 0.0, "step": 1e-4}},
])
def test_the_exported_c_robot_matches_the_python_loop(tmp_path, changes):
    """export-c of a robot: compiled with -Wall -Wextra -Werror -pedantic, fed the logged
    measurements and references, its torques, commands and couplings equal the Python
    loop's to 1e-12 (relative to each joint's range)."""
    import shutil

    from proxsmc.codegen import CFLAGS, export_c

    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    sc = scenario_from_dict(_arm_tables(**changes))
    res = proxsmc.simulate(sc)
    export_c(sc, tmp_path, prefix="arm")
    exe = tmp_path / "arm_harness"
    subprocess.run(["cc", *CFLAGS, str(tmp_path / "arm.c"), str(tmp_path / "arm_joint.c"),
                    str(tmp_path / "arm_harness.c"), "-lm", "-o", str(exe)], check=True)
    R = sc.run().ref_array()
    rows = np.column_stack([res.time, res["q_meas"], res["qdot_meas"], res["qd"],
                            res["qd_dot"], R[2].T])
    text = "\n".join(",".join(repr(float(x)) for x in row) for row in rows)
    out = subprocess.run([str(exe)], input="header\n" + text + "\n", capture_output=True,
                         text=True, check=True).stdout
    got = np.array([[float(x) for x in line.split(",")] for line in out.splitlines()])
    n = 2
    for j, name in enumerate(("u", "a", "coupling")):
        ref = res[name]
        c = got[:, j * n:(j + 1) * n]
        if name == "coupling" and not np.isfinite(ref).any():
            assert np.isnan(c).all()
            continue
        assert np.array_equal(np.isnan(c), np.isnan(ref)), name  # (NaN: a lost sample)
        span = np.nanmax(ref, axis=0) - np.nanmin(ref, axis=0) + 1e-300
        scale = np.maximum(span, np.nanmax(np.abs(ref), axis=0))
        ok = np.isfinite(ref)
        assert np.all((np.abs(c - ref) <= 1e-12 * scale)[ok]), name


def test_no_name_of_the_joint_laws_shadows_another_law_in_the_interpreted_namespace():
    """proxsmc.engine.pyloop merges the laws' modules into one namespace: a function of
    laws.joints named like one of laws.integrate (an `advance`) would replace it there."""
    from proxsmc.engine import pyloop

    seen = {}
    for mod in pyloop._MODULES:
        for name, obj in vars(mod).items():
            if name.startswith("__"):
                continue
            if name in seen and seen[name][1] is not obj and (
                    callable(obj) or callable(seen[name][1])):
                pytest.fail(f"{mod.__name__}.{name} shadows {seen[name][0]}.{name}")
            seen.setdefault(name, (mod.__name__, obj))


def test_tune_suggests_the_joint_gains_from_the_arm():
    """The guideline sees each joint as the worst case of the arm: inertia max_i M_ii(q0),
    torque min_i (u_max,i - u_min,i) / 2, so Gamma starts at what every joint can be given."""
    from proxsmc.tuning import suggest_gains

    sc = load_scenario("arm2-tracking")
    s = suggest_gains(sc)
    run = sc.run()
    M = run.model.mass(run.q0)
    assert s.basis.b_op == 1.0 / max(M[0, 0], M[1, 1])
    assert s.basis.u_half == 15.0
    assert s.start["controller.Gamma"] == pytest.approx(15.0 / max(M[0, 0], M[1, 1]))
    assert set(s.start) == {"controller.KP", "controller.KD", "controller.H",
                            "controller.Gamma"}


def test_tune_a_robot_over_a_payload_range(tmp_path):
    pytest.importorskip("optuna")
    from proxsmc.tuning import tune

    sc = scenario_from_dict(_arm_tables(simulation__duration=0.5))
    res = tune(sc, vary={"plant.m2": ("uniform", 0.8, 1.6)}, samples=3, trials=5,
               objectives=["max_error_norm:max", "tv_u:mean"],
               constraints=["saturated_fraction:max<=0.5"], storage=tmp_path / "s.db")
    assert res.feasible and len(res.trials) == 5
    runs = res.runs()
    df = next(iter(runs.values()))
    assert len(df) == 3 and "peak_coupling_norm" in df.columns
    again = proxsmc.simulate(res.tuned)
    assert again["q"].shape == (501, 2)
    with pytest.raises(ParameterError, match="no metric 'rmse_3'.*rmse_1, rmse_2"):
        tune(sc, trials=1, objectives=["rmse_3:mean"], storage=tmp_path / "t.db")


def test_the_robot_gym_env_with_zero_residual_is_the_closed_loop():
    gym = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    from proxsmc.interop.gym import JointTrackingEnv

    sc = scenario_from_dict(_arm_tables(simulation__duration=0.3))
    ref = proxsmc.simulate(sc)
    env = JointTrackingEnv(sc, error_scale=0.1, action="residual")
    obs, _ = env.reset(seed=1)
    assert obs.shape == (10,) and env.action_space.shape == (2,)
    done, total = False, 0.0
    while not done:
        obs, r, term, trunc, info = env.step(np.zeros(2))
        total += r
        done = term or trunc
    tr = env.trajectory()
    assert np.array_equal(tr["q"], ref["q"]) and np.array_equal(tr["u"][:-1], ref["u"][:-1])
    assert trunc and not term and -300 <= total < 0
    # the input mode driven by the recorded torques is the same run
    inp = JointTrackingEnv(sc, error_scale=0.1)
    inp.reset(seed=0)
    for k in range(sc.run().N):
        inp.step(ref["u"][k])
    assert np.array_equal(inp.trajectory()["q"], ref["q"])
    check_env(JointTrackingEnv(sc, error_scale=0.1), skip_render_check=True)
    env = gym.make("proxsmc/Arm2Tracking-v0")
    assert env.observation_space.shape == (10,)
    with pytest.raises(ValueError, match="2 finite numbers"):
        e = JointTrackingEnv(sc, error_scale=0.1)
        e.reset()
        e.step([1.0])


def test_the_robot_metrics_follow_their_definitions():
    """metricinfo.JOINT_METRIC_INFO's definitions, recomputed from the result's columns."""
    from proxsmc.metricinfo import JOINT_METRIC_INFO, is_joint_metric

    res = proxsmc.simulate(scenario_from_dict(_arm_tables(simulation__q0=[-0.7, 0.9])))
    m = res.metrics
    assert all(is_joint_metric(k) for k in m)
    for name, (_, _, where) in JOINT_METRIC_INFO.items():
        assert (name in m) == (where != "joint"), name
        assert (f"{name}_2" in m) == (where != "robot"), name
    e, u, fc = res["e"], res["u"], res["coupling"]
    T = 0.001
    for i in range(2):
        k = f"_{i + 1}"
        assert m["rmse" + k] == pytest.approx(math.sqrt(sum(x * x for x in e[:, i]) / len(e)))
        assert m["iae" + k] == pytest.approx(sum(abs(x) for x in e[:, i]) * T)
        assert m["tv_u" + k] == pytest.approx(sum(abs(u[j + 1, i] - u[j, i])
                                                  for j in range(len(u) - 1)) / 0.5)
        step = [0.3, 0.6][i] - [-0.7, 0.9][i]
        q = res["q"][:, i]
        assert m["overshoot" + k] == pytest.approx(max(0.0, max(
            math.copysign(1.0, step) * (x - [0.3, 0.6][i]) for x in q)) / abs(step))
    assert m["rmse"] == pytest.approx(math.sqrt((m["rmse_1"] ** 2 + m["rmse_2"] ** 2) / 2))
    assert m["peak_coupling_norm"] == pytest.approx(max(math.hypot(*row) for row in fc))
    assert m["saturated_fraction"] == pytest.approx(
        sum(1 for row in res["saturated"] if row.any()) / len(e))
    assert m["max_error_norm"] == pytest.approx(max(math.hypot(*row) for row in e))
    assert not is_joint_metric("rmse_0") and not is_joint_metric("max_error_norm_1")


def test_compare_draws_a_robot_joint_by_joint():
    from proxsmc.plotting import plot_compare

    sc = scenario_from_dict(_arm_tables(simulation__duration=0.2))
    runs = {"epsmc": proxsmc.simulate(sc),
            "pid": proxsmc.simulate(sc.with_controller("pid", T=0.001, KP=400.0, KD=20.0))}
    fig = plot_compare(runs)
    axes = fig.axes
    assert len(axes) == 5  # q_1, q_2, ||e||, u_1, u_2
    assert axes[0].get_ylabel() == "$q_1$ [rad]" and axes[4].get_ylabel() == "$u_2$ [N m]"
    assert axes[2].get_yscale() == "log"
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert labels == ["reference", "epsmc", "pid"]


@pytest.mark.parametrize("name", ["arm2-tracking", "arm2-recovery"])
def test_the_default_substeps_meet_the_accuracy_contract(name):
    """One RK4 step per period (the default) keeps q and q' within 1e-8 of their range of
    the same loop at 64 substeps (RK4's error falls as h^4: 64 substeps are ~1e7 closer)."""
    sc = load_scenario(name).with_values({"simulation.duration": 1.0})
    assert sc.run().substeps == 1
    one = proxsmc.simulate(sc)
    fine = proxsmc.simulate(sc.with_values({"simulation.substeps": 64}))
    for col in ("q", "qdot"):
        span = np.ptp(fine[col], axis=0)
        assert np.all(np.abs(one[col] - fine[col]) <= 1e-8 * span), col


# -- the measurement: [sensor] per joint -------------------------------------------------------
def _encoder_noise(run, std, seed):
    """(n, N + 1): joint i's position noise, numpy's normal stream [seed, i] (the contract
    of [sensor] seed for robots)."""
    return np.array([np.random.default_rng([seed, i]).normal(0.0, s, run.N + 1)
                     for i, s in enumerate(std)])


@pytest.mark.parametrize("proxy", ["box", "ball"])
def test_noisy_encoders_and_differenced_velocity_against_the_independent_loop(proxy):
    """Each joint's controller reads its encoder (the position plus its own noise stream)
    and the backward difference of it: the closed loop agrees with the oracle loop fed the
    same measurement (written out here) within 1e-8 of each joint's range at every sample;
    the same oracle fed the true velocity disagrees, so the check can fail."""
    std, seed = [2e-5, 5e-5], 7
    sc = scenario_from_dict(_arm_tables(
        controller__proxy=proxy, model__m2=1.2, sensor__velocity="difference",
        sensor__noise_q=std, sensor__seed=seed))
    run = sc.run()
    res = proxsmc.simulate(sc)
    nz = _encoder_noise(run, std, seed)
    T = run.T

    def encoder(k, q, v, qm_prev):
        qm = q + nz[:, k]
        return qm, (v if k == 0 else (qm - qm_prev) / T)

    def encoder_true_velocity(k, q, v, qm_prev):
        return q + nz[:, k], v

    q_ref, p_ref = _oracle(run, encoder)
    span = np.ptp(q_ref, axis=0)
    assert np.all(np.abs(res["q"] - q_ref) <= 1e-8 * span)
    assert np.all(np.abs(res["p"] - p_ref) <= 1e-8 * span)
    assert np.array_equal(res["q_meas"], res["q"] + nz.T)
    q_bad, _ = _oracle(run, encoder_true_velocity)
    assert np.max(np.abs(res["q"] - q_bad) / span) > 1e-6


def test_the_filtered_velocity_of_each_joint_is_scipys_butterworth_and_the_law_reads_it():
    """velocity = "filtered", a cutoff per joint: each joint's estimate is scipy's
    Butterworth (butter + lfilter, started at rest on the initial velocity) of the
    difference of its noisy position, to 1e-9; the law's sigma_q and the model term are
    computed from the measured state (and differ from the true state's)."""
    from scipy import signal

    cut, std, seed = [40.0, 60.0], [1e-4, 5e-5], 3
    sc = scenario_from_dict(_arm_tables(
        controller__proxy="box", model__m2=1.2, sensor__velocity="filtered",
        sensor__cutoff=cut, sensor__noise_q=std, sensor__seed=seed,
        simulation__qdot0=[0.5, -0.2]))
    run = sc.run()
    res = proxsmc.simulate(sc)
    T = run.T
    qm, vm = res["q_meas"], res["qdot_meas"]
    assert np.array_equal(qm, res["q"] + _encoder_noise(run, std, seed).T)
    for i in range(2):
        b, a = signal.butter(2, cut[i], fs=1.0 / T)
        v0 = run.qdot0[i]
        want = signal.lfilter(b, a, np.diff(qm[:, i]) / T,
                              zi=signal.lfiltic(b, a, [v0, v0], [v0, v0]))[0]
        assert vm[0, i] == v0
        assert np.max(np.abs(vm[1:, i] - want)) <= 1e-9 * np.max(np.abs(want))
    c = run.controllers[0]
    sq = res["qd_dot"] - vm + c.H * (res["qd"] - qm)  # eq. (3) at the measurement
    assert np.max(np.abs(res["sigma_q"] - sq)) <= 1e-12 * np.max(np.abs(sq))
    free = ~(res["saturated"] > 0).any(axis=1)
    assert free.mean() > 0.9

    def torque(Q, V):
        return np.array([run.model.mass(Q[k]) @ res["a"][k] + run.model.bias(Q[k], V[k])
                         for k in np.flatnonzero(free)])

    u = res["u"][free]
    assert np.max(np.abs(torque(qm, vm) - u)) <= 1e-9 * np.max(np.abs(u))
    assert np.max(np.abs(torque(res["q"], res["qdot"]) - u)) > 1e-6 * np.max(np.abs(u))


def test_a_sweep_over_the_encoder_noise_gives_each_run_its_own_estimator_state():
    """A sweep builds each noise level's run, on threads: every row equals that run's own
    simulate (the estimators' states are each run's own)."""
    from proxsmc.batch import sweep

    sc = scenario_from_dict(_arm_tables(
        simulation__duration=0.2, sensor__velocity="levant", sensor__L=400.0))
    grid = [0.0, 1e-5, 1e-4, 3e-4]
    df = sweep(sc, {"sensor.noise_q": ("grid", grid)})
    for i, s in enumerate(grid):
        one = proxsmc.simulate(sc.with_values({"sensor.noise_q": s}))
        assert df["rmse"].iat[i] == one.metrics["rmse"]
        assert df["tv_u"].iat[i] == one.metrics["tv_u"]
    assert len(set(df["tv_u"])) == 4


def test_a_robot_with_a_sensor_round_trips_verifies_and_exports_its_estimators(tmp_path):
    """The resolved scenario keeps the sensor; verify says the measured state is not the
    true one; export-c writes the velocity estimator (one for joints that share a sensor,
    one per joint otherwise), and joint 2's, compiled, gives its recorded estimate to 1e-12."""
    import shutil

    from proxsmc.analysis import verify
    from proxsmc.codegen import CFLAGS, export_c

    sc = scenario_from_dict(_arm_tables(sensor__velocity="filtered", sensor__cutoff=[50.0, 80.0],
                                        sensor__noise_q=1e-5, simulation__duration=0.2))
    back = scenario_from_dict(sc.run().to_dict())
    assert back.run().sensors == sc.run().sensors
    rep = verify(sc, levels=2)
    assumptions = rep.to_dict()["assumptions"]
    assert not assumptions["exact_state"]["holds"]
    assert "filtered" in assumptions["velocity_measured"]["detail"]
    shared = scenario_from_dict(_arm_tables(sensor__velocity="levant", sensor__L=300.0))
    names = {p.name for p in export_c(shared, tmp_path / "shared")}
    assert {"psmc_velocity.c", "psmc_velocity.h", "psmc.c"} <= names
    names = {p.name for p in export_c(sc, tmp_path / "own")}
    assert {"psmc_j1_velocity.c", "psmc_j2_velocity.c"} <= names and "psmc_velocity.c" not in names
    if shutil.which("cc") is None:
        return
    d = tmp_path / "own"
    exe = d / "j2"
    subprocess.run(["cc", *CFLAGS, str(d / "psmc_j2_velocity.c"),
                    str(d / "psmc_j2_velocity_harness.c"), "-lm", "-o", str(exe)], check=True)
    res = proxsmc.simulate(sc)
    q, v0 = res["q_meas"][:, 1], float(res["qdot"][0, 1])
    lines = "\n".join(f"{float(x)!r},{v0 if k == 0 else math.nan!r}" for k, x in enumerate(q))
    out = subprocess.run([str(exe)], input=lines + "\n", capture_output=True, text=True,
                         check=True).stdout.split()
    got = np.array([float(x) for x in out[1:]])
    want = res["qdot_meas"][:, 1]
    assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want))


def test_the_robot_gym_env_observes_the_measured_state_and_refuses_faults():
    """With a noiseless sensor and a differenced velocity, zero residual is simulate's
    closed loop bit for bit and the observation is the measured error; with noise each
    episode draws its own; [faults] is refused."""
    pytest.importorskip("gymnasium")
    from proxsmc.interop.gym import JointTrackingEnv

    sc = scenario_from_dict(_arm_tables(sensor__velocity="difference",
                                        simulation__duration=0.2))
    sim = proxsmc.simulate(sc)
    env = JointTrackingEnv(sc, error_scale=0.1, action="residual")
    obs, info = env.reset(seed=1)
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(np.zeros(2))
        done = term or trunc
    tr = env.trajectory()
    for name in ("u", "q_meas", "qdot_meas"):
        assert np.array_equal(tr[name], sim[name]), name
    k = sc.run().N
    want = np.concatenate([sim["qd"][k] - sim["q_meas"][k], sim["qd_dot"][k]
                           - sim["qdot_meas"][k]])
    assert np.array_equal(obs[:4], want)
    noisy = sc.with_values({"sensor.noise_q": 1e-4})
    env = JointTrackingEnv(noisy, error_scale=0.1)
    first = env.reset(seed=1)[0]
    again = env.reset(seed=2)[0]
    assert not np.array_equal(first[:2], again[:2])
    assert np.array_equal(first, env.reset(seed=1)[0])
    with pytest.raises(ParameterError, match=r"\[faults\] table cannot be run as a Gym"):
        JointTrackingEnv(sc.with_values({"faults.stuck": {"start": 0.1}}), error_scale=0.1)


# -- faults per joint ---------------------------------------------------------------------------
def _faulty_arm(**changes):
    return scenario_from_dict(_arm_tables(
        controller__proxy="box", simulation__duration=0.5,
        faults__quantization={"start": 0.0, "step": [1e-4, 2e-4]},
        faults__stuck={"start": 0.1, "duration": 0.05},
        faults__delay={"start": 0.2, "duration": 0.1, "samples": [3, 5]},
        faults__dropout={"start": 0.35, "duration": 0.02}, **changes))


def test_encoder_faults_follow_their_definitions():
    """Each joint's measurement under quantization (its own step), a stuck sensor, a delay
    (its own length) and a dropout, written out here from the recorded true state: bit for
    bit; during the dropout the measurement is refused and the torque is held (the model
    term at the last valid measurement, the law's held command)."""
    sc = _faulty_arm()
    res = proxsmc.simulate(sc)
    t, q, qm = res.time, res["q"], res["q_meas"]
    step, lag = np.array([1e-4, 2e-4]), [3, 5]
    quant = step * np.floor(q / step + 0.5)
    eps = 1e-9 * 1e-3
    free = t < 0.1 - eps
    assert np.array_equal(qm[free], quant[free])
    stuck = (t >= 0.1 - eps) & (t < 0.15 - eps)
    k0 = int(np.flatnonzero(stuck)[0])
    assert np.array_equal(qm[stuck], np.broadcast_to(quant[k0], qm[stuck].shape))
    for i in range(2):
        delayed = np.flatnonzero((t >= 0.2 - eps) & (t < 0.3 - eps))
        assert np.array_equal(qm[delayed, i], quant[delayed - lag[i], i])
    drop = (t >= 0.35 - eps) & (t < 0.37 - eps)
    assert np.isnan(qm[drop]).all() and (res["invalid"][drop] == 1.0).all()
    kd = int(np.flatnonzero(drop)[0])
    assert np.array_equal(res["u"][drop], np.broadcast_to(res["u"][kd - 1], res["u"][drop].shape))
    bits = proxsmc.faults.FAULT_BITS
    assert (res["faults"][stuck].astype(int) & bits["stuck"]).all()
    assert (res["faults"][drop].astype(int) & bits["dropout"]).all()
    after = t > 0.4
    assert np.all(np.isfinite(res["u"])) and np.max(np.abs(qm[after] - q[after])) <= 2e-4


def test_a_torque_rate_limit_per_joint_binds_and_holds():
    sc = scenario_from_dict(_arm_tables(controller__proxy="box",
                                        faults__rate_limit={"start": 0.0, "rate": [400.0, 150.0]}))
    res = proxsmc.simulate(sc)
    du = np.abs(np.diff(res["u"], axis=0))
    T = sc.run().T
    for i, rate in enumerate([400.0, 150.0]):
        assert np.all(du[:, i] <= rate * T * (1 + 1e-12))
        assert np.mean(du[:, i] >= rate * T * (1 - 1e-12)) > 0.02  # it binds


def test_quantized_encoders_against_the_independent_loop():
    """The closed loop with each joint's encoder quantized agrees with the Radau oracle loop
    fed the quantized position (written out here) within 1e-8 of each joint's range."""
    step = np.array([1e-3, 2e-3])
    sc = scenario_from_dict(_arm_tables(
        controller__proxy="ball", model__m2=1.2,
        faults__quantization={"start": 0.0, "step": step.tolist()}))
    res = proxsmc.simulate(sc)

    def encoder(k, q, v, qm_prev):
        return step * np.floor(q / step + 0.5), v

    q_ref, _ = _oracle(sc.run(), encoder)
    span = np.ptp(q_ref, axis=0)
    assert np.all(np.abs(res["q"] - q_ref) <= 1e-8 * span)
    q_plain, _ = _oracle(sc.run())
    assert np.max(np.abs(res["q"] - q_plain) / span) > 1e-6


def test_faults_in_both_tiers_the_resolved_scenario_and_verify():
    from proxsmc.analysis import verify

    sc = _faulty_arm(faults__rate_limit={"start": 0.0, "rate": 300.0},
                     faults__spikes={"start": 0.05, "magnitude": [1e-3, 2e-3], "rate": 20.0},
                     faults__seed=4, sensor__velocity="difference")
    compiled, interpreted = _loop_args(sc), _loop_args(sc)
    assert LJ.joint_loop(*compiled) == python_laws()["joint_loop"](*interpreted) == 0
    assert np.array_equal(compiled[-1].view(np.uint64), interpreted[-1].view(np.uint64))
    res = proxsmc.simulate(sc)
    spiked = res["q_meas"] - res["q"]
    assert (np.abs(spiked) > 5e-4).any(axis=0).all()  # each joint its own spikes
    assert not np.array_equal(spiked[:, 0] != 0, spiked[:, 1] != 0)
    back = scenario_from_dict(sc.run().to_dict())
    assert back.run().faults == sc.run().faults
    a = verify(sc, levels=2).to_dict()["assumptions"]
    assert not a["no_faults"]["holds"] and "injected fault" in a["no_faults"]["detail"]


@pytest.mark.parametrize("changes,match", [
    ({"faults__valve": {"start": 0.0, "tau": 0.01}}, r"valve is not available for robots"),
    ({"faults__load_change": {"start": 0.0, "m2": 2.0}}, r"load_change is not available"),
    ({"faults__delay": {"start": 0.0, "samples": [1, 2, 3]}}, r"faults.delay\] samples has 3"),
    ({"faults__stuck": {"start": -1.0}}, r"start must be >= 0.*joint 1"),
    ({"faults__quantization": {"start": 0.0, "step": [1e-3, 0.0]}}, r"step must be > 0.*joint 2"),
    ({"faults__drop": {"start": 0.0}}, r"unknown key 'drop'.*did you mean 'dropout'"),
])
def test_bad_robot_faults_are_refused_naming_the_key(changes, match):
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(_arm_tables(**changes))


# -- a robot against a rig: proxsmc rig / proxsmc run -------------------------------------------
def _serve(sc, **kw):
    import threading

    from proxsmc.rig.emulator import RigServer

    srv = RigServer(sc, port=0, **kw)
    th = threading.Thread(target=srv.serve, daemon=True)
    th.start()
    return srv, th


def test_a_robot_against_its_emulated_rig_in_lockstep_is_simulate_bit_for_bit():
    """proxsmc.run against proxsmc rig (UDP, lockstep): every joint's command, measurement
    and estimate equal simulate's bit for bit, with encoder noise, a filtered velocity, a
    dropout and a delay; the dropped samples are counted and answered as refused ones.  With
    a rate limit (the rig's actuator) the measurements still equal simulate's."""
    sc = scenario_from_dict(_arm_tables(
        controller__proxy="box", model__m2=1.2, simulation__duration=0.3,
        sensor__velocity="filtered", sensor__cutoff=50.0, sensor__noise_q=1e-5,
        faults__dropout={"start": 0.1, "duration": 0.01, "probability": 0.5},
        faults__delay={"start": 0.15, "duration": 0.05, "samples": 2}))
    srv, th = _serve(sc)
    res = proxsmc.run(sc, rig=srv.address, timeout=5.0)
    th.join(10)
    sim = proxsmc.simulate(sc)
    assert res.status == "completed" and res.stats["samples"] == sc.run().N + 1
    for name in ("u", "a", "q_meas", "qdot_meas", "p"):
        assert np.array_equal(res[name], sim[name], equal_nan=True), name
    lost = int(np.isnan(sim["q_meas"]).any(axis=1).sum())
    assert lost > 0 and res.stats["dropped_nonfinite"] == lost == res.stats["invalid"]
    assert res["q"].shape == (sc.run().N + 1, 2)
    limited = sc.with_values({"faults.rate_limit": {"start": 0.0, "rate": 300.0}})
    srv, th = _serve(limited)
    res = proxsmc.run(limited, rig=srv.address, timeout=5.0)
    th.join(10)
    sim = proxsmc.simulate(limited)
    assert np.array_equal(res["q_meas"], sim["q_meas"], equal_nan=True)
    assert np.max(np.abs(np.diff(sim["u"], axis=0))) <= 300.0 * 1e-3 * (1 + 1e-12)


def test_a_robot_loses_its_rig_and_sends_the_safe_torques():
    """A rig that falls silent: after max_timeouts timeouts the loop stops with 'rig lost',
    having sent the safe torques (0 N m within each joint's limits) for each timeout."""
    from proxsmc.rig.emulator import RigFaults

    sc = scenario_from_dict(_arm_tables(controller__proxy="box", simulation__duration=0.5))
    srv, th = _serve(sc, faults=RigFaults(silent_after=0.05), idle=3.0)
    res = proxsmc.run(sc, rig=srv.address, timeout=0.05, max_timeouts=3)
    srv.stop()
    th.join(10)
    assert res.status == "rig lost" and res.stats["timeouts"] == 3
    assert res.stats["safe_sent"] >= 3
    last = [u for seq, u, _ in srv.stats.commands][-3:]
    assert all(np.array_equal(u, [0.0, 0.0]) for u in last)
    assert res.stats["samples"] == 50  # samples 0 .. 49 came (t < 0.05 s)


def test_a_robot_in_real_time_against_its_rig():
    """A short real-time run on this (shared, loaded) machine: it completes, every answered
    sample has finite torques; no timing figure is asserted."""
    sc = scenario_from_dict(_arm_tables(controller__proxy="box", simulation__duration=0.3))
    srv, th = _serve(sc, realtime=True, privileges=False)
    res = proxsmc.run(sc, rig=srv.address, realtime=True, privileges=False, timeout=1.0)
    th.join(10)
    s = res.stats
    assert res.status == "completed" and s["mode"] == "realtime"
    assert s["samples"] >= 50 and s["samples"] + s["skipped_periods"] >= 50  # of 301
    got = np.isfinite(res.data["seq"])
    assert got.sum() == s["samples"]
    assert np.all(np.isfinite(res["u"][got])) and np.nanmax(np.abs(res["q_meas"])) < 3.0


def test_cli_rig_and_run_of_a_robot_in_processes(tmp_path):
    import socket

    pd = pytest.importorskip("pandas")
    sc = scenario_from_dict(_arm_tables(controller__proxy="box", simulation__duration=0.1))
    path = tmp_path / "arm.toml"
    path.write_text(sc.to_toml())
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    exe = [str(Path(sys.executable).with_name("proxsmc"))]
    rig = subprocess.Popen([*exe, "rig", str(path), "--listen", f"127.0.0.1:{port}", "--idle",
                            "30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = rig.stdout.readline()
        assert "lockstep on 127.0.0.1" in line, rig.stderr.read()
        out = subprocess.run([*exe, "run", str(path), "--rig", f"127.0.0.1:{port}", "--out",
                              str(tmp_path / "run")], capture_output=True, text=True,
                             timeout=120)
        assert out.returncode == 0, out.stderr
        assert rig.wait(timeout=30) == 0
    finally:
        if rig.poll() is None:
            rig.kill()
            rig.wait()
    log = pd.read_parquet(tmp_path / "run" / "log.parquet")
    sim = proxsmc.simulate(sc)
    for i in (1, 2):
        assert np.array_equal(log[f"u_{i}"].to_numpy(), sim[f"u_{i}"])
    doc = json.loads((tmp_path / "run" / "run.json").read_text())
    assert doc["status"] == "completed" and doc["metrics"]["rmse_1"] == sim.metrics["rmse_1"]


def test_a_sweep_over_the_plant_and_the_model_of_the_same_link_gives_each_run_its_model():
    """plant.m2 also sets the model's m2 unless the model sets it: varied with model.m2, in
    either order, every row is that pair's own simulate (before the fix the first key of
    the sweep overwrote the model's value when it came second)."""
    from proxsmc.batch import sweep

    sc = scenario_from_dict(_arm_tables(simulation__duration=0.1))
    df = sweep(sc, {"model.m2": ("grid", [1.0, 1.2]), "plant.m2": ("grid", [0.8, 1.4])})
    for i in range(len(df)):
        pair = {"plant.m2": float(df["plant.m2"].iat[i]), "model.m2": float(df["model.m2"].iat[i])}
        assert df["rmse"].iat[i] == proxsmc.simulate(sc.with_values(pair)).metrics["rmse"]


# -- the specialized joint kernels and the sweep's lanes ----------------------------------------
def _same_bits(a, b) -> bool:
    return np.array_equal(np.asarray(a).view(np.uint64), np.asarray(b).view(np.uint64))


@pytest.mark.parametrize("sc", [
    pytest.param(lambda: load_scenario("arm2-recovery"), id="epsmc-ball"),
    pytest.param(lambda: scenario_from_dict(_arm_tables(
        controller__type="pid", controller__proxy=None, controller__KP=400.0,
        controller__KI=400.0, controller__KD=20.0, controller__H=None,
        controller__Gamma=None, disturbance__type="sine", disturbance__amplitude=[2.0, -1.0],
        disturbance__frequency=2.0, sensor__velocity=["true", "difference"],
        sensor__noise_q=1e-4, faults__quantization={"start": 0.0, "step": 1.5e-3},
        faults__dropout={"start": 0.2, "duration": 0.01})),
        id="pid-torque-disturbed-faults-two-velocities"),
])
def test_a_specialized_joint_kernel_gives_the_generic_kernels_bits(sc):
    """A run's specialized kernel (its key's codes, features and n compiled as constants:
    proxsmc.engine.specialize.module_for) records the same bits as the generic kernel, which
    reads them from its arguments; the key says what the run has."""
    from proxsmc.engine.specialize import module_for

    sc = sc()
    run = sc.run()
    key = run.kernel_key()
    mod = module_for(key)
    assert mod.SPECIAL and mod.K_N == 2 and mod.K_CTYPE == run.law.ctype
    assert key.noise == (run.arrays()["NZ"].shape[2] > 0)
    assert key.ball == (run.proxy == "ball") and key.through_model == run.through_model
    generic, special = _loop_args(sc), _loop_args(sc)
    assert LJ.joint_loop(*generic) == mod.joint_loop(*special)
    assert _same_bits(generic[-1], special[-1])
    assert np.isfinite(special[-1][:, LJ.J_U]).all()


def _sweep_rows_equal_simulate(sc, key, values):
    from proxsmc.batch import sweep

    df = sweep(sc, {key: ("grid", values)})
    assert list(df[key]) == values
    for i, v in enumerate(values):
        one = proxsmc.simulate(sc.with_values({key: v}))
        assert set(one.metrics) <= set(df.columns)
        for k, m in one.metrics.items():
            got = df[k].iat[i]
            assert got == m or (math.isnan(m) and math.isnan(got)), (v, k, got, m)
    return df


@pytest.mark.parametrize("mode", ["generic", "specialized", "python"])
def test_the_sweeps_lanes_give_each_run_the_metrics_of_its_own_simulate(monkeypatch, mode):
    """proxsmc.engine.joints.joint_lanes (the runs of a sweep reduced to metrics as they go,
    no record kept) gives each run the metrics of its own simulate, bit for bit: in the
    generic and the specialized kernel and interpreted; with runs patched by the plan
    (plant.m2) and runs built from the scenario (a reference's amplitude), and with runs of
    two kernels in one chunk (the proxy box or ball: two lane groups, the rows in order; not
    specialized, where it would compile a second kernel)."""
    from proxsmc.engine import specialize, tier

    if mode == "python":
        monkeypatch.setattr(tier, "MODE", "python")
    else:
        monkeypatch.setattr(specialize, "KERNELS", mode)
    sc = scenario_from_dict(_arm_tables(simulation__duration=0.3,
                                        reference__type="sine", reference__value=None,
                                        reference__amplitude=[0.5, 0.4],
                                        reference__offset=[0.3, 0.6],
                                        reference__frequency=0.5, simulation__q0=[0.2, 0.7]))
    df = _sweep_rows_equal_simulate(sc, "plant.m2", [0.8, 1.1, 1.6])
    assert len(set(df["rmse"])) == 3 and np.isfinite(df["tip_max_error"]).all()
    _sweep_rows_equal_simulate(sc, "reference.frequency", [0.3, 0.9])
    if mode == "specialized":
        return
    df = _sweep_rows_equal_simulate(sc, "controller.proxy", ["ball", "box", "ball"])
    assert df["rmse"].iat[0] == df["rmse"].iat[2] != df["rmse"].iat[1]


@pytest.mark.parametrize("mode", ["generic", "python"])
def test_a_sweep_as_lanes_with_noise_faults_and_a_disturbance_gives_each_runs_metrics(
        monkeypatch, mode):
    """The lanes of a patched key (plant.m2) share the base run's noise, fault windows and
    disturbance, as the runs of the plan do: each run's metrics are its own simulate's, bit
    for bit, with encoder noise and Levant's differentiator, a dropout and a sine torque."""
    from proxsmc.engine import specialize, tier

    if mode == "python":
        monkeypatch.setattr(tier, "MODE", "python")
    else:
        monkeypatch.setattr(specialize, "KERNELS", mode)
    sc = scenario_from_dict(_arm_tables(
        simulation__duration=0.2, sensor__velocity="levant", sensor__L=[300.0, 500.0],
        sensor__noise_q=1e-4, sensor__noise_qdot=1e-3, sensor__seed=3,
        faults__dropout={"start": 0.05, "duration": 0.02},
        disturbance__type="sine", disturbance__amplitude=[2.0, -1.0],
        disturbance__frequency=2.0))
    from proxsmc import robot

    real, took = robot.lane_rows, []
    monkeypatch.setattr(robot, "lane_rows", lambda *a, **k: took.append(real(*a, **k))
                        or took[-1])
    df = _sweep_rows_equal_simulate(sc, "plant.m2", [0.8, 1.4])
    assert took and all(t is not None for t in took)  # (the lanes ran it)
    assert df["rmse"].iat[0] != df["rmse"].iat[1]


def test_a_plans_lanes_are_its_runs_arrays_stacked_and_refuse_what_they_cannot_run():
    """proxsmc.batch.joints.JointPlan.lanes (a chunk's runs as the base run's arrays stacked,
    the varied values written as a column) holds, row by row, the arrays of the runs
    JointPlan.runs makes; a key that builds its runs gives no lanes, and rows whose kernel
    keys differ (an estimator per row) are refused by robot.lane_key, so that the sweep takes
    its run-by-run path (robot.lane_rows: None)."""
    from proxsmc.batch.joints import JointPlan
    from proxsmc.robot import lane_key, lane_rows

    sc = scenario_from_dict(_arm_tables(simulation__duration=0.05))
    plan = JointPlan(sc, {"plant.m2": [0.7, 1.7, 1.1], "reference.value": [0.1, 0.2, 0.3]})
    values = {"plant.m2": np.array([0.8, 1.3, 1.6])}
    A = plan.lanes(values, 3)
    runs = plan.runs(values, 3)
    for name in ("pp", "mp", "C", "x0", "ulo", "uhi", "DP", "vel", "SP", "FP"):
        for b, (_, a) in enumerate(runs):
            assert np.array_equal(A[name][b], a[name], equal_nan=True), name
    assert np.array_equal(A["R"][A["ri"][2]], runs[2][1]["R"])
    assert A["pp"][:, 1].tolist() == [0.8, 1.3, 1.6]
    assert plan.lanes({"reference.value": np.array([0.1, 0.2])}, 2) is None
    key = lane_key(plan.base, A)
    assert key == plan.base.kernel_key(runs[0][1])
    mixed = {**A, "C": A["C"].copy()}
    mixed["C"][1, :, L.X_EST] = L.EST_TDE
    assert lane_key(plan.base, mixed) is None and lane_rows(plan.base, mixed) is None


def test_the_tip_error_is_the_largest_distance_of_the_end_effectors_at_every_sample():
    """tip_max_error (its bound skips the samples that cannot beat the largest so far) is
    the maximum over every sample of the distance between the end effector at q and at q_d,
    computed here from the recorded trajectory with the arm's own forward kinematics."""
    for sc in (load_scenario("arm2-recovery"),
               # (torques too weak to hold the arm: it falls, its error grows at every sample)
               scenario_from_dict(_arm_tables(plant__l1=0.7, plant__lc1=0.3,
                                              plant__u_min=[-2.0, -1.0],
                                              plant__u_max=[2.0, 1.0]))):
        res = proxsmc.simulate(sc)
        arm = sc.run().plant
        d = arm.tips(res["q"]) - arm.tips(res["qd"])
        assert res.metrics["tip_max_error"] == np.max(np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2))


def test_the_arms_tip_bound_never_skips_a_distance_above_the_floor():
    """The arm's tip error (proxsmc.plants.arm2.arm2_tip_law) returns the distance itself,
    the same bits as without its bound, whenever that distance exceeds the floor; it skips
    (returns less than the floor) only below it.  Random states, and the tightest case of
    the bound (the links aligned, a small error of q1 alone: the bound exceeds the distance
    by a relative e^2 / 24 only), the floor just below the distance."""
    from proxsmc._jit import py
    from proxsmc.plants.arm2 import arm2_tip, arm2_tip_law

    law = py(arm2_tip_law)
    pp = proxsmc.plants.Arm2(l1=0.7, lc1=0.3).to_array()
    rng = np.random.default_rng(7)

    def distance(q, qd):
        (x, y), (xd, yd) = arm2_tip(q[0], q[1], pp), arm2_tip(qd[0], qd[1], pp)
        dx, dy = x - xd, y - yd  # (Python's ** 2 may differ from dx * dx by an ulp)
        return math.sqrt(dx * dx + dy * dy)

    cases = [(rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)) for _ in range(200)]
    cases += [(np.array([0.4 + e, 0.0]), np.array([0.4, 0.0])) for e in (1e-3, 1e-6, -2e-4)]
    for q, qd in cases:
        d = distance(q, qd)
        for floor in (-1.0, 0.0, d * (1 - 1e-12), d * 0.5, d * 2.0):
            got = law(pp, q, qd, floor)
            if d > floor:
                assert got == d, (q, qd, floor)
            else:
                assert got <= floor or got == d
