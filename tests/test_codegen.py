"""C export: the generated C controller, compiled with the system compiler, reproduces the
Python controller of a logged run to 1e-12 (relative), for every controller type and every
built-in model; the comparison is sharp enough to see a parameter off by 1e-9."""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import numpy as np
import pytest

import proxsmc
from proxsmc.codegen import CFLAGS, compile_harness, export_c, generate_c
from proxsmc.engine.controllers import SIGNALS

CC = shutil.which(os.environ.get("CC") or "cc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on PATH")

RTOL = 1e-12
DURATION = 0.5
INPUTS = ("t", "q_meas", "qdot_meas", "qd", "qd_dot", "qd_ddot")

# gains of the non-default controllers on the shipped example of each built-in plant
GAINS = {
    "pma-tracking": {
        "psmc": dict(KP=40000.0, KI=1e5, KD=400.0, H=0.05, F=20.0),
        "smc": dict(H=5.0, Gamma=2.0),
        "smc-bl": dict(H=5.0, Gamma=20.0, phi=0.01),
        "pid": dict(KP=2e5, KI=1e6, KD=2000.0, u0=400.0),
        "stsmc": dict(H=20.0, k1=20.0, k2=400.0)},
    "pendulum-tracking": {
        "psmc": dict(KP=10000.0, KI=0.0, KD=200.0, H=0.1, F=20.0),
        "smc": dict(H=10.0, Gamma=5.0),
        "smc-bl": dict(H=10.0, Gamma=20.0, phi=0.1),
        "pid": dict(KP=200.0, KI=100.0, KD=10.0),
        "stsmc": dict(H=10.0, k1=5.0, k2=50.0)},
    "maglev-regulation": {
        "psmc": dict(KP=40000.0, KI=0.0, KD=400.0, H=0.1, F=5.0),
        "smc": dict(H=10.0, Gamma=1.0),
        "smc-bl": dict(H=10.0, Gamma=5.0, phi=0.01),
        "pid": dict(KP=100.0, KI=0.0, KD=1.0, u0=0.49),  # cannot hold it: refused samples
        "stsmc": dict(H=10.0, k1=2.0, k2=20.0)},
    "msd-tracking": {
        "psmc": dict(KP=2000.0, KI=500.0, KD=50.0, H=0.05, F=20.0, output="force"),
        "smc": dict(H=10.0, Gamma=2.0),
        "smc-bl": dict(H=10.0, Gamma=20.0, phi=0.05),
        "pid": dict(KP=500.0, KI=200.0, KD=20.0),
        "stsmc": dict(H=10.0, k1=5.0, k2=50.0)},
}
RBF = dict(estimator="rbf", rbf_v_max=0.01, rbf_gain=1e4, rbf_w_max=50.0, rbf_q_min=0.0325,
           rbf_q_max=0.0365)
CASES = [(name, ctype) for name in GAINS for ctype in ("epsmc", *GAINS[name])]


def scenario(name, ctype="epsmc", **extra):
    sc = proxsmc.load_scenario(name).with_values({"simulation.duration": DURATION})
    if ctype != "epsmc" or extra:
        gains = dict(GAINS[name][ctype]) if ctype != "epsmc" else {
            k: v for k, v in sc.tables["controller"].items() if k != "type"}
        gains.update(extra)
        gains.setdefault("T", 0.001)
        sc = sc.with_controller(ctype, **gains)
    return sc


def run_c(controller, rows, tmp_path, prefix="psmc"):
    """Export, compile with the spec's flags, feed the measurement rows, parse the output."""
    export_c(controller, tmp_path, prefix=prefix)
    exe = compile_harness(tmp_path, prefix=prefix, cc=CC)
    text = "\n".join(",".join(repr(float(x)) for x in row) for row in rows)
    out = subprocess.run([str(exe)], input="t,q,qdot,qd,qd_dot,qd_ddot\n" + text + "\n",
                         capture_output=True, text=True, check=True).stdout.splitlines()
    assert out[0] == "u," + ",".join(SIGNALS)
    return np.array([[float(x) for x in line.split(",")] for line in out[1:]])


def logged(sc):
    """The measurement sequence of a simulated run and the Python outputs (u, signals)."""
    res = proxsmc.simulate(sc)
    rows = np.column_stack([res[c] for c in INPUTS])
    expected = np.column_stack([res[c] for c in ("u", *SIGNALS)])
    return res, rows, expected


