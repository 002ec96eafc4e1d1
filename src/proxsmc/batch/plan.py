"""From varied scenario values to the kernel's arrays, exactly as the scalar path builds them.

The reference way (the *scenario path*) builds, for every run, the scenario with the run's
values (:func:`scenario_with`) and prepares it, as ``proxsmc.simulate`` would: the
scenario's own rules apply (the model follows the plant unless ``[model]`` overrides a
key, default substeps from the plant, ``q0`` from the reference...), and so do its error
messages.  This costs a few milliseconds a run.

The *column path* is the fast way for keys that only copy their value into parameter
vectors: probing the scenario at several values of each key shows which vector entries a
key writes (``plant.mass`` -> the plant's mass and, when ``[model]`` does not set it, the
model's mass).  It is used only when every varied key is such a copy, at every probe, and
changes nothing else (no reference, noise or kernel shape).  Without ``[simulation]
substeps`` a run takes its plant's own default substeps: for ``plant.*`` keys the column
path computes them per run from the plant (``plant.suggest_substeps``, what ``prepare``
does), after checking at every probe that the scenario gives the same; ``simulation.q0``
and ``simulation.qdot0`` then take the scenario path.  The tests hold both paths equal.
"""

from __future__ import annotations

import dataclasses
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from ..engine.closedloop import exact_allowed
from ..engine.integrate import METHODS
from ..params import ScenarioError, suggest
from ..scenario import TABLES, Scenario
from .kernel import VECTORS, ArrayCache, Group, group_rows, row_of

__all__ = ["scenario_with", "Plan", "make_plan", "WarningTally", "collect_warnings"]

# tables whose keys the default substeps (plant.suggest_substeps(T, q0, qdot0)) depend on
_SUBSTEP_KEYS = ("plant.", "simulation.q0", "simulation.qdot0")


def _offset(row, name: str) -> int:
    """Position of vector ``name`` in the flattened row."""
    start = 0
    for k in VECTORS:
        if k == name:
            return start
        start += len(row.vectors[k])
    raise KeyError(name)


def _default_substeps(run, plant_values: dict, integrator: str = "auto",
                      substeps: int | None = None) -> tuple[int, int]:
    """The (integrator code, substeps) ``prepare`` gives a run whose plant differs by
    ``plant_values``: those the plant itself chooses (checked against the scenario at the
    probe values, see _probe)."""
    method, n = run.plant.replace(**plant_values).choose_integrator(
        run.T, run.q0, run.qdot0, integrator, substeps,
        exact=exact_allowed(run.disturbance))
    return METHODS[method], n


def _core(shape) -> tuple:
    """A group's shape without its integrator and substeps (computed per run)."""
    key, T, N, _ = shape
    return dataclasses.replace(key, method=-1), T, N


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v


def scenario_with(scenario: Scenario, values: dict) -> Scenario:
    """A copy of ``scenario`` with dotted keys set (``plant.mass``, ``faults.valve.tau``...),
    validated by the scenario itself."""
    tables = dict(scenario.tables)  # copied along the edited paths only: Scenario copies all
    copied: set[int] = set()
    for dotted, value in values.items():
        parts = dotted.split(".")
        if len(parts) < 2 or not all(parts):
            raise ScenarioError(f"'{dotted}' is not a 'table.key' path")
        if parts[0] not in TABLES:
            raise ScenarioError(f"unknown table [{parts[0]}] in '{dotted}'"
                                + suggest(parts[0], TABLES) + f"; known: {', '.join(TABLES)}")
        node = tables
        for p in parts[:-1]:
            nxt = node.get(p, {})
            if not isinstance(nxt, dict):
                raise ScenarioError(f"'{dotted}': {p} is a value, not a table")
            if id(nxt) not in copied:
                nxt = dict(nxt)
                copied.add(id(nxt))
                node[p] = nxt
            node = nxt
        node[parts[-1]] = _plain(value)
    return Scenario(tables, source=scenario.source, base_dir=scenario.base_dir)


