"""The batch engine: many closed-loop runs side by side, and Monte Carlo sweeps.

- :func:`sweep` -- a scenario over varied parameters, one DataFrame row per run;
  resumable on disk (``out=``), reproducible under a seed.
- :class:`SweepSpec` / :func:`make_spec` / :func:`run_chunk` -- the sweep as a
  deterministic list of runs and the pure function computing a chunk of it.
- :func:`simulate_runs` -- any list of prepared runs (:func:`proxsmc.simulate.prepare`)
  through the compiled batch kernel, metrics and optionally trajectories.
- :func:`summarize` -- quantiles and worst cases of a sweep's table.

Every run goes through the lockstep loop :mod:`proxsmc.engine.lockstep`, specialized per
kernel key (:mod:`proxsmc.engine.specialize`); ``simulate`` runs the same kernel with one
lane, so a sweep row equals ``simulate`` of the scenario with that row's values, bit for
bit.
"""

from .distributions import KINDS, Distribution, parse_distribution, parse_vary_arg
from .kernel import simulate_runs
from .spec import SweepSpec, make_spec, run_chunk
from .summary import summarize
from .sweep import run_sweep, sweep, sweep_trajectories

__all__ = ["sweep", "run_sweep", "sweep_trajectories", "SweepSpec", "make_spec", "run_chunk",
           "simulate_runs", "summarize", "Distribution", "parse_distribution", "parse_vary_arg",
           "KINDS"]
