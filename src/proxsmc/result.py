"""The result of one simulated run: its signals, metrics, units and resolved scenario."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._files import atomic_write, jsonable

__all__ = ["SimulationResult"]


@dataclass
class SimulationResult:
    """One simulated run: every signal per sample, the metrics, and what produced it.

    ``result["q"]`` (or ``result.data["q"]``) is a signal; ``result.time`` the
    sample times; ``result.metrics`` the metrics of :data:`proxsmc.METRICS`;
    ``result.scenario`` the full resolved scenario (a dict, TOML-ready);
    ``result.integrator`` the plant integrator that ran (``{"method": "exact", "rk4" or "radau",
    "substeps": n}``, also in ``scenario["simulation"]`` and in ``metrics.json``).
    """

    data: dict[str, np.ndarray]
    metrics: dict[str, float]
    scenario: dict[str, Any] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)

    @property
    def integrator(self) -> dict[str, Any]:
        sim = self.scenario.get("simulation", {})
        return {"method": sim.get("integrator"), "substeps": sim.get("substeps")}

    @property
    def time(self) -> np.ndarray:
        return self.data["t"]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(self.data)

    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame(self.data)

    def to_csv(self, path) -> None:
        """CSV with a header row and one column per signal (atomic write)."""
        cols = list(self.data)
        arr = np.column_stack([self.data[c] for c in cols])

        def write(fh):
            fh.write(",".join(cols) + "\n")
            np.savetxt(fh, arr, delimiter=",", fmt="%.17g")

        atomic_write(path, write)

    def metrics_json(self) -> str:
        """The metrics and the integrator that ran, as JSON (NaN as null)."""
        doc = {**self.metrics, "integrator": self.integrator}
        return json.dumps(jsonable(doc), indent=2, allow_nan=False)

    def to_json(self, path) -> None:
        """The whole result (signals, metrics, scenario) as JSON (atomic write)."""
        doc = {"metrics": self.metrics, "scenario": self.scenario, "units": self.units,
               "signals": {k: v.tolist() for k, v in self.data.items()}}
        atomic_write(path, lambda fh: json.dump(jsonable(doc), fh, allow_nan=False))

    def plot(self, path=None, title: str | None = None):
        """Position and reference, error, input, proxy (matplotlib); saved if ``path``."""
        from .plotting import plot_result

        return plot_result(self, path=path, title=title)
