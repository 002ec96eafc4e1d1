"""Reference trajectories ``qd(t)`` with their first and second derivatives.

Each reference is a frozen dataclass with ``evaluate(t) -> (qd, qd', qd'')``
on an array of times (analytic derivatives where they exist).  The simulator
evaluates it on the sample grid once; the same values feed every path.
Positions are in the plant's position unit (m for the PMA).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from .params import ParameterError, check_fields, finite_number, param

__all__ = ["Reference", "Sine", "Constant", "Step", "Multisine", "MinJerk", "Samples",
           "REFERENCES", "make_reference"]


@dataclass(frozen=True, kw_only=True)
class Reference:
    type_name: ClassVar[str] = ""

    def __post_init__(self):
        check_fields(self)
        self._check()

    def _check(self):
        pass

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(qd, qd_dot, qd_ddot)`` at times ``t`` [s]."""
        raise NotImplementedError

    def setpoint(self) -> float | None:
        """The final value of a set-point reference (step, constant), else None."""
        return None

    def to_dict(self) -> dict[str, Any]:
        out = {"type": self.type_name}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True, kw_only=True)
class Sine(Reference):
    """``qd = offset + amplitude sin(2 pi frequency t + phase)``."""

    type_name: ClassVar[str] = "sine"
    amplitude: float = param("q-unit", "amplitude")
    frequency: float = param("Hz", "frequency", lo=0.0)
    offset: float = param("q-unit", "offset", 0.0)
    phase: float = param("rad", "phase", 0.0)

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        w = 2.0 * math.pi * self.frequency
        arg = w * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return self.offset + self.amplitude * s, self.amplitude * w * c, -self.amplitude * w * w * s


@dataclass(frozen=True, kw_only=True)
class Constant(Reference):
    """A fixed set point (large-error recovery from an initial position elsewhere)."""

    type_name: ClassVar[str] = "constant"
    value: float = param("q-unit", "set point")

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        return np.full_like(t, self.value), np.zeros_like(t), np.zeros_like(t)

    def setpoint(self):
        return self.value


@dataclass(frozen=True, kw_only=True)
class Step(Reference):
    """A jump from ``initial`` to ``final`` at ``time``; with ``rise_time > 0`` a quintic
    (C2, minimum-jerk) blend over that interval instead of a jump."""

    type_name: ClassVar[str] = "step"
    initial: float = param("q-unit", "value before the step")
    final: float = param("q-unit", "value after the step")
    time: float = param("s", "start of the step", 0.0, lo=0.0)
    rise_time: float = param("s", "smoothing interval (0: an ideal jump)", 0.0, lo=0.0)

    def evaluate(self, t):
        return _blend(np.asarray(t, dtype=float), self.initial, self.final, self.time,
                      self.rise_time)

    def setpoint(self):
        return self.final


@dataclass(frozen=True, kw_only=True)
class MinJerk(Reference):
    """Minimum-jerk point-to-point move from ``start`` to ``end`` over ``duration``."""

    type_name: ClassVar[str] = "min-jerk"
    start: float = param("q-unit", "initial position")
    end: float = param("q-unit", "final position")
    t_start: float = param("s", "start time of the move", 0.0, lo=0.0)
    duration: float = param("s", "duration of the move", lo=0.0, lo_open=True)

    def evaluate(self, t):
        return _blend(np.asarray(t, dtype=float), self.start, self.end, self.t_start,
                      self.duration)

    def setpoint(self):
        return self.end


def _blend(t, a, b, t0, rise):
    """Quintic 10s^3 - 15s^4 + 6s^5 blend from a to b over [t0, t0 + rise] (a jump if 0)."""
    if rise == 0.0:
        q = np.where(t >= t0, b, a)
        return q.astype(float), np.zeros_like(t), np.zeros_like(t)
    s = np.clip((t - t0) / rise, 0.0, 1.0)
    inside = (t > t0) & (t < t0 + rise)
    d = b - a
    q = a + d * (10 * s**3 - 15 * s**4 + 6 * s**5)
    qd = np.where(inside, d * (30 * s**2 - 60 * s**3 + 30 * s**4) / rise, 0.0)
    qdd = np.where(inside, d * (60 * s - 180 * s**2 + 120 * s**3) / rise**2, 0.0)
    return q, qd, qdd


