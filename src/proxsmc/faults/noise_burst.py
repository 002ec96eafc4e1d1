"""Extra white Gaussian measurement noise in a window, drawn beforehand into the
measurement noise: its descriptor (its draw is its law)."""

from __future__ import annotations

from dataclasses import dataclass

from ..engine import record as E
from ..params import param
from .base import Window


@dataclass(frozen=True, kw_only=True)
class NoiseBurst(Window):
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
