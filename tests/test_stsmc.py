"""Super-twisting SMC: each discretization against a hand-written reference of its update.

The implicit step is checked against a brute-force solve (bisection, written here from the
set-valued equation, not from the closed form) of

    y + T k1 |y|^(1/2) sgn(y) + T^2 k2 Sgn(y) ∋ s_k + T (p_hat_k - w_k),

p_hat_k the perturbation estimate, for thousands of random (seeded) states, gains and periods;
the explicit one against the Euler formula.  Broken variants must fail the same checks.

On the sampled loop ``s_{k+1} = s_k + T (p - v_k)`` (written here, v_k recovered from the
output): the fixed point under a constant p is s = 0 (the prediction without p, the form
before issue 22, and the prediction ``xi = s_k`` fail this), reached exactly in finite time;
from the set ``|s| <= T^2 k2``, ``|s + T x2| <= T^2 k2`` in at most two steps (derived in
docs/model-free.md); the estimate is exact at a limit.  Closed loop: finite output inside the
limits at every sample, the anti-windup hold, the reset and refused-sample rules, the issue's
Targets and the implicit form's smaller input variation at equal gains.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import proxsmc
from proxsmc import PMA, STSMC, MassSpringDamper, ParameterError, Sine, simulate
from proxsmc.controllers.stsmc import sta_implicit_solve
from proxsmc.engine import controllers as L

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
    """u and w_{k+1} of one stsmc sample from the issue's equations (b_hat, f_hat given);
    x['ph'], x['pi']: the perturbation estimate and prediction from the previous sample
    (x['pi'] NaN: none), x['fc']: the estimate's low-pass cutoff [Hz] (0: none)."""
    T, h, k1, k2, w = x["T"], x["H"], x["k1"], x["k2"], x["w"]
    s = x["qd_dot"] - x["v"] + h * (x["qd"] - x["q"])
    if implicit:
        ph = x["ph"]
        if not math.isnan(x["pi"]):
            lam = 1.0 - math.exp(-2 * math.pi * x["fc"] * T) if x["fc"] > 0 else 1.0
            ph += lam * (s - x["pi"]) / T
        xi = s + T * (ph - w)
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
    c["k1"][zero < 0.05] = 1e-9  # next to 0 (k1 = 0 is refused: issue 23)
    c["qd_dot"][(zero > 0.05) & (zero < 0.08)] = np.nan  # on the surface: s = 0 exactly
    # the previous sample's estimate and prediction (pi NaN: a first sample)
    c["ph"] = rng.standard_normal(n) * lu(-3, 1)
    c["pi"] = c["qd_dot"] - c["v"] + 0.01 * rng.standard_normal(n) * lu(-5, 0)
    c["pi"][rng.random(n) < 0.2] = np.nan
    c["fc"] = np.where(rng.random(n) < 0.5, 0.0, lu(-1, 2))
    return c


def _case(c, i):
    x = {k: float(v[i]) for k, v in c.items()}
    if math.isnan(x["qd_dot"]):
        x["qd_dot"] = x["v"] - x["H"] * (x["qd"] - x["q"])
        x["qd"] = x["q"]
    return x


def _law_step(x, disc):
    """One Controller.step of stsmc on a mass (f = 0, b = 1/m) with w (and for the implicit
    form the estimate and the previous prediction) preset from x."""
    plant = MassSpringDamper(m=2.0, c=0.0, k=0.0, u_min=-1e15, u_max=1e15)
    fc = x["fc"] if disc == "implicit" else 0.0
    ctrl = STSMC(T=x["T"], H=x["H"], k1=x["k1"], k2=x["k2"], discretization=disc,
                 p_cutoff=fc, model=plant)
    ctrl.reset(x["q"], x["v"])
    ctrl._state[L.ST_W] = x["w"]
    t = 0.0
    if disc == "implicit":
        ctrl._state[L.ST_A] = x["ph"]
        if not math.isnan(x["pi"]):
            # a previous valid sample one period ago, with its prediction of this s
            ctrl._state[L.ST_PDOT] = x["pi"]
            ctrl._state[L.ST_TPREV] = 1.0
            t = 1.0 + x["T"]
    u = ctrl.step(t, x["q"], x["v"], x["qd"], x["qd_dot"], x["qd_ddot"])
    return u, ctrl.state[L.ST_W], dict(x, f=0.0, b=0.5, fc=fc)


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
        ds = 0.0 if math.isnan(x["pi"]) or disc == "explicit" else abs(s - x["pi"]) / x["T"]
        scale_u = (abs(xr["qd_ddot"]) + xr["H"] * abs(xr["qd_dot"] - xr["v"]) + abs(x["w"])
                   + x["k1"] * math.sqrt(abs(s)) + abs(s) / x["T"] + x["T"] * x["k2"]
                   + abs(x["ph"]) + ds) / 0.5
        scale_w = scale_w + abs(x["ph"]) + ds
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
    solve = getattr(sta_implicit_solve, "py_func", sta_implicit_solve)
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
# the sampled loop s_{k+1} = s_k + T (p - v_k): fixed point, finite-time convergence

