"""Velocity from position (``proxsmc.engine.sensors``): each estimator against an independent
oracle, its guard at every sample, the strict ``[sensor]`` keys, and the unchanged default
paths."""

from __future__ import annotations

import math
import os
import shutil
import subprocess

import numpy as np
import pytest
import scipy.optimize
import scipy.signal

import proxsmc
from proxsmc import Sensor
from proxsmc._jit import py
from proxsmc.engine import sensors as S
from proxsmc.params import ParameterError, ScenarioError
from proxsmc.sensors.filtered import butterworth_tustin
from proxsmc.sensors.levant import LEVANT_LAM0, LEVANT_LAM1, levant_update

T = 1e-3


def _series(sensor: Sensor, q, v0=0.0, T=T):
    return S.velocity_series(sensor.mode, np.ascontiguousarray(q, dtype=float), v0, T,
                             sensor.to_array(T))


# -- the filtered difference ------------------------------------------------------------
@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("cutoff", [3.0, 40.0, 400.0])
def test_filter_coefficients_are_scipy_butterworth(order, cutoff):
    """The closed-form Tustin coefficients equal scipy.signal.butter (zpk + bilinear, with
    prewarping at the cutoff): an independent derivation of the same filter."""
    b, a = butterworth_tustin(order, cutoff, T)
    bs, as_ = scipy.signal.butter(order, cutoff, fs=1.0 / T)
    np.testing.assert_allclose(b[:order + 1], bs, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a[:order + 1], as_, rtol=1e-12, atol=1e-15)
    # -3 dB at exactly the cutoff, unit gain at DC
    _, h = scipy.signal.freqz(b, a, worN=[0.0, cutoff], fs=1.0 / T)
    assert abs(h[0]) == pytest.approx(1.0, rel=1e-12)
    assert abs(h[1]) == pytest.approx(1.0 / math.sqrt(2.0), rel=1e-9)


def _oracle_filtered(q, v0, order, cutoff):
    """scipy's lfilter of scipy's Butterworth on the backward difference, started in the
    steady state of a constant difference v0 (what the estimator's reset assumes)."""
    b, a = scipy.signal.butter(order, cutoff, fs=1.0 / T)
    d = np.diff(q) / T
    y, _ = scipy.signal.lfilter(b, a, d, zi=scipy.signal.lfilter_zi(b, a) * v0)
    return np.concatenate([[v0], y])


@pytest.mark.parametrize("order", [1, 2])
def test_filtered_response_matches_lfilter(order):
    rng = np.random.default_rng(3)
    t = np.arange(3000) * T
    q = 0.01 * np.sin(2 * np.pi * 1.3 * t) + rng.normal(0.0, 2e-6, t.size)
    sensor = Sensor(velocity="filtered", cutoff=25.0, order=order)
    got = _series(sensor, q, v0=0.02)
    want = _oracle_filtered(q, 0.02, order, 25.0)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


