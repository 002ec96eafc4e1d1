"""Files written whole or not at all, and the TOML and JSON forms proxsmc writes.

The bottom of the output layer: every command, report and result writes through
:func:`atomic_write`; nothing here knows a scenario or a run.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

__all__ = ["atomic_write", "atomic_write_bytes", "to_toml", "jsonable"]


def atomic_write(path, write, binary: bool = False) -> None:
    """Write a file atomically: ``write(fileobj)`` into a temporary file in the same folder,
    then rename it over ``path`` (a crash or Ctrl-C leaves the old file or none, never half
    a file). ``binary`` opens the temporary file in binary mode."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    mask = os.umask(0o022)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)  # mkstemp makes 0600 files; give the usual permissions
    try:
        with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="")) as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path, write: Callable[[BinaryIO], None]) -> None:
    """Binary :func:`atomic_write`: ``write(fh)`` then rename."""
    atomic_write(path, write, binary=True)


def jsonable(obj):
    """``obj`` with numpy scalars as Python ones and non-finite floats as None (JSON)."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer | np.bool_):
        return obj.item()
    return obj


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(doc: dict[str, dict[str, Any]]) -> str:
    """Write a scenario mapping (tables of scalars and lists) as TOML."""
    lines = []
    for table, values in doc.items():
        lines.append(f"[{table}]")
        for k, v in values.items():
            if v is None or callable(v):
                continue
            lines.append(f"{k} = {_toml_value(v)}")
        lines.append("")
    return "\n".join(lines)
