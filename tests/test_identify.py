"""proxsmc identify: recovery of known parameters, uncertainty, diagnostics, bad data.

Data come from two sources: proxsmc's own open-loop simulation (a different substep
count from the fit's) and, for the noise-free recovery, an independent restatement of
the PMA integrated by scipy's DOP853 at tight tolerance, so the fit cannot pass by
sharing a mistake with the data it fits.
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from proxsmc import PMA, MassSpringDamper
from proxsmc.cli import main
from proxsmc.identification import (
    IdentificationError,
    design_excitation,
    experiment_from_arrays,
    identify,
)
from proxsmc.identification.model import Model
from proxsmc.identification.stats import whiteness

NAMES = ("K0", "K1", "F0", "F1", "B0i", "B1i", "B0d", "B1d")
# a PMA whose eight coefficients differ from the preset by up to 20 %
TRUE = PMA.from_preset(mass=10.0).replace(K0=6200.0, K1=27.0, F0=200.0, F1=1.25,
                                          B0i=1150.0, B1i=6.0, B0d=520.0, B1d=-0.9)


def simulate(plant, t, u, x0=None, nsub=16, tau=0.0):
    """proxsmc's open-loop simulation of ``plant`` under the held input ``u``."""
    x0 = (plant.static_contraction(u[0]), 0.0) if x0 is None else x0
    dummy = experiment_from_arrays(t, np.linspace(0.0, 1.0, len(t)), u)
    q, v, fails = Model(plant).simulate(Model(plant).theta0, dummy, x0, nsub, tau)
    assert fails == 0
    return q, v


def record(duration=4.0, seed=0, noise=0.0, plant=TRUE, tau=0.0, noise_seed=1):
    t, u = design_excitation("pma", duration, 1e-3, seed=seed)
    q, _ = simulate(plant, t, u, tau=tau)
    q = q + np.random.default_rng(noise_seed).normal(0.0, noise, len(q)) if noise else q
    return experiment_from_arrays(t, q, u)


def pma_scipy(plant, t, u, x0):
    """The PMA restated (stable form of eq. 24) and integrated interval by interval by
    DOP853, rtol 1e-12: an oracle independent of proxsmc's Radau integrator."""
    M, g = plant.mass, plant.g

    def rhs(_, y, P):
        x, v = y
        B = plant.B0i + plant.B1i * P if v >= 0 else plant.B0d + plant.B1d * P
        return [v, (plant.F0 + plant.F1 * P - M * g - B * v - (plant.K0 + plant.K1 * P) * x) / M]

    out = np.empty(len(t))
    y = np.array(x0, dtype=float)
    out[0] = y[0]
    for k in range(len(t) - 1):
        s = solve_ivp(rhs, (t[k], t[k + 1]), y, method="DOP853", rtol=1e-12, atol=1e-15,
                      args=(u[k],))
        y = s.y[:, -1]
        out[k + 1] = y[0]
    return out


def rel_err(res, plant=TRUE):
    return {n: abs(v / getattr(plant, n) - 1.0) for n, v in zip(res.free, res.values,
                                                                  strict=True)}


# -- recovery -----------------------------------------------------------------------------
def test_noise_free_recovery_from_an_independent_integration():
    t, u = design_excitation("pma", 4.0, 1e-3, seed=3)
    t, u = t[:2001], u[:2001]  # 2 s: the scipy oracle is slow
    x0 = (TRUE.static_contraction(u[0]) - 1e-3, 0.0)
    q = pma_scipy(TRUE, t, u, x0)
    res = identify(experiment_from_arrays(t, q, u), "pma", fix={"mass": 10.0})
    assert res.converged
    err = rel_err(res)
    assert max(err.values()) < 1e-6, err
    assert abs(res.records[0].x0[0] - x0[0]) < 1e-9
    assert res.records[0].fit_percent > 99.9999


