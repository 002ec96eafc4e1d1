"""The closed-form implicit proxy steps against a brute-force solve of their equations.

For thousands of random (seeded) states, references, gains and sample periods, the
set-valued backward-Euler equations of the issue are solved by bisection
(:mod:`oracle`, written from the equations, not from our code) and compared with
``Controller.step``.  Deliberately broken laws (explicit proxy, wrong sign) must fail
the same check, so that the check can fail.
"""

from __future__ import annotations

import numpy as np
import pytest
from oracle import epsmc_step_massive, epsmc_step_massless, psmc_step, solve_inclusion

from proxsmc import EPSMC, PMA, PSMC, MassSpringDamper

N_CASES = 2000
RTOL = 1e-9
EPS = np.finfo(float).eps
ROUND = 64.0  # ulps of the magnitude scale of a quantity


def _loguniform(rng, lo, hi, n):
    return 10.0 ** rng.uniform(lo, hi, n)


def _plant(name):
    if name == "msd":
        # wide limits: the command is compared before and after saturation
        return MassSpringDamper(u_min=-1e12, u_max=1e12)
    return PMA.from_preset("reynolds2003", mass=10.0)


def random_cases(seed, n, plant_name):
    """Random gains, periods, states and references; proxies near and far from q."""
    rng = np.random.default_rng(seed)
    if plant_name == "msd":
        q = rng.uniform(-0.9, 0.9, n)
        scale = 0.1
    else:
        q = rng.uniform(0.02, 0.035, n)  # PMA contraction where b_hat > 0
        scale = 0.003
    c = {
        "T": _loguniform(rng, -4, -1, n),
        "KP": _loguniform(rng, 0, 6, n),
        "KD": _loguniform(rng, -3, 3, n),
        "KI": _loguniform(rng, 0, 7, n),
        "H": _loguniform(rng, -3, 2, n),
        "Gamma": _loguniform(rng, -2, 4, n),
        "m_p": _loguniform(rng, -4, 1, n),
        "q": q,
    }
    # some zero gains (never KP and KD together)
    zero = rng.random(n)
    c["KP"][zero < 0.08] = 0.0
    c["KD"][(zero > 0.08) & (zero < 0.16)] = 0.0
    c["KI"][zero > 0.85] = 0.0
    c["Gamma"][(zero > 0.5) & (zero < 0.52)] = 0.0

    def spread(k):
        return scale * rng.standard_normal(n) * _loguniform(rng, -5, 0, n) * k

    c["P"] = q + spread(1.0)
    c["qd"] = q + spread(1.0)
    c["v"] = spread(10.0)
    c["W"] = spread(10.0)
    c["qd_dot"] = spread(10.0)
    c["qd_ddot"] = spread(300.0)
    c["A"] = spread(0.1)
    c["t"] = rng.uniform(0.0, 10.0, n)
    # the same measurement twice in a row for a few cases (proxy at rest on the surface)
    same = rng.random(n) < 0.03
    c["P"][same] = c["qd"][same]
    return c


def _scalar(c, i):
    return {k: float(v[i]) for k, v in c.items()}


def run_steps(make, cases, n, plant, reset_kw):
    """One step of a fresh controller per case from the state given by ``reset_kw(case)``."""
    keys = ("u", "p", "p_dot", "coupling", "u_cmd", "f_hat", "b_hat", "sigma_p", "a", "b_clamped")
    out = {k: np.empty(n) for k in keys}
    for i in range(n):
        ci = _scalar(cases, i)
        ctrl = make(ci).with_model(plant)
        ctrl.reset(**reset_kw(ci))
        u = ctrl.step(ci["t"], ci["q"], ci["v"], ci["qd"], ci["qd_dot"], ci["qd_ddot"])
        sig = ctrl.signals
        out["u"][i] = u
        for k in keys[1:8]:
            out[k][i] = sig[k]
        out["b_clamped"][i] = sig["b_clamped"]
        out["a"][i] = ctrl.state[2]
    return out


