"""Any serial robot from a URDF file, its dynamics from Pinocchio (``type = "urdf"``).

``M(q)`` is Pinocchio's composite rigid body algorithm (CRBA), the model term
``M a + C q' + g`` its recursive Newton-Euler algorithm (RNEA), and the forward dynamics
its articulated body algorithm (ABA), each plus the viscous friction ``F_v q'`` that a URDF
does not carry.  Pinocchio (``pip install proxsmc[robots]``) runs in Python: a closed loop
of this robot is the interpreted tier of :mod:`proxsmc.engine.joints`, four ABA calls per RK4
substep and one RNEA call per sample (about 10-20 us each here), while the built-in arm
(:class:`proxsmc.plants.arm2.Arm2`) runs compiled.  The robots shipped with proxsmc are
in ``proxsmc/examples/robots/`` (a ``file`` without a folder names one of them).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..params import ParameterError, check_fields, param
from .joints import JointPlant, register_joint_plant

__all__ = ["UrdfRobot", "shipped_robots"]


def shipped_robots() -> list[str]:
    """The URDF files shipped in ``proxsmc/examples/robots/``."""
    d = resources.files("proxsmc") / "examples" / "robots"
    return sorted(p.name for p in d.iterdir() if p.name.endswith(".urdf"))


def _pinocchio():
    try:
        import pinocchio
    except ImportError:
        raise ParameterError("type = 'urdf' needs Pinocchio: pip install 'proxsmc[robots]' "
                             "(the package 'pin')") from None
    return pinocchio


@dataclass(frozen=True, kw_only=True)
class UrdfRobot(JointPlant):
    """A serial robot read from a URDF file; dynamics by Pinocchio (CRBA, RNEA, ABA)."""

    type_name: ClassVar[str] = "urdf"
    compiled: ClassVar[bool] = False

    file: str = param("-", "the URDF file (a bare name: one shipped in "
                      "proxsmc/examples/robots, e.g. 'planar3.urdf')", kind=str)
    joints: tuple | None = param("-", "the joints to actuate, by name (default: every "
                                 "movable joint; the others are locked at 0)", None,
                                 kind=list)
    gravity: tuple = param("m/s^2", "gravity in the base frame (3 numbers)",
                           (0.0, 0.0, -9.81), kind=tuple)
    fv: tuple = param("N m s/rad", "viscous friction of each joint (a number: every joint)",
                      (0.0,), kind=tuple, lo=0.0)

    def __post_init__(self):
        check_fields(self)
        pin = _pinocchio()
        path = self.path
        try:
            model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as exc:
            raise ParameterError(f"file: '{self.file}' is not a URDF Pinocchio can read: "
                                 f"{exc}") from None
        names = [model.names[i] for i in range(1, model.njoints)]
        if self.joints is not None:
            if not self.joints or not all(isinstance(j, str) for j in self.joints):
                raise ParameterError("joints must be a non-empty list of joint names")
            unknown = [j for j in self.joints if j not in names]
            if unknown:
                raise ParameterError(f"joints: no joint '{unknown[0]}' in {self.file}; its "
                                     f"joints: {', '.join(names)}")
            lock = [model.getJointId(j) for j in names if j not in self.joints]
            if lock:
                model = pin.buildReducedModel(model, lock, pin.neutral(model))
        if model.nq != model.nv or model.nv == 0:
            raise ParameterError(f"{self.file}: proxsmc drives revolute and prismatic joints "
                                 f"(nq = nv); this model has nq = {model.nq}, nv = {model.nv}")
        if len(self.gravity) != 3:
            raise ParameterError(f"gravity needs 3 numbers, got {len(self.gravity)}")
        model.gravity.linear = np.array(self.gravity, dtype=float)
        object.__setattr__(self, "_model", model)
        object.__setattr__(self, "_data", model.createData())
        object.__setattr__(self, "_pin", pin)
        object.__setattr__(self, "joints", tuple(model.names[i]
                                                  for i in range(1, model.njoints)))
        if len(self.fv) == 1:
            object.__setattr__(self, "fv", self.fv * model.nv)
        elif len(self.fv) != model.nv:
            raise ParameterError(f"fv has {len(self.fv)} values; give one number or "
                                 f"{model.nv} (one per joint)")
        object.__setattr__(self, "_fv", np.array(self.fv, dtype=float))
        self._check_limits()

    @property
    def path(self) -> Path:
        p = Path(self.file)
        if p.is_file():
            return p
        if p.parent == Path(".") and self.file in shipped_robots():
            return Path(str(resources.files("proxsmc") / "examples" / "robots" / self.file))
        raise ParameterError(f"file: no URDF file '{self.file}' (shipped: "
                             f"{', '.join(shipped_robots())})")

    @property
    def n(self) -> int:
        return int(self._model.nv)

    def accel(self, q, v, u):
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        tau = np.asarray(u, dtype=float) - self._fv * v
        return np.array(self._pin.aba(self._model, self._data, q, v, tau))

    def torque(self, q, v, a):
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        return (np.array(self._pin.rnea(self._model, self._data, q, v,
                                        np.asarray(a, dtype=float))) + self._fv * v)

    def mass(self, q):
        m = np.array(self._pin.crba(self._model, self._data, np.asarray(q, dtype=float)))
        return np.triu(m) + np.triu(m, 1).T  # CRBA fills the upper triangle

    def energy(self, q, v) -> float:
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        pin = self._pin
        return float(pin.computeKineticEnergy(self._model, self._data, q, v)
                     + pin.computePotentialEnergy(self._model, self._data, q))

    def to_dict(self) -> dict:
        out = super().to_dict()
        out["file"] = str(self.file)
        return out


register_joint_plant(UrdfRobot)
