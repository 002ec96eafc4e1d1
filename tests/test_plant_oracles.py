"""Independent oracles of the built-in plants' equations, restated from their sources.

Nothing here calls the plants' own laws to build the expectation: each oracle is the
published model written again in its own units, compared with ``Plant.fb`` (and with
the compiled ``q'' = f + b u``) at random states and inputs. A plant law with a wrong
sign, unit or coefficient fails here even if every other test shares the mistake.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from proxsmc import PMA, MagLev, MassSpringDamper, Pendulum

RNG_SEED = 20031


# -- pneumatic muscle -------------------------------------------------------------------
# Reynolds, Repperger, Phillips & Bandry, Ann. Biomed. Eng. 31 (2003), three-element model,
# as reprinted by Lilly & Quesada, IEEE TNSRE 12(3) (2004), eq. 2.1-2.4, in N, mm, kPa:
#   M x'' + B(P) x' + K(P) x = F(P) - M g,   x the contraction [mm]
#   K = 5.71 + 0.0307 P  [N/mm],  F = 179.2 + 1.39 P  [N]
#   B = 1.01 + 0.00691 P [N s/mm] while inflating (x' >= 0), 0.6 - 0.000803 P deflating
PUBLISHED_MM = dict(K0=5.71, K1=0.0307, F0=179.2, F1=1.39, B0i=1.01, B1i=0.00691, B0d=0.6,
                    B1d=-0.000803)


def pma_accel_mm(x_mm, v_mm, P, M, g, c=PUBLISHED_MM):
    """x'' [mm/s^2] of the published model: forces in N, so the mass term needs kg*mm/s^2
    = 1e-3 N."""
    K = c["K0"] + c["K1"] * P
    F = c["F0"] + c["F1"] * P
    B = c["B0i"] + c["B1i"] * P if v_mm >= 0 else c["B0d"] + c["B1d"] * P
    force = F - M * g - B * v_mm - K * x_mm  # N
    return force / (M * 1e-3)


def test_pma_preset_is_the_published_model_converted():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(200):
        M = rng.uniform(0.5, 20.0)
        plant = PMA.from_preset("reynolds2003", mass=M)
        x = rng.uniform(0.0, 0.06)  # m
        v = rng.uniform(-0.3, 0.3) * (1 if rng.random() < 0.8 else 0)  # m/s, sometimes 0
        P = rng.uniform(207.0, 621.0)
        f, b = plant.fb(x, v)
        want = pma_accel_mm(1e3 * x, 1e3 * v, P, M, plant.g) * 1e-3  # m/s^2
        got = f + b * P
        assert got == pytest.approx(want, rel=1e-12, abs=1e-12 * (abs(f) + abs(b * P)))
        # b = d q'' / d P: the published model is affine in P
        b_want = (pma_accel_mm(1e3 * x, 1e3 * v, P + 1.0, M, plant.g)
                  - pma_accel_mm(1e3 * x, 1e3 * v, P, M, plant.g)) * 1e-3
        assert b == pytest.approx(b_want, rel=1e-9, abs=1e-12)


def test_pma_other_coefficients_follow_the_same_equation():
    """The law is the equation, not the preset: random coefficients, same oracle."""
    rng = np.random.default_rng(RNG_SEED + 1)
    for _ in range(100):
        c = {k: v * rng.uniform(0.5, 1.5) for k, v in PUBLISHED_MM.items()}
        si = {k: (v * 1e3 if k in ("K0", "K1", "B0i", "B1i", "B0d", "B1d") else v)
              for k, v in c.items()}  # N/mm -> N/m, N s/mm -> N s/m
        plant = PMA(mass=10.0, **si)
        x, v, P = rng.uniform(0, 0.06), rng.uniform(-0.2, 0.2), rng.uniform(207, 621)
        f, b = plant.fb(x, v)
        want = pma_accel_mm(1e3 * x, 1e3 * v, P, 10.0, plant.g, c) * 1e-3
        assert f + b * P == pytest.approx(want, rel=1e-11)


def test_pma_oracle_would_catch_a_sign_error():
    """The oracle can fail: the printed eq. (24) signs (REFERENCE 1) disagree with it."""
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    x, v, P = 0.03, 0.05, 400.0
    f, b = plant.fb(x, v)
    c = PUBLISHED_MM
    K, B = c["K0"] + c["K1"] * P, c["B0i"] + c["B1i"] * P
    F = c["F0"] + c["F1"] * P
    printed = (F - 10.0 * plant.g + B * 50.0 + K * 30.0) / (10.0 * 1e-3) * 1e-3
    assert abs(f + b * P - printed) > 1.0


# -- pendulum / single joint -------------------------------------------------------------
# Point mass m on a massless rod of length l, viscous joint friction, torque tau
# (e.g. Spong, Hutchinson & Vidyasagar, Robot Modeling and Control, 2006):
#   m l^2 theta'' = -m g l sin(theta) - m l^2 c theta' + tau   (c per unit inertia, 1/s)
def test_pendulum_is_newtons_law_for_a_point_mass():
    rng = np.random.default_rng(RNG_SEED + 2)
    for _ in range(200):
        m, ell = rng.uniform(0.1, 5.0), rng.uniform(0.1, 2.0)
        c, g = rng.uniform(0.0, 2.0), rng.uniform(1.0, 10.0)
        plant = Pendulum(m=m, l=ell, g=g, c=c)
        th, w, tau = rng.uniform(-6, 6), rng.uniform(-10, 10), rng.uniform(-20, 20)
        inertia = m * ell * ell
        want = (-m * g * ell * math.sin(th) - inertia * c * w + tau) / inertia
        f, b = plant.fb(th, w)
        assert f + b * tau == pytest.approx(want, rel=1e-12, abs=1e-12)
        assert b == pytest.approx(1.0 / inertia, rel=1e-14)


# -- magnetic levitation -----------------------------------------------------------------
# Ball of mass m below an electromagnet, air gap x (down positive), force k i^2 / x^2 upwards
# (the standard point-mass levitation model with the force law k i^2 / x^2, e.g. Wong,
# "Design of a magnetic levitation control system", IEEE Trans. Educ. 29(4), 1986):
#   m x'' = m g - k i^2 / x^2,   input u = i^2
def test_maglev_is_the_inverse_square_magnet():
    rng = np.random.default_rng(RNG_SEED + 3)
    for _ in range(200):
        m, k = rng.uniform(0.01, 1.0), rng.uniform(1e-5, 1e-3)
        plant = MagLev(m=m, k=k)
        x, v, i = rng.uniform(0.001, 0.05), rng.uniform(-1, 1), rng.uniform(0.0, 2.0)
        want = (m * plant.g - k * i * i / (x * x)) / m
        f, b = plant.fb(x, v)
        assert f + b * i * i == pytest.approx(want, rel=1e-12, abs=1e-12)


# -- mass-spring-damper ------------------------------------------------------------------
# Newton's second law for a mass on a linear spring and viscous damper (e.g. Ogata,
# Modern Control Engineering): m x'' + c x' + k x = u
def test_msd_is_the_textbook_oscillator():
    rng = np.random.default_rng(RNG_SEED + 4)
    for _ in range(200):
        m, c, k = rng.uniform(0.1, 10), rng.uniform(0, 20), rng.uniform(0, 500)
        plant = MassSpringDamper(m=m, c=c, k=k)
        x, v, u = rng.uniform(-1, 1), rng.uniform(-5, 5), rng.uniform(-100, 100)
        want = (u - c * v - k * x) / m
        f, b = plant.fb(x, v)
        assert f + b * u == pytest.approx(want, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("plant", [PMA.from_preset(mass=10.0), Pendulum(), MagLev(),
                                   MassSpringDamper()], ids=lambda p: p.type_name)
def test_compiled_accel_equals_fb(plant):
    """The integrator's q'' (compiled) is the law the oracles checked through fb."""
    from proxsmc.engine.openloop import accel_samples

    rng = np.random.default_rng(RNG_SEED + 5)
    lo, hi = plant.q_range
    q = rng.uniform(max(lo, -1.0) + 1e-3, min(hi, 1.0), 50)
    v = rng.uniform(-0.1, 0.1, 50)
    u = rng.uniform(plant.u_min, plant.u_max, 50)
    out = np.empty(50)
    accel_samples(plant.ptype, plant.to_array(), q, v, u, np.zeros(5), out)
    want = [plant.accel(a, b, c) for a, b, c in zip(q, v, u, strict=True)]
    np.testing.assert_allclose(out, want, rtol=1e-14, atol=1e-14)