def model_terms(plant, c):
    """f_hat and b_hat at the measured state, b_hat clamped to the plant's minimum."""
    fb = np.array([plant.fb(q, v, t) for q, v, t in zip(c["q"], c["v"], c["t"], strict=True)])
    f, b = fb[:, 0], fb[:, 1]
    bmin = plant.b_min_default
    b = np.where(plant.b_sign * b >= bmin, b, plant.b_sign * bmin)
    return f, b


def bad_fraction(got, expected, scale, rtol=RTOL):
    """Share of cases where |got - expected| > rtol |expected| + 64 eps scale."""
    tol = rtol * np.abs(expected) + ROUND * EPS * scale
    return np.mean(~(np.abs(got - expected) <= tol))


def assert_close(name, got, expected, scale, rtol=RTOL):
    """Relative ``rtol`` agreement, plus a rounding floor of ``ROUND`` ulps of ``scale``, the
    sum of the magnitudes of the terms that make the quantity (they cancel: p' = (p - P)/T)."""
    tol = rtol * np.abs(expected) + ROUND * EPS * scale
    err = np.abs(got - expected)
    bad = ~(err <= tol)
    if bad.any():
        i = int(np.argmax(err / tol))
        raise AssertionError(f"{name}: {bad.sum()} of {len(got)} cases differ; worst case "
                             f"{i}: got {got[i]!r}, brute force {expected[i]!r}")


def p_scale(c):
    return (np.abs(c["P"]) + np.abs(c["q"]) + np.abs(c["qd"])
            + c["T"] * (np.abs(c["v"]) + np.abs(c["qd_dot"]) + np.abs(c["W"])))


# ---------------------------------------------------------------------------------------
# EPSMC, massless proxy

def epsmc_expected(c, plant):
    p, pdot, coupling, on = epsmc_step_massless(c["T"], c["KP"], c["KD"], c["H"], c["Gamma"],
                                                c["P"], c["q"], c["v"], c["qd"], c["qd_dot"])
    f, b = model_terms(plant, c)
    u = (coupling - f - c["H"] * c["v"] + c["H"] * c["qd_dot"] + c["qd_ddot"]) / b
    return dict(p=p, p_dot=pdot, coupling=coupling, u_cmd=u, on=on, f_hat=f, b_hat=b)


def epsmc_scales(c, exp):
    sp = p_scale(c)
    sc = (c["KP"] * (sp + np.abs(c["q"])) + c["KD"] * (sp / c["T"] + np.abs(c["v"]))
          + c["Gamma"])
    su = (sc + np.abs(exp["f_hat"]) + c["H"] * (np.abs(c["v"]) + np.abs(c["qd_dot"]))
          + np.abs(c["qd_ddot"])) / np.abs(exp["b_hat"])
    return dict(p=sp, p_dot=sp / c["T"], coupling=sc, u_cmd=su)


def check_against(got, exp, scales, plant):
    for k in ("p", "p_dot", "coupling", "u_cmd"):
        assert_close(k, got[k], exp[k], scales[k])
    assert_close("f_hat", got["f_hat"], exp["f_hat"], np.abs(exp["f_hat"]))
    np.testing.assert_array_equal(got["b_hat"], exp["b_hat"])
    np.testing.assert_array_equal(got["u"], np.clip(got["u_cmd"], plant.u_min, plant.u_max))


@pytest.mark.parametrize("plant_name", ["msd", "pma"])
def test_epsmc_massless_step_equals_brute_force(plant_name):
    plant = _plant(plant_name)
    c = random_cases(1, N_CASES, plant_name)
    got = run_steps(lambda ci: EPSMC(T=ci["T"], KP=ci["KP"], KD=ci["KD"], H=ci["H"],
                                     Gamma=ci["Gamma"]),
                    c, N_CASES, plant, lambda ci: dict(q0=ci["q"], qdot0=ci["W"], p0=ci["P"]))
    exp = epsmc_expected(c, plant)
    # both regimes of the set-valued equation are exercised
    assert 0.1 < exp["on"].mean() < 0.9
    check_against(got, exp, epsmc_scales(c, exp), plant)
    # the coupling bound holds exactly
    assert np.all(np.abs(got["coupling"]) <= c["Gamma"])