M_SL = 2.0  # the mass of the sliding-variable plant below (b = 1/M_SL, f = 0)


def _sliding_plant(T, H, k1, k2, u_lim=1e15, **extra):
    plant = MassSpringDamper(m=M_SL, c=0.0, k=0.0, u_min=-u_lim, u_max=u_lim)
    return STSMC(T=T, H=H, k1=k1, k2=k2, model=plant, **extra)


def law_switching(ctrl):
    """A step function (k, s) -> v_k of the library's law: measurements with q = qd = 0,
    qd' = qd'' = 0, q' = -s, so that sigma_q = s; v_k is recovered from the output as
    b u - (qd'' - f + H (qd' - q')) = u / M_SL - H s (the output after the limits)."""
    def step(k, s):
        u = ctrl.step(k * ctrl.T, 0.0, -s, 0.0, 0.0, 0.0)
        return u / M_SL - ctrl.H * s
    return step


def wrong_prediction(T, k1, k2, which):
    """The implicit step with a wrong prediction, written here: 'unperturbed' the form before
    issue 22 (xi = s_k - T w_k: p taken as 0), 'no-increment' xi = s_k (w taken as p)."""
    solve = getattr(sta_implicit_solve, "py_func", sta_implicit_solve)
    state = {"w": 0.0}

    def step(k, s):
        w = state["w"]
        xi = s - T * w if which == "unperturbed" else s
        y, g = solve(xi, T * k1, T * T * k2)
        state["w"] = w + T * k2 * g
        return k1 * math.sqrt(abs(y)) * np.sign(y) + state["w"]
    return step


def sampled_loop(step, s0, p, T, n):
    """s_0..s_n of s_{k+1} = s_k + T (p - v_k) (the sliding variable under a zero-order-held
    switching term v_k and a perturbation p, the exact model of the law)."""
    s = np.empty(n + 1)
    s[0] = s0
    for k in range(n):
        s[k + 1] = s[k] + T * (p(k) - step(k, s[k]))
    return s


LOOP_CASES = [  # T, H, k1, k2, p, s0
    (1e-3, 20.0, 20.0, 400.0, 4.3, 0.01),
    (1e-3, 20.0, 20.0, 400.0, -1.0, -0.2),
    (1e-4, 5.0, 2.0, 50.0, 0.3, 1e-3),
    (1e-2, 1.0, 1.5, 2.0, -0.7, 0.5),
    (5e-3, 50.0, 300.0, 1e4, 30.0, -1.0),
    (2e-4, 10.0, 1e-3, 800.0, 2.0, 0.05),  # k1 next to 0 (0 is refused: issue 23)
]


def _settled(s, p, T, k_from):
    """s at rounding level from sample k_from on: |s| <= 1e-9 of the offset T |p| of the form
    before issue 22 (the loop's own scale)."""
    return np.all(np.abs(s[k_from:]) <= 1e-9 * T * abs(p))


@pytest.mark.parametrize("case", LOOP_CASES)
def test_fixed_point_under_a_constant_perturbation_is_s_zero(case):
    T, H, k1, k2, p, s0 = case
    n = 3000
    ctrl = _sliding_plant(T, H, k1, k2)
    ctrl.reset(0.0, -s0)
    s = sampled_loop(law_switching(ctrl), s0, lambda k: p, T, n)
    assert _settled(s, p, T, n - 100), (np.abs(s[-100:]).max(), T * p)
    # the integral holds the perturbation, the estimate is exact
    assert abs(ctrl.state[L.ST_W] - p) <= 1e-9 * abs(p)
    assert abs(ctrl.state[L.ST_A] - p) <= 1e-9 * abs(p)


