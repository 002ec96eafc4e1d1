"""A fault schedule (:class:`Faults`, the ``[faults]`` table) and the registry of the fault
kinds, in the order of the compiled fault vector."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..engine import record as E
from ..params import ParameterError, ScenarioError, build, suggest
from .base import Window
from .delay import Delay
from .dropout import Dropout
from .noise_burst import NoiseBurst
from .quantization import Quantization
from .rate_limit import RateLimit
from .spikes import Spikes
from .stuck import Stuck
from .valve import Valve

FAULT_KINDS = E.FAULT_KINDS
FAULT_BITS = E.FAULT_BITS


# the fault kinds by [faults] key, in the order of the compiled vector (the drawn ones draw
# in this order); the load change (plant overrides) is Faults' own
_KINDS: dict[str, type[Window]] = {c.name: c for c in sorted(
    (NoiseBurst, Spikes, Dropout, Stuck, Delay, Quantization, RateLimit, Valve),
    key=lambda c: c.index)}


def check_kinds(kinds: dict[str, type[Window]]) -> None:
    """Refuse fault descriptors whose index is not their name's place in the compiled
    vector (:data:`proxsmc.engine.record.FAULT_KINDS`) or whose slot is outside it."""
    for name, cls in kinds.items():
        if name not in FAULT_KINDS or cls.index != FAULT_KINDS.index(name):
            raise TypeError(f"fault '{name}': index {cls.index} is not its place in "
                            "proxsmc.engine.record.FAULT_KINDS")
        if cls.stage not in ("", "measurement", "actuator") or (
                (cls.law is None) != (cls.stage == "") or (cls.drawn and cls.law is not None)):
            raise TypeError(f"fault '{name}': a fault the loop applies declares its stage "
                            "('measurement' or 'actuator') and its compiled law; a drawn one "
                            "neither")
        if cls.slot is not None and not 2 * E.N_FKIND <= cls.slot[1] < E.N_FPARAM:
            raise TypeError(f"fault '{name}': slot {cls.slot} is outside the parameters of "
                            "the fault vector")


check_kinds(_KINDS)
E.install_faults([(c.index, c.stage, c.law) for c in _KINDS.values()])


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
                window = build(Window, {k: v.pop(k) for k in ("start", "duration") if k in v},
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
