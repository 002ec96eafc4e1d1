"""A sweep's chunks on a Dask cluster: ``proxsmc sweep ... --scheduler tcp://HOST:PORT``.

Each chunk not yet on disk is one Dask task running :func:`proxsmc.batch.run_chunk` on a
worker.  The client writes every chunk to the sweep's folder as soon as it arrives and
then releases it, so the results stream to disk and the resume logic of
:class:`proxsmc.batch.store.SweepStore` works unchanged.  The rows are those of the
single-machine run whatever the number of workers or chunks: a run's values depend only
on (seed, key, run index).

A worker that dies is replaced (a ``LocalCluster``'s nanny restarts it) and Dask
recomputes the tasks it was running or holding (``distributed.scheduler.allowed-failures``
times, 3 by default); the chunks already written are kept.

Dask is an optional extra (``pip install 'proxsmc[dask]'``): this module imports it only
when an executor is opened, so parsing ``--scheduler`` needs no Dask.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import pickle
import re
import threading
import uuid
from collections.abc import Iterator

from .. import _jit
from ..params import ParameterError
from .plan import WarningTally, collect_warnings
from .progress import Progress
from .spec import SweepSpec, run_chunk

__all__ = ["parse_scheduler", "check_scheduler", "dask_executor", "DaskExecutor"]

_ADDRESS = re.compile(r"tcp://(?P<host>\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+):(?P<port>\d{1,5})")
_LOCAL = re.compile(r"local:(?P<n>\d+)")
_SCHEDULER_FORMS = "tcp://HOST:PORT (a running Dask scheduler) or local:N (N local workers)"


def parse_scheduler(text: str) -> tuple[str, str | int]:
    """``("local", N)`` for ``local:N``, ``("address", "tcp://HOST:PORT")`` for a scheduler;
    anything else is a :class:`ParameterError` naming ``scheduler``."""
    if not isinstance(text, str):
        raise ParameterError(f"scheduler: expected {_SCHEDULER_FORMS}, got {text!r}")
    text = text.strip()
    m = _LOCAL.fullmatch(text)
    if m:
        n = int(m["n"])
        if n < 1:
            raise ParameterError(f"scheduler: local:N needs N >= 1 workers, got '{text}'")
        return "local", n
    m = _ADDRESS.fullmatch(text)
    if m:
        port = int(m["port"])
        if not 1 <= port <= 65535:
            raise ParameterError(f"scheduler: port {port} of '{text}' is not in 1..65535")
        return "address", text
    raise ParameterError(f"scheduler: expected {_SCHEDULER_FORMS}, got '{text}'")


def check_scheduler(text: str) -> tuple[str, str | int]:
    """:func:`parse_scheduler`, and a :class:`ParameterError` if Dask is not installed
    (without importing it)."""
    parsed = parse_scheduler(text)
    if importlib.util.find_spec("distributed") is None:
        _import_distributed()
    return parsed


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise ParameterError("scheduler: running a sweep on Dask needs the dask extra: "
                             "pip install 'proxsmc[dask]'") from None
    return distributed


@contextlib.contextmanager
def dask_executor(scheduler: str, *, announce=None):
    """Open ``scheduler`` (``local:N`` or ``tcp://HOST:PORT``, see :func:`parse_scheduler`)
    and yield a :class:`DaskExecutor` on it; at exit the client (and a local cluster) is
    closed.  ``announce``: a stream to write one line about the cluster to (its address,
    workers, dashboard link), or None.

    ``local:N`` starts ``N`` worker processes of one thread each on 127.0.0.1, each
    kernel call using ``cpu_count // N`` threads (``NUMBA_NUM_THREADS``)."""
    kind, where = parse_scheduler(scheduler)
    distributed = _import_distributed()
    with contextlib.ExitStack() as stack:
        if kind == "local":
            threads = max(1, (os.cpu_count() or 1) // where)
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=where, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=":0", env={"NUMBA_NUM_THREADS": str(threads)}))
            client = stack.enter_context(distributed.Client(cluster))
        else:
            try:
                client = distributed.Client(where, timeout="15s")
            except (OSError, TimeoutError) as exc:
                raise ParameterError(f"scheduler: cannot reach the Dask scheduler at "
                                     f"{where}: {exc}") from None
            stack.enter_context(client)
        executor = DaskExecutor(client, local=kind == "local")
        if announce is not None:
            announce.write(executor.describe() + "\n")
            announce.flush()
        yield executor