def test_epsmc_step_satisfies_the_inclusion():
    """Residual check on our own output: |c| <= Gamma; |c| < Gamma only on the surface,
    c = +Gamma only where sigma >= 0 and c = -Gamma only where sigma <= 0."""
    plant = _plant("msd")
    c = random_cases(2, N_CASES, "msd")
    got = run_steps(lambda ci: EPSMC(T=ci["T"], KP=ci["KP"], KD=ci["KD"], H=ci["H"],
                                     Gamma=ci["Gamma"]),
                    c, N_CASES, plant, lambda ci: dict(q0=ci["q"], qdot0=0.0, p0=ci["P"]))
    sigma = c["qd_dot"] - got["p_dot"] + c["H"] * (c["qd"] - got["p"])
    sig_scale = np.abs(c["qd_dot"]) + p_scale(c) / c["T"] + c["H"] * p_scale(c)
    assert np.all(np.abs(got["sigma_p"] - sigma) <= 1e3 * EPS * sig_scale)
    inside = np.abs(got["coupling"]) < c["Gamma"]
    assert np.all(np.abs(sigma[inside]) <= 1e3 * EPS * sig_scale[inside])
    up = got["coupling"] == c["Gamma"]
    down = got["coupling"] == -c["Gamma"]
    assert np.all(sigma[up & ~down] >= -1e3 * EPS * sig_scale[up & ~down])
    assert np.all(sigma[down & ~up] <= 1e3 * EPS * sig_scale[down & ~up])
    assert np.all(inside | up | down)


# ---------------------------------------------------------------------------------------
# EPSMC, proxy with mass (eq. 7)

@pytest.mark.parametrize("plant_name", ["msd", "pma"])
def test_epsmc_massive_step_equals_brute_force(plant_name):
    plant = _plant(plant_name)
    c = random_cases(3, N_CASES, plant_name)
    got = run_steps(lambda ci: EPSMC(T=ci["T"], KP=ci["KP"], KD=ci["KD"], H=ci["H"],
                                     Gamma=ci["Gamma"], m_p=ci["m_p"]),
                    c, N_CASES, plant, lambda ci: dict(q0=ci["q"], qdot0=ci["W"], p0=ci["P"]))
    p, w, coupling, on = epsmc_step_massive(c["T"], c["KP"], c["KD"], c["H"], c["Gamma"],
                                            c["m_p"], c["P"], c["W"], c["q"], c["v"], c["qd"],
                                            c["qd_dot"], c["qd_ddot"])
    assert 0.1 < on.mean() < 0.9
    f, b = model_terms(plant, c)
    u = (coupling - f - c["H"] * c["v"] + c["H"] * c["qd_dot"] + c["qd_ddot"]) / b
    exp = dict(p=p, p_dot=w, coupling=coupling, u_cmd=u, f_hat=f, b_hat=b)
    sw = (np.abs(c["W"]) + np.abs(c["qd_dot"]) + np.abs(c["v"]) + np.abs(c["qd_ddot"]) * c["T"]
          + (c["KP"] * c["T"] * p_scale(c) + c["Gamma"] * c["T"] / c["m_p"])
          / (1.0 + c["KD"] * c["T"] / c["m_p"]) + p_scale(c) / c["T"])
    sp = p_scale(c) + c["T"] * sw
    sc = c["KP"] * (sp + np.abs(c["q"])) + c["KD"] * (sw + np.abs(c["v"])) + c["Gamma"]
    su = (sc + np.abs(f) + c["H"] * (np.abs(c["v"]) + np.abs(c["qd_dot"]))
          + np.abs(c["qd_ddot"])) / np.abs(b)
    check_against(got, exp, dict(p=sp, p_dot=sw, coupling=sc, u_cmd=su), plant)


