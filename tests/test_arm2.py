"""The two-link arm's dynamics (proxsmc.plants.arm2) against independent oracles: the
inertia matrix from the links' Jacobians, the Coriolis matrix from the Christoffel symbols
of that inertia, gravity from the gradient of the potential energy (all by finite
differences of the geometry alone), the properties of the class (M symmetric positive
definite, M' - 2C skew-symmetric), and energy along scipy Radau trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from proxsmc.params import ParameterError
from proxsmc.plants import arm2 as A

P = A.Arm2Parameters(m1=1.3, m2=0.8, l1=0.45, l2=0.35, lc1=0.2, lc2=0.15, I1=0.03, I2=0.012,
                     fv1=0.0, fv2=0.0, g=9.81)
p = P.to_array()
RNG = np.random.default_rng(7)
STATES = [tuple(RNG.uniform(-math.pi, math.pi, 2)) + tuple(RNG.uniform(-3.0, 3.0, 2))
          for _ in range(25)]


def centres(q):
    """The links' centres of mass and angles from the geometry alone."""
    q1, q2 = q
    c1 = np.array([P.lc1 * math.cos(q1), P.lc1 * math.sin(q1)])
    c2 = np.array([P.l1 * math.cos(q1) + P.lc2 * math.cos(q1 + q2),
                   P.l1 * math.sin(q1) + P.lc2 * math.sin(q1 + q2)])
    return c1, c2, np.array([q1, q1 + q2])


def jacobian(fn, q, h=1e-6):
    """d fn / d q by central differences (columns: q1, q2)."""
    cols = []
    for k in range(2):
        dq = np.zeros(2)
        dq[k] = h
        cols.append((np.asarray(fn(q + dq)) - np.asarray(fn(q - dq))) / (2 * h))
    return np.stack(cols, axis=-1)


def mass_oracle(q):
    """M = sum of m J_v' J_v + I J_w' J_w over the links."""
    q = np.asarray(q, dtype=float)
    jv1 = jacobian(lambda x: centres(x)[0], q)
    jv2 = jacobian(lambda x: centres(x)[1], q)
    jw = jacobian(lambda x: centres(x)[2], q)
    return (P.m1 * jv1.T @ jv1 + P.m2 * jv2.T @ jv2
            + P.I1 * np.outer(jw[0], jw[0]) + P.I2 * np.outer(jw[1], jw[1]))


def mass(q):
    m11, m12, m22 = A.arm2_mass(q[0], q[1], p)
    return np.array([[m11, m12], [m12, m22]])


def coriolis(q, v):
    c11, c12, c21, c22 = A.arm2_coriolis(q[0], q[1], v[0], v[1], p)
    return np.array([[c11, c12], [c21, c22]])


def dmass(q, h=1e-6):
    """dM/dq_k, k = 0, 1 (central differences of the module's M)."""
    q = np.asarray(q, dtype=float)
    out = []
    for k in range(2):
        dq = np.zeros(2)
        dq[k] = h
        out.append((mass(q + dq) - mass(q - dq)) / (2 * h))
    return out


