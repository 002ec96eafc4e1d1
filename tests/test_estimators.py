"""Estimators of f + d (``estimator = "tde" | "rbf"``) against independent oracles.

- a hand-written reference of each update (numpy, from the equations of the issue and of
  docs/model-free.md, not calling the law) replayed over random measurement sequences;
- analytic cases: the time-delay estimate is exact for a constant f + d with b_bar = b; the
  RBF estimate converges on a plant whose f the network represents exactly;
- bounded output at every sample for every model-based law with each estimator, weights
  inside the projection radius at every sample;
- the TDE condition warned about, bad keys refused, and the default estimator unchanged.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import proxsmc
from proxsmc import (
    EPSMC,
    PID,
    PMA,
    PSMC,
    SMC,
    STSMC,
    CallablePlant,
    MassSpringDamper,
    ParameterError,
    Sine,
    SMCBoundaryLayer,
    simulate,
)
from proxsmc.controllers import EstimatorWarning
from proxsmc.engine import controllers as L

T = 1e-3
PLANT = PMA.from_preset("reynolds2003", mass=10.0)
MODEL = PLANT.replace(mass=7.0)
REF = Sine(amplitude=0.002, frequency=0.5, offset=0.0345)
RBF = dict(rbf_v_max=0.01, rbf_gain=1e4, rbf_w_max=50.0, rbf_q_min=0.0325, rbf_q_max=0.0365)


def _sequence(seed, n, q0=0.0345):
    """A random but smooth measurement + reference sequence (t, q, v, qd, qd', qd'')."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * T
    q = q0 + 0.001 * np.sin(3.0 * t + rng.uniform(0, 6)) + 1e-5 * rng.standard_normal(n)
    v = 0.003 * np.cos(3.0 * t) + 1e-3 * rng.standard_normal(n)
    qd = q0 + 0.0012 * np.sin(2.0 * t)
    return np.column_stack([t, q, v, qd, 0.0024 * np.cos(2.0 * t), -0.0048 * np.sin(2.0 * t)])


def _replay(ctrl, rows):
    ctrl.reset(rows[0, 1], rows[0, 2])
    out = {k: np.empty(len(rows)) for k in ("u", *L.SIGNALS)}
    for k, r in enumerate(rows):
        out["u"][k] = ctrl.step(*(float(x) for x in r))
        for name, value in ctrl.signals.items():
            out[name][k] = value
    return out


# ---------------------------------------------------------------------------------------
# time-delay estimation

@pytest.mark.parametrize("cutoff", [None, 30.0])
@pytest.mark.parametrize("b_bar", [None, 0.04])
def test_tde_equals_the_hand_written_reference(cutoff, b_bar):
    rows = _sequence(1, 400)
    ctrl = EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, estimator="tde", b_bar=b_bar,
                 tde_cutoff=cutoff, model=MODEL)
    log = _replay(ctrl, rows)
    a = 0.0 if cutoff is None else 1.0 - math.exp(-2.0 * math.pi * cutoff * T)
    f_ref = np.empty(len(rows))
    for k, (_, q, v, *_rest) in enumerate(rows):
        f_model, b_model = MODEL.fb(q, v)
        bb = b_model if b_bar is None else b_bar
        assert log["b_hat"][k] == pytest.approx(bb, rel=1e-15)
        if k == 0:
            f_ref[k] = f_model  # no samples k-1 yet: the model's f
            continue
        raw = (v - rows[k - 1, 2]) / T - bb * log["u"][k - 1]
        f_ref[k] = raw if cutoff is None else f_ref[k - 1] + a * (raw - f_ref[k - 1])
    np.testing.assert_allclose(log["f_hat"], f_ref, rtol=1e-9, atol=1e-9)
    # and the law uses it: eq. (6) with the estimate and b_bar
    h = 5.0
    u_cmd = (log["coupling"] - log["f_hat"] - h * rows[:, 2] + h * rows[:, 4] + rows[:, 5]) \
        / log["b_hat"]
    np.testing.assert_allclose(log["u_cmd"], u_cmd, rtol=1e-9)