@pytest.mark.parametrize("which", ["unperturbed", "no-increment"])
@pytest.mark.parametrize("case", LOOP_CASES[:4])
def test_a_wrong_prediction_fails_the_fixed_point_check(case, which):
    T, H, k1, k2, p, s0 = case
    n = 3000
    s = sampled_loop(wrong_prediction(T, k1, k2, which), s0, lambda k: p, T, n)
    assert not _settled(s, p, T, n - 100)
    if which == "unperturbed":  # settles at the offset s = T p
        assert abs(s[-1] - T * p) <= 1e-6 * T * abs(p)


def _steps_to_origin(s, p, T):
    """The first sample from which s stays at rounding level."""
    bad = np.nonzero(np.abs(s) > 1e-9 * T * abs(p))[0]
    return 0 if bad.size == 0 else int(bad[-1]) + 1


@pytest.mark.parametrize("case", LOOP_CASES)
def test_from_the_inner_set_the_origin_is_reached_in_two_steps(case):
    """|s_k| <= T^2 k2 and |s_k + T x2_k| <= T^2 k2 (x2 = p - w, the estimate exact): y = 0
    twice, then s = 0 and x2 = 0 exactly (docs/model-free.md); a third step is not needed."""
    T, H, k1, k2, p, _ = case
    rng = np.random.default_rng(7)
    d = T * T * k2
    for _ in range(50):
        s0 = d * rng.uniform(-1, 1)
        x2 = (d * rng.uniform(-1, 1) - s0) / T
        ctrl = _sliding_plant(T, H, k1, k2)
        ctrl.reset(0.0, -s0)
        ctrl._state[L.ST_W] = p - x2
        ctrl._state[L.ST_A] = p  # the estimate of a previous period, exact
        ctrl._state[L.ST_PDOT] = s0  # that period's prediction, exact
        ctrl._state[L.ST_TPREV] = -T
        s = sampled_loop(law_switching(ctrl), s0, lambda k: p, T, 6)
        assert abs(s[1]) <= 1e-9 * T * abs(p) + 1e-15 * abs(s0) / T
        assert np.all(np.abs(s[2:]) <= 1e-9 * T * abs(p))
        assert abs(ctrl.state[L.ST_W] - p) <= 1e-9 * abs(p)


def test_finite_time_convergence_from_far_away():
    """From any start the loop reaches s = 0 (to rounding) in a finite number of samples and
    stays there; the count grows with the start and falls with the gains.  No closed-form
    bound on the count is asserted (docs/model-free.md); measured 18 to 126 samples at these
    gains, 2 to 29 at 4 k1, 16 k2: the check is that it is done within 1 s at 1 kHz."""
    T, H, k1, k2, p = 1e-3, 20.0, 20.0, 400.0, 4.3
    counts = {}
    for s0 in (1e-3, 1e-2, 1e-1, 1.0, -1.0):
        for gain in (1.0, 4.0):
            ctrl = _sliding_plant(T, H, k1 * gain, k2 * gain * gain)
            ctrl.reset(0.0, -s0)
            s = sampled_loop(law_switching(ctrl), s0, lambda k: p, T, 20000)
            n = _steps_to_origin(s, p, T)
            assert n < 1000, (s0, gain, n)
            counts[s0, gain] = n
    for s0 in (1e-2, 1e-1, 1.0):
        assert counts[s0, 4.0] < counts[s0, 1.0]
    assert counts[1e-3, 1.0] < counts[1e-1, 1.0] < counts[1.0, 1.0]