def test_noisy_recovery_within_the_intervals_and_white_residual():
    res = identify(record(noise=2e-6), "pma", fix={"mass": 10.0})
    assert res.converged and res.identifiable
    for n, (lo, hi) in res.interval.items():
        assert lo <= getattr(TRUE, n) <= hi, (n, lo, hi)
    assert res.records[0].whiteness["white"] is True
    assert res.sigma == pytest.approx(2e-6, rel=0.05)
    # the intervals are not vacuous: all narrower than 1 % of the value
    assert np.all(res.half_width < 0.01 * np.abs(res.values))


def test_equation_error_start_is_close_and_used():
    res = identify(record(noise=0.0), "pma", fix={"mass": 10.0})
    ee = res.equation_error
    assert ee is not None and set(ee) == set(NAMES)
    assert all(abs(ee[n] / getattr(TRUE, n) - 1) < 0.1 for n in NAMES), ee


def test_equation_error_skipped_where_the_law_is_not_linear():
    """With the PMA's mass free, q'' is not affine in the parameters (1/M)."""
    res = identify(record(), "pma", start={"mass": 9.0}, free=["mass", "K0", "F0"],
                   max_nfev=3)
    assert res.equation_error is None
    assert "not linear in mass" in res.equation_error_note


def test_several_records_jointly_each_with_its_initial_state():
    a, b = record(duration=4.0, seed=1, noise=2e-6), record(duration=4.0, seed=2, noise=2e-6,
                                                            noise_seed=7)
    res = identify([a, b], "pma", fix={"mass": 10.0})
    assert res.converged and len(res.records) == 2
    for r, e in zip(res.records, (a, b), strict=True):
        assert abs(r.x0[0] - e.q[0]) < 1e-5
    assert max(rel_err(res).values()) < 0.01


def test_given_initial_state_is_used_not_estimated():
    e = record(noise=0.0)
    x0 = (TRUE.static_contraction(e.u[0]), 0.0)
    res = identify(e, "pma", fix={"mass": 10.0}, x0=[x0])
    assert res.records[0].x0 == x0
    assert res.n_unknowns == 8
    assert max(rel_err(res).values()) < 1e-6


def test_validation_record_fit():
    res = identify(record(noise=2e-6), "pma", fix={"mass": 10.0},
                   validate=[record(duration=4.0, seed=9, noise=2e-6, noise_seed=3)])
    assert len(res.validation) == 1
    assert res.validation[0].fit_percent > 98.0


def test_other_builtin_plant_msd():
    plant = MassSpringDamper(m=2.0, c=3.0, k=50.0)
    t = np.arange(3001) * 1e-3
    u = np.where((t % 0.8) < 0.4, 20.0, -15.0) + 5 * np.sin(2 * np.pi * 3 * t)
    q, _ = simulate(plant, t, u, x0=(0.0, 0.0))
    start = MassSpringDamper(m=1.5, c=4.0, k=40.0)
    res = identify(experiment_from_arrays(t, q, u), start)
    assert res.converged
    assert max(rel_err(res, plant).values()) < 1e-6


# -- diagnostics --------------------------------------------------------------------------
def test_unidentifiable_when_the_muscle_never_deflates():
    """Rising pressure steps: the overdamped muscle only contracts, so the deflation
    damping never acts: reported as not identifiable, with the warning."""
    t = np.arange(3001) * 1e-3
    u = 250.0 + 100.0 * np.floor(t / 1.0)
    q, v = simulate(TRUE, t, u, x0=(TRUE.static_contraction(250.0) - 1e-4, 0.0))
    assert np.all(v >= 0.0)
    res = identify(experiment_from_arrays(t, q, u), "pma", fix={"mass": 10.0})
    bad = [n for n, s in zip(res.free, res.se, strict=True) if not np.isfinite(s)]
    assert set(bad) == {"B0d", "B1d"}
    assert res.rank < res.n_unknowns and not res.identifiable
    assert any("not identifiable" in w and "B0d" in w for w in res.warnings)
    assert any("one damping mode" in w for w in res.warnings)
    assert "not identifiable" in res.summary()


