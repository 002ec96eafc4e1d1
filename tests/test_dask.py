"""Sweeps on a Dask cluster (``proxsmc.batch.distributed``): a real ``LocalCluster`` of two
single-thread worker processes on 127.0.0.1.

The oracle is the single-machine sweep of the same spec (same seed, other chunking): the
rows must be equal bitwise, every run exactly once, also when a worker process is killed
with SIGKILL in the middle of the sweep.  Without ``--scheduler`` nothing of Dask may be
imported.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import pickle
import signal
import subprocess
import sys
import time
import warnings

import pandas as pd
import pytest

import proxsmc
from proxsmc.batch import make_spec, run_chunk, run_sweep, sweep
from proxsmc.batch.distributed import check_scheduler, parse_scheduler
from proxsmc.batch.plan import WarningTally, scenario_with
from proxsmc.cli import main
from proxsmc.params import ParameterError

VARY = {"plant.mass": ("uniform", 8.0, 12.0), "controller.Gamma": ("uniform", 10.0, 30.0)}

HOOK = "executor" in inspect.signature(run_sweep).parameters
needs_hook = pytest.mark.skipif(not HOOK, reason="run_sweep(..., executor=) not there yet "
                                "(hook in proxsmc/batch/sweep.py pending)")


def _cli_has_scheduler() -> bool:
    from proxsmc.cli.sweep import add_parser

    sub = argparse.ArgumentParser().add_subparsers()
    return "--scheduler" in add_parser(sub).format_help()


needs_flag = pytest.mark.skipif(not _cli_has_scheduler(), reason="--scheduler not in "
                                "'proxsmc sweep --help' yet (hook in proxsmc/cli/sweep.py "
                                "pending)")


@pytest.fixture(scope="module")
def scenario():
    return scenario_with(proxsmc.load_scenario("pma-tracking"),
                         {"simulation.duration": 0.3, "disturbance.type": "constant",
                          "disturbance.value": 0.0})


@pytest.fixture(scope="module")
def executor():
    pytest.importorskip("distributed")
    from proxsmc.batch.distributed import dask_executor

    with dask_executor("local:2") as ex:
        ex.client.wait_for_workers(2, timeout=60)
        yield ex


def _collect(ex, spec, todo=None, on_chunk=None):
    """All chunks through the executor: the table in run order and the yield count."""
    todo = list(range(spec.n_chunks)) if todo is None else todo
    frames, seen, tally = {}, [], WarningTally()
    for c, df in ex.chunks(spec, todo, tally):
        seen.append(c)
        frames[c] = df
        if on_chunk is not None:
            on_chunk(c)
    table = pd.concat([frames[c] for c in sorted(frames)], ignore_index=True)
    return table, seen, tally


def _complete(df, n):
    assert df["run"].tolist() == list(range(n)), "runs missing, duplicated or out of order"


# -- no Dask without the flag ---------------------------------------------------------------
def test_parse_scheduler():
    assert parse_scheduler("local:2") == ("local", 2)
    assert parse_scheduler(" tcp://10.0.0.5:8786 ") == ("address", "tcp://10.0.0.5:8786")
    assert parse_scheduler("tcp://[::1]:8786") == ("address", "tcp://[::1]:8786")
    assert parse_scheduler("tcp://node-3.cluster:8786") == ("address",
                                                            "tcp://node-3.cluster:8786")


@pytest.mark.parametrize("text, message", [
    ("local:0", "N >= 1"), ("local:", "expected tcp://HOST:PORT"),
    ("local:two", "expected"), ("10.0.0.5:8786", "expected"), ("tcp://host", "expected"),
    ("tcp://host:99999", "not in 1..65535"), ("http://host:8786", "expected"), ("", "expected"),
])
def test_bad_scheduler_is_refused_naming_it(text, message):
    with pytest.raises(ParameterError, match="scheduler") as info:
        parse_scheduler(text)
    assert message in str(info.value)


def test_nothing_of_dask_is_imported_without_the_flag(tmp_path):
    code = f"""
import sys
import proxsmc
from proxsmc.cli import main
from proxsmc.batch.distributed import parse_scheduler
parse_scheduler("local:2")
sc = proxsmc.batch.plan.scenario_with(proxsmc.load_scenario("pma-tracking"),
                                      {{"simulation.duration": 0.05}})
proxsmc.sweep(sc, {{"plant.mass": ("uniform", 8.0, 12.0)}}, samples=4, out={str(tmp_path / 'a')!r})
open({str(tmp_path / 's.toml')!r}, "w").write(sc.to_toml())
rc = main(["sweep", {str(tmp_path / 's.toml')!r}, "--vary", "plant.mass=uniform:8:12",
           "--samples", "3", "--out", {str(tmp_path / 'b')!r}, "--quiet", "--no-figures"])
assert rc == 0, rc
bad = sorted(m for m in sys.modules if m.split(".")[0] in ("dask", "distributed"))
print(bad)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_missing_dask_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed
    with pytest.raises(ParameterError, match=r"pip install 'proxsmc\[dask\]'"):
        check_scheduler("local:2")