@pytest.mark.parametrize("aw", [True, False])
def test_the_estimate_is_exact_while_the_output_is_at_a_limit(aw):
    """The prediction uses the output after the limits, so a limit does not corrupt p_hat
    (without the anti-windup the command stays beyond the limit for longer)."""
    T, H, k1, k2, p, s0 = 1e-3, 0.1, 20.0, 400.0, 4.3, 0.1
    # |v| <= 6 - H s: recovers, slowly
    ctrl = _sliding_plant(T, H, k1, k2, u_lim=12.0, anti_windup=aw)
    ctrl.reset(0.0, -s0)
    step = law_switching(ctrl)
    sat, s = 0, s0
    for k in range(1500):
        v = step(k, s)
        sat += ctrl.signals["saturated"] == 1.0
        if k >= 1:
            assert abs(ctrl.state[L.ST_A] - p) <= 1e-9 * abs(p), k
        s = s + T * (p - v)
    assert sat > (20 if not aw else 3)  # the start saturates
    assert abs(s) <= 1e-9 * T * abs(p)


def test_p_cutoff_low_passes_the_estimate_and_keeps_the_fixed_point():
    T, H, k1, k2, p, s0 = 1e-3, 20.0, 20.0, 400.0, 4.3, 0.01
    fc = 5.0
    ctrl = _sliding_plant(T, H, k1, k2, p_cutoff=fc)
    ctrl.reset(0.0, -s0)
    step = law_switching(ctrl)
    s, ph = s0, []
    for k in range(5000):
        s = s + T * (p - step(k, s))
        ph.append(ctrl.state[L.ST_A])
    ph = np.array(ph)
    lam = 1.0 - math.exp(-2 * math.pi * fc * T)
    # the estimate is not exact after one step (a first-order lag of p)...
    assert abs(ph[1] - p) > 0.5 * abs(p)
    assert abs(ph[1] - lam * p) <= 1e-9 * abs(p)
    # ...and the fixed point is still s = 0
    assert abs(s) <= 1e-9 * T * abs(p) and abs(ph[-1] - p) <= 1e-9 * abs(p)


def test_p_cutoff_is_refused_on_the_explicit_form():
    with pytest.raises(ParameterError, match="p_cutoff"):
        STSMC(T=1e-3, H=20.0, k1=20.0, k2=400.0, discretization="explicit", p_cutoff=5.0)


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
    ph, pred = ctrl.state[L.ST_A], ctrl.state[L.ST_PDOT]
    assert ph != 0.0  # the implicit form's perturbation estimate
    ctrl.step(0.02, math.nan, 0.0, 0.2, 0.0, 0.0)  # refused sample: w and the estimate held
    assert ctrl.signals["invalid"] == 1.0 and ctrl.state[L.ST_W] == w
    assert ctrl.state[L.ST_A] == ph and ctrl.state[L.ST_PDOT] == pred
    # the next valid sample is two periods after the last valid one: its prediction is not
    # this sample's, the estimate is held (a new prediction is made)
    ctrl.step(0.021, 0.1, 0.0, 0.2, 0.0, 0.0)
    assert ctrl.state[L.ST_A] == ph and ctrl.state[L.ST_PDOT] != pred
    ctrl.step(0.022, 0.1, 0.0, 0.2, 0.0, 0.0)  # consecutive again: updated
    assert ctrl.state[L.ST_A] != ph
    ctrl.reset(0.1, 0.0)
    assert ctrl.state[L.ST_W] == 0.0 and ctrl.state[L.ST_A] == 0.0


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
    """The issues' case (docs/model-free.md): 7 kg model, 10 kg plant, 1 m/s^2 sine at 1.7 Hz.
    Both forms, with and without the tde estimator: tv <= smc's / 10 at an RMS error no worse
    and no sample at a limit; the implicit form varies the input less than the explicit one
    (issue 22: the implicit form without tde now meets the RMS target too)."""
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
    runs = {(disc, est): proxsmc.simulate(sc.with_controller("stsmc", discretization=disc,
                                                             estimator=est, **st))
            for disc in ("implicit", "explicit") for est in ("model", "tde")}
    m = {key: r.metrics for key, r in runs.items()}
    for key, mk in m.items():
        assert mk["tv_u_per_s"] <= smc["tv_u_per_s"] / 10, key
        assert mk["rmse"] <= smc["rmse"], key
        u = runs[key]["u"]
        assert not np.any((u <= sc.model.u_min) | (u >= sc.model.u_max)), key
    for est in ("model", "tde"):
        assert m["implicit", est]["tv_u_per_s"] < m["explicit", est]["tv_u_per_s"]
    # no steady offset: the implicit form is now as accurate as the explicit one
    assert m["implicit", "model"]["rmse"] <= m["explicit", "model"]["rmse"]