@pytest.mark.parametrize("state", STATES[:10])
def test_the_inertia_matrix_is_the_links_jacobians(state):
    q = np.array(state[:2])
    assert np.allclose(mass(q), mass_oracle(q), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("state", STATES)
def test_inertia_symmetric_positive_definite_and_m_dot_minus_2c_skew(state):
    q, v = np.array(state[:2]), np.array(state[2:])
    m = mass(q)
    assert np.linalg.eigvalsh(m).min() > 0.0
    dm = dmass(q)
    m_dot = dm[0] * v[0] + dm[1] * v[1]
    n = m_dot - 2.0 * coriolis(q, v)
    assert np.abs(n + n.T).max() <= 1e-8 * (1.0 + np.abs(n).max())
    # the Christoffel symbols of M give C
    c = np.zeros((2, 2))
    for k in range(2):
        for j in range(2):
            c[k, j] = sum(0.5 * (dm[i][k, j] + dm[j][k, i] - dm[k][i, j]) * v[i]
                          for i in range(2))
    assert np.allclose(coriolis(q, v), c, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("state", STATES[:10])
def test_gravity_is_the_gradient_of_the_potential(state):
    q = np.array(state[:2])

    def potential(x):
        c1, c2, _ = centres(x)
        return P.g * (P.m1 * c1[1] + P.m2 * c2[1])

    grad = jacobian(lambda x: np.array([potential(x)]), q)[0]
    assert np.allclose(A.arm2_gravity(q[0], q[1], p), grad, rtol=1e-8, atol=1e-9)
    e = A.arm2_energy(q[0], q[1], 0.0, 0.0, p)
    assert e == pytest.approx(potential(q), rel=1e-12, abs=1e-12)


def _rhs(pp, u=(0.0, 0.0), forward=A.arm2_forward):
    def rhs(t, x):
        a1, a2 = forward(x[0], x[1], x[2], x[3], u[0], u[1], pp)
        return [x[2], x[3], a1, a2]

    return rhs


def test_energy_is_conserved_without_input_or_friction_and_a_broken_sign_is_caught():
    x0 = [0.4, -1.1, 2.0, -1.5]
    sol = solve_ivp(_rhs(p), (0.0, 2.0), x0, method="Radau", rtol=1e-10, atol=1e-12,
                    dense_output=True)
    energies = [A.arm2_energy(*sol.sol(t), p) for t in np.linspace(0.0, 2.0, 41)]
    scale = max(abs(e) for e in energies)
    assert np.ptp(energies) <= 1e-8 * scale

    def broken(q1, q2, v1, v2, u1, u2, pp):  # the Coriolis torques with the wrong sign
        m11, m12, m22 = A.arm2_mass(q1, q2, pp)
        c11, c12, c21, c22 = A.arm2_coriolis(q1, q2, v1, v2, pp)
        g1, g2 = A.arm2_gravity(q1, q2, pp)
        r1 = u1 + (c11 * v1 + c12 * v2) - g1
        r2 = u2 + (c21 * v1 + c22 * v2) - g2
        det = m11 * m22 - m12 * m12
        return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    bad = solve_ivp(_rhs(p, forward=broken), (0.0, 2.0), x0, method="Radau", rtol=1e-10,
                    atol=1e-12)
    assert abs(A.arm2_energy(*bad.y[:, -1], p) - energies[0]) > 1e-3 * scale


def test_work_of_the_input_and_friction_balances_the_energy():
    """dE/dt = q'.u - q'.F_v q': integrated alongside the state, it equals E(t) - E(0)."""
    pf = A.Arm2Parameters(**{**{k: getattr(P, k) for k in A.ARM2_LAYOUT}, "fv1": 0.3,
                             "fv2": 0.1}).to_array()
    u = (1.5, -0.7)
    base = _rhs(pf, u)

    def rhs(t, x):
        dx = base(t, x)
        power = x[2] * u[0] + x[3] * u[1] - pf[A.A_FV1] * x[2] ** 2 - pf[A.A_FV2] * x[3] ** 2
        return dx + [power]

    x0 = [0.2, 0.9, -1.0, 0.5, 0.0]
    sol = solve_ivp(rhs, (0.0, 1.5), x0, method="Radau", rtol=1e-10, atol=1e-12)
    e0 = A.arm2_energy(*x0[:4], pf)
    e1 = A.arm2_energy(*sol.y[:4, -1], pf)
    assert e1 - e0 == pytest.approx(sol.y[4, -1], rel=1e-7, abs=1e-9)


def test_forward_dynamics_inverts_the_equation_of_motion():
    for q1, q2, v1, v2 in STATES[:10]:
        u = RNG.uniform(-5.0, 5.0, 2)
        a = np.array(A.arm2_forward(q1, q2, v1, v2, u[0], u[1], p))
        n = np.array(A.arm2_bias(q1, q2, v1, v2, p))
        assert np.allclose(mass((q1, q2)) @ a + n, u, rtol=1e-12, atol=1e-12)


def test_compiled_and_interpreted_give_the_same_bits():
    for q1, q2, v1, v2 in STATES[:5]:
        args = (q1, q2, v1, v2, 0.3, -0.2, p)
        assert A.arm2_forward(*args) == A.arm2_forward.py_func(*args)
        assert A.arm2_energy(q1, q2, v1, v2, p) == A.arm2_energy.py_func(q1, q2, v1, v2, p)


def test_the_tip_and_the_parameters():
    x, y = A.arm2_tip(0.0, math.pi / 2, p)
    assert (x, y) == pytest.approx((P.l1, P.l2), abs=1e-15)
    with pytest.raises(ParameterError, match="m1"):
        A.Arm2Parameters(m1=-1.0)
    assert list(A.Arm2Parameters().to_array()) == [
        1.0, 1.0, 0.5, 0.5, 0.25, 0.25, 1.0 / 48.0, 1.0 / 48.0, 0.0, 0.0, 9.81]


def test_against_pinocchio_on_the_urdf_of_the_same_arm(tmp_path):
    """M (CRBA), C q' + g (RNEA at zero acceleration) and g against Pinocchio on the arm's
    URDF, gravity along -y: 1e-12."""
    pin = pytest.importorskip("pinocchio")
    path = tmp_path / "arm2.urdf"
    path.write_text(A.arm2_urdf(P))
    model = pin.buildModelFromUrdf(str(path))
    model.gravity.linear = np.array([0.0, -P.g, 0.0])
    data = model.createData()
    assert model.nq == 2
    for q1, q2, v1, v2 in STATES:
        q, v = np.array([q1, q2]), np.array([v1, v2])
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T  # CRBA fills the upper triangle
        assert np.allclose(mass(q), m, rtol=0, atol=1e-12)
        nle = pin.rnea(model, data, q, v, np.zeros(2))
        assert np.allclose(A.arm2_bias(q1, q2, v1, v2, p), nle, rtol=0, atol=1e-12)
        grav = pin.computeGeneralizedGravity(model, data, q)
        assert np.allclose(A.arm2_gravity(q1, q2, p), grav, rtol=0, atol=1e-12)
        a = pin.aba(model, data, q, v, np.array([0.7, -0.4]))
        assert np.allclose(A.arm2_forward(q1, q2, v1, v2, 0.7, -0.4, p), a, rtol=1e-12,
                           atol=1e-11)
