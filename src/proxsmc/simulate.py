"""Sampled-data simulation: ``proxsmc.simulate``.

At ``t_k = k T`` the controller reads the measurement and the reference and
computes ``u_k``; the actuator saturates it to ``[u_min, u_max]`` and holds
it until ``t_{k+1}`` while the plant integrates (the exact step, explicit RK4 or Radau IIA
by the plant, see :mod:`proxsmc.engine.integrate`).  The result holds every sample
``k = 0..N``.  One run is the lockstep kernel of :mod:`proxsmc.engine.lockstep` with one
lane (:mod:`proxsmc.engine.closedloop`).  This module is the entry point over the layers
below it: a scenario (:mod:`proxsmc.scenario`) is loaded, built, prepared
(:mod:`proxsmc.engine.closedloop`), run, and returned as a result (:mod:`proxsmc.result`);
it also re-exports their names that callers have imported from here.
"""

from __future__ import annotations

from ._files import atomic_write, jsonable
from .controllers import Controller
from .engine.closedloop import (  # noqa: F401  (re-exported: imported from proxsmc.simulate by callers)
    MAX_SAMPLES,
    Run,
    exact_allowed,
    execute,
    kernel_key,
    metrics_of,
    prepare,
    result_from,
)
from .params import ParameterError
from .plants import Plant
from .references import Reference
from .result import SimulationResult
from .scenario import Scenario, load_scenario

__all__ = ["simulate", "SimulationResult", "Run", "prepare", "atomic_write", "metrics_of"]
_jsonable = jsonable  # the name callers of this module have used


def simulate(scenario_or_plant, controller: Controller | None = None,
             reference: Reference | None = None, **options) -> SimulationResult:
    """Simulate a scenario (a path, a ready scenario name, or a loaded :class:`Scenario`),
    or ``simulate(plant, controller, reference, duration=..., q0=..., qdot0=...,
    disturbance=..., sensor=..., substeps=..., settle_band=..., faults=...)`` from objects."""
    if isinstance(scenario_or_plant, Plant):
        if controller is None or reference is None:
            raise ParameterError("simulate(plant, controller, reference, duration=...) needs "
                                 "all three objects")
        run = prepare(scenario_or_plant, controller, reference, **options)
    else:
        sc = scenario_or_plant
        if not isinstance(sc, Scenario):
            sc = load_scenario(sc)
        if controller is not None or reference is not None or options:
            raise ParameterError("simulate(scenario) takes no other arguments")
        run = sc.run()
        if getattr(run, "open_loop", False) or getattr(run, "joints", False):
            return run.simulate()  # an [input] file drives the plant, or an n-joint robot
    traj, met = execute(run, record=True)
    return result_from(run, traj, met)
