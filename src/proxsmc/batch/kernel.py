"""Many prepared runs through the compiled kernel at once.

A :class:`proxsmc.simulate.Run` is turned into the rows the lockstep kernel
(:mod:`proxsmc.engine.lockstep`, specialized by :mod:`proxsmc.engine.specialize`) reads, the
same vectors ``Run.arrays()`` gives the scalar path; runs that share the kernel's
compile-time choices (plant, model, law and disturbance types, integrator, velocity
measurement, noise, faults) and its loop bounds (T, N, substeps) are stacked and run in
lockstep, blocks of lanes over the cores.  One run alone is the same kernel with one
lane: batch and scalar results are the same code, bit for bit.

Large per-run arrays (the reference and the noise, ``(N+1)`` samples each) are shared
between the runs of a call when they are equal, so a sweep that does not vary the
reference or the noise keeps O(runs) memory.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass, field

import numpy as np

from ..engine import record as E
from ..engine.closedloop import Run, kernel_key
from ..engine.integrate import METHODS, RADAU
from ..engine.specialize import SPECIALIZE_LANES, many_kinds, runner
from ..params import ParameterError

_METHOD_NAMES = {v: k for k, v in METHODS.items()}

__all__ = ["VECTORS", "RunRow", "row_of", "Group", "group_rows", "run_group", "run_groups",
           "simulate_runs"]

# the per-run parameter vectors of the kernel, in the order of the flattened row
VECTORS = ("pp", "mp", "cp", "dp", "sp", "x0", "nsub", "ulim", "met_par", "fp", "pp_load")


@dataclass
class RunRow:
    """One run as the kernel sees it: the shape key, its vectors, its reference and noise."""

    shape: tuple  # (KernelKey, T, N, substeps): must be equal within a call
    vectors: dict[str, np.ndarray]
    ref: np.ndarray  # (3, N+1)
    noise: np.ndarray  # (2, N+1) or (2, 0)

    def flat(self) -> np.ndarray:
        return np.concatenate([self.vectors[k] for k in VECTORS])


class ArrayCache:
    """Reference and noise arrays of runs, computed once per distinct reference / sensor."""

    def __init__(self):
        self._ref: dict = {}
        self._noise: dict = {}

    def ref(self, run: Run) -> np.ndarray:
        key = (run.reference, run.T, run.N)
        try:
            hit = self._ref.get(key)
        except TypeError:  # an unhashable reference: no caching
            return run.ref_array()
        if hit is None:
            hit = self._ref[key] = run.ref_array()
        return hit

    def noise(self, run: Run) -> np.ndarray:
        key = (run.sensor, json.dumps(run.faults.to_dict(), sort_keys=True, default=str),
               run.T, run.N)
        hit = self._noise.get(key)
        if hit is None:
            hit = self._noise[key] = run.faults.noise(run.sensor.noise(run.N + 1), run.times())
        return hit


def row_of(run: Run, cache: ArrayCache | None = None) -> RunRow:
    """The kernel's view of one prepared run (what ``execute`` passes to the lockstep kernel)."""
    if not run.compiled:
        raise ParameterError("the batch engine runs built-in (compiled) plants, models and "
                             "disturbances only; simulate user-defined ones one at a time")
    cache = cache or ArrayCache()
    vectors = dict(
        pp=run.plant.to_array(), mp=run.model.to_array(), cp=run.controller.to_array(),
        dp=run.disturbance.to_array(), sp=run.sensor.to_array(run.T),
        x0=np.array([run.q0, run.qdot0]),
        nsub=np.array([float(run.substeps)]),
        ulim=np.array([run.plant.u_min, run.plant.u_max]), met_par=run.metric_params(),
        fp=run.faults.vector(), pp_load=run.faults.load_plant(run.plant).to_array())
    noise = cache.noise(run)
    shape = (kernel_key(run, noise), run.T, run.N, run.substeps)
    return RunRow(shape=shape, vectors=vectors, ref=cache.ref(run), noise=noise)


@dataclass
class Group:
    """Runs stacked for one kernel call; ``index`` are their positions in the caller's list."""

    shape: tuple
    index: np.ndarray
    vectors: dict[str, np.ndarray]  # each (B, n)
    ref: np.ndarray  # (1 or B, 3, N+1)
    noise: np.ndarray  # (1 or B, 2, N+1 or 0)
    fp: np.ndarray = field(init=False)
    pp_load: np.ndarray = field(init=False)

    def __post_init__(self):
        self.fp = _shared(self.vectors["fp"])
        self.pp_load = _shared(self.vectors["pp_load"])

    @property
    def size(self) -> int:
        return len(self.index)