@dataclass(frozen=True, kw_only=True)
class Multisine(Reference):
    """``qd = offset + sum_i amplitudes[i] sin(2 pi frequencies[i] t + phases[i])``."""

    type_name: ClassVar[str] = "multisine"
    amplitudes: tuple = dataclasses.field(default=())
    frequencies: tuple = dataclasses.field(default=())
    phases: tuple = dataclasses.field(default=())
    offset: float = param("q-unit", "offset", 0.0)

    def _check(self):
        for name in ("amplitudes", "frequencies", "phases"):
            v = getattr(self, name)
            if not isinstance(v, list | tuple | np.ndarray) or not all(
                    finite_number(x)
                    for x in v):
                raise ParameterError(f"{name} must be a list of finite numbers, got {v!r}")
            object.__setattr__(self, name, tuple(float(x) for x in v))
        if not self.amplitudes or len(self.amplitudes) != len(self.frequencies):
            raise ParameterError("amplitudes and frequencies must be non-empty lists of the "
                                 "same length")
        if self.phases and len(self.phases) != len(self.amplitudes):
            raise ParameterError("phases must be empty or as long as amplitudes")
        if any(f < 0 for f in self.frequencies):
            raise ParameterError("frequencies must be >= 0")

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        q = np.full_like(t, self.offset)
        qd = np.zeros_like(t)
        qdd = np.zeros_like(t)
        phases = self.phases or (0.0,) * len(self.amplitudes)
        for a, f, ph in zip(self.amplitudes, self.frequencies, phases, strict=True):
            w = 2.0 * math.pi * f
            s, c = np.sin(w * t + ph), np.cos(w * t + ph)
            q += a * s
            qd += a * w * c
            qdd -= a * w * w * s
        return q, qd, qdd


@dataclass(frozen=True, kw_only=True)
class Samples(Reference):
    """Samples ``(t, q)`` from a CSV file (columns ``t`` and ``q``, or the first two),
    interpolated by a C2 cubic spline (not-a-knot), constant outside the samples."""

    type_name: ClassVar[str] = "csv"
    path: str = param("-", "CSV file with columns t [s] and q [q-unit]", kind=str)
    column: str = param("-", "column holding the position", "q", kind=str)

    def _check(self):
        from scipy.interpolate import CubicSpline

        p = Path(self.path)
        if not p.is_file():
            raise ParameterError(f"path: no such file '{self.path}'")
        try:
            import pandas as pd

            df = pd.read_csv(p)
        except Exception as exc:  # noqa: BLE001 - any parse failure is a user error
            raise ParameterError(f"path: cannot read '{self.path}' as CSV: {exc}") from None
        tcol = "t" if "t" in df.columns else df.columns[0]
        qcol = self.column if self.column in df.columns else None
        if qcol is None:
            if self.column != "q" or len(df.columns) < 2:
                raise ParameterError(f"column: '{self.column}' not in {list(df.columns)}")
            qcol = df.columns[1]
        t = df[tcol].to_numpy(dtype=float)
        q = df[qcol].to_numpy(dtype=float)
        if len(t) < 4 or not np.all(np.isfinite(t)) or not np.all(np.isfinite(q)):
            raise ParameterError(f"path: '{self.path}' needs at least 4 finite samples")
        if not np.all(np.diff(t) > 0):
            raise ParameterError(f"path: times in '{self.path}' must increase strictly")
        object.__setattr__(self, "_spline", CubicSpline(t, q))
        object.__setattr__(self, "_span", (t[0], t[-1]))

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        lo, hi = self._span
        tc = np.clip(t, lo, hi)
        inside = (t >= lo) & (t <= hi)
        sp = self._spline
        return sp(tc), np.where(inside, sp(tc, 1), 0.0), np.where(inside, sp(tc, 2), 0.0)


REFERENCES: dict[str, type[Reference]] = {c.type_name: c for c in (Sine, Constant, Step,
                                                                   Multisine, MinJerk, Samples)}


def make_reference(type_name: str, **values) -> Reference:
    if type_name not in REFERENCES:
        from .params import suggest

        raise ParameterError(f"unknown reference type '{type_name}'"
                             + suggest(type_name, REFERENCES)
                             + f"; known: {', '.join(REFERENCES)}")
    return REFERENCES[type_name](**values)
