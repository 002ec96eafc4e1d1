"""What a sweep varies: distributions of scenario values, drawn reproducibly.

A distribution is given as a tuple (Python) or a ``KIND:ARGS`` string (command line):

=============== ============================== =====================================
kind            Python                         command line
=============== ============================== =====================================
uniform         ``("uniform", lo, hi)``        ``uniform:8:12``
normal          ``("normal", mean, std)``      ``normal:10:0.5``
log-uniform     ``("log-uniform", lo, hi)``    ``log-uniform:1e3:1e5``
choice          ``("choice", [a, b, ...])``    ``choice:1e4,2e4,4e4``
grid            ``("grid", [a, b, ...])``      ``grid:1e4,2e4,4e4``
=============== ============================== =====================================

Grids combine as a product; for every grid point the sweep draws ``samples`` runs of
the random distributions.  The ``s``-th draw of a key is the same at every grid point
(common random numbers: the grid points are compared on the same loads and
disturbances).  Draws come from a counter-based generator keyed by ``(seed, key, s)``, so
a run's values depend on nothing but the seed, the key and the run's index: not on the
chunking, the order of the keys, or the other keys varied.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..params import ParameterError, suggest

__all__ = ["Distribution", "KINDS", "parse_distribution", "parse_vary_arg", "parse_vary_args",
           "uniforms"]

KINDS = ("uniform", "normal", "log-uniform", "choice", "grid")
RANDOM_KINDS = ("uniform", "normal", "log-uniform", "choice")

_GOLDEN = 0x9E3779B97F4A7C15
_MASK = (1 << 64) - 1


def _mix(z: np.ndarray) -> np.ndarray:
    """The splitmix64 finalizer on uint64 arrays (wrapping arithmetic)."""
    z = z ^ (z >> np.uint64(30))
    z = z * np.uint64(0xBF58476D1CE4E5B9)
    z = z ^ (z >> np.uint64(27))
    z = z * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def _stream(seed: int, key: str) -> int:
    """A 64-bit stream key for (seed, key name)."""
    h = int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")
    z = np.array([(seed * _GOLDEN + h) & _MASK], dtype=np.uint64)
    return int(_mix(_mix(z))[0])


def uniforms(seed: int, key: str, counters: np.ndarray) -> np.ndarray:
    """Uniform numbers in (0, 1), one per counter, for stream (seed, key): a pure function."""
    base = np.uint64(_stream(seed, key))
    c = np.asarray(counters, dtype=np.uint64)
    z = _mix(base + (c + np.uint64(1)) * np.uint64(_GOLDEN))
    return ((z >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0 ** -53


def _number(text: str, where: str):
    """A CLI token as int (if it reads as one), float, true/false, or the string itself."""
    t = text.strip()
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    try:
        return int(t)
    except ValueError:
        pass
    try:
        v = float(t)
    except ValueError:
        return t
    if not math.isfinite(v):
        raise ParameterError(f"{where}: {text!r} is not a finite number")
    return v


def _real(v, what: str, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        raise ParameterError(f"{where}: {what} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ParameterError(f"{where}: {what} must be finite, got {v!r}")
    return v


def _scalar(v, where: str):
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, bool | int | str):
        return v
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ParameterError(f"{where}: values must be finite, got {v!r}")
        return v
    raise ParameterError(f"{where}: values must be numbers or strings, got {v!r}")


@dataclass(frozen=True)
class Distribution:
    """One varied key's distribution: ``kind`` (see :data:`KINDS`) and its arguments."""

    kind: str
    args: tuple

    @property
    def is_grid(self) -> bool:
        return self.kind == "grid"

    @property
    def values(self) -> tuple:
        """The listed values of a choice or grid."""
        return self.args if self.kind in ("choice", "grid") else ()

    def draw(self, seed: int, key: str, counters: np.ndarray) -> np.ndarray:
        """Values for draw numbers ``counters`` (a random kind) or grid indices (grid)."""
        counters = np.asarray(counters, dtype=np.int64)
        if self.kind == "grid":
            return _array(self.args)[counters]
        u = uniforms(seed, key, counters)
        if self.kind == "uniform":
            lo, hi = self.args
            return lo + (hi - lo) * u
        if self.kind == "log-uniform":
            lo, hi = self.args
            return np.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * u)
        if self.kind == "normal":
            from scipy.special import ndtri

            mean, std = self.args
            return mean + std * ndtri(u)
        # choice
        idx = np.minimum((u * len(self.args)).astype(np.int64), len(self.args) - 1)
        return _array(self.args)[idx]

    def to_json(self) -> list:
        if self.kind in ("choice", "grid"):
            return [self.kind, list(self.args)]
        return [self.kind, *self.args]

    def describe(self) -> str:
        if self.kind in ("choice", "grid"):
            return f"{self.kind}:" + ",".join(str(v) for v in self.args)
        return f"{self.kind}:" + ":".join(repr(v) for v in self.args)


