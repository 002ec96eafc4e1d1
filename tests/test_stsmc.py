"""Super-twisting SMC: each discretization against a hand-written reference of its update.

The implicit step is checked against a brute-force solve (bisection, written here from the
set-valued equation, not from the closed form) of

    y + T k1 |y|^(1/2) sgn(y) + T^2 k2 Sgn(y) ∋ s_k - T w_k,

for thousands of random (seeded) states, gains and periods; the explicit one against the
Euler formula.  Broken variants must fail the same checks.  Closed loop: finite output inside
the limits at every sample, the anti-windup hold, the reset rules, and the implicit form's
smaller input variation at equal gains.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import proxsmc
from proxsmc import PMA, STSMC, MassSpringDamper, ParameterError, Sine, simulate
from proxsmc.laws import controllers as L

N_CASES = 2000
RTOL = 1e-9


def bisect_sta(xi, a, c, iters=200):
    """y of y + a |y|^(1/2) sgn(y) + c Sgn(y) ∋ xi by bisection of the monotone map."""
    if abs(xi) <= c:
        return 0.0  # 0 + c [-1, 1] contains xi
    # |xi| > c: y has the sign of xi, F(0+) = c < |xi| <= F(|xi|) on that side
    lo, hi = (0.0, xi) if xi > 0 else (xi, 0.0)

    def F(y):
        sg = 1.0 if y > 0 else -1.0
        return y + a * math.sqrt(abs(y)) * sg + c * sg

    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if mid == 0.0 or F(mid) == xi:
            break
        if F(mid) < xi:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def reference_step(x, implicit, broken=None):
    """u and w_{k+1} of one stsmc sample from the issue's equations (b_hat, f_hat given)."""
    T, h, k1, k2, w = x["T"], x["H"], x["k1"], x["k2"], x["w"]
    s = x["qd_dot"] - x["v"] + h * (x["qd"] - x["q"])
    if implicit:
        xi = s - T * w
        y = bisect_sta(xi, T * k1, T * T * k2)
        g = (1.0 if y > 0 else -1.0) if y != 0.0 else (xi / (T * T * k2) if k2 > 0 else 0.0)
        if broken == "sign":
            g = -g
        w_new = w + T * k2 * g
        sw = k1 * math.sqrt(abs(y)) * np.sign(y) + w_new
    else:
        sg = float(np.sign(s))
        sw = k1 * math.sqrt(abs(s)) * sg + w
        w_new = w + T * k2 * sg
        if broken == "late":
            sw = k1 * math.sqrt(abs(s)) * sg + w_new
    u = (x["qd_ddot"] - x["f"] + h * (x["qd_dot"] - x["v"]) + sw) / x["b"]
    return u, w_new


def random_cases(seed, n):
    rng = np.random.default_rng(seed)

    def lu(lo, hi):
        return 10.0 ** rng.uniform(lo, hi, n)

    c = {"T": lu(-4, -2), "H": lu(-1, 2), "k1": lu(-1, 2.5), "k2": lu(0, 4),
         "q": rng.uniform(-0.5, 0.5, n)}
    spread = 0.01 * rng.standard_normal(n) * lu(-5, 0)
    c["qd"] = c["q"] + spread
    c["v"] = 0.1 * rng.standard_normal(n) * lu(-5, 0)
    c["qd_dot"] = c["v"] + 0.1 * rng.standard_normal(n) * lu(-6, 0)
    c["qd_ddot"] = rng.standard_normal(n)
    c["w"] = rng.standard_normal(n) * lu(-3, 1)
    zero = rng.random(n)
    c["k1"][zero < 0.05] = 0.0
    c["qd_dot"][(zero > 0.05) & (zero < 0.08)] = np.nan  # on the surface: s = 0 exactly
    return c


def _case(c, i):
    x = {k: float(v[i]) for k, v in c.items()}
    if math.isnan(x["qd_dot"]):
        x["qd_dot"] = x["v"] - x["H"] * (x["qd"] - x["q"])
        x["qd"] = x["q"]
    return x


def _law_step(x, disc):
    """One Controller.step of stsmc on a mass (f = 0, b = 1/m) with w preset to x['w']."""
    plant = MassSpringDamper(m=2.0, c=0.0, k=0.0, u_min=-1e15, u_max=1e15)
    ctrl = STSMC(T=x["T"], H=x["H"], k1=x["k1"], k2=x["k2"], discretization=disc,
                 model=plant)
    ctrl.reset(x["q"], x["v"])
    ctrl._state[L.ST_W] = x["w"]
    u = ctrl.step(0.0, x["q"], x["v"], x["qd"], x["qd_dot"], x["qd_ddot"])
    return u, ctrl.state[L.ST_W], dict(x, f=0.0, b=0.5)