# -- the executor on two workers ------------------------------------------------------------
def test_same_rows_as_the_local_sweep_whatever_the_chunks(executor, scenario):
    spec = make_spec(scenario, VARY, samples=90, seed=7, chunk_size=7)  # last chunk: 6 runs
    table, seen, _ = _collect(executor, spec)
    assert sorted(seen) == list(range(spec.n_chunks)) and len(seen) == spec.n_chunks
    _complete(table, 90)
    local = sweep(scenario, VARY, samples=90, seed=7, chunk_size=32)
    pd.testing.assert_frame_equal(table, local, check_exact=True)


def test_a_running_scheduler_by_its_address(executor, scenario):
    """tcp://HOST:PORT: a second client on the cluster's scheduler, as on a real cluster."""
    from proxsmc.batch.distributed import dask_executor

    address = executor.client.scheduler.address
    assert parse_scheduler(address) == ("address", address)
    with dask_executor(address) as ex:
        assert ex.client is not executor.client and ex.workers() == 2
        assert ex.describe().startswith(f"dask: scheduler {address}, 2 workers")
        spec = make_spec(scenario, VARY, samples=30, seed=4, chunk_size=8)
        table, _, _ = _collect(ex, spec)
    pd.testing.assert_frame_equal(table, sweep(scenario, VARY, samples=30, seed=4),
                                  check_exact=True)


def test_only_the_chunks_asked_for(executor, scenario):
    spec = make_spec(scenario, VARY, samples=40, seed=1, chunk_size=8)
    table, seen, _ = _collect(executor, spec, todo=[4, 1])
    assert sorted(seen) == [1, 4]
    want = pd.concat([run_chunk(spec, *spec.chunk_bounds(c)) for c in (1, 4)],
                     ignore_index=True)
    pd.testing.assert_frame_equal(table, want, check_exact=True)


def test_worker_warnings_are_counted_like_local(executor):
    """RangeWarnings raised on the workers building runs (amplitudes beyond the PMA's
    range) arrive in the client's tally: same count, same example run as the local sweep."""
    sc = scenario_with(proxsmc.load_scenario("pma-tracking"), {"simulation.duration": 0.05})
    with pytest.warns(proxsmc.RangeWarning):
        spec = make_spec(sc, {"reference.amplitude": ("uniform", 0.001, 0.04)}, samples=40,
                         seed=0, chunk_size=5)
    _, _, tally = _collect(executor, spec, todo=list(range(spec.n_chunks))[::-1])
    local = WarningTally()
    for c in range(spec.n_chunks):
        run_chunk(spec, *spec.chunk_bounds(c), tally=local)
    assert local.seen and tally.seen == local.seen


def test_the_worker_task_counts_its_warnings_and_checks_the_laws():
    """The task as a worker runs it: warnings of building the runs go to the tally it
    returns (the plan's are the client's, already reported), none escape; a worker with
    other law sources is refused."""
    from proxsmc import _jit
    from proxsmc.batch.distributed import _chunk_task

    sc = scenario_with(proxsmc.load_scenario("pma-tracking"), {"simulation.duration": 0.05})
    with pytest.warns(proxsmc.RangeWarning):
        spec = make_spec(sc, {"reference.amplitude": ("uniform", 0.001, 0.04)}, samples=12,
                         seed=0, chunk_size=6)
    payload, laws = pickle.dumps(spec), os.path.basename(_jit.CACHE_DIR)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        c, df, tally = _chunk_task(1, 6, 12, payload=payload, token=f"test-{os.getpid()}",
                                   laws=laws)
    assert not caught, [str(w.message) for w in caught]
    assert c == 1 and tally.seen
    want = run_chunk(spec, 6, 12, tally=WarningTally())
    pd.testing.assert_frame_equal(df, want, check_exact=True)
    with pytest.raises(ParameterError, match="other proxsmc laws"):
        _chunk_task(0, 0, 6, payload=payload, token="t", laws="numba-0000000000000000")


def _proxsmc_tasks(dask_scheduler):
    return sum(1 for k in dask_scheduler.tasks if "proxsmc-chunk" in str(k))


def test_closing_cancels_the_chunks_not_yet_yielded(executor, scenario):
    spec = make_spec(scenario, VARY, samples=400, seed=2, chunk_size=4)
    gen = executor.chunks(spec, list(range(spec.n_chunks)), WarningTally())
    got = [next(gen), next(gen)]
    assert len({c for c, _ in got}) == 2
    gen.close()
    deadline = time.monotonic() + 20
    while executor.client.run_on_scheduler(_proxsmc_tasks) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert executor.client.run_on_scheduler(_proxsmc_tasks) == 0


