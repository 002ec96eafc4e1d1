"""The one place that decides how proxsmc compiles its kernels.

All laws (plant equations, control laws, integrator, simulation loop) are
plain Python functions decorated with :func:`jit`.  They are compiled by numba
with an on-disk cache, so a second start of the CLI does not compile again.

numba's cache does not notice when a function *called* by a cached kernel
changes in another file; so the cache lives in a folder keyed by a hash of
every law source file and the numba version (``~/.cache/proxsmc/`` or
``$PROXSMC_CACHE_DIR``): any change to a law compiles afresh.

Setting ``PROXSMC_DISABLE_JIT=1`` runs the very same functions as pure
Python (slow; for debugging).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

DISABLED = os.environ.get("PROXSMC_DISABLE_JIT", "") not in ("", "0")


def _cache_dir() -> str:
    h = hashlib.sha256(numba.__version__.encode())
    here = Path(__file__).parent
    for p in sorted((here / "laws").glob("*.py")) + [Path(__file__)]:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    root = os.environ.get("PROXSMC_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "proxsmc")
    return os.path.join(root, "numba-" + h.hexdigest()[:16])


CACHE_DIR = _cache_dir()
if not DISABLED:
    numba.config.CACHE_DIR = CACHE_DIR


def jit(func=None, *, parallel: bool = False, inline: bool = False, nrt: bool = True):
    """Compile ``func`` with numba (nopython, cached; no fastmath: exact IEEE results).

    ``inline=True`` inlines the function into its callers at numba's level (for the small
    laws called in the integrator's inner loop: their calls then cost nothing).
    ``nrt=False`` compiles without numba's reference counting (a function that allocates
    nothing, e.g. a loop over lanes that takes a view of each lane's vectors: without it,
    every view costs two atomic reference count updates and a loop with them does not
    vectorize)."""

    def wrap(f):
        if DISABLED:
            return f
        opts = {} if nrt else {"_nrt": False}
        return numba.njit(cache=True, parallel=parallel, error_model="numpy",
                          inline="always" if inline else "never", **opts)(f)

    return wrap(func) if func is not None else wrap


def py(func):
    """The pure-Python function behind a possibly compiled law."""
    return getattr(func, "py_func", func)
