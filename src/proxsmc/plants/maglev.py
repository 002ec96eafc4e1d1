"""Magnetic levitation: its descriptor and its compiled equations."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .._jit import jit
from ..engine import plants as L
from ..params import param
from .base import Plant

# magnetic levitation, q = air gap below the magnet: q'' = g - (k/m) u / q^2, u = i^2
MAG_M, MAG_K, MAG_G = range(3)


@jit(inline=True)
def maglev_fb(q, v, p):
    """q'' = g - (k/m) u / q^2 with u = i^2 (b < 0: more current pulls the ball up)."""
    return p[MAG_G], -p[MAG_K] / (p[MAG_M] * q * q)


@dataclass(frozen=True, kw_only=True)
class MagLev(Plant):
    """Magnetic levitation ball below an electromagnet: ``q'' = g - (k/m) u / q^2``.

    ``q`` is the air gap in m (positive downwards), the input ``u = i^2`` the
    squared coil current in A^2; ``b = -k / (m q^2)`` is negative and depends
    on the state. Open loop unstable.
    """

    type_name: ClassVar[str] = "maglev"
    ptype: ClassVar[int] = L.MAGLEV
    layout: ClassVar[tuple[str, ...]] = ("m", "k", "g")
    fb_law = maglev_fb
    fb_args = "q, v, p"
    c_model = "model_maglev.c"
    units: ClassVar[dict[str, str]] = {"q": "m", "u": "A^2"}
    b_sign: ClassVar[float] = -1.0
    b_min_default: ClassVar[float] = 0.1
    q_range: ClassVar[tuple[float, float]] = (0.0005, 0.05)

    m: float = param("kg", "ball mass", 0.05, lo=0.0, lo_open=True)
    k: float = param("N m^2/A^2", "magnetic force constant (F = k i^2 / q^2)", 1e-4,
                     lo=0.0, lo_open=True)
    g: float = param("m/s^2", "gravitational acceleration", 9.81, lo=0.0)
    u_min: float = param("A^2", "lowest squared current", 0.0, lo=0.0)
    u_max: float = param("A^2", "highest squared current", 4.0, lo=0.0)