class DaskExecutor:
    """Computes a sweep's chunks on the workers of a ``distributed.Client``: pass it to
    ``run_sweep(spec, out, executor=...)``."""

    def __init__(self, client, local: bool = False):
        self.client = client
        self.local = local  # the scheduler runs in this environment

    def workers(self) -> int:
        """Workers connected to the scheduler now."""
        try:
            return len(self.client.nthreads())
        except Exception:  # noqa: BLE001 - a progress line must not fail the sweep
            return 0

    def describe(self) -> str:
        n = self.workers()
        try:
            link = self.client.dashboard_link
        except Exception:  # noqa: BLE001 - a scheduler without the service
            link = None
        dash = f"; dashboard {link}" if link else "; no dashboard"
        if link and self.local and importlib.util.find_spec("bokeh") is None:
            dash += " (install bokeh>=3.1 to see it)"
        wait = " (no workers yet: the chunks wait for one)" if n == 0 else ""
        return (f"dask: scheduler {self.client.scheduler.address}, {_workers(n)}"
                f"{wait}{dash}")

    def progress(self, total: int, done: int = 0, stream=None) -> Progress:
        """The progress line of :class:`proxsmc.batch.progress.Progress` with the number
        of workers."""
        return _ClusterProgress(total, done, stream=stream, executor=self)

    def chunks(self, spec: SweepSpec, todo, tally: WarningTally) -> Iterator[tuple]:
        """Submit one task per chunk of ``todo`` and yield ``(chunk, DataFrame)`` as they
        finish, in any order; the warnings the workers counted are merged into ``tally``.
        Closing the generator (an interrupt, an error) cancels the chunks not yet yielded.
        """
        from distributed import as_completed

        payload = pickle.dumps(spec)
        token = hashlib.sha256(payload).hexdigest()[:12]
        laws = os.path.basename(_jit.CACHE_DIR)
        name = f"proxsmc-chunk-{token}-{uuid.uuid4().hex[:8]}"
        todo = [int(c) for c in todo]
        futures = {}
        try:
            bounds = [spec.chunk_bounds(c) for c in todo]
            submitted = self.client.map(_chunk_task, todo, [b[0] for b in bounds],
                                        [b[1] for b in bounds], key=[(name, c) for c in todo],
                                        payload=payload, token=token, laws=laws)
            futures = dict(zip(todo, submitted, strict=True))
            for fut in as_completed(submitted):
                c, df, worker_tally = _result(fut)
                start, stop = spec.chunk_bounds(c)
                if len(df) != stop - start or df["run"].iloc[0] != start:
                    raise RuntimeError(f"chunk {c}: a worker returned runs "
                                       f"{df['run'].iloc[0]}.. ({len(df)} rows), not "
                                       f"{start}..{stop - 1}")
                _merge_earliest(tally, worker_tally)
                del futures[c]
                fut.release()
                yield c, df
        finally:
            if futures:
                with contextlib.suppress(Exception):
                    self.client.cancel(list(futures.values()))
                futures.clear()


def _merge_earliest(tally: WarningTally, other: WarningTally) -> None:
    """Add ``other``'s counts; keep the lowest run as the example, as the local sweep
    (chunks in order) does, whatever order the chunks arrive in."""
    for cat, (n, run, msg) in other.seen.items():
        entry = tally.seen.get(cat)
        if entry is None:
            tally.seen[cat] = [n, run, msg]
            continue
        entry[0] += n
        if run < entry[1]:
            entry[1], entry[2] = run, msg


def _result(fut):
    try:
        return fut.result()
    except ModuleNotFoundError as exc:
        if (exc.name or "").startswith("proxsmc"):
            raise ParameterError("scheduler: the Dask workers cannot import proxsmc; install "
                                 "the same proxsmc on them") from None
        raise


def _workers(n: int) -> str:
    return f"{n} worker" + ("" if n == 1 else "s")


class _ClusterProgress(Progress):
    def __init__(self, total, done, stream=None, executor=None):
        super().__init__(total, done, stream=stream)
        self.executor = executor

    def line(self, now=None) -> str:
        return super().line(now) + f"{_workers(self.executor.workers())}  "


# -- on the workers ---------------------------------------------------------------------
_SPECS: dict[str, SweepSpec] = {}  # unpickled specs of this process, by payload hash
_LOCK = threading.Lock()  # one kernel call at a time: it uses all the process's threads


def _chunk_task(c: int, start: int, stop: int, *, payload: bytes, token: str, laws: str):
    """Runs ``start .. stop-1`` (chunk ``c``) on a worker: ``(c, DataFrame, WarningTally)``.
    ``payload`` is the pickled spec (``token`` its hash), ``laws`` the client's law sources
    (the compile cache folder's name)."""
    mine = os.path.basename(_jit.CACHE_DIR)
    if mine != laws:
        raise ParameterError(f"scheduler: a Dask worker runs other proxsmc laws ({mine}) "
                             f"than the client ({laws}); install the same proxsmc on both")
    with _LOCK:
        _limit_threads()
        spec = _SPECS.get(token)
        if spec is None:
            spec = pickle.loads(payload)
            with collect_warnings():  # the client reported them (make_spec)
                spec.get_plan()
            if len(_SPECS) >= 4:
                _SPECS.pop(next(iter(_SPECS)))
            _SPECS[token] = spec
        tally = WarningTally()
        df = run_chunk(spec, start, stop, tally=tally)
    return c, df, tally


def _limit_threads() -> None:
    """Honour ``NUMBA_NUM_THREADS`` of the worker's environment (``local:N`` sets it) even
    when numba was imported before the nanny set it (spawn re-imports the main module)."""
    want = os.environ.get("NUMBA_NUM_THREADS", "")
    if want.isdigit() and int(want) >= 1 and not _jit.DISABLED:
        import numba

        numba.set_num_threads(min(int(want), numba.config.NUMBA_NUM_THREADS))

