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


def _pma_restated(plant, q, v, u):
    """q'' of the PMA (stable form of eq. 24) and its partial derivatives in NAMES, written
    out: the law is affine in the eight coefficients given the mass."""
    M, inf = plant.mass, v >= 0.0
    B = np.where(inf, plant.B0i + plant.B1i * u, plant.B0d + plant.B1d * u)
    a = (plant.F0 + plant.F1 * u - M * plant.g - B * v - (plant.K0 + plant.K1 * u) * q) / M
    d = np.column_stack([-q, -u * q, np.ones_like(q), u, -v * inf, -u * v * inf, -v * ~inf,
                         -u * v * ~inf]) / M
    return a, d


def test_equation_error_regressor_is_exact_for_the_affine_pma_law():
    """The regressor, finite differences of the plant's own law, equals the partial
    derivatives written out to rounding, and exact samples of the law give the eight
    coefficients back to rounding (no smoothing involved)."""
    from proxsmc.identification.equation_error import fit_samples, regressors

    rng = np.random.default_rng(11)
    n = 500
    q, v, u = rng.uniform(0.0, 0.06, n), rng.uniform(-0.3, 0.3, n), rng.uniform(207, 621, n)
    start = PMA.from_preset(mass=10.0)
    a0, phi = regressors(Model(start), q, v, u)
    a_want, phi_want = _pma_restated(start, q, v, u)
    np.testing.assert_allclose(a0, a_want, rtol=1e-12, atol=1e-12 * np.abs(a_want).max())
    col = np.abs(phi_want).max(axis=0)  # each column to rounding of its own size
    np.testing.assert_allclose(phi / col, phi_want / col, rtol=1e-10, atol=1e-12)
    a_true, _ = _pma_restated(TRUE, q, v, u)
    ee = fit_samples(Model(start), {"q": q, "v": v, "u": u, "a": a_true})
    assert ee.reason == "" and ee.theta is not None
    np.testing.assert_allclose(ee.theta, [getattr(TRUE, k) for k in NAMES], rtol=1e-10)
    # one mode never visited: its two columns are zero and stay at the start values
    ee = fit_samples(Model(start), {"q": q, "v": np.abs(v), "u": u,
                                    "a": _pma_restated(TRUE, q, np.abs(v), u)[0]})
    np.testing.assert_allclose(ee.theta[:6], [getattr(TRUE, k) for k in NAMES[:6]], rtol=1e-10)
    assert list(ee.theta[6:]) == [start.B0d, start.B1d]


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


def test_constant_input_not_refused_where_the_law_separates_the_parameters():
    """A step from rest at one input level fixes the mass-spring-damper's m, c and k (the
    static gain 1/k, the frequency and the damping): fitted exactly, with the warning."""
    plant = MassSpringDamper(m=2.0, c=3.0, k=50.0)
    t = np.arange(3001) * 1e-3
    u = np.full(len(t), 20.0)
    q, _ = simulate(plant, t, u, x0=(0.0, 0.0))
    res = identify(experiment_from_arrays(t, q, u), MassSpringDamper(m=1.5, c=4.0, k=40.0))
    assert res.converged and res.identifiable
    assert max(rel_err(res, plant).values()) < 1e-6
    assert any("one input level (u = 20)" in w for w in res.warnings)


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
    # the files say so too: a comment in identified.toml, false in fit.json
    toml = res.to_toml()
    assert any(line.startswith("# warning: not identifiable") and "B0d" in line
               for line in toml.splitlines())
    assert tomllib.loads(toml)["plant"]["B0d"] == res.plant.B0d
    doc = json.loads(res.to_json())
    assert doc["parameters"]["B0d"]["identifiable"] is False
    assert doc["parameters"]["B0d"]["se"] is None and doc["parameters"]["K0"]["se"] > 0


def _one_pressure_level():
    t = np.arange(2001) * 1e-3
    u = np.full(len(t), 400.0)
    q, _ = simulate(TRUE, t, u, x0=(0.030, 0.0))
    return experiment_from_arrays(t, q, u)


def test_one_pressure_level_refused_where_the_pairs_cannot_be_told_apart():
    """At one pressure K0 and K1 (and F0, F1; B0i, B1i...) act only as K0 + K1 u: refused,
    naming the pairs, before any fit."""
    e = _one_pressure_level()
    with pytest.raises(IdentificationError, match=r"input is constant \(u = 400 in every "
                       r"record\), so K0 and K1, F0 and F1, B0i and B1i.* cannot be told"):
        identify(e, "pma", fix={"mass": 10.0})


