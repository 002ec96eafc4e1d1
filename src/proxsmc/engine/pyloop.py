"""The pure-Python path: the very same laws and loop, run uncompiled with user plants.

Compiled kernels cannot call arbitrary Python objects.  For user-defined
plants (and models) this module clones the law functions of
:mod:`proxsmc.engine` as plain Python functions that share one namespace, in
which the plant dispatch also knows the user's plant objects.  Nothing is
written twice: the clones run the original code objects.
"""

from __future__ import annotations

import builtins
import types

from .._jit import pure
from . import (
    controllers,
    disturbance,
    integrate,
    joints,
    lockstep,
    plants,
    record,
    sensors,
)

_MODULES = (plants, disturbance, sensors, integrate, controllers, record, lockstep, joints)
USER_PLANT = plants.USER
USER_MODEL = plants.USER - 1


def python_laws(plant=None, model=None, dist=None, robot=None, robot_model=None) -> dict:
    """A namespace of pure-Python law functions in which ``USER_PLANT`` / ``USER_MODEL``
    dispatch to ``plant`` / ``model`` (objects with ``fb(q, v, t)``), a disturbance
    vector of type -1 to the callable ``dist(t)``, and the joint plants ``ROBOT`` /
    ``ROBOT_MODEL`` of :mod:`proxsmc.engine.joints` to ``robot`` / ``robot_model`` (objects
    with ``accel(q, v, u)`` and ``torque(q, v, a)``: a URDF robot)."""
    ns: dict = {"__builtins__": builtins}
    for mod in _MODULES:
        ns.update({k: v for k, v in vars(mod).items() if not k.startswith("__")})
    for name, obj in list(ns.items()):
        fn = getattr(obj, "py_func", obj)
        if isinstance(fn, types.FunctionType) and fn.__module__ in {m.__name__ for m in _MODULES}:
            ns[name] = types.FunctionType(fn.__code__, ns, name, fn.__defaults__, fn.__closure__)
    for name in [n for n in ns if n.startswith("_reg_")]:  # the components of other
        ns[name] = pure(ns[name])  # modules (_jit.bind), with what they call
    builtin_fb = ns["plant_fb"]
    builtin_switch = ns["plant_switch"]
    users = {USER_PLANT: plant, USER_MODEL: model}

    def plant_fb(ptype, q, v, t, mode, p):
        if ptype < 0:
            return users[ptype].fb_mode(q, v, t, mode)
        return builtin_fb(ptype, q, v, t, mode, p)

    def plant_switch(ptype, q, v, p):
        if ptype < 0:
            return users[ptype].switch(q, v)
        return builtin_switch(ptype, q, v, p)

    builtin_dist = ns["disturbance_kind"]

    def disturbance_kind(kind, t, dp):
        if kind < 0:
            return dist(t)
        return builtin_dist(kind, t, dp)

    ns["disturbance_kind"] = disturbance_kind
    ns["plant_fb"] = plant_fb
    robots = {joints.ROBOT: robot, joints.ROBOT_MODEL: robot_model}
    builtin_accel = ns["joint_accel"]
    builtin_torque = ns["joint_torque"]

    def joint_accel(jtype, pp, q, v, u, a):
        if jtype < 0:
            a[:] = robots[jtype].accel(q, v, u)
            return 0
        return builtin_accel(jtype, pp, q, v, u, a)

    def joint_torque(jtype, pp, q, v, a, u):
        if jtype < 0:
            u[:] = robots[jtype].torque(q, v, a)
            return 0
        return builtin_torque(jtype, pp, q, v, a, u)

    ns["joint_accel"] = joint_accel
    ns["joint_torque"] = joint_torque
    ns["plant_switch"] = plant_switch
    return ns


def python_kernel(run, key):
    """The generic lockstep loop of :mod:`proxsmc.engine.lockstep` as pure Python, for a run
    with user-defined parts (same arguments as the compiled kernel; pass ``kind`` with the
    user types: see :func:`user_kind`)."""
    ns = python_laws(run.plant, run.model, run.disturbance)
    ns["GENERIC"] = True
    return ns["run_lanes"]


def user_kind(run, key):
    """``key.kind()`` with the plant, model and disturbance of user-defined parts."""
    kind = key.kind()
    kind[0] = run.plant.ptype if run.plant.compiled else USER_PLANT
    kind[1] = run.model.ptype if run.model.compiled else USER_MODEL
    kind[3] = disturbance.DYNAMIC
    return kind


_BUILTIN: dict = {}


def builtin_laws() -> dict:
    """:func:`python_laws` for the built-in plants and disturbances, built once per process
    (the interpreted tier of :mod:`proxsmc.engine.tier`)."""
    if not _BUILTIN:
        _BUILTIN.update(python_laws())
    return _BUILTIN


def forget() -> None:
    """Drop :func:`builtin_laws`'s namespace (a law registered since: built again on use)."""
    _BUILTIN.clear()