def test_the_lfilter_comparison_catches_a_wrong_coefficient():
    """The oracle test can fail: one coefficient off by 1e-6 is seen."""
    t = np.arange(2000) * T
    q = 0.01 * np.sin(2 * np.pi * 1.3 * t)
    sensor = Sensor(velocity="filtered", cutoff=25.0, order=2)
    sp = sensor.to_array(T)
    sp[S.SP_A1] *= 1.0 + 1e-6
    got = S.velocity_series(sensor.mode, q, 0.0, T, sp)
    want = _oracle_filtered(q, 0.0, 2, 25.0)
    assert not np.allclose(got, want, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("order", [1, 2])
def test_filtered_ramp_and_quadratic_with_the_known_lag(order):
    """A ramp position gives its slope exactly; a quadratic c t^2 / 2 gives c (t - lag)
    once the transient has died, lag = T/2 (the difference) + the filter's DC group delay,
    close to the continuous filter's 1/w_c (order 1) or sqrt(2)/w_c (order 2)."""
    fc = 20.0
    sensor = Sensor(velocity="filtered", cutoff=fc, order=order)
    t = np.arange(4000) * T
    ramp = _series(sensor, 0.03 + 0.2 * t, v0=0.0)
    np.testing.assert_allclose(ramp[2000:], 0.2, rtol=1e-10)
    c = 0.7
    quad = _series(sensor, 0.5 * c * t * t, v0=0.0)
    lag = sensor.lag(T)
    np.testing.assert_allclose(quad[2000:], c * (t[2000:] - lag), rtol=1e-9, atol=1e-12)
    wc = 2 * np.pi * fc
    cont = 0.5 * T + (1.0 if order == 1 else math.sqrt(2.0)) / wc
    assert lag == pytest.approx(cont, rel=0.01)


# -- Levant's differentiator ------------------------------------------------------------
def _levant_step_oracle(z0, z1, q, h, L):
    """The implicit-Euler step solved by a root finder: find e = z0_new - q with
    e + a |e|^(1/2) sgn(e) + c Sgn(e) - r containing 0."""
    a = h * LEVANT_LAM1 * math.sqrt(L)
    c = h * h * LEVANT_LAM0 * L
    r = z0 + h * z1 - q

    def F(e):
        return e + a * math.sqrt(abs(e)) * math.copysign(1.0, e) + c * math.copysign(1.0, e) - r

    if abs(r) <= c:
        e, s = 0.0, r / c
    else:
        lo, hi = (1e-300, abs(r)) if r > 0 else (-abs(r), -1e-300)
        e = scipy.optimize.brentq(F, lo, hi, xtol=1e-300, rtol=4 * np.finfo(float).eps)
        s = math.copysign(1.0, e)
    return q + e, z1 - h * LEVANT_LAM0 * L * s


def test_levant_step_matches_a_root_finder():
    rng = np.random.default_rng(7)
    sensor = Sensor(velocity="levant", L=2.0)
    sp = sensor.to_array(T)
    for _ in range(300):
        z0, z1, q = rng.normal(0.0, 1e-3), rng.normal(0.0, 0.1), rng.normal(0.0, 1e-3)
        h = T * rng.integers(1, 4)
        ss = np.zeros(S.N_SSTATE)
        ss[S.SS_Z0], ss[S.SS_Z1] = z0, z1
        got = py(levant_update)(q, h, sp, ss)
        w0, w1 = _levant_step_oracle(z0, z1, q, h, 2.0)
        assert ss[S.SS_Z0] == pytest.approx(w0, rel=1e-12, abs=1e-15)
        assert got == pytest.approx(w1, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("c", [0.5, -1.9])
def test_levant_is_exact_on_a_quadratic_after_its_transient(c):
    """|q''| = |c| <= lam0 L: from a wrong initial velocity the estimate reaches, in finite
    time, the exact discrete derivative (q_k - q_{k-1}) / T = c (t_k - T/2), and stays."""
    L = 2.0
    sensor = Sensor(velocity="levant", L=L)
    t = np.arange(3000) * T
    q = 0.01 + 0.5 * c * t * t
    v = _series(sensor, q, v0=0.3)
    exact = c * (t - 0.5 * T)
    err = np.abs(v - exact)
    assert err[0] > 0.1  # a real transient
    hit = int(np.argmax(err < 1e-9 * (1.0 + np.abs(exact))))
    assert 0 < hit < 1500
    np.testing.assert_allclose(v[hit:], exact[hit:], rtol=1e-9, atol=1e-12)
    assert sensor.lag(T) == 0.5 * T


def test_levant_does_not_chatter_where_the_explicit_rule_does():
    """On a constant position, the implicit step settles (estimate 0 to rounding, and
    constant from then on); the explicit Euler rule of the same differentiator keeps
    switching."""
    L = 50.0
    sensor = Sensor(velocity="levant", L=L)
    q = np.full(2000, 0.02)
    v = _series(sensor, q, v0=0.05)
    assert np.all(v[1000:] == v[1000]) and abs(v[1000]) < 1e-12
    z0, z1, zs = 0.02, 0.05, []
    a1, a0 = LEVANT_LAM1 * math.sqrt(L), LEVANT_LAM0 * L
    for qk in q:
        e = z0 - qk
        z0, z1 = (z0 + T * (-a1 * math.sqrt(abs(e)) * np.sign(e) + z1),
                  z1 - T * a0 * np.sign(e))
        zs.append(z1)
    assert np.max(np.abs(zs[1000:])) > 0.5 * T * a0  # chattering of the explicit rule


# -- the guard ----------------------------------------------------------------------------
def _noisy_with_dropouts(n=6000, seed=5):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * T
    q = 0.03 + 0.003 * np.sin(2 * np.pi * 0.5 * t) + rng.normal(0.0, 2e-6, n)
    q[rng.random(n) < 0.05] = np.nan
    q[100:140] = np.nan  # a long dropout
    q[7] = np.inf
    return q


@pytest.mark.parametrize("sensor", [Sensor(velocity="filtered", cutoff=15.0, order=1),
                                    Sensor(velocity="filtered", cutoff=150.0, order=2),
                                    Sensor(velocity="levant", L=0.05)],
                         ids=["filtered-1", "filtered-2", "levant"])
def test_estimates_are_finite_and_bounded_at_every_sample(sensor):
    """NaN/inf dropouts in noisy positions: a finite estimate at every sample, within the
    bound of its law: the filter's l1 gain times the largest difference over a gap
    (filtered); a change of at most h lam0 L per step, h the gap (Levant)."""
    q = _noisy_with_dropouts()
    v = _series(sensor, q, v0=0.0)
    assert np.all(np.isfinite(v))
    valid = np.flatnonzero(np.isfinite(q))
    if sensor.velocity == "filtered":
        d = np.diff(q[valid]) / (np.diff(valid) * T)
        b, a = butterworth_tustin(sensor.order, sensor.cutoff, T)
        imp = scipy.signal.lfilter(b, a, np.r_[1.0, np.zeros(5000)])
        assert np.max(np.abs(v)) <= np.sum(np.abs(imp)) * np.max(np.abs(d)) * (1 + 1e-9)
    else:
        gap = np.diff(valid) * T
        dv = np.abs(np.diff(v[valid]))
        assert np.all(dv <= gap * LEVANT_LAM0 * sensor.L * (1 + 1e-12))
        invalid = np.flatnonzero(~np.isfinite(q))
        invalid = invalid[invalid > 0]
        assert np.all(v[invalid] == v[invalid - 1])  # held through a dropout


def test_a_gap_is_differenced_over_its_length():
    """A ramp with dropouts still gives its slope exactly (the gap's length is used)."""
    sensor = Sensor(velocity="filtered", cutoff=30.0, order=2)
    t = np.arange(3000) * T
    q = 0.2 * t
    q[1500:1510] = np.nan
    q[2000] = np.nan
    v = _series(sensor, q, v0=0.2)
    np.testing.assert_allclose(v, 0.2, rtol=1e-10)


# -- through the closed loop ----------------------------------------------------------------
def _loop(values, **extra):
    sc = proxsmc.load_scenario("pma-tracking").with_values(
        {"simulation.duration": 0.5, **values})
    return sc, proxsmc.simulate(sc)


@pytest.mark.parametrize("values", [
    {"sensor.velocity": "filtered", "sensor.cutoff": 12.0, "sensor.order": 1},
    {"sensor.velocity": "levant", "sensor.L": 0.03}], ids=["filtered", "levant"])
def test_the_loop_reads_the_estimator_of_its_measured_positions(values):
    """simulate's logged qdot_meas is the estimator run over its logged q_meas; the batch
    path (sweep) gives the same run bit for bit."""
    from proxsmc.batch.kernel import simulate_runs

    sc, res = _loop({"sensor.noise_q": 2e-6, **values})
    run = sc.run()
    want = S.velocity_series(run.sensor.mode, res["q_meas"], res["qdot_meas"][0], T,
                             run.sensor.to_array(T))
    np.testing.assert_array_equal(res["qdot_meas"], want)
    met, trajs = simulate_runs([run, run], record=True)
    np.testing.assert_array_equal(met[1], [res.metrics[k] for k in proxsmc.METRICS])
    assert np.array_equal(trajs[0][:, 10], res["qdot_meas"])


def test_the_default_paths_are_unchanged():
    """velocity = "true" passes the velocity channel through; "difference" is the plain
    backward difference of the measured position, bit for bit, NaN where a position is."""
    _, res = _loop({"sensor.noise_q": 2e-6, "sensor.noise_qdot": 1e-4})
    rng = np.random.default_rng(0)
    rng.normal(0.0, 2e-6, res["q"].size)
    noise_v = rng.normal(0.0, 1e-4, res["q"].size)
    assert np.array_equal(res["qdot_meas"], res["qdot"] + noise_v)
    _, res = _loop({"sensor.noise_q": 2e-6, "sensor.velocity": "difference"})
    qm = res["q_meas"]
    assert np.array_equal(res["qdot_meas"][1:], (qm[1:] - qm[:-1]) / T)
    assert res["qdot_meas"][0] == res["qdot"][0]


def test_filtered_velocity_survives_a_dropout_fault_in_the_loop():
    sc, res = _loop({"sensor.velocity": "levant", "sensor.L": 0.05,
                     "faults.dropout": {"start": 0.1, "duration": 0.2, "probability": 0.3}})
    assert np.any(np.isnan(res["q_meas"]))
    assert np.all(np.isfinite(res["qdot_meas"]))
    assert np.all(np.isfinite(res["u"]))


# -- strict keys ------------------------------------------------------------------------------
@pytest.mark.parametrize("values, words", [
    ({"velocity": "true", "cutoff": 10.0}, ("cutoff", "filtered")),
    ({"velocity": "difference", "order": 1}, ("order", "filtered")),
    ({"velocity": "filtered", "cutoff": 10.0, "L": 1.0}, ("L", "levant")),
    ({"velocity": "levant", "L": 1.0, "cutoff": 5.0}, ("cutoff", "filtered")),
    ({"velocity": "filtered"}, ("needs cutoff",)),
    ({"velocity": "levant"}, ("needs L",)),
    ({"velocity": "filtered", "cutoff": 10.0, "order": 3}, ("order", "<= 2")),
    ({"velocity": "filtered", "cutoff": 0.0}, ("cutoff", "> 0")),
    ({"velocity": "levant", "L": -1.0}, ("L", "> 0")),
    ({"velocity": "filtered", "cutoff": 10.0, "order": 1.5}, ("order", "integer")),
    ({"velocity": "levnt", "L": 1.0}, ("velocity", "did you mean 'levant'")),
])
def test_bad_sensor_keys_are_refused(values, words):
    with pytest.raises(ParameterError) as exc:
        Sensor(**values)
    for w in words:
        assert w in str(exc.value)
    sc = proxsmc.load_scenario("pma-tracking")
    with pytest.raises(ScenarioError) as exc:
        sc.with_values({f"sensor.{k}": v for k, v in values.items()})
    assert str(exc.value).startswith("[sensor]")


def test_a_cutoff_above_nyquist_is_refused():
    sc = proxsmc.load_scenario("pma-tracking")
    with pytest.raises(ScenarioError, match=r"cutoff .* Nyquist .* 500 Hz"):
        sc.with_values({"sensor.velocity": "filtered", "sensor.cutoff": 500.0})


def test_filtered_defaults_to_order_2_and_round_trips():
    s = Sensor(velocity="filtered", cutoff=10.0)
    assert s.order == 2
    assert s.to_dict() == {"noise_q": 0.0, "noise_qdot": 0.0, "velocity": "filtered",
                           "cutoff": 10.0, "order": 2, "seed": 0}
    sc = proxsmc.load_scenario("pma-tracking").with_values(
        {"sensor.velocity": "levant", "sensor.L": 0.03})
    text = proxsmc.scenario.to_toml(sc.run().to_dict())
    assert 'velocity = "levant"' in text and "L = 0.03" in text
    assert "cutoff" not in text


# -- the C export -------------------------------------------------------------------------------
CC = shutil.which(os.environ.get("CC") or "cc")


@pytest.mark.skipif(CC is None, reason="no C compiler on PATH")
@pytest.mark.parametrize("sensor", [Sensor(velocity="filtered", cutoff=15.0, order=1),
                                    Sensor(velocity="filtered", cutoff=80.0, order=2),
                                    Sensor(velocity="levant", L=0.05),
                                    Sensor(velocity="difference")],
                         ids=["filtered-1", "filtered-2", "levant", "difference"])
def test_exported_c_estimator_matches_python(sensor, tmp_path):
    """The generated C (strict C99, -Werror) gives the Python estimates to 1e-12 on noisy
    positions with dropouts; NaN exactly where Python's is NaN."""
    from proxsmc.codegen import CFLAGS
    from proxsmc.codegen.sensor import generate_sensor_c

    files = generate_sensor_c(sensor, T, prefix="rig")
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    exe = tmp_path / "rig_velocity_harness"
    subprocess.run([CC, *CFLAGS, str(tmp_path / "rig_velocity.c"),
                    str(tmp_path / "rig_velocity_harness.c"), "-lm", "-o", str(exe)],
                   check=True, capture_output=True, text=True)
    q = _noisy_with_dropouts(3000)
    lines = "\n".join(f"{float(x)!r},{0.01 if k == 0 else math.nan!r}"
                      for k, x in enumerate(q))
    out = subprocess.run([str(exe)], input=lines + "\n", check=True, capture_output=True,
                         text=True).stdout.split()
    assert out[0] == "v_est"
    got = np.array([float(x) for x in out[1:]])
    want = _series(sensor, q, v0=0.01)
    assert got.shape == want.shape
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    ok = np.isfinite(want)
    np.testing.assert_allclose(got[ok], want[ok], rtol=1e-12, atol=1e-12 * np.max(np.abs(
        want[ok])))


def test_export_c_of_a_scenario_brings_its_velocity_estimator(tmp_path):
    from proxsmc.codegen import export_c

    names = {p.name for p in export_c("reproduce-noisy-sensor-levant", tmp_path, prefix="j")}
    assert {"j.h", "j.c", "j_harness.c", "j_velocity.h", "j_velocity.c",
            "j_velocity_harness.c"} == names
    assert "L = 0.03" in (tmp_path / "j_velocity.h").read_text()
    names = {p.name for p in export_c("pma-tracking", tmp_path / "plain")}
    assert names == {"psmc.h", "psmc.c", "psmc_harness.c"}


@pytest.mark.parametrize("key, values", [("sensor.L", [0.02, 0.05, 0.3]),
                                         ("sensor.cutoff", [5.0, 20.0])])
def test_sweep_over_estimator_keys_equals_single_runs(key, values):
    """A sweep varies the estimator's keys (the column path for L, which only copies into
    the sensor vector; the scenario path for cutoff) and each row is its single run."""
    velocity = {"sensor.L": "levant", "sensor.cutoff": "filtered"}[key]
    first = {"sensor.L": {"sensor.L": 1.0}, "sensor.cutoff": {"sensor.cutoff": 10.0}}[key]
    sc = proxsmc.load_scenario("pma-tracking").with_values(
        {"simulation.duration": 0.3, "sensor.noise_q": 2e-6, "sensor.velocity": velocity,
         **first})
    from proxsmc.batch.plan import make_plan

    assert make_plan(sc, {key: values}).fast == (key == "sensor.L")
    df = proxsmc.sweep(sc, {key: ("grid", values)})
    for i, v in enumerate(values):
        m = proxsmc.simulate(sc.with_values({key: v})).metrics
        assert df["rmse"].iloc[i] == m["rmse"] and df["tv_u_per_s"].iloc[i] == m["tv_u_per_s"]


def test_cli_refuses_a_stray_sensor_key(tmp_path, capsys):
    from proxsmc.cli import main

    text = proxsmc.load_scenario("pma-tracking").to_toml() + "\n"
    path = tmp_path / "s.toml"
    path.write_text(text.replace("[sensor]\n", "[sensor]\ncutoff = 10.0\n"))
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "[sensor] cutoff is a parameter of velocity = 'filtered'" in err
    assert "Traceback" not in err


def test_tde_differences_the_estimated_velocity():
    """The TDE's acceleration is the difference of the velocity the loop hands it: with a
    filtered velocity, its f_hat at k equals (v_k - v_{k-1}) / T - b_hat u_{k-1} of the
    logged estimate (no low-pass on the estimate, b_bar the model's b_hat)."""
    _, res = _loop({"sensor.noise_q": 2e-6, "sensor.velocity": "filtered",
                    "sensor.cutoff": 10.0, "sensor.order": 1, "controller.estimator": "tde"})
    v, u, fh, bh = res["qdot_meas"], res["u"], res["f_hat"], res["b_hat"]
    want = (v[2:] - v[1:-1]) / T - bh[2:] * u[1:-1]
    np.testing.assert_allclose(fh[2:], want, rtol=1e-9, atol=1e-9 * np.max(np.abs(want)))
    raw = (res["qdot"][2:] - res["qdot"][1:-1]) / T - bh[2:] * u[1:-1]
    assert not np.allclose(fh[2:], raw, rtol=1e-3)