def test_tde_holds_its_estimate_over_a_refused_sample():
    rows = _sequence(2, 8)
    rows[4, 1] = math.nan
    ctrl = SMC(T=T, H=20.0, Gamma=2.0, estimator="tde", model=MODEL)
    log = _replay(ctrl, rows)
    assert log["invalid"][4] == 1.0
    assert log["f_hat"][5] == log["f_hat"][3]  # no samples k-1 after the refused one: held
    raw = (rows[6, 2] - rows[5, 2]) / T - log["b_hat"][6] * log["u"][5]
    assert log["f_hat"][6] == pytest.approx(raw, rel=1e-12)


@pytest.mark.parametrize("law", ["epsmc", "smc-bl", "stsmc"])
def test_tde_is_exact_for_a_constant_f_with_b_bar_equal_to_b(law):
    """q'' = d + u/m (a free mass, constant disturbance d): f + d = d, and with b_bar = 1/m the
    estimate (v_k - v_{k-1})/T - b_bar u_{k-1} is d at every sample after the first."""
    plant = MassSpringDamper(m=2.0, c=0.0, k=0.0)
    d = 0.7
    ctrls = {"epsmc": EPSMC(T=T, KP=400.0, KD=40.0, H=5.0, Gamma=20.0, estimator="tde"),
             "smc-bl": SMCBoundaryLayer(T=T, H=5.0, Gamma=2.0, phi=0.05, estimator="tde"),
             "stsmc": STSMC(T=T, H=5.0, k1=2.0, k2=20.0, estimator="tde")}
    ref = Sine(amplitude=0.1, frequency=1.0, offset=0.05)
    dist = proxsmc.ConstantDisturbance(value=d)
    r = simulate(plant, ctrls[law], ref, duration=1.0, disturbance=dist)
    np.testing.assert_allclose(r["f_hat"][1:], d, rtol=1e-7)
    assert r["f_hat"][0] == 0.0  # the model's f at rest
    # a wrong b_bar is not exact (the check can fail)
    wrong = simulate(plant, ctrls[law].replace(b_bar=0.8), ref, duration=1.0, disturbance=dist)
    assert np.max(np.abs(wrong["f_hat"][1:] - d)) > 1e-3


def test_tde_condition_is_warned_about():
    with pytest.warns(EstimatorWarning, match="b / b_bar"):
        EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, estimator="tde", b_bar=0.01,
              model=MODEL)  # b_model / b_bar ~ 3-5 over the operating range
    with warnings.catch_warnings():
        warnings.simplefilter("error", EstimatorWarning)
        EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, estimator="tde", b_bar=0.04,
              model=MODEL)
        sc = proxsmc.load_scenario("pma-tracking").with_values(
            {"controller.estimator": "tde", "model.mass": 7.0})  # b / b_bar = 0.7
    with pytest.warns(EstimatorWarning, match="the plant"):
        sc.with_values({"model.mass": 25.0})  # b / b_bar = 2.5 for the true 10 kg plant


# ---------------------------------------------------------------------------------------
# RBF network

def _axis(lo, hi, n, width):
    """Centres and width along one axis: n points from lo to hi, width x spacing; one centre:
    the middle, width x the span."""
    if n == 1:
        return np.array([0.5 * (lo + hi)]), width * (hi - lo)
    return np.linspace(lo, hi, n), width * (hi - lo) / (n - 1)


def _basis(q, v, c):
    """numpy: the Gaussian grid of docs/model-free.md."""
    cq, wq = _axis(c["qlo"], c["qhi"], int(c["nq"]), c["width"])
    cv, wv = _axis(-c["vmax"], c["vmax"], int(c["nv"]), c["width"])
    return np.exp(-0.5 * ((q - cq[:, None]) / wq) ** 2 - 0.5 * ((v - cv[None, :]) / wv) ** 2)


@pytest.mark.parametrize("prior,w_max,nq,nv", [("model", 50.0, 4, 3), ("none", 50.0, 4, 3),
                                               ("model", 0.02, 4, 3), ("model", 50.0, 1, 2)])
