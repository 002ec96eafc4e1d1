"""Which engine runs a call: the compiled kernel, or the very same laws interpreted.

Every law of :mod:`proxsmc.engine` is a plain Python function that numba compiles; the
same functions also run as Python (:mod:`proxsmc.engine.pyloop`, which clones them into one
namespace).  Compiling a kernel costs seconds (BENCHMARKS.md, "First start": about 8-9 s
for the PMA + EPSMC kernel on a 2-core machine), interpreting it about 40-300 us per
sample, so a first ``proxsmc simulate`` of a 10 s run at 1 kHz is over in about a second
interpreted, where compiling it would take ten.  The choice (``PROXSMC_ENGINE``):

- ``auto`` (default): the compiled kernel when it is already built (this process ran it, or
  a marker in the cache folder says an earlier one built it), or when the work of the call
  is larger than what a compile costs; otherwise interpreted, as long as the interpreted
  time this process has spent stays within :data:`BUDGET_S` (the cost of a compile: past
  it, the next call compiles, so no job interprets for longer than a compile would take:
  the classic rent-or-buy rule, never worse than twice the better choice);
- ``compiled``: always compiled (what the benchmarks and the compiled-path tests use);
- ``python``: always interpreted (slow for big jobs; for debugging).

Both tiers run the same code on the same IEEE doubles (no fastmath) and give the same bits
(``tests/test_tier.py`` checks it on every shipped scenario, faults and sensor chains
included).  Where Python's arithmetic refuses what the compiled code carries on with (a
division by zero, an overflow in ``math.exp``, a ``math.sqrt`` of a negative: the compiled
law's result is then inf or NaN, which its guards handle), the interpreted call stops and
the call is run compiled instead, so the compiled law's answer always stands.

:func:`on_compile` registers a listener for the line the CLI shows while a kernel compiles.
"""

from __future__ import annotations

import contextlib
import os
import time
import warnings
from pathlib import Path

from .. import _jit

__all__ = ["MODE", "BUDGET_S", "choose", "runner", "on_compile", "heavy", "light", "state"]

MODE = os.environ.get("PROXSMC_ENGINE", "auto")
if MODE not in ("auto", "compiled", "python"):
    raise ValueError(f"PROXSMC_ENGINE must be auto, compiled or python, got {MODE!r}")
if _jit.DISABLED:  # PROXSMC_DISABLE_JIT: nothing is compiled
    MODE = "python"

# the interpreted seconds a process may spend before it compiles: about one first compile
# of a kernel here (the PMA + EPSMC kernel: 8-9 s on the 2-core benchmark machine; the
# generic kernel about 14.5 s)
BUDGET_S = 8.0
BUDGET_MANY_S = 15.0  # the generic kernel's
# interpreted seconds per lane, sample and substep by integrator: the slowest of the shipped
# scenarios measured here, rounded up (exact: 40-290 us a sample, 290 for SMC, whose input
# switches every sample; RK4 60-100 us a substep); Radau's is a guess at several times RK4's
# (its Newton iteration; no shipped scenario steps Radau to measure it on)
COST_S = {"exact": 3e-4, "rk4": 1.5e-4, "radau": 1.2e-3}

_state = {"spent": 0.0, "compiled_runs": 0, "interpreted_runs": 0, "fallbacks": 0,
          "helper_calls": 0}
HELPER_CALLS = 2000  # interpreted helper calls (about 0.2 ms each) before the compiled one
_BUILT: set = set()  # (cache folder, kernel name) built or loaded in this process
_LISTENERS: list = []
_HEAVY = [0]


def state() -> dict:
    """This process's counts: interpreted seconds spent, compiled and interpreted calls,
    interpreted calls that fell back to the compiled kernel."""
    return dict(_state)


@contextlib.contextmanager
def heavy():
    """The scope of a job known to run far more than a compile's worth of work (``proxsmc
    reproduce``): its calls take the compiled kernel from the first one."""
    _HEAVY[0] += 1
    try:
        yield
    finally:
        _HEAVY[0] -= 1


@contextlib.contextmanager
def light():
    """Inside a :func:`heavy` job, the calls whose kernel the job does not otherwise build
    (``proxsmc reproduce``'s robot runs): the budget rule decides for them again."""
    saved = _HEAVY[0]
    _HEAVY[0] = 0
    try:
        yield
    finally:
        _HEAVY[0] = saved