def _shared(rows: np.ndarray) -> np.ndarray:
    """(1, n) when every row is the same (NaN-aware), else the rows themselves."""
    if len(rows) > 1 and _all_equal(rows):
        return np.ascontiguousarray(rows[:1])
    return np.ascontiguousarray(rows)


def _all_equal(rows: np.ndarray) -> bool:
    first = rows[0]
    same = (rows == first) | (np.isnan(rows) & np.isnan(first))
    return bool(np.all(same))


def _stack_big(arrays: list[np.ndarray]) -> np.ndarray:
    """Per-run (k, N+1) arrays as (1, k, N+1) when all are one object, else (B, k, N+1); a
    (k, 0) array (no noise) among others becomes zeros, which the kernel adds exactly."""
    first = arrays[0]
    if all(a is first for a in arrays):
        return first[None]
    n = max(a.shape[1] for a in arrays)
    out = np.zeros((len(arrays), first.shape[0], n))
    for i, a in enumerate(arrays):
        if a.shape[1]:
            out[i] = a
    return out


def group_rows(rows: list[RunRow]) -> list[Group]:
    """Stack runs by shape key (kernel compile-time choices), keeping the callers' order."""
    by_shape: dict[tuple, list[int]] = {}
    for i, r in enumerate(rows):
        by_shape.setdefault(r.shape, []).append(i)
    groups = []
    for shape, idx in by_shape.items():
        members = [rows[i] for i in idx]
        vectors = {k: np.ascontiguousarray(np.stack([m.vectors[k] for m in members]))
                   for k in VECTORS}
        groups.append(Group(shape=shape, index=np.array(idx), vectors=vectors,
                            ref=_stack_big([m.ref for m in members]),
                            noise=_stack_big([m.noise for m in members])))
    return groups


def run_group(g: Group, record: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """Run one group through its specialized lockstep kernel: metrics (B, N_MET) and, if
    ``record``, the trajectories (B, N_COL, N+1)."""
    key, T, N, nsub = g.shape
    v = g.vectors
    B = g.size
    traj = np.empty((B, E.N_COL, N + 1)) if record else np.empty((0, E.N_COL, N + 1))
    met = np.empty((B, E.N_MET))
    # lane-by-lane runs (Radau, faulty) gain from threads at any size; lockstep ones
    # above LANES_SERIAL
    lane_by_lane = key.method == RADAU or key.faults
    parallel = not record and B > 1 and (lane_by_lane or B > LANES_SERIAL)
    fn = runner(key, _METHOD_NAMES[key.method], lanes=B, N=N, nsub=int(nsub), parallel=parallel)
    fn(key.kind(), v["pp"], v["mp"], v["cp"], v["dp"], v["sp"], g.ref, v["x0"], T, N,
       int(nsub), g.noise, v["ulim"], v["met_par"], g.fp, g.pp_load, traj, met)
    return met, (traj if record else None)


LANES_SERIAL = 64  # groups up to this many runs run on one thread (threads would gain little)


def run_groups(groups: list[Group], record: bool = False):
    """:func:`run_group` of each group in turn, yielding (group, metrics, trajectories).
    Small groups of two kinds or more share the generic kernel (one compile serves them
    all: a specialized kernel compiles in about 60 % of the generic one's time, BENCHMARKS.md
    section 7), as within :func:`proxsmc.engine.specialize.many_kinds`."""
    small = {g.shape[0] for g in groups if g.size < SPECIALIZE_LANES}
    with many_kinds() if len(small) > 1 else contextlib.nullcontext():
        for g in groups:
            yield (g, *run_group(g, record))


def simulate_runs(runs: list[Run], record: bool = False):
    """Simulate prepared runs side by side: metrics (len(runs), N_MET) in the given order and,
    if ``record``, a list of trajectories ((N+1, N_COL) each; runs may differ in N)."""
    cache = ArrayCache()
    rows = [row_of(r, cache) for r in runs]
    met = np.empty((len(runs), E.N_MET))
    trajs: list = [None] * len(runs)
    for g, m, tr in run_groups(group_rows(rows), record):
        met[g.index] = m
        if record:
            for j, i in enumerate(g.index):
                trajs[i] = tr[j].T  # (N+1, N_COL), each column contiguous
    return (met, trajs) if record else (met, None)