# ---------------------------------------------------------------------------------------
# Kikuuwe's PSMC (PID coupling), both output modes, from a state with an integral

def psmc_check(c, plant, output, first):
    """``first``: one step from reset; else a second step from the state the first left."""
    n = N_CASES
    got = {}
    states = np.empty((n, 3))
    u0 = 400.0 if plant.type_name == "pma" else 3.0
    keys = ("u", "p", "p_dot", "coupling", "u_cmd", "f_hat", "b_hat", "a")
    for k in keys:
        got[k] = np.empty(n)
    rng = np.random.default_rng(7)
    jitter = rng.standard_normal((n, 3))
    for i in range(n):
        ci = _scalar(c, i)
        ctrl = PSMC(T=ci["T"], KP=ci["KP"], KI=ci["KI"], KD=ci["KD"], H=ci["H"] * 1e-2,
                    F=ci["Gamma"], output=output, u0=u0, model=plant)
        ctrl.reset(ci["q"], ci["W"], p0=ci["P"])
        args = (ci["t"], ci["q"], ci["v"], ci["qd"], ci["qd_dot"], ci["qd_ddot"])
        if not first:
            # a first step elsewhere, then the step under test from the state it left
            ctrl.step(ci["t"] - ci["T"], ci["q"] + 1e-3 * jitter[i, 0] * abs(ci["P"] - ci["q"]),
                      ci["v"] * (1 + jitter[i, 1]), ci["qd"], ci["qd_dot"], ci["qd_ddot"])
        st = ctrl.state
        states[i] = st[:3]
        u = ctrl.step(*args)
        sig = ctrl.signals
        got["u"][i] = u
        for k in keys[1:7]:
            got[k][i] = sig[k]
        got["a"][i] = ctrl.state[2]
    P, A = states[:, 0], states[:, 2]
    H = c["H"] * 1e-2
    p, pdot, a, tau, on = psmc_step(c["T"], c["KP"], c["KI"], c["KD"], H, c["Gamma"], P, A,
                                    c["q"], c["v"], c["qd"], c["qd_dot"])
    assert 0.1 < on.mean() < 0.9
    f, b = model_terms(plant, c)
    if output == "model":
        u = (tau + c["qd_ddot"] - f) / b
    else:
        u = u0 + tau
    cc = dict(c, P=P)
    sp = p_scale(cc)
    st = (c["KP"] * (sp + np.abs(c["q"])) + c["KI"] * (np.abs(A) + c["T"] * sp)
          + c["KD"] * (sp / c["T"] + np.abs(c["v"])) + c["Gamma"])
    su = (st + np.abs(c["qd_ddot"]) + np.abs(f)) / np.abs(b) if output == "model" else st + u0
    exp = dict(p=p, p_dot=pdot, coupling=tau, u_cmd=u, f_hat=f, b_hat=b)
    check_against(got, exp, dict(p=sp, p_dot=sp / c["T"], coupling=st, u_cmd=su), plant)
    assert_close("a", got["a"], a, np.abs(A) + c["T"] * sp)
    assert np.all(np.abs(got["coupling"]) <= c["Gamma"])


@pytest.mark.parametrize("output", ["model", "force"])
@pytest.mark.parametrize("first", [True, False], ids=["from-reset", "second-step"])
def test_psmc_step_equals_brute_force(output, first):
    plant = _plant("msd")
    psmc_check(random_cases(4, N_CASES, "msd"), plant, output, first)


def test_psmc_step_equals_brute_force_pma():
    plant = _plant("pma")
    psmc_check(random_cases(5, N_CASES, "pma"), plant, "model", False)


# ---------------------------------------------------------------------------------------
# The same check must reject broken laws

def explicit_epsmc(c):
    """Forward (explicit) proxy: sgn evaluated at the previous proxy position."""
    T, KP, KD, H = c["T"], c["KP"], c["KD"], c["H"]
    sigma_old = c["qd_dot"] - c["W"] + H * (c["qd"] - c["P"])
    coupling = c["Gamma"] * np.sign(sigma_old)
    # K_P (p - q) + K_D ((p - P)/T - v) = coupling, solved for p
    p = (coupling + KP * c["q"] + KD * c["P"] / T + KD * c["v"]) / (KP + KD / T)
    return p, (p - c["P"]) / T, coupling


