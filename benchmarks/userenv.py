"""The environment of a first start as a new user meets it (``run.py``, ``arm2.py``).

A fresh clone installed with ``pip install -e .`` has bytecode (``__pycache__``) for its
dependencies, written by pip, but none for proxsmc's own sources: its first start compiles
them and writes the ``.pyc`` files, which its later starts read.  So a first start is timed
with proxsmc's ``__pycache__`` folders removed and ``PYTHONDONTWRITEBYTECODE`` unset (a
machine may set it, as the one these benchmarks ran on does: every start then compiled the
sources again, about 0.25 s of each "cached" start).
"""

from __future__ import annotations

import shutil
from pathlib import Path

NOT_A_USERS = ("PYTHONDONTWRITEBYTECODE", "PYTHONPYCACHEPREFIX")


def user_env(env: dict) -> dict:
    """``env`` without the variables that change how Python caches bytecode."""
    return {k: v for k, v in env.items() if k not in NOT_A_USERS}


def fresh_bytecode(src: Path) -> None:
    """Remove the ``__pycache__`` folders under ``src`` (proxsmc's sources, as a clone has
    them before its first start)."""
    for d in Path(src).rglob("__pycache__"):
        shutil.rmtree(d, ignore_errors=True)
