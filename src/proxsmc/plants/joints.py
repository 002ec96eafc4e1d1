"""n-joint robots ``M(q) q'' + C(q, q') q' + g(q) + F_v q' = u + d``: the plant descriptors.

A joint plant declares its number of joints ``n``, its parameters (SI; the torque limits
``u_min``, ``u_max`` one per joint, a number meaning every joint), and its dynamics: the
forward dynamics ``q'' = M^-1 (u - n(q, q'))`` and the model term ``u = M a + n`` with
``n = C q' + g + F_v q'``.  The built-in arm (:class:`Arm2`, ``type = "arm2"``) has them
compiled in closed form with its descriptor (:mod:`proxsmc.plants.arm2`), registered in the
tables of :mod:`proxsmc.engine.joints` under its code, so the compiled closed loop inlines
them; a URDF robot (:class:`proxsmc.plants.urdf.UrdfRobot`, ``type = "urdf"``) computes them
with Pinocchio in Python.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..engine import joints as LJ
from ..params import Checked, ParameterError, param

__all__ = ["JointPlant", "JOINT_PLANTS", "register_joint_plant", "is_joint_type"]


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