def test_one_pressure_level_warns_and_reports_the_lost_parameters():
    t = np.arange(2001) * 1e-3
    u = np.full(len(t), 400.0)
    q, _ = simulate(TRUE, t, u, x0=(0.030, 0.0))
    res = identify(experiment_from_arrays(t, q, u), "pma", fix={"mass": 10.0}, max_nfev=10)
    assert any("one pressure level" in w for w in res.warnings)
    assert not res.identifiable


def test_valve_lag_mismatch_fails_whiteness_and_warns():
    res = identify(record(noise=2e-6, tau=0.005), "pma", fix={"mass": 10.0})
    assert res.records[0].whiteness["white"] is False
    assert any("not white" in w for w in res.warnings)
    assert "NOT white" in res.summary()


def test_whiteness_detects_colour_and_passes_white_noise():
    rng = np.random.default_rng(0)
    e = rng.normal(size=5000)
    assert whiteness(e)["white"] is True
    coloured = np.convolve(e, np.ones(5) / 5, mode="same")
    assert whiteness(coloured)["white"] is False
    assert whiteness(np.zeros(5000), floor=1e-12)["white"] is None


# -- bad data -----------------------------------------------------------------------------
def _arrays(n=3000):
    e = record()
    return e.t[:n].copy(), e.q[:n].copy(), e.u[:n].copy()


def test_bad_data_refused():
    t, q, u = _arrays()
    with pytest.raises(IdentificationError, match="too short"):
        experiment_from_arrays(t[:50], q[:50], u[:50])
    q2 = q.copy()
    q2[10] = np.nan
    with pytest.raises(IdentificationError, match="not finite at sample 10"):
        experiment_from_arrays(t, q2, u)
    t2 = t.copy()
    t2[100:] += 0.0005
    with pytest.raises(IdentificationError, match="sample period is not constant"):
        experiment_from_arrays(t2, q, u)
    with pytest.raises(IdentificationError, match="no input column 'u'"):
        experiment_from_arrays(t, q, None)
    with pytest.raises(IdentificationError, match="not excited"):
        experiment_from_arrays(t, np.full(len(t), 0.03), np.full(len(t), 400.0))
    e = experiment_from_arrays(t, q, u)
    with pytest.raises(IdentificationError, match="'K9' is not a parameter"):
        identify(e, "pma", fix={"mass": 10.0}, free=["K0", "K9"])
    with pytest.raises(IdentificationError, match="unknown parameter 'mas'"):
        identify(e, "pma", fix={"mas": 10.0})
    with pytest.raises(IdentificationError, match="missing required parameter 'mass'"):
        identify(e, "pma")
    with pytest.raises(IdentificationError, match="unknown plant type"):
        identify(e, "pmaa", fix={"mass": 10.0})


def test_not_converged_is_said_and_write_refused(tmp_path):
    res = identify(record(noise=2e-6), "pma", fix={"mass": 10.0}, max_nfev=1)
    assert not res.converged
    assert "DID NOT CONVERGE" in res.summary()
    with pytest.raises(IdentificationError, match="did not converge"):
        res.write(tmp_path / "out")
    assert not (tmp_path / "out").exists()


# -- CLI ------------------------------------------------------------------------------------
def _write_csv(path, cols):
    names = list(cols)
    arr = np.column_stack([cols[n] for n in names])
    with open(path, "w") as fh:
        fh.write(",".join(names) + "\n")
        np.savetxt(fh, arr, delimiter=",", fmt="%.17g")