def test_rbf_equals_the_hand_written_reference(prior, w_max, nq, nv):
    rows = _sequence(3, 300)
    rbf = dict(RBF, rbf_w_max=w_max, rbf_nq=nq, rbf_nv=nv, rbf_width=1.5, rbf_prior=prior)
    ctrl = EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, estimator="rbf", model=MODEL, **rbf)
    log = _replay(ctrl, rows)
    c = dict(nq=nq, nv=nv, qlo=0.0325, qhi=0.0365, vmax=0.01, width=1.5)
    W = np.zeros((nq, nv))
    projected = 0
    for k, (_, q, v, qd, qd_d, _) in enumerate(rows):
        phi = _basis(q, v, c)
        sigma = qd_d - v + 5.0 * (qd - q)  # eq. (3)
        W = W - T * 1e4 * sigma * phi
        n = np.linalg.norm(W)
        if n > w_max:
            W *= w_max / n
            projected += 1
        f_ref = (MODEL.fb(q, v)[0] if prior == "model" else 0.0) + np.sum(W * phi)
        assert log["f_hat"][k] == pytest.approx(f_ref, rel=1e-9, abs=1e-9)
        assert log["w_norm"][k] == pytest.approx(np.linalg.norm(W), rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(ctrl.rbf_weights, W, rtol=1e-9, atol=1e-12)
    assert (projected > 10) == (w_max < 1.0)  # the small radius is active


@pytest.mark.parametrize("law", ["epsmc", "psmc"])
def test_rbf_adapts_on_the_law_s_sliding_variable(law):
    """psmc: slope 1/H; and the default centre range: the model's operating range."""
    rows = _sequence(4, 50)
    rbf = {k: v for k, v in RBF.items() if k not in ("rbf_q_min", "rbf_q_max")}
    if law == "psmc":
        ctrl = PSMC(T=T, KP=4e4, KI=1e5, KD=400.0, H=0.05, F=20.0, estimator="rbf",
                    model=MODEL, **rbf)
    else:
        ctrl = EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, estimator="rbf", model=MODEL,
                     **rbf)
    _replay(ctrl, rows)
    lo, hi = MODEL.operating_range()
    c = dict(nq=7, nv=7, qlo=lo, qhi=hi, vmax=0.01, width=1.0)
    W = np.zeros((7, 7))
    for _, q, v, qd, qd_d, _ in rows:
        sigma = qd_d - v + ((qd - q) / 0.05 if law == "psmc" else 5.0 * (qd - q))
        W = W - T * 1e4 * sigma * _basis(q, v, c)
    np.testing.assert_allclose(ctrl.rbf_weights, W, rtol=1e-9, atol=1e-12)


def test_rbf_estimate_converges_on_a_representable_plant():
    """q'' = W*' phi(q, q') + u with the network's own basis (3 x 3, widths 1.5 spacings):
    the error f_hat - f along the run falls from the first second's to 2 % of |f|, and keeps
    falling."""
    c = dict(nq=3, nv=3, qlo=-0.1, qhi=0.1, vmax=0.6, width=1.5)
    w_star = np.random.default_rng(7).uniform(-3.0, 3.0, (3, 3))

    def f_true(q, v, t=0.0):
        return float(np.sum(w_star * _basis(q, v, c)))

    plant = CallablePlant(f_func=f_true, b_func=lambda q, v, t: 1.0, u_min=-1e3, u_max=1e3)
    ctrl = EPSMC(T=T, KP=400.0, KD=40.0, H=5.0, Gamma=50.0, estimator="rbf", rbf_prior="none",
                 b_bar=1.0, rbf_nq=3, rbf_nv=3, rbf_q_min=-0.1, rbf_q_max=0.1, rbf_v_max=0.6,
                 rbf_width=1.5, rbf_gain=1000.0, rbf_w_max=100.0)
    r = simulate(plant, ctrl, Sine(amplitude=0.08, frequency=1.0), duration=6.0, q0=0.0)
    f = np.array([f_true(q, v) for q, v in zip(r["q"], r["qdot"], strict=True)])
    err = r["f_hat"] - f

    def rms(k0):
        return float(np.sqrt(np.mean(err[k0:k0 + 1000] ** 2)))

    scale = float(np.sqrt(np.mean(f ** 2)))
    assert rms(5000) < 0.02 * scale
    assert rms(5000) < 0.1 * rms(0) and rms(5000) < 0.8 * rms(1000)
    assert np.all(r["w_norm"] <= 100.0)
    # an estimator that does not adapt (gain 0) stays wrong: the check can fail
    frozen = simulate(plant, ctrl.replace(rbf_gain=0.0), Sine(amplitude=0.08, frequency=1.0),
                      duration=1.0, q0=0.0)
    f0 = np.array([f_true(q, v) for q, v in zip(frozen["q"], frozen["qdot"], strict=True)])
    assert np.sqrt(np.mean((frozen["f_hat"] - f0) ** 2)) > 0.5 * scale


