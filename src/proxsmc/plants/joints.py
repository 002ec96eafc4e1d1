"""n-joint robots ``M(q) q'' + C(q, q') q' + g(q) + F_v q' = u + d``: the plant descriptors.

A joint plant declares its number of joints ``n``, its parameters (SI; the torque limits
``u_min``, ``u_max`` one per joint, a number meaning every joint), and its dynamics: the
forward dynamics ``q'' = M^-1 (u - n(q, q'))`` and the model term ``u = M a + n`` with
``n = C q' + g + F_v q'``.  The built-in arm (:class:`Arm2`, ``type = "arm2"``) has them
compiled in closed form (:mod:`proxsmc.plants.arm2`), registered in the tables of
:mod:`proxsmc.engine.joints` under its code, so the compiled closed loop inlines them; a URDF
robot (:class:`proxsmc.plants.urdf.UrdfRobot`, ``type = "urdf"``) computes them with
Pinocchio in Python.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._jit import jit, pure
from ..engine import joints as LJ
from ..params import Checked, ParameterError, check_fields, param
from .arm2 import (
    A_L1,
    A_L2,
    ARM2_LAYOUT,
    Arm2Parameters,
    arm2_bias,
    arm2_energy,
    arm2_forward,
    arm2_mass,
    arm2_tip,
)

__all__ = ["JointPlant", "Arm2", "JOINT_PLANTS", "register_joint_plant", "is_joint_type"]


@dataclass(frozen=True, kw_only=True)
class JointPlant(metaclass=Checked):
    """Base of the n-joint plants: the torque limits per joint and the dynamics' interface."""

    type_name: ClassVar[str] = ""
    jtype: ClassVar[int] = LJ.ROBOT  # code in the compiled tables (negative: Python only)
    compiled: ClassVar[bool] = True
    units: ClassVar[dict[str, str]] = {"q": "rad", "u": "N m"}

    u_min: tuple = param("N m", "lowest torque of each joint (a number: every joint)",
                         -50.0, kind=tuple)
    u_max: tuple = param("N m", "highest torque of each joint (a number: every joint)",
                         50.0, kind=tuple)

    @property
    def n(self) -> int:
        raise NotImplementedError

    def _check_limits(self):
        n = self.n
        for key in ("u_min", "u_max"):
            value = getattr(self, key)
            if len(value) == 1:
                object.__setattr__(self, key, value * n)
            elif len(value) != n:
                raise ParameterError(f"{key} has {len(value)} values; give one number or "
                                     f"{n} (one per joint)")
        for i, (lo, hi) in enumerate(zip(self.u_min, self.u_max, strict=True)):
            if not lo < hi:
                raise ParameterError(f"joint {i + 1}: u_min ({lo!r}) must be below u_max "
                                     f"({hi!r})")

    @property
    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.u_min, dtype=float), np.array(self.u_max, dtype=float)

    def to_array(self) -> np.ndarray:
        """The parameter vector the compiled dynamics read (empty for a Python robot)."""
        return np.zeros(0)

    def accel(self, q, v, u) -> np.ndarray:
        """``q'' = M(q)^-1 (u - C(q, q') q' - g(q) - F_v q')`` [rad/s^2]."""
        raise NotImplementedError

    def torque(self, q, v, a) -> np.ndarray:
        """``u = M(q) a + C(q, q') q' + g(q) + F_v q'`` [N m]."""
        raise NotImplementedError

    def mass(self, q) -> np.ndarray:
        """The inertia matrix M(q) (n x n) [kg m^2]."""
        raise NotImplementedError

    def bias(self, q, v) -> np.ndarray:
        """``C(q, q') q' + g(q) + F_v q'`` [N m]."""
        return self.torque(q, v, np.zeros(self.n))

    def gravity(self, q) -> np.ndarray:
        """``g(q)`` [N m] (the bias at rest)."""
        return self.bias(q, np.zeros(self.n))

    def tip(self, q) -> tuple[float, float] | None:
        """The end effector in the plane of motion (x, y) [m], where the plant knows it."""
        return None

    def tips(self, Q, pp=None) -> np.ndarray | None:
        """:meth:`tip` of every row of ``Q`` (m x n): (m, 2) [m], or None (``pp``: the
        parameter vector, default this plant's)."""
        return None

    def to_dict(self) -> dict:
        out = {"type": self.type_name}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


# -- the two-link arm ---------------------------------------------------------------------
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


# -- the registry ---------------------------------------------------------------------------
JOINT_PLANTS: dict[str, type[JointPlant]] = {}
_COMPILED: dict[int, tuple] = {}


def register_joint_plant(cls: type[JointPlant], accel=None, torque=None, tip=None):
    """Add an n-joint plant type (``accel``, ``torque``: its compiled dynamics in the forms
    of :data:`proxsmc.engine.joints.ACCEL_ARGS` / ``TORQUE_ARGS``, for a compiled plant;
    ``tip``: its end effector in the plane, :data:`proxsmc.engine.joints.TIP_ARGS`, where
    it has one: the ``tip_max_error`` metric)."""
    if not cls.type_name:
        raise ParameterError(f"{cls.__name__}: no type_name")
    JOINT_PLANTS[cls.type_name] = cls
    if cls.compiled:
        if accel is None or torque is None or cls.jtype < 0:
            raise ParameterError(f"{cls.__name__}: a compiled joint plant needs a code >= 0 "
                                 "and its compiled accel and torque")
        _COMPILED[cls.jtype] = (cls.jtype, accel, torque, tip)
        LJ.install_joint_plants(list(_COMPILED.values()))
    return cls


def is_joint_type(name) -> bool:
    """Whether ``[plant] type`` names an n-joint robot."""
    return isinstance(name, str) and name in JOINT_PLANTS


register_joint_plant(Arm2, arm2_accel_law, arm2_torque_law, arm2_tip_law)