def test_cli_fit_writes_toml_json_png_usable_as_model(tmp_path, capsys):
    e = record(noise=2e-6)
    v = record(duration=4.0, seed=5, noise=2e-6, noise_seed=4)
    _write_csv(tmp_path / "a.csv", {"t": e.t, "q": e.q, "u": e.u})
    _write_csv(tmp_path / "v.csv", {"t": v.t, "q": v.q, "u": v.u})
    rc = main(["identify", str(tmp_path / "a.csv"), "--plant", "pma", "--fix", "mass=10.0",
               "--validate", str(tmp_path / "v.csv"), "--out", str(tmp_path / "fit")])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "validation" in out and "wrote identified.toml, fit.json, fit.png" in out
    doc = json.loads((tmp_path / "fit" / "fit.json").read_text())
    assert doc["converged"] is True
    assert set(doc["parameters"]) == set(NAMES)
    import hashlib

    assert doc["estimation"][0]["sha256"] == hashlib.sha256(
        (tmp_path / "a.csv").read_bytes()).hexdigest()
    assert doc["validation"][0]["fit_percent"] > 98.0
    assert len(doc["correlation"]) == 8
    for n in NAMES:
        lo, hi = doc["parameters"][n]["ci95"]
        assert lo <= getattr(TRUE, n) <= hi
    assert (tmp_path / "fit" / "fit.png").stat().st_size > 10000
    plant_t = tomllib.loads((tmp_path / "fit" / "identified.toml").read_text())["plant"]
    from proxsmc import load_scenario

    sc = load_scenario("pma-tracking").with_values({f"model.{k}": v for k, v in
                                                    plant_t.items()})
    assert sc.model.K0 == pytest.approx(TRUE.K0, rel=1e-3)
    assert sc.model.to_dict() == {**plant_t}