@dataclass
class WarningTally:
    """Warnings raised while building runs (e.g. RangeWarning), counted instead of repeated:
    ``{category: [count, first run, first message]}``."""

    seen: dict = field(default_factory=dict)

    def add(self, run: int, caught) -> None:
        for w in caught:
            entry = self.seen.setdefault(w.category, [0, run, str(w.message)])
            entry[0] += 1

    def merge(self, other: WarningTally) -> None:
        for cat, (n, run, msg) in other.seen.items():
            entry = self.seen.setdefault(cat, [0, run, msg])
            entry[0] += n

    def emit(self, total: int, stacklevel: int = 3) -> None:
        for cat, (n, run, msg) in self.seen.items():
            warnings.warn(f"in {n} of {total} runs, e.g. run {run}: {msg}", cat,
                          stacklevel=stacklevel)


@contextmanager
def collect_warnings():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield caught


@dataclass
class Plan:
    """How a sweep's varied keys reach the kernel: ``columns`` (key -> flat row positions)
    for the column path, or None for the scenario path."""

    scenario: Scenario
    keys: tuple[str, ...]
    columns: dict[str, np.ndarray] | None
    base_flat: np.ndarray
    base_group_row: object
    reason: str = ""
    per_run_bytes: int = 0
    # plant keys whose runs take the plant's own default substeps (no [simulation] substeps)
    substep_keys: tuple[str, ...] = ()
    base_run: object = None

    @property
    def fast(self) -> bool:
        return self.columns is not None

    def groups(self, values: dict[str, np.ndarray], n: int, cache: ArrayCache | None = None,
               tally: WarningTally | None = None, first: int = 0) -> list[Group]:
        """Kernel groups for ``n`` runs with ``values[key][i]`` for run ``i``; warnings of
        the scenario path go to ``tally`` (run numbers counted from ``first``)."""
        if self.fast:
            return self._column_groups(values, n)
        cache = cache or ArrayCache()
        rows = []
        for i in range(n):
            with collect_warnings() as caught:
                sc = scenario_with(self.scenario, {k: values[k][i] for k in self.keys})
            if tally is not None:
                tally.add(first + i, caught)
            elif caught:
                for w in caught:
                    warnings.warn(w.message, w.category, stacklevel=2)
            rows.append(row_of(sc.run(), cache))
        return group_rows(rows)

    def _column_groups(self, values, n) -> list[Group]:
        flat = np.repeat(self.base_flat[None, :], n, axis=0)
        for key, cols in self.columns.items():
            col = np.asarray(values[key], dtype=np.float64)
            flat[:, cols] = col[:, None]
        base = self.base_group_row
        bkey, T, N, bsub = base.shape
        integ = [(bkey.method, bsub)] * n
        if self.substep_keys:
            at = _offset(base, "nsub")
            pp = slice(_offset(base, "pp"), _offset(base, "pp") + len(base.vectors["pp"]))
            ul = _offset(base, "ulim")
            seen: dict[tuple, tuple[int, int]] = {}
            integrator = self.scenario.simulation.get("integrator", "auto")
            given = self.scenario.simulation.get("substeps")
            run = self.base_run
            for i in range(n):
                pv = tuple(_plain(values[k][i]) for k in self.substep_keys)
                if pv not in seen:
                    # the plant's own choice from the run's parameter vector and input range,
                    # which the column path holds equal to those of the run's plant (_probe)
                    method, nsub = run.plant.choose_integrator(
                        run.T, run.q0, run.qdot0, integrator, given, p=flat[i, pp],
                        u_lim=(flat[i, ul], flat[i, ul + 1]),
                        exact=exact_allowed(run.disturbance))
                    seen[pv] = (METHODS[method], nsub)
                integ[i] = seen[pv]
                flat[i, at] = integ[i][1]
        by: dict[tuple[int, int], list[int]] = {}
        for i, mn in enumerate(integ):
            by.setdefault(mn, []).append(i)
        groups = []
        for (method, nsub), idx in by.items():
            rows = flat[np.array(idx)]
            vectors = {}
            start = 0
            for k in VECTORS:
                w = len(base.vectors[k])
                vectors[k] = np.ascontiguousarray(rows[:, start:start + w])
                start += w
            shape = (dataclasses.replace(bkey, method=method), T, N, nsub)
            groups.append(Group(shape=shape, index=np.array(idx), vectors=vectors,
                                ref=base.ref[None], noise=base.noise[None]))
        return groups


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


