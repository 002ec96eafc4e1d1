"""proxsmc: proxy-based sliding mode control for second-order nonlinear systems.

Plants ``q'' = f(q, q', t) + b(q, q', t) u + d(t)``, the extended model-based
PSMC of Ding, Huang & Cao in an exact chattering-free discrete form, Kikuuwe's
PSMC and the SMC / boundary-layer SMC / PID baselines, and a sampled-data
simulator whose plant integration is checked against tight-tolerance Radau.
"""

from ._version import __version__ as __version__  # noqa: PLC0414
from .batch import sweep
from .controllers import CONTROLLERS, EPSMC, PID, PSMC, SMC, STSMC, Controller, SMCBoundaryLayer
from .disturbances import (
    CallableDisturbance,
    ConstantDisturbance,
    SineDisturbance,
    StepDisturbance,
)
from .engine.controllers import SIGNALS
from .engine.record import COLUMNS, METRICS
from .params import ParameterError, RangeWarning, ScenarioError
from .plants import PLANTS, PMA, CallablePlant, MagLev, MassSpringDamper, Pendulum, Plant, UserPlant
from .references import REFERENCES, Constant, MinJerk, Multisine, Reference, Samples, Sine, Step
from .scenario import Scenario, example_names, load_scenario
from .sensors import Sensor
from .simulate import SimulationResult, simulate
from .tuning import suggest_gains, tune

_LAZY = {"identify", "design_excitation", "FitResult"}  # proxsmc.identification: scipy-heavy
_RIG = {"run", "Rig", "RigResult"}  # proxsmc.rig: the loop with a rig (sockets, pyarrow)


def __getattr__(name):
    if name in _LAZY:
        from . import identification

        return getattr(identification, name)
    if name in _RIG:
        from . import rig

        return getattr(rig, name)
    raise AttributeError(f"module 'proxsmc' has no attribute '{name}'")

__all__ = [
    "EPSMC", "PSMC", "SMC", "SMCBoundaryLayer", "STSMC", "PID", "Controller", "CONTROLLERS",
    "PMA", "Pendulum", "MagLev", "MassSpringDamper", "CallablePlant", "UserPlant", "Plant",
    "PLANTS", "Sine", "Constant", "Step", "Multisine", "MinJerk", "Samples", "Reference",
    "REFERENCES", "ConstantDisturbance", "SineDisturbance", "StepDisturbance",
    "CallableDisturbance", "Sensor", "Scenario", "load_scenario", "example_names", "simulate",
    "SimulationResult", "sweep", "ParameterError", "ScenarioError", "RangeWarning", "SIGNALS",
    "COLUMNS", "METRICS", "tune", "suggest_gains", "identify", "design_excitation",
    "FitResult", "run", "Rig", "RigResult",
]
