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
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

from ..batch.progress import _clock
from ..params import ParameterError

__all__ = ["STUDY_NAME", "SAMPLERS", "open_study", "optimize", "complete_trials", "feasible"]

STUDY_NAME = "proxsmc-tune"
CONFIG_ATTR = "proxsmc_config"


def _optuna():
    try:
        import optuna
    except ModuleNotFoundError:  # pragma: no cover - depends on the install
        raise ParameterError("tune needs Optuna: pip install 'proxsmc[tune]'") from None
    # ERROR: a trial abandoned by Ctrl-C is not logged with its traceback (an error in a
    # trial is raised to the caller anyway: the study runs with catch=())
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    return optuna


def _tpe(optuna, seed):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, n_startup_trials=10)


SAMPLERS = {
    "tpe": _tpe,
    "nsga2": lambda optuna, seed: optuna.samplers.NSGAIISampler(seed=seed, population_size=20),
    "random": lambda optuna, seed: optuna.samplers.RandomSampler(seed=seed),
}


def _sampler(name: str, seed: int, done: int):
    optuna = _optuna()
    if name not in SAMPLERS:
        from ..params import suggest

        raise ParameterError(f"sampler: unknown '{name}'" + suggest(name, SAMPLERS)
                             + f"; known: {', '.join(SAMPLERS)}")
    return SAMPLERS[name](optuna, (seed + 7919 * done) % 2**32)


def complete_trials(study) -> list:
    optuna = _optuna()
    return study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))


def _differences(old: dict, new: dict) -> list[str]:
    return [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]


def open_study(storage: Path | None, config: dict, n_objectives: int, sampler: str, seed: int):
    """Create the study, or load it from ``storage`` (an SQLite file) if it holds the same
    configuration; returns ``(study, fresh)``."""
    optuna = _optuna()
    text = json.dumps(config, sort_keys=True, default=str)
    url = None
    if storage is not None:
        Path(storage).parent.mkdir(parents=True, exist_ok=True)
        url = f"sqlite:///{Path(storage).resolve()}"
    directions = ["minimize"] * n_objectives
    if url is not None and Path(storage).exists():
        names = [s.study_name for s in optuna.get_all_study_summaries(url)]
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


class ProgressLine:
    """``tune: 37/300 trials, 20 feasible, best rmse:q95 1.2e-05 (trial 31), 0.25 s/trial,
    left 01:05`` on stderr (in place on a terminal, every ``every`` seconds otherwise)."""

    def __init__(self, total: int, done: int, first: str, stream=None, every: float = 10.0):
        self.total, self.start, self.first = total, done, first
        self.stream = stream or sys.stderr
        self.every = every
        self.t0 = time.perf_counter()
        self._last = -1e9
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, done: int, feasible: int, best: tuple | None) -> None:
        now = time.perf_counter()
        final = done >= self.total
        if not (self._tty or final or now - self._last >= self.every):
            return
        self._last = now
        n = done - self.start
        per = (now - self.t0) / n if n > 0 else math.nan
        left = per * (self.total - done) if n > 0 else math.nan
        b = f"best {self.first} {best[0]:.4g} (trial {best[1]})" if best else "no feasible yet"
        line = (f"tune: {done}/{self.total} trials, {feasible} feasible, {b}, "
                f"{per:.2f} s/trial, left {_clock(left)}  ")
        self.stream.write(("\r" if self._tty else "") + line
                          + ("\n" if final or not self._tty else ""))
        self.stream.flush()


@contextlib.contextmanager
def graceful_interrupt():
    """Within: the first Ctrl-C sets ``flag["stop"]`` (the study stops after the trial in
    hand); a second one raises KeyboardInterrupt at once.  Outside the main thread a no-op."""
    flag = {"stop": False}
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        if flag["stop"]:
            raise KeyboardInterrupt
        flag["stop"] = True
        sys.stderr.write("\ninterrupt: stopping after the trial in hand (Ctrl-C again to stop "
                         "at once)\n")

    old = signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, old)


def optimize(study, objective, trials: int, progress=None, enqueue=()) -> None:
    """Run trials until ``trials`` are complete.  ``objective(trial)`` returns the objective
    values and sets the trial's constraints; ``progress(done, feasible, best)`` after each;
    the first Ctrl-C stops after the trial in hand (KeyboardInterrupt is then raised)."""
    done = len(complete_trials(study))
    for params in enqueue if done == 0 and not study.trials else ():
        study.enqueue_trial(params)
    state = {"feasible": 0, "best": None}
    for t in complete_trials(study):
        _count(t, state)

    with graceful_interrupt() as flag:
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