# ---------------------------------------------------------------------------------------
# every model-based law with each estimator, closed loop

LAWS = {
    "epsmc": EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0),
    "psmc": PSMC(T=T, KP=4e4, KI=2e5, KD=400.0, H=0.05, F=20.0),
    "smc": SMC(T=T, H=20.0, Gamma=20.0),
    "smc-bl": SMCBoundaryLayer(T=T, H=20.0, Gamma=20.0, phi=0.01),
    "stsmc": STSMC(T=T, H=20.0, k1=20.0, k2=400.0),
}
ESTIMATOR_GAINS = {"tde": dict(estimator="tde", tde_cutoff=100.0),
                   "rbf": dict(estimator="rbf", **dict(RBF, rbf_w_max=3.0))}


@pytest.mark.parametrize("est", sorted(ESTIMATOR_GAINS))
@pytest.mark.parametrize("law", sorted(LAWS))
def test_bounded_output_and_weights_at_every_sample(law, est):
    ctrl = LAWS[law].replace(**ESTIMATOR_GAINS[est]).with_model(MODEL)
    dist = proxsmc.SineDisturbance(amplitude=1.0, frequency=1.7)
    r = simulate(PLANT, ctrl, REF, duration=2.0, q0=0.0345, disturbance=dist)
    for name in ("q", "qdot", "u", "f_hat", "b_hat"):
        assert np.all(np.isfinite(r[name])), name
    assert np.all((r["u"] >= PLANT.u_min) & (r["u"] <= PLANT.u_max))
    assert r.metrics["diverged"] == 0.0 and r.metrics["invalid_samples"] == 0
    if est == "rbf":
        assert np.all(r["w_norm"] <= 3.0 * (1 + 1e-12))  # = ||W|| (the reference test)


def test_default_estimator_is_the_model_bit_for_bit():
    for law, ctrl in LAWS.items():
        a = simulate(PLANT, ctrl.with_model(MODEL), REF, duration=0.5)
        b = simulate(PLANT, ctrl.replace(estimator="model").with_model(MODEL), REF,
                     duration=0.5)
        assert np.array_equal(a["u"], b["u"]), law
        assert np.array_equal(a["f_hat"], b["f_hat"], equal_nan=True), law
        f_model = np.array([MODEL.fb(q, v)[0] for q, v in zip(a["q_meas"], a["qdot_meas"],
                                                               strict=True)])
        np.testing.assert_array_equal(a["f_hat"], f_model)


# ---------------------------------------------------------------------------------------
# keys

BAD = [
    (dict(estimator="kalman"), "estimator"),
    (dict(tde_cutoff=10.0), "tde_cutoff is a parameter of estimator = 'tde'"),
    (dict(estimator="tde", rbf_gain=1.0), "rbf_gain"),
    (dict(estimator="rbf", rbf_gain=1.0, rbf_w_max=1.0), "needs rbf_v_max"),
    (dict(estimator="rbf", rbf_v_max=0.01, rbf_w_max=1.0), "needs rbf_gain"),
    (dict(estimator="rbf", rbf_v_max=0.01, rbf_gain=1.0), "needs rbf_w_max"),
    (dict(RBF, estimator="rbf", rbf_nq=8, rbf_nv=7), "rbf_nq \\* rbf_nv"),
    (dict(RBF, estimator="rbf", rbf_q_min=0.04, rbf_q_max=0.03), "rbf_q_min"),
    (dict(RBF, estimator="rbf", rbf_prior="zero"), "rbf_prior"),
    (dict(estimator="tde", b_bar=0.0), "b_bar"),
    (dict(estimator="tde", b_bar=-0.03), "b_bar"),
    (dict(estimator="tde", tde_cutoff=-1.0), "tde_cutoff"),
    (dict(b_bar=0.03), "b_bar is a parameter of estimator"),
]