def _probe(scenario, key, values, base, cache) -> tuple[np.ndarray | None, str, int, bool]:
    """(flat positions the key copies its value into, or None; why not; per-run bytes of
    the large arrays it changes; whether its runs take the plant's default substeps)."""
    why = ""
    own_substeps = False
    given = scenario.simulation.get("substeps")
    if key.startswith(_SUBSTEP_KEYS):
        if key.startswith("plant.") and key.count(".") == 1:
            own_substeps = True  # integrator and substeps per run, checked at every probe
        elif given is None:
            why = f"{key} changes the default substeps"
    nsub_at = _offset(base, "nsub")
    nbytes = 0
    base_flat = base.flat()
    cols: set[int] = set()
    flats = []
    for v in values:
        row = row_of(scenario_with(scenario, {key: v}).run(), cache)
        if (_core(row.shape) != _core(base.shape)) if own_substeps else row.shape != base.shape:
            return None, f"{key} changes the kernel's shape (types, T, N or velocity)", 0, False
        if not _same(row.ref, base.ref):
            nbytes = max(nbytes, row.ref.nbytes)
            why = why or f"{key} changes the reference"
        if not _same(row.noise, base.noise):
            nbytes = max(nbytes, row.noise.nbytes, base.noise.nbytes)
            why = why or f"{key} changes the measurement noise"
        val = _plain(v)
        if isinstance(val, bool) or not isinstance(val, int | float):
            why = why or f"{key} is not a number"
        flat = row.flat()
        if own_substeps and not why:
            base_run = scenario.run()
            integrator = scenario.simulation.get("integrator", "auto")
            got = (row.shape[0].method, int(flat[nsub_at]))
            if got != _default_substeps(base_run, {key.split(".", 1)[1]: val}, integrator,
                                        given):
                why = f"{key}: the run's substeps are not the plant's own default"
            flat = flat.copy()
            flat[nsub_at] = base_flat[nsub_at]  # computed per run, not copied
        cols.update(np.flatnonzero(~((flat == base_flat)
                                     | (np.isnan(flat) & np.isnan(base_flat)))).tolist())
        flats.append((flat, val))
    if why:
        return None, why, nbytes, False
    idx = np.array(sorted(cols), dtype=np.int64)
    if not idx.size or not all(np.all(f[idx] == float(v)) for f, v in flats):
        return None, f"{key} does not only copy its value into parameter vectors", 0, False
    return idx, "", 0, own_substeps


def make_plan(scenario: Scenario, probes: dict[str, list]) -> Plan:
    """Probe each key at its probe values (valid values, e.g. a distribution's extremes) and
    choose the column path if every key qualifies (see the module docstring)."""
    keys = tuple(probes)
    cache = ArrayCache()
    base = row_of(scenario.run(), cache)
    columns: dict[str, np.ndarray] = {}
    substep_keys = []
    reason = ""
    per_run = 0
    for key in keys:
        idx, why, nbytes, own = _probe(scenario, key, probes[key], base, cache)
        per_run += nbytes
        if idx is None:
            reason = reason or why
        else:
            columns[key] = idx
            if own:
                substep_keys.append(key)
    taken = [c for idx in columns.values() for c in idx.tolist()]
    if not reason and len(taken) != len(set(taken)):
        reason = "two varied keys write the same parameter"
    return Plan(scenario=scenario, keys=keys, columns=None if reason else columns,
                base_flat=base.flat(), base_group_row=base, reason=reason,
                per_run_bytes=per_run, substep_keys=tuple(substep_keys),
                base_run=scenario.run())