def _kill_a_busy_worker(client) -> tuple[str, int, list]:
    """SIGKILL the process of a worker that is running chunks now: (address, pid, the keys
    of the chunks it was running)."""
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        busy = {w: [k for k in keys if "proxsmc-chunk" in str(k)]
                for w, keys in client.processing().items()}
        busy = {w: keys for w, keys in busy.items() if keys}
        if busy:
            addr, keys = next(iter(busy.items()))
            pid = client.run(os.getpid, workers=[addr])[addr]
            os.kill(pid, signal.SIGKILL)
            return addr, pid, keys
        time.sleep(0.01)
    raise AssertionError("no worker was running a chunk")


def test_a_killed_worker_loses_no_rows(executor, scenario):
    """Kill a worker process mid-sweep: its chunks are recomputed on the other worker (and
    on its restarted replacement); every run arrives exactly once, equal to the local run."""
    from distributed import get_task_stream

    spec = make_spec(scenario, VARY, samples=600, seed=11, chunk_size=6)
    victim = {}

    def on_chunk(c):
        if not victim:
            victim["address"], victim["pid"], victim["keys"] = \
                _kill_a_busy_worker(executor.client)

    with get_task_stream(executor.client) as stream:
        table, seen, _ = _collect(executor, spec, on_chunk=on_chunk)
    assert victim["keys"]
    ran_on = {tuple(t["key"]) if isinstance(t["key"], list) else t["key"]: t["worker"]
              for t in stream.data if "proxsmc-chunk" in str(t["key"])}
    for key in victim["keys"]:  # what it was running was finished by another worker
        assert ran_on[key] != victim["address"], (key, ran_on.get(key))
    assert sorted(seen) == list(range(spec.n_chunks)) and len(seen) == spec.n_chunks
    _complete(table, 600)
    local = sweep(scenario, VARY, samples=600, seed=11)
    pd.testing.assert_frame_equal(table, local, check_exact=True)
    executor.client.wait_for_workers(2, timeout=60)
    assert victim["address"] not in executor.client.nthreads()
    assert victim["pid"] not in executor.client.run(os.getpid).values()


# -- through run_sweep and the CLI (once the hooks are in) -----------------------------------
@needs_hook
def test_run_sweep_streams_to_disk_survives_a_kill_and_resumes(executor, scenario, tmp_path):
    spec = make_spec(scenario, VARY, samples=300, seed=5, chunk_size=6)
    out = tmp_path / "sw"
    state = {"calls": 0}

    def progress(done, total):
        state["calls"] += 1
        files = len(list((out / "chunks").glob("chunk-*.parquet")))
        assert files * spec.chunk_size >= done  # each chunk is on disk before it counts
        if done and "pid" not in state:
            state["addr"], state["pid"], _ = _kill_a_busy_worker(executor.client)
        if done >= 20 * spec.chunk_size:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out=out, progress=progress, executor=executor)
    kept = {int(p.stem.split("-")[1]) for p in (out / "chunks").glob("chunk-*.parquet")}
    assert 20 <= len(kept) < spec.n_chunks
    # the nanny's replacement for the killed worker: a few seconds alone, but once over a
    # minute in a full suite on the shared 2-core machine (a fresh process, imports, spawn)
    executor.client.wait_for_workers(2, timeout=180)
    df = run_sweep(spec, out=out, executor=executor)
    info = df.attrs["sweep"]
    assert sorted(info["reused_chunks"]) == sorted(kept)
    assert sorted(info["computed_chunks"]) == sorted(set(range(spec.n_chunks)) - kept)
    _complete(df, 300)
    local = sweep(scenario, VARY, samples=300, seed=5)
    pd.testing.assert_frame_equal(df, local, check_exact=True)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "runs.parquet"), local,
                                  check_exact=True)


@needs_flag
def test_cli_scheduler_local_gives_the_local_table(scenario, tmp_path, capsys):
    pytest.importorskip("distributed")
    scen = tmp_path / "s.toml"
    scen.write_text(scenario.to_toml())
    out = tmp_path / "o"
    rc = main(["sweep", str(scen), "--samples", "60", "--vary", "plant.mass=uniform:8:12",
               "--seed", "3", "--chunk-size", "8", "--out", str(out), "--no-figures",
               "--scheduler", "local:2"])
    _, err = capsys.readouterr()
    assert rc == 0, err
    assert "dask: scheduler tcp://127.0.0.1:" in err and "2 workers" in err
    local = sweep(scen, {"plant.mass": ("uniform", 8.0, 12.0)}, samples=60, seed=3)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "runs.parquet"), local,
                                  check_exact=True)
    assert json.loads((out / "summary.json").read_text())["runs"] == 60


@needs_flag
@pytest.mark.parametrize("value, message", [
    ("localhost:8786", "expected tcp://HOST:PORT"), ("local:0", "N >= 1")])
def test_cli_bad_scheduler_exits_2_with_one_line(scenario, tmp_path, capsys, value, message):
    scen = tmp_path / "s.toml"
    scen.write_text(scenario.to_toml())
    rc = main(["sweep", str(scen), "--vary", "plant.mass=uniform:8:12", "--out",
               str(tmp_path / "o"), "--scheduler", value])
    _, err = capsys.readouterr()
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("proxsmc sweep: error:"), err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
