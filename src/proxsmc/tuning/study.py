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

import json
import math
import warnings
from pathlib import Path

from ..batch.progress import Progress, _clock, graceful_interrupt
from ..params import ParameterError

__all__ = ["STUDY_NAME", "SAMPLERS", "require_optuna", "check_sampler", "open_study", "optimize",
           "complete_trials", "feasible", "ProgressLine"]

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
