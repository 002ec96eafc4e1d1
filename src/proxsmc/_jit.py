"""The one place that decides how proxsmc compiles its kernels.

All laws (plant equations, control laws, integrator, simulation loop) are
plain Python functions decorated with :func:`jit`.  They are compiled by numba
with an on-disk cache, so a second start of the CLI does not compile again.
Setting the environment variable ``PROXSMC_DISABLE_JIT=1`` runs the very same
functions as pure Python (slow; for debugging and coverage).
"""

from __future__ import annotations

import os

import numba

DISABLED = os.environ.get("PROXSMC_DISABLE_JIT", "") not in ("", "0")


def jit(func=None, *, parallel: bool = False):
    """Compile ``func`` with numba (nopython, cached, fastmath off for exact IEEE results)."""

    def wrap(f):
        if DISABLED:
            return f
        return numba.njit(cache=True, parallel=parallel, error_model="numpy")(f)

    return wrap(func) if func is not None else wrap


def py(func):
    """The pure-Python function behind a possibly compiled law."""
    return getattr(func, "py_func", func)
