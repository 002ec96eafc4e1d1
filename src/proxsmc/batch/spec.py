"""A sweep as a deterministic list of runs: :class:`SweepSpec`.

Run ``i`` is grid point ``i // samples`` (grids combine as a product, the last key
fastest) and draw ``i % samples`` of the random distributions.  Its values depend only
on the spec (scenario, varied keys, samples, seed), never on chunking or workers; a
chunk ``[start, stop)`` of runs is computed by the pure function :func:`run_chunk`.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import _jit
from ..engine import record as E
from ..params import ParameterError, ScenarioError
from ..scenario import Scenario, load_scenario, to_toml
from .distributions import Distribution, parse_distribution
from .kernel import run_groups, simulate_runs
from .plan import Plan, WarningTally, collect_warnings, make_plan, scenario_with

__all__ = ["SweepSpec", "make_spec", "run_chunk", "CHUNK_WORK", "MAX_CHUNK", "MIN_CHUNK"]

CHUNK_WORK = 400_000_000  # RK4 substeps per chunk: about a second on one core
RADAU_COST = 40  # one Radau substep (Newton iterations, switch search) in RK4 substeps
MIN_CHUNK, MAX_CHUNK = 16, 4096
CHUNK_BYTES = 256 * 2**20  # bound on the per-run large arrays held for one chunk
MAX_CORNERS = 64
KEEP_BUILT = 8  # scenarios a spec keeps built (SweepSpec.scenario_at)
# a robot's chunk: seconds of work, the compiled loop's cost per joint and substep and the
# cost of building a run and its metrics (measured on arm2-tracking, 2-core machine)
JOINT_CHUNK_S, JOINT_SUBSTEP_S, JOINT_RUN_S = 1.0, 2e-7, 3e-3


@dataclass
class SweepSpec:
    """What to run: a validated scenario, its varied keys, ``samples`` draws, a seed."""

    scenario: Scenario
    vary: dict[str, Distribution]
    samples: int
    seed: int
    chunk_size: int = 0
    plan: Plan | None = field(default=None, repr=False)
    _built: dict = field(default_factory=dict, repr=False, compare=False)

    # -- the list of runs ---------------------------------------------------------------
    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self.vary)

    @property
    def joints(self) -> bool:
        """A sweep of an n-joint robot (:mod:`proxsmc.robot`: its own metrics and plan)."""
        return self.scenario.joints

    @property
    def grid_keys(self) -> tuple[str, ...]:
        return tuple(k for k, d in self.vary.items() if d.is_grid)

    @property
    def grid_shape(self) -> tuple[int, ...]:
        return tuple(len(self.vary[k].values) for k in self.grid_keys)

    @property
    def n_runs(self) -> int:
        return math.prod(self.grid_shape) * self.samples

    @property
    def n_chunks(self) -> int:
        return -(-self.n_runs // self.chunk_size)

    def chunk_bounds(self, c: int) -> tuple[int, int]:
        start = c * self.chunk_size
        return start, min(start + self.chunk_size, self.n_runs)

    def values(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """The varied values of runs ``start .. stop-1`` (one array per key)."""
        if not 0 <= start <= stop <= self.n_runs:
            raise ParameterError(f"runs {start}..{stop} outside 0..{self.n_runs}")
        i = np.arange(start, stop, dtype=np.int64)
        g, s = np.divmod(i, self.samples)
        out = {}
        grid_idx = np.unravel_index(g, self.grid_shape) if self.grid_keys else ()
        gi = dict(zip(self.grid_keys, grid_idx, strict=True))
        for key, dist in self.vary.items():
            out[key] = dist.draw(self.seed, key, gi[key] if dist.is_grid else s)
        return out

    # -- identity -----------------------------------------------------------------------
    def manifest(self) -> dict[str, Any]:
        """What identifies the sweep (written to ``sweep.json``; a resume must match it)."""
        return {
            "scenario_source": self.scenario.source,
            "scenario_sha256": _tables_hash(self.scenario.tables),
            "vary": {k: d.to_json() for k, d in self.vary.items()},
            "samples": self.samples, "seed": self.seed, "chunk_size": self.chunk_size,
            "n_runs": self.n_runs, "n_chunks": self.n_chunks,
            "laws": os.path.basename(_jit.CACHE_DIR),
        }

    def scenario_toml(self) -> str:
        return to_toml(self.scenario.tables)

    # -- pickling (for workers): tables, not built objects --------------------------------
    def __getstate__(self):
        sc = self.scenario
        return {"tables": sc.tables, "source": sc.source, "base_dir": str(sc.base_dir),
                "vary": self.vary, "samples": self.samples, "seed": self.seed,
                "chunk_size": self.chunk_size}

    def __setstate__(self, st):
        self.scenario = Scenario(st["tables"], source=st["source"], base_dir=Path(st["base_dir"]))
        self.vary = st["vary"]
        self.samples = st["samples"]
        self.seed = st["seed"]
        self.chunk_size = st["chunk_size"]
        self.plan = None
        self._joint_plan = None
        self._built = {}

    def scenario_at(self, values: dict) -> Scenario:
        """:func:`scenario_with` of the sweep's scenario, the first few combinations kept
        (the validation's builds at the bounds serve the plan's probes at the same values)."""
        key = tuple((k, type(v).__name__, v) for k, v in values.items())
        sc = self._built.get(key)
        if sc is None:
            sc = scenario_with(self.scenario, values)
            if len(self._built) < KEEP_BUILT:
                self._built[key] = sc
        return sc

    def joint_plan(self):
        """A robot sweep's :class:`proxsmc.batch.joints.JointPlan` (built once)."""
        if getattr(self, "_joint_plan", None) is None:
            from .joints import JointPlan

            with collect_warnings():
                self._joint_plan = JointPlan(self.scenario, self._probes(), self.scenario_at)
        return self._joint_plan

    def get_plan(self) -> Plan | None:
        """How the runs are built from arrays (None for a robot, whose plan is
        :meth:`joint_plan`)."""
        if self.joints:
            return None
        if self.plan is None:
            self.plan = make_plan(self.scenario, self._probes())
        return self.plan

    def _extremes(self) -> dict[str, list]:
        """Per key the values that bound what the sweep will use (for validation)."""
        out = {}
        for key, d in self.vary.items():
            if d.kind in ("uniform", "log-uniform"):
                out[key] = list(d.args)
            elif d.kind == "normal":
                v = d.draw(self.seed, key, np.arange(self.samples))
                out[key] = [float(v.min()), float(v.max())]
            else:
                out[key] = _distinct(d.values)
        return out

    def _probes(self) -> dict[str, list]:
        ext = self._extremes()
        probes = {}
        for key, vals in ext.items():
            d = self.vary[key]
            if d.kind in ("uniform", "log-uniform", "normal"):
                mid = d.draw(self.seed, key, np.arange(min(self.samples, 3)))
                vals = _distinct(vals + [float(x) for x in mid])
            probes[key] = vals[:8]
        return probes

    # -- trajectories ---------------------------------------------------------------------
    def trajectories(self, runs) -> dict[int, Any]:
        """Recompute the chosen runs with their trajectories: ``{run: SimulationResult}``."""
        from ..engine.closedloop import result_from

        runs = [int(r) for r in runs]
        for r in runs:
            if not 0 <= r < self.n_runs:
                raise ParameterError(f"run {r} is not in this sweep (0..{self.n_runs - 1})")
        if self.joints:
            out = {}
            for r in runs:
                vals = self.values(r, r + 1)
                out[r] = scenario_with(self.scenario, {k: v[0] for k, v in vals.items()}
                                       ).run().simulate()
            return out
        prepared = []
        for r in runs:
            vals = self.values(r, r + 1)
            prepared.append(scenario_with(self.scenario, {k: v[0] for k, v in vals.items()}).run())
        met, trajs = simulate_runs(prepared, record=True)
        return {r: result_from(p, tr, m)
                for r, p, tr, m in zip(runs, prepared, trajs, met, strict=True)}