def _array(values: tuple) -> np.ndarray:
    """Listed values as an array: int64, float64, bool, or object (strings, mixed)."""
    if all(isinstance(v, bool) for v in values):
        return np.array(values, dtype=bool)
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=np.int64)
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=np.float64)
    return np.array(values, dtype=object)


def parse_distribution(spec: Any, key: str = "", flag: str = "vary") -> Distribution:
    """A distribution from a tuple ``(kind, *args)``, a ``KIND:ARGS`` string or a
    :class:`Distribution`; raises :class:`ParameterError` naming ``flag``, the key and the
    problem."""
    where = f"{flag} {key}" if key else flag
    if isinstance(spec, Distribution):
        spec = spec.to_json()
    if isinstance(spec, str):
        return _from_text(spec, where)
    if not isinstance(spec, list | tuple) or not spec or not isinstance(spec[0], str):
        raise ParameterError(f"{where}: give a distribution as (kind, *args) with kind one of "
                             f"{', '.join(KINDS)}; got {spec!r}")
    kind, args = spec[0], tuple(spec[1:])
    return _checked(kind, args, where)


def _from_text(text: str, where: str) -> Distribution:
    kind, sep, rest = text.partition(":")
    kind = kind.strip()
    if not sep or not rest.strip():
        raise ParameterError(f"{where}: expected KIND:ARGS (e.g. uniform:8:12 or "
                             f"grid:1e4,2e4), got {text!r}")
    if kind in ("choice", "grid"):
        values = [_number(t, where) for t in rest.split(",")]
        if any(isinstance(v, str) and not v.strip() for v in values):
            raise ParameterError(f"{where}: empty value in {text!r}")
        return _checked(kind, (values,), where)
    return _checked(kind, tuple(_number(t, where) for t in rest.split(":")), where)


def _checked(kind: str, args: tuple, where: str) -> Distribution:
    if kind not in KINDS:
        raise ParameterError(f"{where}: unknown distribution '{kind}'" + suggest(kind, KINDS)
                             + f"; known: {', '.join(KINDS)}")
    if kind in ("choice", "grid"):
        if len(args) != 1 or not isinstance(args[0], list | tuple | np.ndarray):
            raise ParameterError(f"{where}: {kind} takes one list of values, e.g. "
                                 f"('{kind}', [1e4, 2e4])")
        values = tuple(_scalar(v, where) for v in args[0])
        if not values:
            raise ParameterError(f"{where}: {kind} needs at least one value")
        return Distribution(kind, values)
    names = {"uniform": ("lo", "hi"), "log-uniform": ("lo", "hi"), "normal": ("mean", "std")}
    want = names[kind]
    if len(args) != 2:
        raise ParameterError(f"{where}: {kind} takes {want[0]} and {want[1]} "
                             f"({kind}:{want[0]}:{want[1]}), got {len(args)} argument(s)")
    a, b = (_real(v, n, where) for v, n in zip(args, want, strict=True))
    if kind == "normal" and not b > 0:
        raise ParameterError(f"{where}: normal std must be > 0, got {b!r}")
    if kind in ("uniform", "log-uniform") and not a < b:
        raise ParameterError(f"{where}: {kind} needs lo < hi, got lo={a!r}, hi={b!r}")
    if kind == "log-uniform" and not a > 0:
        raise ParameterError(f"{where}: log-uniform needs lo > 0, got {a!r}")
    return Distribution(kind, (a, b))


def parse_vary_arg(text: str, flag: str = "--vary") -> tuple[str, Distribution]:
    """``KEY=KIND:ARGS`` (the CLI's ``--vary``, or ``flag``) -> (key, distribution)."""
    key, sep, spec = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ParameterError(f"{flag}: expected KEY=KIND:ARGS (e.g. plant.mass=uniform:8:12), "
                             f"got {text!r}")
    return key, parse_distribution(spec.strip(), key, flag.lstrip("-"))


def parse_vary_args(texts, flag: str = "--vary") -> dict[str, Distribution]:
    """Repeated ``KEY=KIND:ARGS`` options -> ``{key: distribution}``; a key given twice is
    refused."""
    out: dict[str, Distribution] = {}
    for text in texts:
        key, dist = parse_vary_arg(text, flag)
        if key in out:
            raise ParameterError(f"{flag} {key} given twice")
        out[key] = dist
    return out
