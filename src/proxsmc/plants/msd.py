"""The mass-spring-damper: its descriptor and its compiled equations."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .._jit import jit
from ..engine import plants as L
from ..params import param
from .base import Plant

# mass-spring-damper: m q'' + c q' + k q = u
MSD_M, MSD_C, MSD_K = range(3)


@jit(inline=True)
def msd_fb(q, v, p):
    """q'' = (-k q - c q' + u)/m."""
    m = p[MSD_M]
    return (-p[MSD_K] * q - p[MSD_C] * v) / m, 1.0 / m


@dataclass(frozen=True, kw_only=True)
class MassSpringDamper(Plant):
    """Linear mass-spring-damper: ``m q'' + c q' + k q = u`` (u a force in N, q in m)."""

    type_name: ClassVar[str] = "msd"
    ptype: ClassVar[int] = L.MSD
    layout: ClassVar[tuple[str, ...]] = ("m", "c", "k")
    fb_law = msd_fb
    fb_args = "q, v, p"
    linear = True
    c_model = "model_msd.c"
    units: ClassVar[dict[str, str]] = {"q": "m", "u": "N"}
    b_min_default: ClassVar[float] = 1e-9
    q_range: ClassVar[tuple[float, float]] = (-1.0, 1.0)

    m: float = param("kg", "mass", 1.0, lo=0.0, lo_open=True)
    c: float = param("N s/m", "damping", 2.0, lo=0.0)
    k: float = param("N/m", "stiffness", 20.0, lo=0.0)
    u_min: float = param("N", "lowest force", -100.0)
    u_max: float = param("N", "highest force", 100.0)