def _close(a, b, scale):
    return abs(a - b) <= RTOL * scale + 1e-300


@pytest.mark.parametrize("disc", ["implicit", "explicit"])
def test_step_equals_the_hand_written_reference(disc):
    c = random_cases(11, N_CASES)
    for i in range(N_CASES):
        x = _case(c, i)
        u, w, xr = _law_step(x, disc)
        u_ref, w_ref = reference_step(xr, disc == "implicit")
        scale_w = abs(x["w"]) + x["T"] * x["k2"] + 1e-12
        assert _close(w, w_ref, scale_w), (i, w, w_ref)
        s = xr["qd_dot"] - xr["v"] + xr["H"] * (xr["qd"] - xr["q"])
        scale_u = (abs(xr["qd_ddot"]) + xr["H"] * abs(xr["qd_dot"] - xr["v"]) + abs(x["w"])
                   + x["k1"] * math.sqrt(abs(s)) + abs(s) / x["T"] + x["T"] * x["k2"]) / 0.5
        assert _close(u, u_ref, scale_u), (i, u, u_ref)


@pytest.mark.parametrize("broken", ["sign", "explicit"])
def test_the_reference_check_rejects_a_broken_implicit_law(broken):
    c = random_cases(12, 300)
    bad = 0
    for i in range(300):
        x = _case(c, i)
        u, w, xr = _law_step(x, "implicit")
        if broken == "sign":
            _, w_ref = reference_step(xr, True, broken="sign")
        else:
            _, w_ref = reference_step(xr, False)
        bad += not _close(w, w_ref, abs(x["w"]) + x["T"] * x["k2"] + 1e-12)
    assert bad > 30


def test_the_reference_check_rejects_a_late_explicit_law():
    c = random_cases(13, 300)
    bad = 0
    for i in range(300):
        x = _case(c, i)
        u, _, xr = _law_step(x, "explicit")
        u_ref, _ = reference_step(xr, False, broken="late")
        bad += not math.isclose(u, u_ref, rel_tol=1e-9, abs_tol=1e-12)
    assert bad > 30


def test_implicit_solution_satisfies_the_inclusion():
    rng = np.random.default_rng(5)
    solve = getattr(L.sta_implicit_solve, "py_func", L.sta_implicit_solve)
    for _ in range(5000):
        xi = rng.standard_normal() * 10.0 ** rng.uniform(-8, 1)
        a = 10.0 ** rng.uniform(-5, 0) * (rng.random() > 0.05)
        c = 10.0 ** rng.uniform(-8, 0)
        y, g = solve(xi, a, c)
        assert -1.0 <= g <= 1.0
        if y != 0.0:
            assert g == np.sign(y)
        resid = y + a * math.sqrt(abs(y)) * np.sign(y) + c * g - xi
        assert abs(resid) <= 1e-12 * (abs(xi) + c + 1e-300)


# ---------------------------------------------------------------------------------------
# closed loop

def _pma_run(disc, duration=1.0, **extra):
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    ctrl = STSMC(T=1e-3, H=20.0, k1=20.0, k2=400.0, discretization=disc, **extra)
    return plant, simulate(plant, ctrl.with_model(plant.replace(mass=7.0)),
                           Sine(amplitude=0.002, frequency=0.5, offset=0.0345),
                           duration=duration, q0=0.0345)


@pytest.mark.parametrize("disc", ["implicit", "explicit"])
def test_output_finite_and_within_limits_at_every_sample(disc):
    plant, r = _pma_run(disc)
    for name in ("q", "u", "w"):
        assert np.all(np.isfinite(r[name])), name
    assert np.all((r["u"] >= plant.u_min) & (r["u"] <= plant.u_max))
    assert r.metrics["diverged"] == 0.0
    assert r.metrics["rmse"] < 5e-4


def test_implicit_has_less_input_variation_than_explicit_at_equal_gains():
    _, imp = _pma_run("implicit")
    _, exp = _pma_run("explicit")
    assert imp.metrics["tv_u_per_s"] < 0.5 * exp.metrics["tv_u_per_s"]