def worst_rel(got, expected):
    """Largest difference per column relative to the column's largest |value|; NaN must
    match NaN (a signal the law does not have)."""
    assert got.shape == expected.shape
    worst = 0.0
    for j in range(expected.shape[1]):
        g, e = got[:, j], expected[:, j]
        assert np.array_equal(np.isnan(g), np.isnan(e)), f"NaN pattern differs in column {j}"
        ok = ~np.isnan(e)
        if ok.any():
            scale = max(np.max(np.abs(e[ok])), 1e-300)
            worst = max(worst, float(np.max(np.abs(g[ok] - e[ok])) / scale))
    return worst


@pytest.mark.parametrize("name,ctype", CASES)
def test_c_matches_python_over_a_logged_run(name, ctype, tmp_path):
    sc = scenario(name, ctype)
    assert sc.plant.u_min == sc.model.u_min and sc.plant.u_max == sc.model.u_max
    res, rows, expected = logged(sc)
    got = run_c(sc.controller, rows, tmp_path)
    err = worst_rel(got, expected)
    assert err <= RTOL, f"{name}/{ctype}: C differs from Python by {err:.3g} (relative)"


VARIANTS = {
    # branch exercised: (scenario, controller, extra gains, extra tables, check on the log)
    "proxy-mass": ("msd-tracking", "epsmc", dict(m_p=0.01), {},
                   lambda r: np.isfinite(r["p"]).all()),
    "b-clamped": ("maglev-regulation", "epsmc", dict(b_min=30.0), {},
                  lambda r: np.nansum(r["b_clamped"]) > 0),
    "saturating": ("pma-step", "epsmc", {}, {}, lambda r: np.nansum(r["saturated"]) > 0),
    "safe-on-invalid": ("maglev-regulation", "pid", dict(on_invalid="safe"), {},
                        lambda r: np.nansum(r["invalid"]) > 0),
    "dropouts-noise-diff": ("pendulum-tracking", "epsmc", {},
                            {"sensor.noise_q": 1e-4, "sensor.velocity": "difference",
                             "faults.dropout": {"start": 0.1, "duration": 0.1,
                                                "probability": 0.5}},
                            lambda r: np.nansum(r["invalid"]) > 0),
    "psmc-force-coupling-bound": ("msd-tracking", "psmc", dict(F=2.0), {},
                                  lambda r: np.nanmax(np.abs(r["coupling"])) == 2.0),
    "stsmc-explicit": ("pma-tracking", "stsmc", dict(discretization="explicit"), {},
                       lambda r: np.ptp(r["w"]) > 0),
    "stsmc-anti-windup": ("pma-step", "stsmc", dict(H=20.0, k1=20.0, k2=4000.0), {},
                          lambda r: np.nansum(r["u_cmd"] > 600.0) > 0),
    "stsmc-p-cutoff": ("pma-tracking", "stsmc", dict(p_cutoff=5.0), {},
                       lambda r: np.ptp(r["w"]) > 0),
    "stsmc-dropouts": ("pendulum-tracking", "stsmc", {},
                       {"faults.dropout": {"start": 0.1, "duration": 0.1, "probability": 0.5}},
                       lambda r: np.nansum(r["invalid"]) > 0),
    "tde-lowpass": ("pma-tracking", "epsmc", dict(estimator="tde", tde_cutoff=50.0), {},
                    lambda r: np.all(np.isfinite(r["f_hat"]))),
    "tde-constant-b-dropouts": ("pendulum-tracking", "smc", dict(estimator="tde", b_bar=3.0),
                                {"sensor.noise_q": 1e-4, "sensor.velocity": "difference",
                                 "faults.dropout": {"start": 0.1, "duration": 0.1,
                                                    "probability": 0.5}},
                                lambda r: np.nansum(r["invalid"]) > 0),
    "rbf-projection": ("pma-tracking", "epsmc", dict(RBF, rbf_w_max=0.5), {},
                       lambda r: np.nanmax(r["w_norm"]) == 0.5),
    "rbf-single-centre-default-range": ("pma-tracking", "smc-bl",
                                        dict(RBF, rbf_nq=1, rbf_nv=2, rbf_q_min=None,
                                             rbf_q_max=None), {},
                                        lambda r: np.nanmax(r["w_norm"]) > 0),
    "rbf-psmc": ("pma-tracking", "psmc", dict(RBF, rbf_nq=5, rbf_nv=3), {},
                 lambda r: np.nanmax(r["w_norm"]) > 0),
    "rbf-stsmc-no-prior": ("pma-tracking", "stsmc", dict(RBF, rbf_prior="none", b_bar=0.04,
                                                          rbf_w_max=40.0), {},
                           lambda r: np.nanmax(r["w_norm"]) > 0),
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_c_matches_python_on_every_branch(variant, tmp_path):
    name, ctype, gains, tables, exercised = VARIANTS[variant]
    if name == "pma-step":
        sc = proxsmc.load_scenario(name).with_values({"simulation.duration": DURATION})
        if ctype != "epsmc":
            sc = sc.with_controller(ctype, T=0.001, **gains)
    else:
        sc = scenario(name, ctype, **gains)
    if tables:
        sc = sc.with_values(tables)
    res, rows, expected = logged(sc)
    assert exercised(res), f"{variant}: the run does not exercise its branch"
    err = worst_rel(run_c(sc.controller, rows, tmp_path), expected)
    assert err <= RTOL, f"{variant}: C differs from Python by {err:.3g} (relative)"


def test_a_model_parameter_off_by_1e9_is_detected(tmp_path):
    sc = scenario("pma-tracking")
    _, rows, expected = logged(sc)
    model = sc.controller.model
    wrong = sc.controller.with_model(model.replace(mass=model.mass * (1 + 1e-9)))
    assert worst_rel(run_c(wrong, rows, tmp_path), expected) > RTOL


def test_c_matches_the_python_class_on_a_replayed_sequence(tmp_path):
    """Against Controller.step directly (not the simulator), with a custom prefix."""
    sc = scenario("pendulum-tracking", "smc-bl")
    ctrl = sc.controller
    t = np.arange(200) * ctrl.T
    rows = np.column_stack([t, 0.3 * np.sin(7 * t), 2.1 * np.cos(7 * t), np.sin(3 * t),
                            3 * np.cos(3 * t), -9 * np.sin(3 * t)])
    ctrl.reset(rows[0, 1], rows[0, 2])
    expected = []
    for r in rows:
        u = ctrl.step(*r)
        expected.append([u, *ctrl.signals.values()])
    got = run_c(ctrl, rows, tmp_path, prefix="joint_ctrl")
    assert worst_rel(got, np.array(expected)) <= RTOL


def test_generated_code_is_self_contained():
    files = generate_c(scenario("pma-tracking", "psmc").controller, prefix="psmc")
    lib = files["psmc.h"] + files["psmc.c"]
    assert set(re.findall(r"#include\s+(\S+)", lib)) == {"<math.h>", '"psmc.h"'}
    for word in ("malloc", "calloc", "realloc", "free(", "static double psmc_state"):
        assert word not in lib
    assert "-std=c99" in CFLAGS and "-Werror" in CFLAGS and "-pedantic" in CFLAGS


def test_user_models_and_bad_prefixes_are_refused():
    plant = proxsmc.CallablePlant(f_func=lambda q, v, t: 0.0, b_func=lambda q, v, t: 1.0,
                                  u_min=-1.0, u_max=1.0)
    ctrl = proxsmc.PID(T=0.01, KP=1.0).with_model(plant)
    with pytest.raises(proxsmc.ParameterError, match="cannot be exported"):
        generate_c(ctrl)
    ok = scenario("msd-tracking").controller
    for bad in ("Psmc", "9x", "a-b", "x" * 40, ""):
        with pytest.raises(proxsmc.ParameterError, match="prefix"):
            generate_c(ok, prefix=bad)


def test_cli_export_c(tmp_path, capsys):
    from proxsmc.cli import main

    path = tmp_path / "sc.toml"
    path.write_text(scenario("msd-tracking", "pid").to_toml())
    assert main(["export-c", str(path), "--out", str(tmp_path / "c"), "--prefix", "msd"]) == 0
    printed = capsys.readouterr().out
    for name in ("msd.h", "msd.c", "msd_harness.c"):
        assert (tmp_path / "c" / name).is_file() and name in printed
    compile_harness(tmp_path / "c", prefix="msd", cc=CC)
    assert main(["export-c", str(path), "--out", str(tmp_path / "d"), "--prefix", "9"]) == 2
    assert main(["export-c", str(tmp_path / "none.toml"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("proxsmc export-c: error:") for line in err)
