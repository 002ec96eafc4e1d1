"""The one place that decides how proxsmc compiles its kernels.

All laws (plant equations, control laws, integrator, simulation loop) are
plain Python functions decorated with :func:`jit`.  They are compiled by numba
with an on-disk cache, so a second start of the CLI does not compile again.

numba's cache does not notice when a function *called* by a cached kernel
changes in another file; so the cache lives in a folder keyed by a hash of
every law source file and the numba version (``~/.cache/proxsmc/`` or
``$PROXSMC_CACHE_DIR``): any change to a law compiles afresh.

The pipeline is numba's, folding the branches on compile-time constants first
(:mod:`proxsmc._fold`): a specialized kernel compiles only the branches it takes.

Setting ``PROXSMC_DISABLE_JIT=1`` runs the very same functions as pure
Python (slow; for debugging).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

DISABLED = os.environ.get("PROXSMC_DISABLE_JIT", "") not in ("", "0")


FOLD_NUMBA = "0.68."  # the numba whose pipeline proxsmc._fold's passes are written against


def _fold_pipeline():
    """numba's pipeline folding the branches on constants (:mod:`proxsmc._fold`), or None
    (numba's own: the same results, longer compiles) with one warning where the installed
    numba is not the one the passes were written for, or they do not load with it."""
    import warnings

    if not numba.__version__.startswith(FOLD_NUMBA):
        warnings.warn(f"numba {numba.__version__} is not the tested {FOLD_NUMBA}x: kernels "
                      "compile with numba's own pipeline (same results, longer first start)",
                      RuntimeWarning, stacklevel=2)
        return None
    try:
        from ._fold import Pipeline
    except (ImportError, AttributeError) as exc:
        warnings.warn(f"the folding passes do not load with numba {numba.__version__} ({exc}): "
                      "kernels compile with numba's own pipeline", RuntimeWarning, stacklevel=2)
        return None
    return Pipeline


def _cache_dir() -> str:
    h = hashlib.sha256(numba.__version__.encode())
    here = Path(__file__).parent
    for p in sorted((here / "laws").glob("*.py")) + [Path(__file__), here / "_fold.py"]:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    root = os.environ.get("PROXSMC_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "proxsmc")
    return os.path.join(root, "numba-" + h.hexdigest()[:16])


CACHE_DIR = _cache_dir()
if not DISABLED:
    numba.config.CACHE_DIR = CACHE_DIR


KERNELS_PACKAGE = "proxsmc._kernels"  # where proxsmc.laws.specialize imports its kernels
_INNER: set = set()  # (module, qualname) of the functions compiled with inner=True


def _inline_here(expr, caller, callee) -> bool:
    """numba's inlining decision for an ``inline="kernel"`` law at one call site: inline into
    a specialized kernel (its types are constants there, the other branches fold away) or
    into an ``inner=True`` function; elsewhere keep the call."""
    fid = caller.func_id
    return (fid.modname.startswith(KERNELS_PACKAGE + ".")
            or (fid.modname, fid.func_qualname) in _INNER)


# PROXSMC_FOLD=0: numba's own pipeline (the same results, longer compiles; should the folding
# passes, written against numba's internals of 0.68, not work with another numba)
FOLD = os.environ.get("PROXSMC_FOLD", "1") != "0"
PIPELINE = _fold_pipeline() if FOLD and not DISABLED else None


def jit(func=None, *, parallel: bool = False, inline: bool | str = False, inner: bool = False,
        nrt: bool = True, nogil: bool = False):
    """Compile ``func`` with numba (nopython, cached; no fastmath: exact IEEE results).

    ``inline``: False, a call (compiled once; LLVM may still inline it); True, inlined into
    every caller at numba's level (the small laws of the inner loops: their calls then cost
    nothing, but each call site compiles their body again); ``"kernel"``, for a dispatch over
    types (plant, disturbance kind) called at many sites: inlined at numba's level only into
    the specialized kernels (:mod:`proxsmc.laws.specialize`, where its types are constants)
    and into ``inner=True`` functions, a call elsewhere (the generic kernel, the Radau
    iteration, the controller), so the first start does not compile every plant at every
    call site.  ``inner=True``: an inner loop of the generic kernel (the RK4 substep, the
    exact step), into which the ``"kernel"`` laws are inlined too.  Inlining never changes a
    result (no fastmath): only compile time and speed.
    ``nrt=False`` compiles without numba's reference counting (a function that allocates
    nothing, e.g. a loop over lanes that takes a view of each lane's vectors: without it,
    every view costs two atomic reference count updates and a loop with them does not
    vectorize).  ``nogil=True``: the compiled function releases the GIL (an entry point
    that Python threads call side by side)."""
    if inline not in (False, True, "kernel"):
        raise ValueError(f"inline must be False, True or 'kernel', got {inline!r}")

    def wrap(f):
        if DISABLED:
            return f
        if inner:
            _INNER.add((f.__module__, f.__qualname__))
        how = {False: "never", True: "always", "kernel": _inline_here}[inline]
        opts = {} if nrt else {"_nrt": False}
        return numba.njit(cache=True, parallel=parallel, error_model="numpy", inline=how,
                          nogil=nogil, pipeline_class=PIPELINE, **opts)(f)

    return wrap(func) if func is not None else wrap


def py(func):
    """The pure-Python function behind a possibly compiled law."""
    return getattr(func, "py_func", func)
