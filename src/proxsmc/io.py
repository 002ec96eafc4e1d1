"""Data formats: writing a simulated trajectory, reading a measured one.

Writers (each atomic: a temporary file in the destination folder, then
``os.replace``, so a reader never sees half a file):

- ``csv``: header row, one column per signal (:data:`proxsmc.COLUMNS`);
- ``npz``: numpy archive, one array per signal, ``metrics.<name>`` scalars and
  the resolved scenario as TOML text in ``scenario_toml``;
- ``mat``: MATLAB/Octave file (``scipy.io.savemat``), one column vector per
  signal under the same names, a struct ``metrics``, a struct ``units`` and the
  string ``scenario_toml``;
- ``json``: :meth:`proxsmc.SimulationResult.to_json` (signals, metrics, scenario).

:func:`load_measured` reads a measured trajectory (CSV with columns ``t``,
``q`` and optionally ``u``) into arrays, refusing malformed files with a
:class:`DataFormatError` that names the file, the line and the column.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._files import atomic_write_bytes, to_toml
from .params import ParameterError, suggest
from .result import SimulationResult

__all__ = ["FORMATS", "SUFFIXES", "DataFormatError", "MeasuredTrajectory", "write_trajectory",
           "write_csv", "write_npz", "write_mat", "write_json", "load_measured",
           "atomic_write_bytes"]


class DataFormatError(ParameterError):
    """A data file cannot be read or written as asked (CLI: exit status 2)."""


# -- writers ------------------------------------------------------------------------------
def write_csv(result: SimulationResult, path) -> None:
    """Header row + one column per signal, full double precision."""
    result.to_csv(path)


def write_json(result: SimulationResult, path) -> None:
    """Signals, metrics, units and the resolved scenario (NaN written as null)."""
    result.to_json(path)


def write_npz(result: SimulationResult, path) -> None:
    """numpy ``.npz``: one array per signal, ``metrics.<name>``, ``scenario_toml``."""
    arrays = {name: np.asarray(col, dtype=np.float64) for name, col in result.data.items()}
    for name, value in result.metrics.items():
        arrays[f"metrics.{name}"] = np.float64(value)
    for name, unit in result.units.items():
        arrays[f"units.{name}"] = np.str_(unit)
    arrays["scenario_toml"] = np.str_(to_toml(result.scenario) if result.scenario else "")
    atomic_write_bytes(path, lambda fh: np.savez(fh, **arrays))


_MATLAB_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,62}$")


def write_mat(result: SimulationResult, path) -> None:
    """MATLAB/Octave ``.mat`` (v5): signals as column vectors, structs ``metrics``, ``units``."""
    from scipy.io import savemat

    reserved = {"metrics", "units", "scenario_toml"}
    for name in list(result.data) + list(result.metrics):
        if not _MATLAB_NAME.match(name) or name in reserved:
            raise DataFormatError(f"'{name}' is not a usable MATLAB variable name")
    doc = {name: np.asarray(col, dtype=np.float64).reshape(-1, 1)
           for name, col in result.data.items()}
    doc["metrics"] = {name: float(v) for name, v in result.metrics.items()}
    doc["units"] = dict(result.units)
    doc["scenario_toml"] = to_toml(result.scenario) if result.scenario else ""
    atomic_write_bytes(path, lambda fh: savemat(fh, doc, format="5", oned_as="column",
                                                        do_compression=True))


FORMATS: dict[str, Callable[[SimulationResult, object], None]] = {
    "csv": write_csv, "npz": write_npz, "mat": write_mat, "json": write_json}
SUFFIXES = {"csv": ".csv", "npz": ".npz", "mat": ".mat", "json": ".json"}


def write_trajectory(result: SimulationResult, path, fmt: str = "csv") -> None:
    """Write ``result`` to ``path`` in format ``fmt`` (one of :data:`FORMATS`)."""
    if fmt not in FORMATS:
        raise DataFormatError(f"unknown format '{fmt}'" + suggest(fmt, FORMATS)
                              + f"; known: {', '.join(FORMATS)}")
    FORMATS[fmt](result, path)


# -- measured trajectories ---------------------------------------------------------------
@dataclass(frozen=True)
class MeasuredTrajectory:
    """A measured run: sample times ``t`` [s] (strictly increasing), positions ``q``
    [q-unit] and, if the file had that column, inputs ``u`` [u-unit] (else None)."""

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray | None
    source: str = "<array>"

    def __len__(self) -> int:
        return len(self.t)


MEASURED_REQUIRED = ("t", "q")
MEASURED_OPTIONAL = ("u",)


def load_measured(path) -> MeasuredTrajectory:
    """Read a measured trajectory from a CSV file with a header row.

    Columns ``t`` [s] and ``q`` [q-unit] are required, ``u`` [u-unit] is
    optional; other columns are ignored (so a ``trajectory.csv`` written by
    ``proxsmc simulate`` loads too). Lines starting with ``#`` are comments.
    Every value must be a finite number, ``t`` strictly increasing, at least
    two rows. Anything else raises :class:`DataFormatError` naming the file,
    the line and the column.
    """
    p = Path(path)
    if not p.is_file():
        raise DataFormatError(f"no such measured-trajectory file: '{path}'")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFormatError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise DataFormatError(f"{p}: cannot read: {exc.strerror}") from None
    rows = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
            if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        raise DataFormatError(f"{p}: the file is empty (expected a header row 't,q[,u]')")
    (hline, header_text), body = rows[0], rows[1:]
    header = [h.strip() for h in next(csv.reader([header_text]))]
    for name in MEASURED_REQUIRED:
        if name not in header:
            near = suggest(name, header)
            raise DataFormatError(f"{p}: line {hline}: no column '{name}' in the header "
                                  f"{header}{near}; required columns: t, q (u optional)")
    dup = sorted({h for h in header if header.count(h) > 1 and h in ("t", "q", "u")})
    if dup:
        raise DataFormatError(f"{p}: line {hline}: column '{dup[0]}' appears twice")
    wanted = [c for c in MEASURED_REQUIRED + MEASURED_OPTIONAL if c in header]
    index = {c: header.index(c) for c in wanted}
    values = {c: np.empty(len(body)) for c in wanted}
    for i, (n, line) in enumerate(body):
        cells = next(csv.reader([line]))
        if len(cells) != len(header):
            raise DataFormatError(f"{p}: line {n}: {len(cells)} fields, the header has "
                                  f"{len(header)}")
        for c in wanted:
            cell = cells[index[c]].strip()
            try:
                x = float(cell)
            except ValueError:
                raise DataFormatError(f"{p}: line {n}, column '{c}': not a number: "
                                      f"{cell!r}") from None
            if not math.isfinite(x):
                raise DataFormatError(f"{p}: line {n}, column '{c}': not finite: {cell!r}")
            values[c][i] = x
    if len(body) < 2:
        raise DataFormatError(f"{p}: needs at least 2 data rows, got {len(body)}")
    t = values["t"]
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        n = body[bad[0] + 1][0]
        raise DataFormatError(f"{p}: line {n}, column 't': times must be strictly increasing "
                              f"({t[bad[0] + 1]!r} after {t[bad[0]]!r})")
    return MeasuredTrajectory(t=t, q=values["q"], u=values.get("u"), source=str(p))
