"""The model being fitted: which plant parameters are free, and its simulation.

Built-in plants simulate through the compiled open-loop kernel
(:mod:`proxsmc.engine.openloop`, the closed loop's own integrator); a
:class:`proxsmc.UserPlant`'s declared parameters through the same code run as
Python (:mod:`proxsmc.engine.pyloop`).  Nothing restates a plant equation.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..engine import openloop as OL
from ..params import suggest
from ..plants import Plant, UserPlant
from .data import Experiment, IdentificationError

__all__ = ["Model", "DEFAULT_FREE", "fittable_names"]

# what a fit frees when --free is not given (the rest stays at its given value)
DEFAULT_FREE: dict[str, tuple[str, ...]] = {
    "pma": ("K0", "K1", "F0", "F1", "B0i", "B1i", "B0d", "B1d"),
    "pendulum": ("m", "l", "c"),
    "maglev": ("k",),
    "msd": ("m", "c", "k"),
}
_NOT_FITTED = ("u_min", "u_max", "sign", "b_min")  # limits, guard settings
_NO_DIST = np.zeros(5)


def fittable_names(plant: Plant) -> tuple[str, ...]:
    """Float parameters of the plant that a fit may free (not the input limits)."""
    names = []
    for f in dataclasses.fields(plant):
        if f.metadata.get("kind", None) is float and f.name not in _NOT_FITTED and f.init:
            names.append(f.name)
    return tuple(names)


def _default_free(plant: Plant) -> tuple[str, ...]:
    if plant.type_name in DEFAULT_FREE and not isinstance(plant, UserPlant):
        return DEFAULT_FREE[plant.type_name]
    return fittable_names(plant)


class Model:
    """A plant with some parameters free.

    Parameters
    ----------
    plant : Plant
        The plant with every parameter set (the free ones at their starting values).
    free : sequence of str, optional
        Names of the parameters to fit (default :data:`DEFAULT_FREE`, or every declared
        float parameter of a user plant).
    """

    def __init__(self, plant: Plant, free=None):
        if not isinstance(plant, Plant):
            raise IdentificationError(f"plant must be a proxsmc Plant, got "
                                      f"{type(plant).__name__}")
        names = fittable_names(plant)
        free = tuple(_default_free(plant) if free is None else free)
        if not free:
            raise IdentificationError(f"plant '{plant.type_name}' has no parameters to fit")
        for name in free:
            if name not in names:
                raise IdentificationError(f"--free: '{name}' is not a parameter of plant "
                                          f"'{plant.type_name}'" + suggest(name, names)
                                          + f"; fittable: {', '.join(names)}")
        if len(set(free)) != len(free):
            raise IdentificationError(f"--free: a parameter is named twice in {list(free)}")
        self.plant = plant
        self.free = free
        self.theta0 = np.array([float(getattr(plant, n)) for n in free])
        self.compiled = plant.compiled
        if self.compiled:
            self._index = np.array([plant.layout.index(n) for n in free])
            self._base = plant.to_array()

    # -- parameters -------------------------------------------------------------------
    def plant_at(self, theta) -> Plant:
        """The plant with the free parameters set to ``theta`` (validated)."""
        return self.plant.replace(**{n: float(x) for n, x in zip(self.free, theta, strict=True)})

    def vector(self, theta) -> np.ndarray:
        """The compiled law's parameter vector at ``theta`` (no validation: bounds keep the
        fit where the law is defined)."""
        pp = self._base.copy()
        pp[self._index] = theta
        return pp

    def substeps(self, experiments) -> int:
        """Radau substeps per period: the plant's own choice at the start of each record,
        doubled for margin (the fit moves the parameters)."""
        return max(2 * self.plant.suggest_substeps(e.T, float(e.q[0])) for e in experiments)

    def accel(self, theta, q, v, u) -> np.ndarray:
        """The plant's ``q'' = f + b u`` at the samples ``(q, v, u)`` with parameters
        ``theta`` (mode from the plant's switching function at each sample)."""
        out = np.empty(len(q))
        if self.compiled:
            OL.accel_samples(self.plant.ptype, self.vector(theta), q, v, u, _NO_DIST, out)
            return out
        plant = self.plant_at(theta)
        for k in range(len(q)):
            f, b = plant.fb(float(q[k]), float(v[k]))
            out[k] = f + b * float(u[k])
        return out

    # -- simulation -------------------------------------------------------------------
    def simulate(self, theta, exp: Experiment, x0, nsub: int, tau: float = 0.0):
        """Positions and velocities at the samples of ``exp`` from state ``x0`` under its
        held input (``tau``: a valve lag the model does not have, for making test data);
        returns (q, v, failures)."""
        n = len(exp)
        q = np.empty(n)
        v = np.empty(n)
        u = np.ascontiguousarray(exp.u[:-1])
        if self.compiled:
            fails = OL.open_loop(self.plant.ptype, self.vector(theta), float(x0[0]),
                                 float(x0[1]), exp.T, nsub, u, float(tau), 10, _NO_DIST, q, v)
        else:
            from ..openloop import python_open_loop

            plant = self.plant_at(theta)
            fails = python_open_loop(plant)(plant.ptype, np.zeros(0), float(x0[0]),
                                            float(x0[1]), exp.T, nsub, u, float(tau), 10,
                                            _NO_DIST, q, v)
        return q, v, int(fails)

    def simulate_many(self, thetas, x0s, exp: Experiment, nsub: int):
        """Positions (m, n) for m parameter rows and initial states, in parallel when
        compiled; and the failure count of each row."""
        thetas = np.atleast_2d(thetas)
        m, n = thetas.shape[0], len(exp)
        Q = np.empty((m, n))
        if self.compiled:
            P = np.ascontiguousarray(np.stack([self.vector(th) for th in thetas]))
            V = np.empty((m, n))
            fails = np.zeros(m, dtype=np.int64)
            OL.open_loop_batch(self.plant.ptype, P, np.ascontiguousarray(x0s, dtype=float),
                               exp.T, nsub, np.ascontiguousarray(exp.u[:-1]), _NO_DIST, Q, V,
                               fails)
            return Q, fails
        fails = np.zeros(m, dtype=np.int64)
        for i in range(m):
            Q[i], _, fails[i] = self.simulate(thetas[i], exp, x0s[i], nsub)
        return Q, fails