@pytest.mark.parametrize("extra,word", BAD)
def test_bad_estimator_keys_are_refused(extra, word):
    sc = proxsmc.load_scenario("pma-tracking")
    gains = {k: v for k, v in sc.tables["controller"].items() if k != "type"}
    with pytest.raises(ParameterError, match=word):
        sc.with_controller("epsmc", **gains, **extra)


def test_estimators_need_a_law_that_uses_f_hat():
    sc = proxsmc.load_scenario("msd-tracking")
    with pytest.raises(ParameterError, match="output = 'model'"):
        sc.with_controller("psmc", T=T, KP=2000.0, KD=50.0, H=0.05, F=20.0, output="force",
                           estimator="tde")
    with pytest.raises(ParameterError, match="unknown key 'estimator'"):
        sc.with_controller("pid", T=T, KP=500.0, estimator="tde")


def test_sweep_runs_the_new_laws_and_estimators_as_simulate_does():
    sc = proxsmc.load_scenario("pma-tracking").with_values({"simulation.duration": 0.3})
    sc = sc.with_controller("stsmc", T=T, H=20.0, k1=20.0, k2=400.0)
    df = proxsmc.sweep(sc, {"controller.estimator": ("grid", ["model", "tde"]),
                            "controller.discretization": ("grid", ["implicit", "explicit"])})
    assert len(df) == 4
    for _, row in df.iterrows():
        one = simulate(sc.with_values({"controller.estimator": row["controller.estimator"],
                                       "controller.discretization":
                                           row["controller.discretization"]}))
        assert row["rmse"] == one.metrics["rmse"]
        assert row["tv_u_per_s"] == one.metrics["tv_u_per_s"]


def test_resolved_scenario_fills_the_rbf_defaults_and_reloads():
    sc = proxsmc.load_scenario("pma-tracking").with_values(
        {"simulation.duration": 0.2, "controller.estimator": "rbf", "controller.rbf_v_max": 0.01,
         "controller.rbf_gain": 1e4, "controller.rbf_w_max": 5.0})
    ctrl = sc.resolved()["controller"]
    lo, hi = sc.model.operating_range()
    assert (ctrl["rbf_nq"], ctrl["rbf_nv"], ctrl["rbf_width"], ctrl["rbf_prior"]) == (
        7, 7, 1.0, "model")
    assert (ctrl["rbf_q_min"], ctrl["rbf_q_max"]) == (lo, hi)
    again = proxsmc.load_scenario(sc.resolved())
    assert np.array_equal(again.controller.to_array(), sc.controller.to_array(), equal_nan=True)
    assert np.array_equal(simulate(again)["u"], simulate(sc)["u"])


def test_targets_of_the_issue_case():
    """The issue's case (docs/model-free.md): tde RMS <= 0.1x of the model's, tv <= 2x, no
    sample at a limit; rbf after 2 s RMS <= 0.5x, weights inside their radius over 60 s."""
    doc = {"plant": {"type": "pma", "preset": "reynolds2003", "mass": 10.0},
           "model": {"mass": 7.0},
           "controller": {"type": "epsmc", "T": T, "KP": 4e4, "KD": 400.0, "H": 5.0,
                          "Gamma": 20.0},
           "reference": {"type": "sine", "amplitude": 0.002, "frequency": 0.5,
                         "offset": 0.0345},
           "disturbance": {"type": "sine", "amplitude": 1.0, "frequency": 1.7},
           "simulation": {"duration": 10.0, "q0": 0.0345}}
    sc = proxsmc.load_scenario(doc)
    model = simulate(sc)
    tde = simulate(sc.with_values({"controller.estimator": "tde"}))
    assert tde.metrics["rmse"] <= 0.1 * model.metrics["rmse"]
    assert tde.metrics["tv_u_per_s"] <= 2.0 * model.metrics["tv_u_per_s"]
    assert tde.metrics["saturated_fraction"] == 0.0
    assert np.all((tde["u"] > PLANT.u_min) & (tde["u"] < PLANT.u_max))
    rbf = simulate(sc.with_values({"simulation.duration": 60.0, **{
        f"controller.{k}": v for k, v in dict(RBF, estimator="rbf").items()}}))
    late = rbf["t"] >= 2.0
    late10 = late & (rbf["t"] <= 10.0)
    rms = float(np.sqrt(np.mean(rbf["e"][late10] ** 2)))
    rms_model = float(np.sqrt(np.mean(model["e"][model["t"] >= 2.0] ** 2)))
    assert rms <= 0.5 * rms_model
    assert np.all(np.isfinite(rbf["w_norm"])) and np.max(rbf["w_norm"]) <= RBF["rbf_w_max"]
    assert np.sqrt(np.mean(rbf["e"][rbf["t"] >= 50.0] ** 2)) <= 0.5 * rms_model