@pytest.mark.parametrize("argv, message", [
    (["--fix", "mass=10", "--free", "K0,Kx"], "'Kx' is not a parameter"),
    (["--fix", "mass"], "expected NAME=VALUE"),
    (["--fix", "mass=abc"], "not a number"),
    ([], "missing required parameter 'mass'"),
    (["--fix", "mass=10", "--bounds", "K0=1:"], "not a number"),
    (["--fix", "mass=10", "--bounds", "B0d=1:2"], "outside"),
])
def test_cli_user_errors_exit_2(tmp_path, capsys, argv, message):
    e = record()
    _write_csv(tmp_path / "a.csv", {"t": e.t, "q": e.q, "u": e.u})
    rc = main(["identify", str(tmp_path / "a.csv"), *argv, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err, err
    assert not (tmp_path / "o" / "fit.json").exists()


def test_cli_bad_files_exit_2(tmp_path, capsys):
    e = record()
    _write_csv(tmp_path / "nou.csv", {"t": e.t, "q": e.q})
    _write_csv(tmp_path / "short.csv", {"t": e.t[:20], "q": e.q[:20], "u": e.u[:20]})
    t = e.t.copy()
    t[500:] *= 1.001
    _write_csv(tmp_path / "jitter.csv", {"t": t, "q": e.q, "u": e.u})
    for name, msg in (("nou.csv", "no column 'u'"), ("short.csv", "too short"),
                      ("jitter.csv", "not constant"), ("missing.csv", "no such")):
        rc = main(["identify", str(tmp_path / name), "--fix", "mass=10", "--out",
                   str(tmp_path / "o")])
        err = capsys.readouterr().err
        assert rc == 2 and msg in err, (name, err)
    (tmp_path / "nan.csv").write_text("t,q,u\n0,0.03,400\n0.001,nan,400\n")
    assert main(["identify", str(tmp_path / "nan.csv"), "--fix", "mass=10"]) == 2
    assert "not finite" in capsys.readouterr().err


def test_cli_not_converged_exits_2_writes_nothing(tmp_path, capsys):
    e = record(noise=2e-6)
    _write_csv(tmp_path / "a.csv", {"t": e.t, "q": e.q, "u": e.u})
    rc = main(["identify", str(tmp_path / "a.csv"), "--fix", "mass=10",
               "--max-evaluations", "1", "--out", str(tmp_path / "o")])
    cap = capsys.readouterr()
    assert rc == 2 and "did not converge" in cap.err
    assert not (tmp_path / "o").exists()


# -- excitation ----------------------------------------------------------------------------
def test_excitation_within_limits_both_modes_seeded(tmp_path, capsys):
    t, u = design_excitation("pma", 30.0, 1e-3, seed=4)
    assert len(t) == 30001 and t[-1] == pytest.approx(30.0)
    plant = PMA.from_preset(mass=10.0)
    assert u.min() >= plant.u_min and u.max() <= plant.u_max
    assert np.ptp(u) > 0.5 * (plant.u_max - plant.u_min)
    _, v = simulate(plant, t, u)
    assert np.mean(v > 1e-4) > 0.1 and np.mean(v < -1e-4) > 0.1  # both damping modes
    t2, u2 = design_excitation("pma", 30.0, 1e-3, seed=4)
    np.testing.assert_array_equal(u, u2)
    assert not np.array_equal(u, design_excitation("pma", 30.0, 1e-3, seed=5)[1])
    rc = main(["identify", "--design", "pma", "--duration", "5", "--seed", "2", "--out",
               str(tmp_path / "exc.csv")])
    assert rc == 0
    head = (tmp_path / "exc.csv").read_text().splitlines()[0]
    assert head == "t,u"
    assert main(["identify", "--design", "pma", "--duration", "1", "--out",
                 str(tmp_path / "x.csv")]) == 2
    assert main(["identify", "--design", "pmx", "--out", str(tmp_path / "x.csv")]) == 2
    assert main(["identify", "--design", "pma", "--fix", "u_min=300,u_max=450", "--out",
                 str(tmp_path / "n.csv")]) == 0
    narrow = np.loadtxt(tmp_path / "n.csv", delimiter=",", skiprows=1)[:, 1]
    assert narrow.min() >= 300.0 and narrow.max() <= 450.0
    assert main(["identify", "--design", "pma", "--fix", "mass=3", "--out",
                 str(tmp_path / "m.csv")]) == 2


def test_user_plant_parameters_fitted():
    """A UserPlant's declared parameters, fitted through the Python path."""
    from dataclasses import dataclass

    from proxsmc import UserPlant
    from proxsmc.params import param

    @dataclass(frozen=True, kw_only=True)
    class Oscillator(UserPlant):
        wn: float = param("rad/s", "natural frequency", 10.0, lo=0.0, lo_open=True)
        zeta: float = param("-", "damping ratio", 0.2, lo=0.0)
        gain: float = param("1/s^2", "input gain", 5.0)
        u_min: float = param("-", "lowest input", -10.0)
        u_max: float = param("-", "highest input", 10.0)

        def f(self, q, v, t):
            return -self.wn ** 2 * q - 2.0 * self.zeta * self.wn * v

        def b(self, q, v, t):
            return self.gain

    truth = Oscillator(wn=12.0, zeta=0.3, gain=6.0)
    t = np.arange(301) * 5e-3
    u = np.where((t % 0.5) < 0.25, 1.0, -1.0)
    q, _ = simulate(truth, t, u, x0=(0.0, 0.0), nsub=2)
    res = identify(experiment_from_arrays(t, q, u), Oscillator(), x0=[(0.0, 0.0)])
    assert res.converged
    assert max(rel_err(res, truth).values()) < 1e-5
    assert math.isfinite(res.se[0])


# -- statistics against direct formulas ----------------------------------------------------
def test_uncertainty_is_the_least_squares_covariance():
    """For a linear model the Jacobian is the design matrix: SE = sqrt(s^2 diag (X'X)^-1),
    s^2 = RSS / (N - p), t quantile for 95 %; correlations from the same matrix."""
    from scipy import stats as st

    from proxsmc.identification.stats import uncertainty

    rng = np.random.default_rng(5)
    X = rng.normal(size=(400, 3)) * [1.0, 10.0, 0.1]
    r = rng.normal(size=400) * 0.3
    scale = np.array([2.0, 0.5, 7.0])
    u = uncertainty(X, r, scale)
    s2 = r @ r / (400 - 3)
    cov = s2 * np.linalg.inv(X.T @ X) * np.outer(scale, scale)
    np.testing.assert_allclose(u.se, np.sqrt(np.diag(cov)), rtol=1e-10)
    np.testing.assert_allclose(u.half_width, st.t.ppf(0.975, 397) * u.se, rtol=1e-12)
    d = np.sqrt(np.diag(cov))
    np.testing.assert_allclose(u.corr, cov / np.outer(d, d), rtol=1e-9, atol=1e-12)
    assert u.rank == 3
    # a column that is a combination of the others: both it and its partners lose their
    # standard errors, an independent column keeps its own
    Xd = np.column_stack([X, X[:, 0] + 2 * X[:, 1]])
    ud = uncertainty(Xd, r, np.ones(4))
    assert ud.rank == 3
    assert np.isinf(ud.se[[0, 1, 3]]).all() and np.isfinite(ud.se[2])


def test_whiteness_statistic_against_a_direct_sum():
    rng = np.random.default_rng(8)
    e = rng.normal(size=777)
    w = whiteness(e, lags=10)
    x = e - e.mean()
    n = len(x)
    r = [np.sum(x[k:] * x[:n - k]) / np.sum(x * x) for k in range(1, 11)]
    Q = n * (n + 2) * sum(rk ** 2 / (n - k) for k, rk in enumerate(r, start=1))
    assert w["Q"] == pytest.approx(Q, rel=1e-10)
    assert w["max_abs_r"] == pytest.approx(max(map(abs, r)), rel=1e-10)


def test_fit_percent_formula():
    from proxsmc.identification.stats import fit_percent

    q = np.array([1.0, 2.0, 3.0, 4.0])
    assert fit_percent(q, q) == 100.0
    assert fit_percent(q, np.full(4, q.mean())) == pytest.approx(0.0)
    qh = q + np.array([0.1, -0.1, 0.1, -0.1])
    assert fit_percent(q, qh) == pytest.approx(100 * (1 - 0.2 / np.sqrt(5.0)))


def test_cli_given_initial_state(tmp_path, capsys):
    e = record(noise=0.0)
    _write_csv(tmp_path / "a.csv", {"t": e.t, "q": e.q, "u": e.u})
    q0 = float(TRUE.static_contraction(e.u[0]))
    rc = main(["identify", str(tmp_path / "a.csv"), "--fix", "mass=10", "--x0", f"{q0!r},0",
               "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    doc = json.loads(out[out.index("{"):])
    assert doc["unknowns"] == 8 and doc["estimation"][0]["q0"] == q0
    assert main(["identify", str(tmp_path / "a.csv"), "--fix", "mass=10", "--x0", "1,2",
                 "--x0", "estimate"]) == 2
    assert "2 initial states for 1 DATA records" in capsys.readouterr().err


def test_api_takes_load_measured_results(tmp_path):
    from proxsmc.io import load_measured

    e = record(noise=0.0)
    _write_csv(tmp_path / "a.csv", {"t": e.t, "q": e.q, "u": e.u})
    res = identify(load_measured(tmp_path / "a.csv"), "pma", fix={"mass": 10.0},
                   free=["K0", "F0"])
    assert res.converged and res.records[0].source.endswith("a.csv")


@pytest.mark.parametrize("truth, start, u_of_t", [
    (__import__("proxsmc").Pendulum(m=1.3, l=0.45, c=0.25), __import__("proxsmc").Pendulum(),
     lambda t: 2.0 * np.sign(np.sin(2 * np.pi * 0.7 * t)) + np.sin(2 * np.pi * 3.1 * t)),
], ids=["pendulum"])
def test_other_builtin_plants_noise_free(truth, start, u_of_t):
    """The pendulum (not linear in l: no equation-error start) from its default values."""
    t = np.arange(1501) * 1e-3
    u = u_of_t(t)
    x0 = (0.2, 0.0)
    q, _ = simulate(truth, t, u, x0=x0)
    assert np.all(np.isfinite(q)) and np.ptp(q) > 0
    res = identify(experiment_from_arrays(t, q, u), start)
    assert res.converged
    assert max(rel_err(res, truth).values()) < 1e-6
    if truth.type_name == "pendulum":
        assert "not linear in m, l" in res.equation_error_note
