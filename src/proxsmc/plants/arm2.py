"""The planar two-link arm in a vertical plane: its descriptor (:class:`Arm2`), its parameters and
its compiled dynamics.

Spong, Hutchinson & Vidyasagar, *Robot Modeling and Control*, section 7.4: joint 1 at the
origin, ``q1`` the angle of link 1 from the horizontal x axis, ``q2`` the angle of link 2
relative to link 1, gravity along -y.  In joint space

    M(q) q'' + C(q, q') q' + g(q) + F_v q' = u (+ d),

with, writing ``c2 = cos q2`` and ``h = -m2 l1 lc2 sin q2``,

- ``M11 = m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 c2) + I1 + I2``,
  ``M12 = M21 = m2 (lc2^2 + l1 lc2 c2) + I2``, ``M22 = m2 lc2^2 + I2``;
- ``C = [[h q2', h (q1' + q2')], [-h q1', 0]]`` (the Christoffel form, so that
  ``M' - 2 C`` is skew-symmetric);
- ``g1 = (m1 lc1 + m2 l1) g cos q1 + m2 lc2 g cos(q1 + q2)``, ``g2 = m2 lc2 g cos(q1 + q2)``;
- ``F_v = diag(fv1, fv2)``.

As a member of the class ``q'' = f(q, q') + B(q) u + d``: ``B = M^-1`` and
``f = -M^-1 (C q' + g + F_v q')`` (:func:`arm2_forward`).  Every function takes the
parameter vector of :data:`ARM2_LAYOUT` and returns plain floats (no allocation: the form a
lockstep kernel inlines).  The arm's plant descriptor, which makes it a scenario's
``[plant] type = "arm2"``, comes with the vector engine (issue 20); these equations are
its single source.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._jit import jit, pure
from ..engine import joints as LJ
from ..params import Checked, check_fields, param
from .joints import JointPlant, register_joint_plant

__all__ = ["ARM2_LAYOUT", "Arm2Parameters", "arm2_mass", "arm2_coriolis", "arm2_gravity",
           "arm2_bias", "arm2_forward", "arm2_energy", "arm2_tip", "arm2_urdf", "Arm2"]

ARM2_LAYOUT = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "fv1", "fv2", "g")
A_M1, A_M2, A_L1, A_L2, A_LC1, A_LC2, A_I1, A_I2, A_FV1, A_FV2, A_G = range(len(ARM2_LAYOUT))


@jit(inline=True)
def arm2_mass(q1, q2, p):
    """The inertia matrix M(q): (M11, M12, M22) [kg m^2] (M21 = M12)."""
    m2 = p[A_M2]
    l1 = p[A_L1]
    lc1 = p[A_LC1]
    lc2 = p[A_LC2]
    c2 = math.cos(q2)
    m22 = m2 * lc2 * lc2 + p[A_I2]
    m12 = m2 * (lc2 * lc2 + l1 * lc2 * c2) + p[A_I2]
    m11 = (p[A_M1] * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2)
           + p[A_I1] + p[A_I2])
    return m11, m12, m22


@jit(inline=True)
def arm2_coriolis(q1, q2, v1, v2, p):
    """The Coriolis and centrifugal matrix C(q, q'): (C11, C12, C21, C22) [kg m^2/s]."""
    h = -p[A_M2] * p[A_L1] * p[A_LC2] * math.sin(q2)
    return h * v2, h * (v1 + v2), -h * v1, 0.0


@jit(inline=True)
def arm2_gravity(q1, q2, p):
    """The gravity torques g(q): (g1, g2) [N m]."""
    g = p[A_G]
    c12 = math.cos(q1 + q2)
    g2 = p[A_M2] * p[A_LC2] * g * c12
    return (p[A_M1] * p[A_LC1] + p[A_M2] * p[A_L1]) * g * math.cos(q1) + g2, g2


@jit(inline=True)
def arm2_bias(q1, q2, v1, v2, p):
    """``C(q, q') q' + g(q) + F_v q'``: (n1, n2) [N m], the torques the input must add to
    M q'' to move the arm."""
    c11, c12, c21, c22 = arm2_coriolis(q1, q2, v1, v2, p)
    g1, g2 = arm2_gravity(q1, q2, p)
    return (c11 * v1 + c12 * v2 + g1 + p[A_FV1] * v1,
            c21 * v1 + c22 * v2 + g2 + p[A_FV2] * v2)


@jit(inline=True)
def arm2_forward(q1, q2, v1, v2, u1, u2, p):
    """The joint accelerations ``q'' = M^-1 (u - C q' - g - F_v q')``: (a1, a2) [rad/s^2]
    (M inverted in closed form: M is symmetric positive definite)."""
    m11, m12, m22 = arm2_mass(q1, q2, p)
    n1, n2 = arm2_bias(q1, q2, v1, v2, p)
    r1 = u1 - n1
    r2 = u2 - n2
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@jit(inline=True)
def arm2_energy(q1, q2, v1, v2, p):
    """Kinetic plus potential energy [J] (potential 0 at y = 0 for both centres of mass)."""
    m11, m12, m22 = arm2_mass(q1, q2, p)
    kinetic = 0.5 * (m11 * v1 * v1 + 2.0 * m12 * v1 * v2 + m22 * v2 * v2)
    y1 = p[A_LC1] * math.sin(q1)
    y2 = p[A_L1] * math.sin(q1) + p[A_LC2] * math.sin(q1 + q2)
    return kinetic + p[A_G] * (p[A_M1] * y1 + p[A_M2] * y2)


@jit(inline=True)
def arm2_tip(q1, q2, p):
    """The end of link 2 in the plane: (x, y) [m]."""
    return (p[A_L1] * math.cos(q1) + p[A_L2] * math.cos(q1 + q2),
            p[A_L1] * math.sin(q1) + p[A_L2] * math.sin(q1 + q2))


@dataclass(frozen=True, kw_only=True)
class Arm2Parameters(metaclass=Checked):
    """The two-link arm's parameters (SI), in the order of :data:`ARM2_LAYOUT`.  The
    defaults are a light arm of two 0.5 m links of 1 kg, uniform rods
    (``lc = l / 2``, ``I = m l^2 / 12``)."""

    m1: float = param("kg", "mass of link 1", 1.0, lo=0.0, lo_open=True)
    m2: float = param("kg", "mass of link 2 (and its payload)", 1.0, lo=0.0, lo_open=True)
    l1: float = param("m", "length of link 1", 0.5, lo=0.0, lo_open=True)
    l2: float = param("m", "length of link 2", 0.5, lo=0.0, lo_open=True)
    lc1: float = param("m", "joint 1 to the centre of mass of link 1", 0.25, lo=0.0)
    lc2: float = param("m", "joint 2 to the centre of mass of link 2", 0.25, lo=0.0)
    I1: float = param("kg m^2", "inertia of link 1 about its centre of mass", 1.0 / 48.0,
                      lo=0.0)
    I2: float = param("kg m^2", "inertia of link 2 about its centre of mass", 1.0 / 48.0,
                      lo=0.0)
    fv1: float = param("N m s/rad", "viscous friction of joint 1", 0.0, lo=0.0)
    fv2: float = param("N m s/rad", "viscous friction of joint 2", 0.0, lo=0.0)
    g: float = param("m/s^2", "gravitational acceleration (along -y)", 9.81, lo=0.0)

    def __post_init__(self):
        check_fields(self)

    def to_array(self) -> np.ndarray:
        """The parameter vector of :data:`ARM2_LAYOUT`."""
        return np.array([float(getattr(self, k)) for k in ARM2_LAYOUT])


def arm2_urdf(params: Arm2Parameters, name: str = "arm2") -> str:
    """The same arm as a URDF robot (two revolute joints about z, the links along their x
    axes, the centres of mass on them): what a rigid-body library (Pinocchio) computes the
    same ``M``, ``C q' + g`` from, with gravity set along -y (URDF has no gravity; friction
    is not part of it).  The inertias about the links' x and y axes, which the planar motion
    never excites, are set equal to ``izz``."""
    if not isinstance(params, Arm2Parameters):
        from ..params import ParameterError

        raise ParameterError(f"arm2_urdf takes Arm2Parameters, got {type(params).__name__}")

    def link(i: int, m: float, lc: float, izz: float) -> str:
        return (f'  <link name="link{i}">\n    <inertial>\n'
                f'      <origin xyz="{lc!r} 0 0" rpy="0 0 0"/>\n'
                f'      <mass value="{m!r}"/>\n'
                f'      <inertia ixx="{izz!r}" ixy="0" ixz="0" iyy="{izz!r}" iyz="0" '
                f'izz="{izz!r}"/>\n    </inertial>\n  </link>\n')

    def joint(i: int, parent: str, x: float) -> str:
        return (f'  <joint name="joint{i}" type="revolute">\n'
                f'    <parent link="{parent}"/>\n    <child link="link{i}"/>\n'
                f'    <origin xyz="{x!r} 0 0" rpy="0 0 0"/>\n    <axis xyz="0 0 1"/>\n'
                f'    <limit lower="-1e3" upper="1e3" effort="1e6" velocity="1e6"/>\n'
                f'  </joint>\n')

    P = params
    return (f'<?xml version="1.0"?>\n<robot name="{name}">\n  <link name="base"/>\n'
            + joint(1, "base", 0.0) + link(1, P.m1, P.lc1, P.I1)
            + joint(2, "link1", P.l1) + link(2, P.m2, P.lc2, P.I2) + "</robot>\n")


@jit(inline=True)
def arm2_accel_law(pp, q, v, u, a):
    """:func:`proxsmc.plants.arm2.arm2_forward` on arrays (the joint tables' form)."""
    a[0], a[1] = arm2_forward(q[0], q[1], v[0], v[1], u[0], u[1], pp)
    return 0


@jit(inline=True)
def arm2_torque_law(pp, q, v, a, u):
    """``u = M(q) a + C q' + g + F_v q'`` of the arm (the model term)."""
    m11, m12, m22 = arm2_mass(q[0], q[1], pp)
    n1, n2 = arm2_bias(q[0], q[1], v[0], v[1], pp)
    u[0] = m11 * a[0] + m12 * a[1] + n1
    u[1] = m12 * a[0] + m22 * a[1] + n2
    return 0


@jit(inline=True)
def arm2_tip_law(pp, q, qd, floor):
    """The distance [m] between the end of link 2 at ``q`` and at ``qd``
    (:func:`proxsmc.plants.arm2.arm2_tip`), or -1 when it is below ``floor`` by the bound
    ``l1 |q1 - qd1| + l2 |(q1 + q2) - (qd1 + qd2)|`` (each link's end moves at most its
    length times the change of its angle; with a margin over the rounding of the
    distance's own computation, so that the largest distance found is the same bits)."""
    e1 = q[0] - qd[0]
    e12 = (q[0] + q[1]) - (qd[0] + qd[1])
    l1 = abs(pp[A_L1])
    l2 = abs(pp[A_L2])
    if (l1 * abs(e1) + l2 * abs(e12)) * (1.0 + 1e-9) + 1e-13 * (l1 + l2) < floor:
        return -1.0
    x, y = arm2_tip(q[0], q[1], pp)
    xd, yd = arm2_tip(qd[0], qd[1], pp)
    dx = x - xd
    dy = y - yd
    return math.sqrt(dx * dx + dy * dy)


def arm2_tips(Q, pp, out):
    """:func:`proxsmc.plants.arm2.arm2_tip` of every row of ``Q`` into ``out`` (run
    interpreted, through :func:`proxsmc._jit.pure`: a result's end-effector path is not
    worth a compile)."""
    for k in range(Q.shape[0]):
        out[k, 0], out[k, 1] = arm2_tip(Q[k, 0], Q[k, 1], pp)


@dataclass(frozen=True, kw_only=True)
class Arm2(Arm2Parameters, JointPlant):
    """The planar two-link arm in a vertical plane (Spong, Hutchinson & Vidyasagar, section
    7.4; :mod:`proxsmc.plants.arm2`): ``q1`` from the horizontal, ``q2`` relative to link 1,
    gravity along -y; torques ``u`` [N m] at the two joints."""

    type_name: ClassVar[str] = "arm2"
    jtype: ClassVar[int] = LJ.ARM2
    layout: ClassVar[tuple[str, ...]] = ARM2_LAYOUT

    def __post_init__(self):
        check_fields(self)
        self._check_limits()

    @property
    def n(self) -> int:
        return 2

    def to_array(self) -> np.ndarray:
        return Arm2Parameters.to_array(self)

    def _qv(self, q, v):
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        return float(q[0]), float(q[1]), float(v[0]), float(v[1])

    def accel(self, q, v, u):
        q1, q2, v1, v2 = self._qv(q, v)
        u = np.asarray(u, dtype=float)
        return np.array(arm2_forward(q1, q2, v1, v2, float(u[0]), float(u[1]),
                                     self.to_array()))

    def torque(self, q, v, a):
        out = np.zeros(2)
        arm2_torque_law(self.to_array(), np.asarray(q, dtype=float),
                        np.asarray(v, dtype=float), np.asarray(a, dtype=float), out)
        return out

    def mass(self, q):
        q = np.asarray(q, dtype=float)
        m11, m12, m22 = arm2_mass(float(q[0]), float(q[1]), self.to_array())
        return np.array([[m11, m12], [m12, m22]])

    def bias(self, q, v):
        q1, q2, v1, v2 = self._qv(q, v)
        return np.array(arm2_bias(q1, q2, v1, v2, self.to_array()))

    def energy(self, q, v) -> float:
        q1, q2, v1, v2 = self._qv(q, v)
        return float(arm2_energy(q1, q2, v1, v2, self.to_array()))

    def tip(self, q):
        q = np.asarray(q, dtype=float)
        return arm2_tip(float(q[0]), float(q[1]), self.to_array())

    def tips(self, Q, pp=None):
        Q = np.ascontiguousarray(Q, dtype=float)
        out = np.empty((Q.shape[0], 2))
        pure(arm2_tips)(Q, self.to_array() if pp is None else pp, out)
        return out

    def parameters(self) -> Arm2Parameters:
        return Arm2Parameters(**{k: getattr(self, k) for k in ARM2_LAYOUT})


register_joint_plant(Arm2, arm2_accel_law, arm2_torque_law, arm2_tip_law)
