"""Faults and imperfections of a real rig, injected into a simulation (table ``[faults]``).

Each fault is a sub-table with a ``start`` time and a ``duration`` (s; omit the
duration for "until the end") and its own parameters::

    [faults]
    seed = 3
    noise_burst = { start = 1.0, duration = 0.5, std_q = 1e-4, std_qdot = 0.01 }
    spikes = { start = 2.0, duration = 1.0, magnitude = 0.005, rate = 5.0 }
    dropout = { start = 3.0, duration = 0.2, probability = 1.0 }
    stuck = { start = 4.0, duration = 0.3 }
    delay = { start = 0.0, samples = 3 }
    quantization = { start = 0.0, step = 1e-5 }
    rate_limit = { start = 0.0, rate = 2000.0 }
    valve = { start = 0.0, tau = 0.02 }
    load_change = { start = 5.0, duration = 2.0, mass = 12.0 }

Noise bursts, spikes and dropouts are drawn here, seeded, into the measurement
noise; the others act in the simulation loop (:mod:`proxsmc.engine.lockstep`, whose
kernels for runs without faults have no fault code).
The trajectory's ``faults`` column is the bit mask of the faults active at each
sample (:data:`FAULT_BITS`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .engine import record as E
from .params import ParameterError, ScenarioError, build, check_fields, param, suggest

__all__ = ["Faults", "FAULT_BITS", "FAULT_KINDS", "fault_names"]

FAULT_KINDS = E.FAULT_KINDS
FAULT_BITS = E.FAULT_BITS


@dataclass(frozen=True, kw_only=True)
class _Window:
    """A fault kind's descriptor: its ``[faults]`` key ``name``, its index in the compiled
    fault vector and bit mask (``index``: the ``F_*`` of :mod:`proxsmc.engine.record`, where
    the loop applies it), its window and parameters (the dataclass fields, with units), the
    parameter the loop reads and its place in the vector (``slot``: (field, ``FP_*``)), and
    for the faults drawn into the measurement noise beforehand, :meth:`draw`."""

    name: ClassVar[str] = ""
    index: ClassVar[int] = -1
    slot: ClassVar[tuple[str, int] | None] = None
    drawn: ClassVar[bool] = False  # drawn into the noise by :meth:`draw`

    start: float = param("s", "when the fault begins", lo=0.0)
    duration: float | None = param("s", "how long it lasts (omitted: to the end of the run)",
                                   None, lo=0.0, lo_open=True)

    def __post_init__(self):
        check_fields(self)

    @property
    def span(self) -> float:
        return math.inf if self.duration is None else self.duration

    def mask(self, t: np.ndarray) -> np.ndarray:
        """Samples inside the window (same rule as ``engine.fault_on``)."""
        tol = 1e-9 * (t[1] - t[0]) if len(t) > 1 else 0.0
        return (t >= self.start - tol) & (t < self.start + self.span - tol)

    def draw(self, rng: np.random.Generator, t: np.ndarray, out: np.ndarray) -> None:
        """Add this fault to the measurement noise ``out`` (2, len(t)), drawing from
        ``rng`` (the drawn kinds, in the order of the vector)."""


@dataclass(frozen=True, kw_only=True)
class NoiseBurst(_Window):
    """Extra white Gaussian measurement noise during the window."""

    name = "noise_burst"
    index = E.F_BURST
    drawn = True

    std_q: float = param("q-unit", "standard deviation added to the position", lo=0.0)
    std_qdot: float = param("q-unit/s", "standard deviation added to the velocity", 0.0, lo=0.0)

    def draw(self, rng, t, out):
        m = self.mask(t)
        out[0, m] += rng.normal(0.0, self.std_q, m.sum()) if self.std_q > 0 else 0.0
        out[1, m] += rng.normal(0.0, self.std_qdot, m.sum()) if self.std_qdot > 0 else 0.0


@dataclass(frozen=True, kw_only=True)
class Spikes(_Window):
    """Single-sample outliers of +-magnitude on the position, Poisson with ``rate``."""

    name = "spikes"
    index = E.F_SPIKE
    drawn = True

    magnitude: float = param("q-unit", "size of a spike", lo=0.0, lo_open=True)
    rate: float = param("1/s", "mean number of spikes per second", lo=0.0, lo_open=True)

    def draw(self, rng, t, out):
        n = len(t)
        dt = t[1] - t[0] if n > 1 else 1.0
        hit = self.mask(t) & (rng.random(n) < min(self.rate * dt, 1.0))
        out[0, hit] += self.magnitude * rng.choice([-1.0, 1.0], hit.sum())


@dataclass(frozen=True, kw_only=True)
class Dropout(_Window):
    """Lost samples: the measurement is NaN with ``probability`` at each sample."""

    name = "dropout"
    index = E.F_DROP
    drawn = True

    probability: float = param("-", "share of samples lost in the window", 1.0, lo=0.0, hi=1.0)

    def draw(self, rng, t, out):
        m = self.mask(t) & (rng.random(len(t)) < self.probability)
        out[:, m] = np.nan


@dataclass(frozen=True, kw_only=True)
class Stuck(_Window):
    """The sensor repeats the value it had when the fault began."""

    name = "stuck"
    index = E.F_STUCK


@dataclass(frozen=True, kw_only=True)
class Delay(_Window):
    """The controller sees the measurement of ``samples`` periods ago."""

    name = "delay"
    index = E.F_DELAY
    slot = ("samples", E.FP_DELAY_N)

    samples: int = param("-", "delay in sample periods", kind=int, lo=1, hi=E.MAX_DELAY)


@dataclass(frozen=True, kw_only=True)
class Quantization(_Window):
    """The position measurement is rounded to a multiple of ``step``."""

    name = "quantization"
    index = E.F_QUANT
    slot = ("step", E.FP_QUANT_STEP)

    step: float = param("q-unit", "quantization step", lo=0.0, lo_open=True)


@dataclass(frozen=True, kw_only=True)
class RateLimit(_Window):
    """The actuator input changes by at most ``rate`` per second."""

    name = "rate_limit"
    index = E.F_RATE
    slot = ("rate", E.FP_RATE)

    rate: float = param("u-unit/s", "largest input rate", lo=0.0, lo_open=True)


@dataclass(frozen=True, kw_only=True)
class Valve(_Window):
    """The plant input follows the command through a first-order lag (pressure dynamics)."""

    name = "valve"
    index = E.F_VALVE
    slot = ("tau", E.FP_VALVE_TAU)

    tau: float = param("s", "time constant", lo=0.0, lo_open=True)


# the fault kinds by [faults] key, in the order of the compiled vector (the drawn ones draw
# in this order); the load change (plant overrides) is Faults' own
_KINDS: dict[str, type[_Window]] = {c.name: c for c in sorted(
    (NoiseBurst, Spikes, Dropout, Stuck, Delay, Quantization, RateLimit, Valve),
    key=lambda c: c.index)}


def check_kinds(kinds: dict[str, type[_Window]]) -> None:
    """Refuse fault descriptors whose index is not their name's place in the compiled
    vector (:data:`proxsmc.engine.record.FAULT_KINDS`) or whose slot is outside it."""
    for name, cls in kinds.items():
        if name not in FAULT_KINDS or cls.index != FAULT_KINDS.index(name):
            raise TypeError(f"fault '{name}': index {cls.index} is not its place in "
                            "proxsmc.engine.record.FAULT_KINDS")
        if cls.slot is not None and not 2 * E.N_FKIND <= cls.slot[1] < E.N_FPARAM:
            raise TypeError(f"fault '{name}': slot {cls.slot} is outside the parameters of "
                            "the fault vector")


check_kinds(_KINDS)


def fault_names(mask: int) -> list[str]:
    """Names of the faults in a bit mask of the ``faults`` column."""
    return [name for name, bit in FAULT_BITS.items() if int(mask) & bit]


@dataclass(frozen=True)
class Faults:
    """A fault schedule: ``{kind: window}`` plus the load change (plant overrides) and a seed."""

    items: dict[str, Any] = dataclasses.field(default_factory=dict)
    load_change: dict[str, Any] | None = None
    seed: int = 0

    @classmethod
    def from_table(cls, table: dict, plant) -> Faults:
        """Validate a ``[faults]`` table against the plant (load-change keys are plant keys)."""
        if not isinstance(table, dict):
            raise ScenarioError(f"[faults] must be a table, got {type(table).__name__}")
        items = {}
        load = None
        seed = table.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ScenarioError(f"[faults] seed must be a non-negative integer, got {seed!r}")
        known = list(_KINDS) + ["load_change", "seed"]
        for key, value in table.items():
            if key == "seed":
                continue
            if key not in known:
                raise ScenarioError(f"[faults] unknown key '{key}'" + suggest(key, known)
                                    + f"; known keys: {', '.join(known)}")
            if not isinstance(value, dict):
                raise ScenarioError(f"[faults] {key} must be a table with start, duration...")
            if key == "load_change":
                v = dict(value)
                window = build(_Window, {k: v.pop(k) for k in ("start", "duration") if k in v},
                               "faults.load_change")
                if not v:
                    raise ScenarioError("[faults.load_change] give at least one plant "
                                        "parameter to change (e.g. mass = 12.0)")
                try:
                    plant.replace(**v)
                except TypeError as exc:
                    bad = [k for k in v if k not in {f.name for f in dataclasses.fields(plant)}]
                    raise ScenarioError(f"[faults.load_change] unknown plant key "
                                        f"'{bad[0] if bad else exc}'") from None
                except ParameterError as exc:
                    raise ScenarioError(f"[faults.load_change] {exc}") from None
                load = {"window": window, "values": v}
            else:
                items[key] = build(_KINDS[key], value, f"faults.{key}")
        return cls(items=items, load_change=load, seed=seed)

    def vector(self) -> np.ndarray:
        """The kernel's fault vector (windows and parameters)."""
        fp = E.no_faults()
        for item in self.items.values():
            fp[2 * item.index] = item.start
            fp[2 * item.index + 1] = item.span
            if item.slot is not None:
                field, at = item.slot
                fp[at] = getattr(item, field)
        if self.load_change is not None:
            w = self.load_change["window"]
            fp[2 * E.F_LOAD] = w.start
            fp[2 * E.F_LOAD + 1] = w.span
        return fp

    def load_plant(self, plant):
        """The plant during the load change (the plant itself when there is none)."""
        if self.load_change is None:
            return plant
        return plant.replace(**self.load_change["values"])

    def noise(self, base: np.ndarray, t: np.ndarray, stream: int | None = None) -> np.ndarray:
        """The measurement noise (2, N+1) with bursts, spikes and dropouts added (seeded;
        ``stream``: an independent stream of the same seed, a robot's joint ``i``'s)."""
        drawn = [self.items[k] for k, c in _KINDS.items() if c.drawn and k in self.items]
        if not drawn:
            return base
        n = len(t)
        out = base.copy() if base.shape[1] == n else np.zeros((2, n))
        rng = np.random.default_rng([self.seed, 0x5EED] if stream is None
                                    else [self.seed, 0x5EED, stream])
        for item in drawn:  # in the vector's order: the draws of every earlier version
            item.draw(rng, t, out)
        return out

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"seed": self.seed}
        for name, item in self.items.items():
            out[name] = {f.name: getattr(item, f.name) for f in dataclasses.fields(item)
                         if getattr(item, f.name) is not None}
        if self.load_change is not None:
            w = self.load_change["window"]
            d = {"start": w.start, **self.load_change["values"]}
            if w.duration is not None:
                d["duration"] = w.duration
            out["load_change"] = d
        return out
