"""Measured experiments for identification: loading and the checks that refuse bad data.

An experiment is one record ``t, q, u`` sampled at a constant period ``T``; the
input ``u[k]`` is taken as held over ``[t_k, t_k + T)`` (what the simulator
does). Every check raises :class:`IdentificationError` naming the file and
what is wrong; nothing is guessed.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..params import ParameterError

__all__ = ["Experiment", "IdentificationError", "load_experiment", "experiment_from_arrays",
           "MIN_SAMPLES", "PERIOD_RTOL"]

MIN_SAMPLES = 100  # fewer samples than this cannot carry a fit of a second-order plant
PERIOD_RTOL = 1e-6  # the sample period may vary by this fraction (rounding in a CSV)


class IdentificationError(ParameterError):
    """Data or options that cannot give an identification (CLI: exit status 2)."""


@dataclass(frozen=True)
class Experiment:
    """One record: times ``t`` [s] (``t[0]`` may be non-zero), positions ``q`` [q-unit],
    inputs ``u`` [u-unit] held over each sample; ``T`` the sample period [s]; ``source``
    the file (or ``<array>``) and ``sha256`` the hash of its bytes (None for arrays)."""

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray
    T: float
    source: str = "<array>"
    sha256: str | None = None

    def __len__(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])


def experiment_from_arrays(t, q, u, source: str = "<array>", sha256: str | None = None
                           ) -> Experiment:
    """Check arrays and make an :class:`Experiment` (see :func:`check_record`)."""
    arrays = []
    for name, x in (("t", t), ("q", q), ("u", u)):
        if x is None:
            raise IdentificationError(f"{source}: no input column 'u': identification needs "
                                      f"the input that produced the positions")
        a = np.asarray(x, dtype=np.float64)
        if a.ndim != 1:
            raise IdentificationError(f"{source}: '{name}' must be one-dimensional")
        arrays.append(a)
    t, q, u = arrays
    if not len(t) == len(q) == len(u):
        raise IdentificationError(f"{source}: t, q and u have different lengths "
                                  f"({len(t)}, {len(q)}, {len(u)})")
    T = check_record(t, q, u, source)
    return Experiment(t=t, q=q, u=u, T=T, source=source, sha256=sha256)


def check_record(t, q, u, source: str) -> float:
    """Refuse a record that cannot be identified from; returns its sample period [s]."""
    n = len(t)
    if n < MIN_SAMPLES:
        raise IdentificationError(f"{source}: too short: {n} samples, an identification "
                                  f"needs at least {MIN_SAMPLES}")
    for name, a in (("t", t), ("q", q), ("u", u)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise IdentificationError(f"{source}: '{name}' is not finite at sample {bad[0]} "
                                      f"(t = {float(t[bad[0]]):.6g} s); remove or repair such "
                                      "samples")
    dt = np.diff(t)
    T = float((t[-1] - t[0]) / (n - 1))
    if not T > 0:
        raise IdentificationError(f"{source}: times must increase")
    dev = np.abs(dt - T)
    k = int(np.argmax(dev))
    if dev[k] > PERIOD_RTOL * T:
        raise IdentificationError(f"{source}: the sample period is not constant: "
                                  f"t[{k + 1}] - t[{k}] = {float(dt[k]):.6g} s, the mean period "
                                  f"is {T:.6g} s (identification needs uniform sampling)")
    if np.ptp(u) == 0.0 and np.ptp(q) <= 20.0 * noise_level(q):
        raise IdentificationError(f"{source}: not excited: the input is constant "
                                  f"({float(u[0]):.6g}) and the position does not move beyond its "
                                  f"noise; the data hold no information on the dynamics")
    return T


def noise_level(q: np.ndarray) -> float:
    """A robust estimate of the white noise on ``q``: the MAD of its third difference,
    scaled (the third difference of a smooth signal sampled finely is tiny)."""
    d3 = np.diff(q, 3)
    if d3.size == 0:
        return 0.0
    # var(d3) = 20 sigma^2 for white noise; MAD -> sigma of a Gaussian: / 0.6745
    return float(np.median(np.abs(d3 - np.median(d3))) / 0.6745 / np.sqrt(20.0))


def load_experiment(path, q_column: str = "q") -> Experiment:
    """Read a measured record with :func:`proxsmc.io.load_measured` and check it.

    ``q_column`` reads the position from another column (``q_meas`` of a simulated
    trajectory file, whose ``q`` is noise-free)."""
    from ..io import load_measured

    m = load_measured(path)
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    q = m.q
    if q_column != "q":
        q = _column(path, q_column, len(m.t))
    if m.u is None:
        raise IdentificationError(f"{path}: no column 'u': identification needs the input "
                                  f"that produced the positions (columns t, q, u)")
    return experiment_from_arrays(m.t, q, m.u, source=str(path), sha256=digest)


def _column(path, name: str, n: int) -> np.ndarray:
    import pandas as pd

    df = pd.read_csv(path, comment="#")
    if name not in df.columns:
        raise IdentificationError(f"{path}: no column '{name}' (columns: "
                                  f"{', '.join(map(str, df.columns))})")
    col = pd.to_numeric(df[name], errors="coerce").to_numpy(dtype=np.float64)
    if len(col) != n:
        raise IdentificationError(f"{path}: column '{name}' has {len(col)} rows, t has {n}")
    return col
