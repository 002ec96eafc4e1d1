"""A robot sweep's plan: which varied keys are written into the base run's arrays.

Building a robot's run from its scenario costs about a millisecond (its plant, model,
controllers per joint, references), a third of the run itself; a sweep over a key that only
sets entries of the run's arrays writes the values into copies of the base run's arrays
instead (:class:`JointPlan`).  The scalar plants' plan is :mod:`.plan`.
"""

from __future__ import annotations

import numpy as np

from .plan import scenario_with

__all__ = ["JointPlan", "PATCHABLE"]


PATCHABLE = ("pp", "mp", "C", "x0", "ulo", "uhi", "DP")  # arrays a plan may change
STATE = ("S",)  # arrays the loop writes: each run its own copy (the measurement's state is
# allocated for each run by proxsmc.engine.joints.joint_measure)


def _same(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a == b) | (np.isnan(a) & np.isnan(b))


class JointPlan:
    """How a robot sweep makes its runs: a varied key that sets entries of the run's arrays
    to its value (``plant.m2`` -> the plant's and, unless ``[model]`` sets it, the model's
    parameter vector) is written into a copy of the base run's arrays; any other key (a
    reference's amplitude, the period, a TDE default derived from the model) builds its
    run from the scenario.  Found by probing each key at up to three values: every entry
    that moves must equal the value at each probe, and nothing else may move.  ``build``:
    how a probe's scenario is built from its values (default :func:`scenario_with`; a
    sweep's :meth:`proxsmc.batch.spec.SweepSpec.scenario_at`, which keeps the scenarios its
    validation built)."""

    def __init__(self, scenario, probes: dict[str, list], build=None):
        self.scenario = scenario
        build = build or (lambda values: scenario_with(scenario, values))
        self.base = scenario.run()
        self.arrays = self.base.arrays()
        self.fast: dict[str, list] = {}
        for key, values in probes.items():
            values = [v for v in values if isinstance(v, int | float)
                      and not isinstance(v, bool)][:3]
            spots = None
            if len(values) >= 2:
                probed = [build({key: v}).run().arrays() for v in values]
                spots = self._spots(probed, values)
            self.fast[key] = spots
        # two keys writing the same entry (plant.m2 also sets the model's m2 unless [model]
        # does; model.m2 with it): the built run says which wins, so build those runs
        seen: dict = {}
        for key, spots in self.fast.items():
            for spot in spots or ():
                seen.setdefault(spot, []).append(key)
        for keys in seen.values():
            if len(keys) > 1:
                for key in keys:
                    self.fast[key] = None

    def _spots(self, probed, values):
        base = self.arrays
        spots = []
        for name, arr in base.items():
            if isinstance(arr, int):  # bound_at
                if any(p[name] != arr for p in probed):
                    return None
                continue
            if any(p[name].shape != arr.shape for p in probed):
                return None
            flat = arr.ravel()
            moved = np.zeros(flat.shape, dtype=bool)
            for p in probed:
                moved |= ~_same(p[name].ravel(), flat)
            if moved.any() and name not in PATCHABLE:
                return None
            for idx in np.flatnonzero(moved):
                if not all(p[name].ravel()[idx] == v for p, v in zip(probed, values,
                                                                       strict=True)):
                    return None
                spots.append((name, int(idx)))
        return spots or None

    def lanes(self, values: dict[str, np.ndarray], n: int) -> dict | None:
        """The chunk's ``n`` runs as lanes of the base run: its arrays stacked, one row per
        run, with the varied values written in (the arrays
        :func:`proxsmc.robot.lane_columns` takes; the reference and the noise shared), or
        None where a varied key builds its runs (:meth:`runs`)."""
        from ..robot import LANE_ROWS

        if not (n and values and all(self.fast.get(k) for k in values)):
            return None
        a = self.arrays
        A = {name: np.repeat(a[name][None], n, axis=0) for name in LANE_ROWS}
        for key, vals in values.items():
            col = np.asarray(vals, dtype=float)
            for name, idx in self.fast[key]:
                A[name].reshape(n, -1)[:, idx] = col
        A["R"], A["NZ"], A["bound_at"] = a["R"][None], a["NZ"][None], a["bound_at"]
        A["ri"] = A["zi"] = np.zeros(n, dtype=np.int64)
        return A

    def runs(self, values: dict[str, np.ndarray], n: int) -> list:
        """The chunk's runs, each a ``(run, arrays)`` (patched) or a JointRun (built)."""
        out = []
        fast = all(self.fast.get(k) for k in values)
        for i in range(n):
            if not fast:
                out.append(scenario_with(self.scenario, {k: v[i] for k, v in
                                                         values.items()}).run())
                continue
            a = {k: (v.copy() if k in PATCHABLE or k in STATE else v)  # (R, NZ, FP: read only)
                 for k, v in self.arrays.items()}
            for key, vals in values.items():
                for name, idx in self.fast[key]:
                    a[name].ravel()[idx] = float(vals[i])
            out.append((self.base, a))
        return out
