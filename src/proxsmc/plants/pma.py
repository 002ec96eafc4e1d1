"""The pneumatic muscle (PMA): Reynolds et al.'s three-element model, eq. (24)-(26) of the
paper, its descriptor and its compiled equations."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .._jit import jit
from ..engine import plants as L
from ..params import param
from .base import Plant

# PMA, eq. (24)-(26) in the stable form M x'' + B(P) x' + K(P) x = F(P) - M g
PMA_MASS, PMA_G, PMA_K0, PMA_K1, PMA_F0, PMA_F1, PMA_B0I, PMA_B1I, PMA_B0D, PMA_B1D = range(10)


@jit(inline=True)
def pma_fb(q, v, mode, p):
    """Eq. (26): f = (F0 - M g - B0 x' - K0 x)/M, b = (F1 - B1 x' - K1 x)/M.

    ``mode`` 1 (x' >= 0, contracting/inflating) uses B0i, B1i; 0 uses B0d, B1d.
    """
    m = p[PMA_MASS]
    # both sets loaded, then selected: no branch, so a lockstep kernel vectorizes it
    b0i = p[PMA_B0I]
    b1i = p[PMA_B1I]
    b0d = p[PMA_B0D]
    b1d = p[PMA_B1D]
    b0 = b0i if mode == 1 else b0d
    b1 = b1i if mode == 1 else b1d
    f = (p[PMA_F0] - m * p[PMA_G] - b0 * v - p[PMA_K0] * q) / m
    b = (p[PMA_F1] - b1 * v - p[PMA_K1] * q) / m
    return f, b


@jit(inline=True)
def pma_switch(q, v, p):
    """The PMA's switching function: the contraction velocity (damping of inflation for
    x' >= 0, of deflation below)."""
    return v


PMA_PRESETS: dict[str, dict[str, float]] = {
    # Reynolds et al. 2003 via Lilly & Quesada 2004, converted to SI lengths (REFERENCE 4)
    "reynolds2003": dict(K0=5710.0, K1=30.7, F0=179.2, F1=1.39, B0i=1010.0, B1i=6.91,
                         B0d=600.0, B1d=-0.803, u_min=207.0, u_max=621.0),
}


@dataclass(frozen=True, kw_only=True)
class PMA(Plant):
    """Pneumatic muscle, Reynolds three-element model, eq. (24)-(26), stable form.

    ``M x'' + B(P) x' + K(P) x = F(P) - M g`` with ``K = K0 + K1 P``,
    ``F = F0 + F1 P``, ``B = B0i + B1i P`` while ``x' >= 0`` (contracting,
    inflation) and ``B0d + B1d P`` while ``x' < 0`` (deflation). ``x`` is the
    contraction in m (0 = fully deflated), the input ``P`` the pressure in kPa.
    Coefficients have no defaults: take them from a preset
    (``PMA.from_preset("reynolds2003", mass=10.0)``) or give them all.
    """

    type_name: ClassVar[str] = "pma"
    ptype: ClassVar[int] = L.PMA
    layout: ClassVar[tuple[str, ...]] = ("mass", "g", "K0", "K1", "F0", "F1", "B0i", "B1i",
                                         "B0d", "B1d")
    fb_law = pma_fb
    fb_args = "q, v, mode, p"
    switch_law = pma_switch
    linear = True
    c_model = "model_pma.c"
    presets: ClassVar[dict[str, dict[str, float]]] = PMA_PRESETS
    units: ClassVar[dict[str, str]] = {"q": "m", "u": "kPa"}
    b_sign: ClassVar[float] = 1.0
    b_min_default: ClassVar[float] = 2e-3
    q_range: ClassVar[tuple[float, float]] = (0.0, 0.06)

    mass: float = param("kg", "moving (hanging) mass M", lo=0.0, lo_open=True)
    K0: float = param("N/m", "spring coefficient, constant part")
    K1: float = param("N/(m kPa)", "spring coefficient, pressure slope")
    F0: float = param("N", "contractile force, constant part")
    F1: float = param("N/kPa", "contractile force, pressure slope")
    B0i: float = param("N s/m", "damping while inflating (x' >= 0), constant part")
    B1i: float = param("N s/(m kPa)", "damping while inflating, pressure slope")
    B0d: float = param("N s/m", "damping while deflating (x' < 0), constant part")
    B1d: float = param("N s/(m kPa)", "damping while deflating, pressure slope")
    g: float = param("m/s^2", "gravitational acceleration", 9.81, lo=0.0)
    u_min: float = param("kPa", "lowest pressure", 207.0)
    u_max: float = param("kPa", "highest pressure", 621.0)

    @classmethod
    def from_preset(cls, preset: str = "reynolds2003", **overrides) -> PMA:
        """The PMA of a preset (default Reynolds et al. 2003), with ``overrides``."""
        return super().from_preset(preset, **overrides)

    def static_contraction(self, P: float) -> float:
        """Equilibrium contraction at pressure P [kPa]: x = (F - M g) / K [m]."""
        return (self.F0 + self.F1 * P - self.mass * self.g) / (self.K0 + self.K1 * P)

    def reachable_band(self) -> tuple[float, float]:
        """Static contractions at u_min and u_max [m]: where references must stay."""
        a, b = self.static_contraction(self.u_min), self.static_contraction(self.u_max)
        return min(a, b), max(a, b)

    def operating_range(self) -> tuple[float, float]:
        return self.reachable_band()