def wrong_sign_epsmc(c):
    """Sliding variable with the sign of the H term flipped (sigma = e' - H e)."""
    T, KP, KD, H = c["T"], c["KP"], c["KD"], c["H"]
    # closed form of the backward-Euler inclusion with sigma = qd' - p' - H (qd - p)
    alpha = KP + KD / T
    p0 = (KP * c["q"] + KD * c["P"] / T + KD * c["v"]) / alpha
    pstar = (c["qd_dot"] + c["P"] / T - H * c["qd"]) / (1.0 / T - H)
    lim = c["Gamma"] / alpha
    p = np.clip(pstar, p0 - lim, p0 + lim)
    return p, (p - c["P"]) / T, alpha * (p - p0)


@pytest.mark.parametrize("broken", [explicit_epsmc, wrong_sign_epsmc],
                         ids=["explicit-proxy", "wrong-sign"])
def test_brute_force_check_rejects_a_broken_law(broken):
    c = random_cases(6, N_CASES, "msd")
    p_exp, pdot_exp, c_exp, _ = epsmc_step_massless(c["T"], c["KP"], c["KD"], c["H"],
                                                    c["Gamma"], c["P"], c["q"], c["v"],
                                                    c["qd"], c["qd_dot"])
    p, pdot, coupling = broken(c)
    sp = p_scale(c)
    sc = c["KP"] * (sp + np.abs(c["q"])) + c["KD"] * (sp / c["T"] + np.abs(c["v"])) + c["Gamma"]
    assert bad_fraction(p, p_exp, sp) > 0.2
    assert bad_fraction(coupling, c_exp, sc) > 0.2
    with pytest.raises(AssertionError):
        assert_close("p", p, p_exp, sp)


def test_brute_force_check_rejects_subtly_broken_laws():
    """Subtle slips (an explicit integral in PSMC, an explicit spring in the massive proxy)
    solved exactly, then judged by the same check: a good share of the cases must fail."""
    c = random_cases(8, N_CASES, "msd")
    T, KP, KI, KD, H, F = c["T"], c["KP"], c["KI"], c["KD"], 1e-2 * c["H"], c["Gamma"]
    P, A, q, v = c["P"], c["A"], c["q"], c["v"]
    p_ok, _, _, tau_ok, _ = psmc_step(T, KP, KI, KD, H, F, P, A, q, v, c["qd"], c["qd_dot"])
    p_bad, tau_bad, _ = solve_inclusion(
        lambda p: KP * (p - q) + KI * A + KD * ((p - P) / T - v),  # a_{k-1} instead of a_k
        lambda p: (c["qd"] - p) + H * (c["qd_dot"] - (p - P) / T), F, q)
    sp = p_scale(c)
    st = KP * (sp + np.abs(q)) + KI * (np.abs(A) + T * sp) + KD * (sp / T + np.abs(v)) + F
    assert bad_fraction(tau_bad, tau_ok, st) > 0.2
    assert bad_fraction(p_bad, p_ok, sp) > 0.2

    mp, W = c["m_p"], c["W"]
    p_ok, w_ok, _, _ = epsmc_step_massive(T, KP, KD, c["H"], F, mp, P, W, q, v, c["qd"],
                                          c["qd_dot"], c["qd_ddot"])
    w_bad, _, _ = solve_inclusion(
        lambda w: (mp * (w - W) / T + mp * c["H"] * w + KP * (P - q) + KD * (w - v)
                   - mp * c["qd_ddot"] - mp * c["H"] * c["qd_dot"]),  # spring at p_{k-1}
        lambda w: c["qd_dot"] - w + c["H"] * (c["qd"] - P - T * w), F, W)
    assert bad_fraction(w_bad, w_ok, np.abs(W) + sp / T) > 0.2
