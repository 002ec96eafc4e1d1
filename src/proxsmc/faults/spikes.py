"""Single-sample outliers on the position, Poisson in time, drawn beforehand into the
measurement noise: its descriptor (its draw is its law)."""

from __future__ import annotations

from dataclasses import dataclass

from ..engine import record as E
from ..params import param
from .base import Window


@dataclass(frozen=True, kw_only=True)
class Spikes(Window):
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
