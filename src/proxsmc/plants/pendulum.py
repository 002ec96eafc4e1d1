"""A pendulum / single robot joint: its descriptor and its compiled equations."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from .._jit import jit
from ..engine import plants as L
from ..params import param
from .base import Plant

# pendulum / single robot joint: q'' = -(g/l) sin q - c q' + u / (m l^2)
PEN_M, PEN_L, PEN_G, PEN_C = range(4)


@jit(inline=True)
def pendulum_fb(q, v, p):
    """q'' = -(g/l) sin q - c q' + u/(m l^2)."""
    ell = p[PEN_L]
    return -(p[PEN_G] / ell) * math.sin(q) - p[PEN_C] * v, 1.0 / (p[PEN_M] * ell * ell)


@dataclass(frozen=True, kw_only=True)
class Pendulum(Plant):
    """Single robot joint / pendulum: ``q'' = -(g/l) sin q - c q' + u / (m l^2)``.

    ``q`` in rad (0 hanging down), ``u`` the joint torque in N m.
    """

    type_name: ClassVar[str] = "pendulum"
    ptype: ClassVar[int] = L.PENDULUM
    layout: ClassVar[tuple[str, ...]] = ("m", "l", "g", "c")
    fb_law = pendulum_fb
    fb_args = "q, v, p"
    c_model = "model_pendulum.c"
    units: ClassVar[dict[str, str]] = {"q": "rad", "u": "N m"}
    b_min_default: ClassVar[float] = 1e-6
    q_range: ClassVar[tuple[float, float]] = (-4 * math.pi, 4 * math.pi)

    m: float = param("kg", "point mass at the tip", 1.0, lo=0.0, lo_open=True)
    l: float = param("m", "length", 0.5, lo=0.0, lo_open=True)  # noqa: E741
    g: float = param("m/s^2", "gravitational acceleration", 9.81, lo=0.0)
    c: float = param("1/s", "viscous damping per unit inertia", 0.1, lo=0.0)
    u_min: float = param("N m", "lowest torque", -20.0)
    u_max: float = param("N m", "highest torque", 20.0)
