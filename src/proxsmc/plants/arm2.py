"""The planar two-link arm in a vertical plane: its parameters and compiled dynamics.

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

import numpy as np

from .._jit import jit
from ..params import Checked, check_fields, param

__all__ = ["ARM2_LAYOUT", "Arm2Parameters", "arm2_mass", "arm2_coriolis", "arm2_gravity",
           "arm2_bias", "arm2_forward", "arm2_energy", "arm2_tip", "arm2_urdf"]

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
