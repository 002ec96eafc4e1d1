"""A candidate's metrics over the uncertain set, through the batch engine.

Every scenario of a study is run at the candidate's values on the same uncertain set: the
sweep of ``vary`` with ``samples`` draws under ``seed``.  The sweep's draws depend only
on (seed, key, draw number), so every trial sees the same loads and disturbances (common
random numbers); all runs of a scenario go to the batch engine in one call (one chunk).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..batch import make_spec, run_sweep, simulate_runs
from ..batch.distributions import parse_distribution
from ..batch.plan import collect_warnings, scenario_with
from ..engine.record import METRICS
from ..params import ParameterError

__all__ = ["Evaluator"]


@dataclass
class Evaluator:
    """``evaluator(values) -> {scenario label: DataFrame}``: one row per run of the uncertain
    set (``run``, the varied keys, every metric of :data:`proxsmc.METRICS`; of a robot, its
    metrics per joint and overall, :func:`proxsmc.robot.joint_metrics`)."""

    scenarios: dict  # label -> Scenario
    vary: dict
    samples: int = 1
    seed: int = 0
    warned: dict = field(default_factory=dict)  # (category, message) -> count

    def __post_init__(self):
        self.vary = {k: parse_distribution(d, k) for k, d in (self.vary or {}).items()}
        if self.vary:
            base = next(iter(self.scenarios.values()))
            self.n_runs = make_spec(base, self.vary, samples=self.samples, seed=self.seed,
                                    chunk_size=1).n_runs
        elif self.samples != 1:
            raise ParameterError(f"samples = {self.samples} needs an uncertain set: give "
                                 "--vary KEY=DIST (without it every trial is one run)")
        else:
            self.n_runs = 1

    def draws(self) -> dict[str, np.ndarray]:
        """The uncertain set itself: the varied values of every run."""
        if not self.vary:
            return {}
        base = next(iter(self.scenarios.values()))
        spec = make_spec(base, self.vary, samples=self.samples, seed=self.seed, chunk_size=1)
        return spec.values(0, spec.n_runs)

    def _one(self, scenario, values):
        import pandas as pd

        sc = scenario_with(scenario, values)
        if not self.vary and sc.joints:  # a robot: its joint metrics
            from ..robot import sweep_rows

            return pd.DataFrame({"run": [0], **sweep_rows([sc.run()])})
        if not self.vary:
            met, _ = simulate_runs([sc.run()])
            return pd.DataFrame({"run": [0], **{m: met[:, j] for j, m in enumerate(METRICS)}})
        spec = make_spec(sc, self.vary, samples=self.samples, seed=self.seed,
                         chunk_size=self.n_runs)
        df = run_sweep(spec)
        df.attrs = {}
        return df

    def __call__(self, values: dict) -> dict:
        out = {}
        with collect_warnings() as caught:
            for label, sc in self.scenarios.items():
                out[label] = self._one(sc, values)
        for w in caught:
            key = (w.category, str(w.message))
            self.warned[key] = self.warned.get(key, 0) + 1
        return out

    def emit_warnings(self) -> None:
        """Each distinct warning of the evaluations once, with how often it came."""
        for (cat, msg), n in self.warned.items():
            warnings.warn(f"in {n} evaluation(s): {msg}", cat, stacklevel=2)
        self.warned.clear()
