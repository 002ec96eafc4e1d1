"""The Optuna study: storage, identity, sampler, the trial loop with a progress line.

A study lives in an SQLite file (Optuna's RDB storage) under the name ``proxsmc-tune``;
its configuration (scenarios, tuned ranges, uncertain set, samples, seed, objectives,
constraints, sampler) is stored with it, and opening the file with another
configuration is refused.  The trial budget is not part of the identity: the same command
with more trials continues the study.  Finished trials are never recomputed.  A Ctrl-C between
trials stops after the trial in hand; one that lands in a trial's batch call (the sweep
stops there) abandons that trial, which Optuna marks failed and which is not counted.  A
resumed study continues with the sampler seeded from (seed, trials so far), so that it
does not draw the first trials' values again.

One study file, one process: :func:`study_lock` holds a lock file (``study.db.lock``
beside it, the ``filelock`` package: an OS lock, released when the process ends, however it
ends) while a study runs; a second ``tune`` on the same file is refused at once, with a
message, rather than racing on the file (Optuna's SQLite storage is not safe for two
processes creating one study: one of them fails in its schema set-up).  A path that is not
an Optuna study (a folder, a text file, another program's SQLite database) is refused before
anything runs, and never written to.
"""

from __future__ import annotations

import json
import math
import sqlite3
import warnings
from contextlib import contextmanager
from pathlib import Path

from ..batch.progress import Progress, _clock, graceful_interrupt
from ..params import ParameterError

__all__ = ["STUDY_NAME", "SAMPLERS", "require_optuna", "check_sampler", "open_study", "optimize",
           "complete_trials", "feasible", "ProgressLine", "check_storage", "study_lock",
           "lock_path"]

STUDY_NAME = "proxsmc-tune"
CONFIG_ATTR = "proxsmc_config"


def require_optuna():
    """The ``optuna`` module, or ParameterError with the install hint."""
    try:
        import optuna
    except ModuleNotFoundError:
        raise ParameterError("tune needs Optuna: pip install 'proxsmc[tune]'") from None
    # ERROR: a trial abandoned by Ctrl-C is not logged with its traceback (an error in a
    # trial is raised to the caller anyway: the study runs with catch=())
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    return optuna


_SQLITE_MAGIC = b"SQLite format 3\x00"
# tables of Optuna's RDB storage (any of them marks a file Optuna made)
_OPTUNA_TABLES = {"studies", "alembic_version", "version_info", "trials"}


def check_storage(storage) -> None:
    """ParameterError unless ``storage`` is missing, empty, or an SQLite file of Optuna's
    (it is read, never written: another program's database is left alone)."""
    if storage is None:
        return
    path = Path(storage)
    where = f"study file '{path}'"
    if path.is_dir():
        raise ParameterError(f"{where} is a folder, not an Optuna study; remove it or use "
                             "another --out folder")
    if not path.exists():
        return
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(_SQLITE_MAGIC))
    except OSError as exc:
        raise ParameterError(f"{where} cannot be read: {exc.strerror or exc}") from None
    if not head:
        return  # an empty file: SQLite makes it a database
    if head != _SQLITE_MAGIC:
        raise ParameterError(f"{where} is not an Optuna study (not an SQLite database); "
                             "move it away or use another --out folder")
    try:
        con = sqlite3.connect(f"file:{path.resolve()}?mode=ro", uri=True)
        try:
            tables = {r[0] for r in con.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table'")}
        finally:
            con.close()
    except sqlite3.Error as exc:
        raise ParameterError(f"{where} is not a readable SQLite database ({exc}); move it "
                             "away or use another --out folder") from None
    if tables and not tables & _OPTUNA_TABLES:
        raise ParameterError(f"{where} is an SQLite database of another program (tables "
                             f"{', '.join(sorted(tables)[:4])}), not an Optuna study; move it "
                             "away or use another --out folder")


def lock_path(storage) -> Path:
    """The lock file of a study file: ``study.db`` -> ``study.db.lock``."""
    p = Path(storage)
    return p.with_name(p.name + ".lock")


@contextmanager
def study_lock(storage):
    """Hold the study file's lock for the ``with`` block (re-entrant in one process); a
    ParameterError at once when another process holds it.  ``storage`` None: no lock."""
    if storage is None:
        yield
        return
    try:
        from filelock import FileLock, Timeout
    except ModuleNotFoundError:
        raise ParameterError("tune needs the filelock package: pip install "
                             "'proxsmc[tune]'") from None
    path = lock_path(storage)
    lock = FileLock(str(path.resolve()), timeout=0, is_singleton=True, thread_local=False)
    try:
        lock.acquire()
    except Timeout:
        raise ParameterError(f"another proxsmc tune is running on '{storage}' (its lock "
                             f"'{path}' is held); wait for it to finish, or use another "
                             "--out folder") from None
    except OSError as exc:
        raise ParameterError(f"cannot lock '{storage}': {exc.strerror or exc}") from None
    try:
        yield
    finally:
        lock.release()


def _tpe(optuna, seed):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, n_startup_trials=10)


SAMPLERS = {
    "tpe": _tpe,
    "nsga2": lambda optuna, seed: optuna.samplers.NSGAIISampler(seed=seed, population_size=20),
    "random": lambda optuna, seed: optuna.samplers.RandomSampler(seed=seed),
}


