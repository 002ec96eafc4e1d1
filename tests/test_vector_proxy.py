"""The implicit proxy step of n joints with one isotropic bound (the "ball" proxy,
proxsmc.engine.controllers.ball_sgn_solve) against its set-valued definition and a
brute-force minimization, and the per-joint box against the scalar step."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from proxsmc.engine import controllers as L

RNG = np.random.default_rng(11)
CASES = [(RNG.normal(size=n), RNG.normal(size=n) * s, a, b)
         for n in (2, 3, 6) for s in (0.01, 1.0, 30.0)
         for a, b in ((1.0, 1.0), (250.0, 20.0), (4e4, 5.0))]


def _ball(x0, xstar, alpha, bound, fn=L.ball_sgn_solve):
    x, f = np.empty_like(x0), np.empty_like(x0)
    saturated = fn(x0, xstar, alpha, bound, x, f)
    return x, f, saturated


@pytest.mark.parametrize("x0,xstar,alpha,bound", CASES)
def test_the_ball_step_solves_its_inclusion(x0, xstar, alpha, bound):
    x, f, saturated = _ball(x0, xstar, alpha, bound)
    assert np.allclose(f, alpha * (x - x0), rtol=1e-12, atol=1e-12 * bound)
    assert np.linalg.norm(f) <= bound * (1.0 + 4e-16)
    r = xstar - x
    if not saturated:  # on the sliding set: x = xstar, the force inside the ball
        assert np.array_equal(x, xstar)
    else:  # the force is the bound along xstar - x, and along d = xstar - x0
        d = xstar - x0
        assert np.allclose(f, bound * r / np.linalg.norm(r), rtol=1e-10, atol=1e-12 * bound)
        assert np.allclose(f, bound * d / np.linalg.norm(d), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("x0,xstar,alpha,bound", CASES[:12])
def test_the_ball_step_minimizes_its_convex_function(x0, xstar, alpha, bound):
    """Brute force: min alpha/2 ||x - x0||^2 + bound ||xstar - x|| by Nelder-Mead."""
    x, _, _ = _ball(x0, xstar, alpha, bound)
    scale = max(np.abs(xstar - x0).max(), 1e-3)

    def cost(z):
        y = x0 + scale * z
        return (0.5 * alpha * np.sum((y - x0) ** 2) + bound * np.linalg.norm(xstar - y)) / (
            alpha * scale * scale + bound * scale)

    best = min((minimize(cost, z0, method="Nelder-Mead",
                         options={"xatol": 1e-12, "fatol": 1e-16, "maxiter": 40000})
                for z0 in (np.zeros_like(x0), (xstar - x0) / scale)), key=lambda r: r.fun)
    assert cost((x - x0) / scale) <= best.fun + 1e-12
    assert np.allclose(x0 + scale * best.x, x, rtol=0, atol=1e-5 * scale)


def test_the_box_is_the_scalar_step_per_joint_and_differs_from_the_ball_when_saturated():
    x0 = np.array([0.0, 0.0])
    xstar = np.array([3.0, 1.0])
    alpha, bound = 1.0, 1.0
    box = [L.implicit_sgn_solve(a, b, alpha, bound) for a, b in zip(x0, xstar, strict=True)]
    f_box = np.array([f for _, f in box])
    assert np.array_equal(f_box, [1.0, 1.0])  # each joint saturates on its own
    _, f_ball, saturated = _ball(x0, xstar, alpha, bound)
    assert saturated and math.isclose(np.linalg.norm(f_ball), 1.0, rel_tol=1e-15)
    # the ball keeps the direction of xstar - x0; the box turns it to the diagonal
    assert np.allclose(f_ball / np.linalg.norm(f_ball), xstar / np.linalg.norm(xstar))
    assert not np.allclose(f_box / np.linalg.norm(f_box), xstar / np.linalg.norm(xstar))
    # one joint alone: the ball is the scalar step
    for a, b in ((0.2, 5.0), (0.2, 0.5), (0.0, -7.0)):
        x, f, _ = _ball(np.array([a]), np.array([b]), 2.0, 3.0)
        assert (x[0], f[0]) == pytest.approx(L.implicit_sgn_solve(a, b, 2.0, 3.0), rel=1e-15)


def test_compiled_and_interpreted_ball_steps_give_the_same_bits():
    for x0, xstar, alpha, bound in CASES[::3]:
        a = _ball(x0, xstar, alpha, bound)
        b = _ball(x0, xstar, alpha, bound, fn=L.ball_sgn_solve.py_func)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]