def test_one_pressure_level_fits_one_of_each_pair_and_warns():
    """Fitting K0, F0, B0i with K1, F1, B1i held: the combinations K + K1 u are recovered
    (noise-free data), the one-level warning stands."""
    e = _one_pressure_level()
    start = PMA.from_preset(mass=10.0)
    res = identify(e, "pma", fix={"mass": 10.0}, free=["K0", "F0", "B0i"])
    assert res.converged
    assert any("one pressure level" in w for w in res.warnings)
    for name, slope in (("K0", "K1"), ("F0", "F1"), ("B0i", "B1i")):
        got = getattr(res.plant, name) + 400.0 * getattr(start, slope)
        want = getattr(TRUE, name) + 400.0 * getattr(TRUE, slope)
        assert got == pytest.approx(want, rel=1e-6), name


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
    (["--fix", "mass=10", "--start", "Kx=1"], "--start: 'Kx' is not a fittable parameter"),
    (["--fix", "mass=10", "--out", "a.csv"], "exists and is not a folder"),
])
def test_cli_user_errors_exit_2(tmp_path, capsys, argv, message):
    e = record()
    _write_csv(tmp_path / "a.csv", {"t": e.t, "q": e.q, "u": e.u})
    argv = [str(tmp_path / a) if a == "a.csv" else a for a in argv]
    rc = main(["identify", str(tmp_path / "a.csv"), "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and message in err, err
    assert not (tmp_path / "o" / "fit.json").exists()


def _one_level_csv(tmp_path):
    e = _one_pressure_level()
    _write_csv(tmp_path / "one_level.csv", {"t": e.t, "q": e.q, "u": e.u})
    return str(tmp_path / "one_level.csv")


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
        assert "np." not in err and len(err.strip().splitlines()) == 1, err  # one plain line
    rc = main(["identify", _one_level_csv(tmp_path), "--fix", "mass=10"])
    err = capsys.readouterr().err
    assert rc == 2 and "input is constant" in err and len(err.strip().splitlines()) == 1, err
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


def test_jacobian_columns_against_a_five_point_stencil():
    """The Jacobian the statistics use (central differences, scaled unknowns, the record's
    initial state in its own columns) against a five-point stencil of the simulation in
    the unknowns' own units, rescaled; the forward one used during the fit agrees to its
    own O(h) accuracy."""
    from proxsmc.identification.fit import _problem

    plant = MassSpringDamper(m=2.0, c=3.0, k=50.0)
    t = np.arange(1501) * 1e-3
    u = np.where((t % 0.6) < 0.3, 20.0, -15.0)
    e = experiment_from_arrays(t, simulate(plant, t, u, x0=(0.01, 0.0))[0], u)
    model = Model(plant)
    prob = _problem(model, [e], [True], model.theta0, {})
    x = np.array([2.0, 3.0, 50.0, 0.01, 0.0])
    z = x / prob.scale
    Jc, Jf = prob.jacobian(z, central=True), prob.jacobian(z)

    def q_at(xx):
        return model.simulate(xx[:3], e, xx[3:], prob.nsub)[0]

    for c in range(5):
        h = 1e-3 * max(abs(x[c]), 0.01)
        pts = [q_at(x + k * h * np.eye(5)[c]) for k in (-2, -1, 1, 2)]
        d = (pts[0] - 8 * pts[1] + 8 * pts[2] - pts[3]) / (12 * h) * prob.scale[c]
        norm = np.linalg.norm(d)
        assert norm > 0
        assert np.linalg.norm(Jc[:, c] - d) < 1e-8 * norm, c  # forward: up to 1.5e-7
        assert np.linalg.norm(Jf[:, c] - d) < 1e-6 * norm, c


def test_intervals_account_for_the_estimated_initial_state(monkeypatch):
    """The parameters' standard errors are the marginal ones of the joint covariance with
    the initial state (q0, v0): never below, and here above, those of the parameters'
    block alone (what one would get by treating the estimated state as known)."""
    import proxsmc.identification.fit as fit_mod
    from proxsmc.identification.stats import uncertainty

    seen = {}

    def spy(J, r, scale):
        seen.update(J=J, r=r, scale=scale)
        return uncertainty(J, r, scale)

    monkeypatch.setattr(fit_mod, "uncertainty", spy)
    res = identify(record(noise=2e-6), "pma", fix={"mass": 10.0})
    assert seen["J"].shape[1] == 10  # eight coefficients and (q0, v0)
    block = uncertainty(seen["J"][:, :8], seen["r"], seen["scale"][:8]).se
    assert np.all(res.se >= block * (1 - 1e-9))
    assert np.max(res.se / block) > 1.01  # 1.8 % wider for F0 on this 4 s record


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
    cap = capsys.readouterr()
    assert rc == 0
    doc = json.loads(cap.out)  # stdout is the JSON alone, the summary on stderr
    assert "proxsmc identify: pma" in cap.err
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