def check_sampler(name: str) -> None:
    """ParameterError unless ``name`` is one of :data:`SAMPLERS`."""
    if name not in SAMPLERS:
        from ..params import suggest

        raise ParameterError(f"sampler: unknown '{name}'" + suggest(name, SAMPLERS)
                             + f"; known: {', '.join(SAMPLERS)}")


def _sampler(name: str, seed: int, done: int):
    optuna = require_optuna()
    check_sampler(name)
    return SAMPLERS[name](optuna, (seed + 7919 * done) % 2**32)


def complete_trials(study) -> list:
    optuna = require_optuna()
    return study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))


def _differences(old: dict, new: dict) -> list[str]:
    return [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]


def open_study(storage: Path | None, config: dict, n_objectives: int, sampler: str, seed: int):
    """Create the study, or load it from ``storage`` (an SQLite file) if it holds the same
    configuration; returns ``(study, fresh)``."""
    optuna = require_optuna()
    text = json.dumps(config, sort_keys=True, default=str)
    url = None
    if storage is not None:
        Path(storage).parent.mkdir(parents=True, exist_ok=True)
        url = f"sqlite:///{Path(storage).resolve()}"
    directions = ["minimize"] * n_objectives
    check_storage(storage)
    if url is not None and Path(storage).exists():
        from sqlalchemy.exc import SQLAlchemyError  # Optuna's RDB storage is sqlalchemy's

        try:
            names = [s.study_name for s in optuna.get_all_study_summaries(url)]
        except SQLAlchemyError as exc:  # a damaged file
            raise ParameterError(f"study file '{storage}' cannot be opened as an Optuna "
                                 f"study ({type(exc).__name__}); move it away or use "
                                 "another --out folder") from None
        if STUDY_NAME in names:
            study = optuna.load_study(study_name=STUDY_NAME, storage=url)
            old = json.loads(study.user_attrs.get(CONFIG_ATTR, "{}"))
            diff = _differences(old, json.loads(text))
            if diff:
                raise ParameterError(f"{storage} holds a study of another configuration "
                                     f"(differs in: {', '.join(diff)}); use another --out "
                                     "folder or delete the file to start over")
            done = len(complete_trials(study))
            study.sampler = _sampler(sampler, seed, done)
            return study, False
    study = optuna.create_study(study_name=STUDY_NAME, storage=url, directions=directions,
                                sampler=_sampler(sampler, seed, 0))
    study.set_user_attr(CONFIG_ATTR, text)
    return study, True


class ProgressLine(Progress):
    """``tune: 37/300 trials, 20 feasible, best rmse:q95 1.2e-05 (trial 31), 0.25 s/trial,
    left 01:05`` on stderr: the sweep's progress line (in place on a terminal, every
    ``every`` seconds otherwise), counting trials."""

    def __init__(self, total: int, done: int, first: str, stream=None, every: float = 10.0):
        super().__init__(total, done, stream=stream, every=every, label="tune")
        self.first = first
        self.feasible, self.best = 0, None

    def __call__(self, done: int, feasible: int, best: tuple | None) -> None:
        self.feasible, self.best = feasible, best
        super().__call__(done, self.total)

    def line(self, now: float | None = None) -> str:
        r = self.rate(now)
        per, left = (1.0 / r, (self.total - self.done) / r) if r > 0 else (math.nan, math.nan)
        b = (f"best {self.first} {self.best[0]:.4g} (trial {self.best[1]})" if self.best
             else "no feasible yet")
        return (f"{self.label}: {self.done}/{self.total} trials, {self.feasible} feasible, {b}, "
                f"{per:.2f} s/trial, left {_clock(left)}  ")


def optimize(study, objective, trials: int, progress=None, enqueue=()) -> None:
    """Run trials until ``trials`` are complete.  ``objective(trial)`` returns the objective
    values and sets the trial's constraints; ``progress(done, feasible, best)`` after each;
    the first Ctrl-C stops after the trial in hand (KeyboardInterrupt is then raised)."""
    done = len(complete_trials(study))
    waiting = any(t.state.name == "WAITING" for t in study.get_trials(deepcopy=False))
    for params in enqueue if done == 0 and not waiting else ():  # again if it was cut short
        study.enqueue_trial(params)
    state = {"feasible": 0, "best": None}
    for t in complete_trials(study):
        _count(t, state)

    with graceful_interrupt("trial") as flag:
        def callback(study, trial):
            if trial.state.name == "COMPLETE":
                _count(trial, state)
                if progress is not None:
                    progress(len(complete_trials(study)), state["feasible"], state["best"])
            if flag["stop"] or len(complete_trials(study)) >= trials:
                study.stop()

        while len(complete_trials(study)) < trials and not flag["stop"]:
            left = trials - len(complete_trials(study))
            study.optimize(objective, n_trials=left, callbacks=[callback], catch=())
        if flag["stop"]:
            raise KeyboardInterrupt


def feasible(trial) -> bool:
    """All constraints of a finished trial met (its ``violations`` user attribute <= 0)."""
    return all(v <= 0.0 for v in trial.user_attrs.get("violations", []))


def _count(trial, state) -> None:
    if feasible(trial):
        state["feasible"] += 1
        v = trial.user_attrs["objectives"][0]
        if state["best"] is None or v < state["best"][0]:
            state["best"] = (v, trial.number)