@pytest.mark.parametrize("disc", ["implicit", "explicit"])
def test_anti_windup_holds_w_while_the_command_is_beyond_a_limit(disc):
    sc = proxsmc.load_scenario("pma-step").with_values({"simulation.duration": 0.5})
    sc = sc.with_controller("stsmc", T=1e-3, H=20.0, k1=20.0, k2=4000.0, discretization=disc)
    r = proxsmc.simulate(sc)
    umin, umax = sc.model.u_min, sc.model.u_max
    w = r["w"]
    w_prev = np.concatenate([[0.0], w[:-1]])
    beyond = (r["u_cmd"] > umax) | (r["u_cmd"] < umin)
    assert beyond.sum() > 10  # the step saturates
    # where the command is beyond a limit, w never moves further into it
    push = np.sign(w - w_prev)
    assert not np.any(beyond & (r["u_cmd"] > umax) & (push > 0))
    assert not np.any(beyond & (r["u_cmd"] < umin) & (push < 0))
    free = proxsmc.simulate(sc.with_values({"controller.anti_windup": False}))
    assert np.max(np.abs(free["w"])) > np.max(np.abs(w))  # without it w winds up further


def test_reset_rules():
    plant = MassSpringDamper()
    ctrl = STSMC(T=1e-3, H=5.0, k1=2.0, k2=50.0, model=plant)
    ctrl.reset(0.1, 0.0)
    assert ctrl.state[L.ST_W] == 0.0
    for k in range(20):
        ctrl.step(k * 1e-3, 0.1, 0.0, 0.2, 0.0, 0.0)
    w = ctrl.state[L.ST_W]
    assert w != 0.0
    ctrl.step(0.02, math.nan, 0.0, 0.2, 0.0, 0.0)  # refused sample: w held
    assert ctrl.signals["invalid"] == 1.0 and ctrl.state[L.ST_W] == w
    ctrl.reset(0.1, 0.0)
    assert ctrl.state[L.ST_W] == 0.0


def test_bad_keys_are_refused():
    base = proxsmc.load_scenario("pma-tracking")
    for gains, word in ((dict(H=20.0, k1=20.0, k2=400.0, discretization="backward"),
                         "discretization"),
                        (dict(H=20.0, k1=-1.0, k2=400.0), "k1"),
                        (dict(H=20.0, k1=20.0), "k2"),
                        (dict(H=20.0, k1=20.0, k2=400.0, Gamma=3.0), "Gamma")):
        with pytest.raises(ParameterError, match=word):
            base.with_controller("stsmc", T=1e-3, **gains)


def test_targets_of_the_issue_case():
    """The issue's case (docs/model-free.md): 7 kg model, 10 kg plant, 1 m/s^2 sine at 1.7 Hz.
    Explicit stsmc: tv <= smc's / 10 at an RMS error no worse; implicit: less input variation
    than explicit, and with the tde estimator also tv <= smc's / 10 at an RMS no worse (without
    it, its O(T) offset loses the RMS: measured and documented, not a target met)."""
    doc = {"plant": {"type": "pma", "preset": "reynolds2003", "mass": 10.0},
           "model": {"mass": 7.0},
           "controller": {"type": "smc", "T": 1e-3, "H": 20.0, "Gamma": 20.0},
           "reference": {"type": "sine", "amplitude": 0.002, "frequency": 0.5,
                         "offset": 0.0345},
           "disturbance": {"type": "sine", "amplitude": 1.0, "frequency": 1.7},
           "simulation": {"duration": 10.0, "q0": 0.0345}}
    sc = proxsmc.load_scenario(doc)
    smc = proxsmc.simulate(sc).metrics
    st = dict(T=1e-3, H=20.0, k1=20.0, k2=400.0)
    m = {(disc, est): proxsmc.simulate(sc.with_controller("stsmc", discretization=disc,
                                                          estimator=est, **st)).metrics
         for disc in ("implicit", "explicit") for est in ("model", "tde")}
    for key in (("explicit", "model"), ("implicit", "tde"), ("explicit", "tde")):
        assert m[key]["tv_u_per_s"] <= smc["tv_u_per_s"] / 10, key
        assert m[key]["rmse"] <= smc["rmse"], key
        assert m[key]["saturated_fraction"] == 0.0, key
    for est in ("model", "tde"):
        assert m["implicit", est]["tv_u_per_s"] < m["explicit", est]["tv_u_per_s"]
    assert m["implicit", "model"]["tv_u_per_s"] <= smc["tv_u_per_s"] / 10
