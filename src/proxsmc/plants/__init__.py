"""Plants of the class ``q'' = f(q, q', t) + b(q, q', t) u + d(t)`` (eq. 1).

Every built-in plant is a frozen dataclass of validated parameters, declared in a module of
its own with its compiled equations (:mod:`~proxsmc.plants.pma`,
:mod:`~proxsmc.plants.pendulum`, :mod:`~proxsmc.plants.maglev`,
:mod:`~proxsmc.plants.msd`); the base class and the registry are in
:mod:`~proxsmc.plants.base`.  A controller's nominal model is a plant object too: give it
other parameters to study model error.

User-defined plants: :class:`CallablePlant` from two callables ``f(q, v, t)``
and ``b(q, v, t)``, or a subclass of :class:`UserPlant` defining ``f`` and
``b``.  They run through the pure-Python path of the simulator (same loop,
same integrator, not compiled).  A compiled plant of your own is one class passed to
:func:`register_plant`.
"""

from __future__ import annotations

from .arm2 import Arm2
from .base import (
    INTEGRATORS,
    PLANTS,
    CallablePlant,
    Plant,
    UserPlant,
    is_builtin,
    make_plant,
    plant_source_hash,
    register_plant,
    unregister_plant,
)
from .joints import JOINT_PLANTS, JointPlant, is_joint_type
from .maglev import MagLev
from .msd import MassSpringDamper
from .pendulum import Pendulum
from .pma import PMA, PMA_PRESETS
from .urdf import UrdfRobot

__all__ = ["Plant", "PMA", "Pendulum", "MagLev", "MassSpringDamper", "CallablePlant",
           "UserPlant", "PLANTS", "PMA_PRESETS", "INTEGRATORS", "make_plant", "register_plant",
           "unregister_plant", "is_builtin", "plant_source_hash", "JointPlant", "Arm2",
           "UrdfRobot", "JOINT_PLANTS", "is_joint_type"]

for _cls in (PMA, Pendulum, MagLev, MassSpringDamper):
    register_plant(_cls)
del _cls