def on_compile(listener):
    """Call ``listener(text)`` before a kernel is compiled (the CLI's progress line); returns
    a function that removes it."""
    _LISTENERS.append(listener)
    return lambda: _LISTENERS.remove(listener) if listener in _LISTENERS else None


def _marker(name: str) -> Path:
    return Path(_jit.CACHE_DIR) / "built" / name


def is_built(name: str) -> bool:
    """Whether the kernel ``name`` was built in this process or into the cache folder."""
    return (_jit.CACHE_DIR, name) in _BUILT or _marker(name).exists()


def _mark_built(name: str) -> None:
    if (_jit.CACHE_DIR, name) in _BUILT:
        return
    _BUILT.add((_jit.CACHE_DIR, name))
    try:
        path = _marker(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch()
    except OSError:  # a read-only cache: numba's own cache decides, the marker is a hint
        pass


def estimate(method: str, lanes: int, N: int, nsub: int) -> float:
    """The interpreted seconds of a call, from :data:`COST_S`."""
    return COST_S.get(method, max(COST_S.values())) * lanes * (N + 1) * max(1, nsub)


def choose(name: str, method: str, lanes: int, N: int, nsub: int, many: bool = False) -> bool:
    """Whether the call runs compiled (True) or interpreted (False); see the module."""
    if MODE != "auto":
        return MODE == "compiled"
    if _HEAVY[0] or is_built(name):
        return True
    budget = BUDGET_MANY_S if many else BUDGET_S
    return _state["spent"] + estimate(method, lanes, N, nsub) > budget


def _say(text: str) -> None:
    for listener in list(_LISTENERS):
        listener(text)


@contextlib.contextmanager
def compiling(name: str, what: str):
    """The scope of a call of a small compiled helper (``name``: its marker in the cache
    folder), which compiles it unless it was built before: the progress line says
    ``compiling <what> (first start only)...`` first, as for a kernel."""
    if not is_built(name):
        _say(f"compiling {what} (first start only)...")
    yield
    _mark_built(name)


def runner(name: str, method: str, lanes: int, N: int, nsub: int, compiled,
           many: bool = False, entry: str = "run_lanes"):
    """The function to call for one kernel call, with the arguments of
    :func:`proxsmc.engine.lockstep.run_lanes`.  ``name``: the kernel the call would compile
    (its marker in the cache folder); ``compiled(announce)`` returns the compiled kernel and
    the name of the one it took, calling ``announce(line)`` first if that one has to be
    compiled (called only when used: getting the kernel compiles it); ``many``: the kernel
    is the generic one, whose compile costs more (:data:`BUDGET_MANY_S`); ``entry``: the
    loop's name in :func:`proxsmc.engine.pyloop.builtin_laws` (``joint_loop``: the n-joint loop).
    The function returns what the loop returns."""

    def run_compiled(*args):
        fn, built = compiled(_say)
        out = fn(*args)
        _mark_built(built)
        _state["compiled_runs"] += 1
        return out

    if choose(name, method, lanes, N, nsub, many):
        return run_compiled

    def run_interpreted(*args):
        from .pyloop import builtin_laws

        fn = builtin_laws()[entry]
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings(), _errstate():
                warnings.simplefilter("ignore")
                out = fn(*args)
        except (ArithmeticError, ValueError):
            _state["fallbacks"] += 1
            return run_compiled(*args)
        finally:
            _state["spent"] += time.perf_counter() - t0
        _state["interpreted_runs"] += 1
        return out

    return run_interpreted


def _errstate():
    import numpy as np

    return np.errstate(all="ignore")  # numpy scalars: inf / NaN, as the compiled code


def interpreted_ok() -> bool:
    """Whether helper laws (the integrator choice's Jacobians) may run interpreted in this
    process: not when compiled is forced, nor once a compiled kernel has run (numba is then
    started, and the compiled helper costs less), nor past :data:`HELPER_CALLS` calls (a
    sweep that builds many runs: compiling the helper then pays)."""
    if MODE == "python":
        return True
    ok = (MODE == "auto" and _state["compiled_runs"] == 0 and not _HEAVY[0]
          and _state["helper_calls"] < HELPER_CALLS)
    _state["helper_calls"] += ok
    return ok
