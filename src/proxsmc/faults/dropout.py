"""Lost samples (a NaN measurement), drawn beforehand into the measurement noise: its
descriptor (its draw is its law)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..engine import record as E
from ..params import param
from .base import Window


@dataclass(frozen=True, kw_only=True)
class Dropout(Window):
    """Lost samples: the measurement is NaN with ``probability`` at each sample."""

    name = "dropout"
    index = E.F_DROP
    drawn = True

    probability: float = param("-", "share of samples lost in the window", 1.0, lo=0.0, hi=1.0)

    def draw(self, rng, t, out):
        m = self.mask(t) & (rng.random(len(t)) < self.probability)
        out[:, m] = np.nan
