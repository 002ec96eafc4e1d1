"""Plant identification from measured data (``proxsmc identify``).

:func:`identify` fits a plant's free parameters to records ``t, q, u``: an
equation-error first estimate where the plant law is linear in them, refined
by output error (the plant simulated by proxsmc's own integrator under the
measured input), with standard errors, intervals, correlations, the
Jacobian's rank, fit percentages and a residual whiteness test.
:func:`design_excitation` writes an input sequence to play on a rig.
"""

from .data import Experiment, IdentificationError, experiment_from_arrays, load_experiment
from .excitation import design_excitation, write_excitation
from .fit import build_plant, identify
from .model import DEFAULT_FREE, Model
from .result import FitResult, RecordFit

__all__ = ["identify", "design_excitation", "write_excitation", "Experiment",
           "IdentificationError", "experiment_from_arrays", "load_experiment", "FitResult",
           "RecordFit", "Model", "DEFAULT_FREE", "build_plant"]