def _distinct(values) -> list:
    out = []
    for v in values:
        if not any(type(v) is type(w) and v == w for w in out):
            out.append(v)
    return out


def _tables_hash(tables: dict) -> str:
    text = json.dumps(tables, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _check_int(name: str, value, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < lo:
        raise ParameterError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


def make_spec(scenario, vary: dict, samples: int = 1, seed: int = 0,
              chunk_size: int | None = None) -> SweepSpec:
    """Validate a sweep: keys and distributions, and the scenario at the bounds of the
    varied values (every combination of the keys' extremes, up to 64; one key at a time
    beyond), so that impossible values are refused up front with the scenario's messages."""
    sc = load_scenario(scenario)
    if not isinstance(vary, dict) or not vary:
        raise ParameterError("vary: give at least one key to vary, e.g. "
                             "{'plant.mass': ('uniform', 8.0, 12.0)}")
    dists = {}
    for key, d in vary.items():
        if not isinstance(key, str) or "." not in key:
            raise ParameterError(f"vary: '{key}' is not a dotted scenario key such as "
                                 "plant.mass or controller.KP")
        dists[key] = parse_distribution(d, key)
    samples = _check_int("samples", samples, 1)
    seed = _check_int("seed", seed, 0)
    if seed >= 2**63:
        raise ParameterError(f"seed must be < 2**63, got {seed}")
    spec = SweepSpec(scenario=sc, vary=dists, samples=samples, seed=seed)
    with collect_warnings() as caught:
        _validate(spec)
        plan = spec.get_plan()
    tally = WarningTally()
    tally.add(-1, caught)
    for cat, (_, _, msg) in tally.seen.items():
        warnings.warn(f"at some of the varied values: {msg}", cat, stacklevel=2)
    if chunk_size is None:
        chunk_size = _default_chunk(sc, plan)
    spec.chunk_size = _check_int("chunk_size", chunk_size, 1)
    return spec


def _validate(spec: SweepSpec) -> None:
    ext = spec._extremes()
    keys = list(ext)
    n = math.prod(len(v) for v in ext.values())
    if n <= MAX_CORNERS:
        combos = [dict(zip(keys, c, strict=True)) for c in itertools.product(*ext.values())]
    else:
        first = {k: v[0] for k, v in ext.items()}
        combos = [first] + [{**first, k: x} for k in keys for x in ext[k][1:]]
    for combo in combos:
        try:
            spec.scenario_at(combo)
        except ScenarioError as exc:
            at = ", ".join(f"{k}={v!r}" for k, v in combo.items())
            raise ScenarioError(f"vary: the scenario is invalid at {at}: {exc}") from None


def _default_chunk(sc: Scenario, plan: Plan | None) -> int:
    run = sc.run()
    if plan is None:  # a robot: about JOINT_CHUNK_S seconds of its compiled loop per chunk
        per_run = run.N * run.substeps * run.n * JOINT_SUBSTEP_S + JOINT_RUN_S
        size = 1 << (max(int(JOINT_CHUNK_S / per_run), 1).bit_length() - 1)
        return int(min(max(size, MIN_CHUNK), MAX_CHUNK))
    work = max(run.N * run.substeps * (RADAU_COST if run.integrator == "radau" else 1), 1)
    n = max(CHUNK_WORK // work, 1)
    if plan.per_run_bytes:
        n = min(n, max(CHUNK_BYTES // plan.per_run_bytes, 1))
    size = 1 << (int(n).bit_length() - 1)
    return int(min(max(size, MIN_CHUNK), MAX_CHUNK))


def run_chunk(spec: SweepSpec, start: int, stop: int, tally: WarningTally | None = None):
    """Runs ``start .. stop-1`` of a sweep (metrics only): a DataFrame with the run index,
    the varied values and every metric of :data:`proxsmc.METRICS`.  A pure function of
    its arguments.  Warnings raised building the runs are counted into ``tally`` if given,
    else raised once per category for the chunk."""
    import pandas as pd

    values = spec.values(start, stop)
    n = stop - start
    if spec.joints:
        from ..robot import lane_rows, sweep_rows

        own = tally is None
        tally = WarningTally() if own else tally
        plan = spec.joint_plan()
        rows = lane_rows(plan.base, plan.lanes(values, n))
        if rows is None:  # (a key that builds its runs, or a run the lanes cannot take)
            with collect_warnings() as caught:
                runs = plan.runs(values, n)
            tally.add(start, caught)
            rows = sweep_rows(runs)
        if own:
            tally.emit(n)
        cols = {"run": np.arange(start, stop, dtype=np.int64), **{k: values[k]
                                                                  for k in spec.keys}}
        return pd.DataFrame({**cols, **rows})
    met = np.empty((n, E.N_MET))
    own = tally is None
    tally = WarningTally() if own else tally
    groups = spec.get_plan().groups(values, n, tally=tally, first=start)
    if own:
        tally.emit(n)
    for g, m, _ in run_groups(groups):
        met[g.index] = m
    cols: dict[str, Any] = {"run": np.arange(start, stop, dtype=np.int64)}
    for k in spec.keys:
        cols[k] = values[k]
    for j, name in enumerate(E.METRICS):
        cols[name] = met[:, j]
    return pd.DataFrame(cols)