# ---------------------------------------------------------------------------------------
# the default estimator is the model, bit for bit as before issue 13 (golden hashes of u)

# sha256 of the 3000 outputs of Controller.step over the fixed measurement sequence of
# _golden_inputs(), computed with proxsmc at commit a451d71 (before the estimators existed)
GOLDEN_U_SHA256 = {
    "epsmc": "173135a856f0e4d7cf4080dbe768ad06890acaa4d140b63b1e9c699dece48b2f",
    "epsmc-mp": "33f99dc801d151569da49a076e82c5ab2686666337aa6daa4013d2636c3f0591",
    "psmc": "8b526b3057282310718ba6a3cae48df9a63eb5dee2702651ed520d50c1f3a46a",
    "smc": "af26c976d5965a3845bd9e9e8c14a0f3ba2fd9eea2ca0588c72fabe18c4bac98",
    "smc-bl": "24c0ecaa044ad949211b2e1d968e1a204c07e067088b2ec4ea92bd858316b1d5",
    "pid": "9d0f024ff6974c8d12ada9f86b9536f67634824c41d9e51886751601f779c159",
}


def _golden_laws():
    m = PMA.from_preset("reynolds2003", mass=8.0)
    T = 1e-3
    return {
        "epsmc": EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, model=m),
        "epsmc-mp": EPSMC(T=T, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, m_p=0.01, model=m),
        "psmc": PSMC(T=T, KP=4e4, KI=2e5, KD=400.0, H=0.05, F=20.0, model=m),
        "smc": SMC(T=T, H=5.0, Gamma=20.0, model=m),
        "smc-bl": SMCBoundaryLayer(T=T, H=5.0, Gamma=20.0, phi=0.01, model=m),
        "pid": PID(T=T, KP=2e5, KI=1e6, KD=2e3, u0=400.0, model=m),
    }


def _golden_inputs():
    rng = np.random.default_rng(12345)
    T = 1e-3
    t = np.arange(3000) * T
    w, w2 = 2 * np.pi * 0.5, 2 * np.pi * 3.1
    qd = 0.034 + 0.003 * np.sin(w * t)
    qd_d = 0.003 * w * np.cos(w * t)
    qd_dd = -0.003 * w**2 * np.sin(w * t)
    q = qd + 2e-5 * np.sin(w2 * t) + rng.normal(0, 2e-6, t.size)
    v = qd_d + 2e-5 * w2 * np.cos(w2 * t) + rng.normal(0, 1e-4, t.size)
    q[1500] = 0.2  # outside the valid range: the measurement guard
    return t, q, v, qd, qd_d, qd_dd


@pytest.mark.parametrize("name", sorted(GOLDEN_U_SHA256))
def test_default_estimator_is_bit_for_bit_the_law_before_estimators(name):
    import hashlib

    t, q, v, qd, qd_d, qd_dd = _golden_inputs()
    c = _golden_laws()[name]
    c.reset(q[0], v[0])
    u = np.array([c.step(t[i], q[i], v[i], qd[i], qd_d[i], qd_dd[i]) for i in range(t.size)])
    assert hashlib.sha256(u.tobytes()).hexdigest() == GOLDEN_U_SHA256[name]


def test_infinite_b_bar_is_refused_as_not_finite():
    with pytest.raises(ParameterError, match="b_bar must be finite, got inf"):
        EPSMC(T=1e-3, KP=4e4, KD=400.0, H=5.0, Gamma=20.0, estimator="tde", b_bar=math.inf)
