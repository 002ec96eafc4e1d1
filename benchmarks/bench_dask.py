"""Sweep throughput on one machine: the local batch engine against a Dask ``local:N``
cluster of the same machine (``proxsmc.batch.distributed``).

Run from the repository root (needs ``pip install 'proxsmc[dask]'``)::

    python benchmarks/bench_dask.py                      # pma-tracking, 10 s runs
    python benchmarks/bench_dask.py --runs 400 --duration 2 --workers 2 --rounds 3

Every round runs the same sweep (``plant.mass`` uniform 8..12 kg, seed 0, default chunk
size) locally and on the cluster, interleaved so that both see the same machine load, and
checks that the two tables are equal.  The cluster is started once (its start and the
workers' first kernel load are timed apart); runs/s counts only ``run_sweep``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
import warnings


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--chunk-size", type=int, default=None)
    a = ap.parse_args()
    warnings.simplefilter("ignore")  # RangeWarnings of some masses: counted, not timed

    import inspect
    import sys

    import pandas as pd

    import proxsmc
    from proxsmc.batch import make_spec, run_sweep
    from proxsmc.batch.distributed import dask_executor
    from proxsmc.batch.plan import scenario_with

    if "executor" not in inspect.signature(run_sweep).parameters:
        sys.exit("bench_dask: needs run_sweep(..., executor=) (the hook of issue 7)")
    sc = scenario_with(proxsmc.load_scenario("pma-tracking"),
                       {"simulation.duration": a.duration, "disturbance.type": "constant",
                        "disturbance.value": 0.0})
    spec = make_spec(sc, {"plant.mass": ("uniform", 8.0, 12.0)}, samples=a.runs, seed=0,
                     chunk_size=a.chunk_size)
    print(f"{a.runs} runs of {a.duration:g} s (pma-tracking), {spec.n_chunks} chunks of "
          f"{spec.chunk_size}; {os.cpu_count()} cores; {a.workers} workers")
    run_sweep(make_spec(sc, {"plant.mass": ("uniform", 8.0, 12.0)}, samples=2))  # load
    t0 = time.perf_counter()
    with dask_executor(f"local:{a.workers}") as ex:
        ex.client.wait_for_workers(a.workers)
        t_start = time.perf_counter() - t0
        t0 = time.perf_counter()
        ex.client.run(_load_kernels)
        t_load = time.perf_counter() - t0
        print(f"cluster start {t_start:.2f} s, first kernel load on the workers "
              f"{t_load:.2f} s")
        local, dask = [], []
        for r in range(a.rounds):
            t0 = time.perf_counter()
            want = run_sweep(spec)
            local.append(a.runs / (time.perf_counter() - t0))
            with tempfile.TemporaryDirectory() as out:
                t0 = time.perf_counter()
                got = run_sweep(spec, out=out, executor=ex)
                dask.append(a.runs / (time.perf_counter() - t0))
            pd.testing.assert_frame_equal(got, want, check_exact=True)
            print(f"round {r}: local {local[-1]:8.1f} runs/s   dask local:{a.workers} "
                  f"{dask[-1]:8.1f} runs/s   (tables equal)")
    print(f"median: local {statistics.median(local):.1f} runs/s, dask local:{a.workers} "
          f"{statistics.median(dask):.1f} runs/s")


def _load_kernels():
    import proxsmc
    from proxsmc.batch import make_spec, run_sweep
    from proxsmc.batch.plan import scenario_with

    sc = scenario_with(proxsmc.load_scenario("pma-tracking"), {"simulation.duration": 0.01})
    run_sweep(make_spec(sc, {"plant.mass": ("uniform", 8.0, 12.0)}, samples=2))


if __name__ == "__main__":
    main()
