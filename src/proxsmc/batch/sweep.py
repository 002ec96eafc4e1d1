"""``proxsmc.sweep``: many closed-loop runs over varied parameters, one table row per run."""

from __future__ import annotations

import time
from collections.abc import Callable

from .plan import WarningTally
from .progress import Progress, graceful_interrupt
from .spec import SweepSpec, make_spec, run_chunk
from .store import SweepStore

__all__ = ["sweep", "run_sweep", "sweep_trajectories"]


def sweep(scenario, vary: dict, samples: int = 1, seed: int = 0, *, out=None,
          chunk_size: int | None = None, progress: bool | Callable[[int, int], None] = False,
          executor=None):
    """Simulate a scenario over varied parameters: a DataFrame with one row per run.

    Parameters
    ----------
    scenario : str, Path or Scenario
        A scenario file, the name of a shipped example, or a loaded scenario.
    vary : dict
        Dotted scenario key -> distribution, e.g. ``{"plant.mass": ("uniform", 8.0, 12.0),
        "controller.KP": ("grid", [1e4, 2e4, 4e4])}``.  Kinds: ``uniform (lo, hi)``,
        ``normal (mean, std)``, ``log-uniform (lo, hi)``, ``choice [values]``,
        ``grid [values]``; the units are those of the key.  Grids combine as a product.
    samples : int
        Draws of the random distributions per grid point (runs = grid points * samples).
    seed : int
        Seed of the draws: the same seed gives the same rows.
    out : path, optional
        Folder to keep the finished chunks in (``sweep.json``, ``chunks/``,
        ``runs.parquet``): calling again with the same arguments resumes, computing only
        the chunks not yet on disk.
    chunk_size : int, optional
        Runs per chunk (default: about four million integrator substeps per chunk).
        Part of the sweep's identity on disk, not of its results.
    progress : bool or callable
        True: a progress line on stderr; a callable gets ``(runs_done, runs_total)`` after
        every chunk (it may raise KeyboardInterrupt to stop; finished chunks are kept).
    executor : optional
        Where the chunks are computed (see :func:`run_sweep`), e.g. the executor of
        ``with proxsmc.batch.distributed.dask_executor("local:2") as ex``.  Same rows.

    Returns
    -------
    pandas.DataFrame
        Columns ``run`` (index of the run), one per varied key (its value) and every metric
        of :data:`proxsmc.METRICS` under the same names, in run order.  ``attrs["sweep"]``
        says which chunks were computed and which were read back from ``out``.
    """
    spec = make_spec(scenario, vary, samples=samples, seed=seed, chunk_size=chunk_size)
    return run_sweep(spec, out=out, progress=progress, executor=executor)


def run_sweep(spec: SweepSpec, out=None, progress=False, executor=None):
    """Run a prepared :class:`SweepSpec` (see :func:`sweep`).

    ``executor``: None computes the chunks here, in order; otherwise an object whose
    ``chunks(spec, todo, tally)`` yields ``(chunk, DataFrame)`` in any order (closing the
    generator cancels the rest) and whose ``progress(total, done)`` makes the progress
    line, e.g. :func:`proxsmc.batch.distributed.dask_executor`.  The table is the same."""
    import pandas as pd

    store = SweepStore(out, spec) if out is not None else None
    done: set[int] = set()
    if store is not None:
        store.open()
        done = store.done_chunks()
    todo = [c for c in range(spec.n_chunks) if c not in done]
    runs_done = sum(spec.chunk_bounds(c)[1] - spec.chunk_bounds(c)[0] for c in done)
    report = _reporter(progress, spec.n_runs, runs_done, executor)
    frames: dict[int, object] = {}
    tally = WarningTally()
    t0 = time.perf_counter()
    with graceful_interrupt() as flag:
        if report is not None:
            report(runs_done, spec.n_runs)
        chunks = _local_chunks(spec, todo, tally) if executor is None else \
            executor.chunks(spec, todo, tally)
        try:
            for c, df in chunks:
                start, stop = spec.chunk_bounds(c)
                if store is not None:
                    store.write_chunk(c, df)
                else:
                    frames[c] = df
                runs_done += stop - start
                if report is not None:
                    report(runs_done, spec.n_runs)
                if flag["stop"]:
                    raise KeyboardInterrupt
        finally:
            chunks.close()
    elapsed = time.perf_counter() - t0
    tally.emit(sum(spec.chunk_bounds(c)[1] - spec.chunk_bounds(c)[0] for c in todo))
    if store is not None:
        result = store.merge()
    else:
        result = pd.concat([frames[c] for c in range(spec.n_chunks)], ignore_index=True)
    result.attrs["sweep"] = {"computed_chunks": todo, "reused_chunks": sorted(done),
                             "n_chunks": spec.n_chunks, "chunk_size": spec.chunk_size,
                             "seconds": elapsed,
                             "column_path": "robot" if spec.joints else spec.get_plan().fast}
    return result


def _local_chunks(spec, todo, tally):
    for c in todo:
        start, stop = spec.chunk_bounds(c)
        yield c, run_chunk(spec, start, stop, tally=tally)


def _reporter(progress, total, done, executor=None):
    if progress is True:
        return Progress(total, done) if executor is None else executor.progress(total, done)
    if callable(progress):
        return progress
    return None


def sweep_trajectories(scenario, vary: dict, runs, samples: int = 1, seed: int = 0):
    """The trajectories of chosen runs of a sweep (same arguments as :func:`sweep`),
    recomputed: ``{run: SimulationResult}``."""
    spec = make_spec(scenario, vary, samples=samples, seed=seed, chunk_size=1)
    return spec.trajectories(runs)
