"""Plant equations ``q'' = f(q, q', t) + b(q, q', t) u``, each written once.

A plant law returns ``(f, b)`` at ``(q, v, t)`` in a given *mode*.  Modes
exist for plants whose equations switch on the state (the PMA switches its
damping between inflation and deflation on the sign of the contraction
velocity); :func:`plant_switch` returns the switching function whose sign
selects the mode, so that the integrator can locate the switch exactly.

Parameter vectors (float64 arrays; layouts fixed by the ``*_P`` index names):
"""

from __future__ import annotations

import math

from .._jit import bind, dispatch, jit

PMA, PENDULUM, MAGLEV, MSD = 0, 1, 2, 3
USER = -1

# PMA, eq. (24)-(26) in the stable form M x'' + B(P) x' + K(P) x = F(P) - M g
PMA_MASS, PMA_G, PMA_K0, PMA_K1, PMA_F0, PMA_F1, PMA_B0I, PMA_B1I, PMA_B0D, PMA_B1D = range(10)
# pendulum / single robot joint: q'' = -(g/l) sin q - c q' + u / (m l^2)
PEN_M, PEN_L, PEN_G, PEN_C = range(4)
# magnetic levitation, q = air gap below the magnet: q'' = g - (k/m) u / q^2, u = i^2
MAG_M, MAG_K, MAG_G = range(3)
# mass-spring-damper: m q'' + c q' + k q = u
MSD_M, MSD_C, MSD_K = range(3)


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
def pendulum_fb(q, v, p):
    """q'' = -(g/l) sin q - c q' + u/(m l^2)."""
    ell = p[PEN_L]
    return -(p[PEN_G] / ell) * math.sin(q) - p[PEN_C] * v, 1.0 / (p[PEN_M] * ell * ell)


@jit(inline=True)
def maglev_fb(q, v, p):
    """q'' = g - (k/m) u / q^2 with u = i^2 (b < 0: more current pulls the ball up)."""
    return p[MAG_G], -p[MAG_K] / (p[MAG_M] * q * q)


@jit(inline=True)
def msd_fb(q, v, p):
    """q'' = (-k q - c q' + u)/m."""
    m = p[MSD_M]
    return (-p[MSD_K] * q - p[MSD_C] * v) / m, 1.0 / m


@jit(inline=True)
def pma_switch(q, v, p):
    """The PMA's switching function: the contraction velocity (damping of inflation for
    x' >= 0, of deflation below)."""
    return v


FB_ARGS = "q, v, t, mode, p"  # what a plant's fb may take, in this order

# the tables over the plant types: empty here, filled from the registered plants by
# install_plants (proxsmc.plants registers the built-in ones on import)
plant_fb = dispatch(globals(), "plant_fb", "ptype, " + FB_ARGS, {}, "(math.nan, math.nan)",
                    "Registry dispatch: ``(f, b)`` of plant ``ptype`` in ``mode``.",
                    inline="constant")
plant_switch = dispatch(globals(), "plant_switch", "ptype, q, v, p", {}, "1.0",
                        "Switching function: its sign (>= 0 -> mode 1) selects the plant's "
                        "mode (1.0 for a plant without modes).", inline="always")
# a user's Python plant (ptype < 0, proxsmc.pyloop) may switch: its switches are located
plant_has_modes = dispatch(globals(), "plant_has_modes", "ptype", {}, "ptype < 0",
                           "Whether the plant's equations switch on the state (then switches "
                           "are located).", inline="always")
plant_linear = dispatch(globals(), "plant_linear", "ptype", {}, "False",
                        "Whether q'' = f + b u is affine in (q, q') within a mode at a held u "
                        "(the PMA, the mass-spring-damper): then the exact integrator applies "
                        "(laws.integrate.exact_step).", inline="always")


def install_plants(plants) -> None:
    """Build :func:`plant_fb`, :func:`plant_switch`, :func:`plant_has_modes` and
    :func:`plant_linear` from the registered plants: ``(code, fb, fb_args, switch, linear)``
    each (``fb_args`` the names of :data:`FB_ARGS` that ``fb`` takes; ``switch`` None for a
    plant without modes; the functions named as :func:`proxsmc._jit.bind` says).
    Called by :mod:`proxsmc.plants` for the built-in plants and when a plant registers."""
    ns = globals()
    fb, switch, modes, linear = {}, {}, {}, {}
    for code, f, args, sw, lin in plants:
        fb[code] = f"{bind(ns, f, 'fb', code)}({args})"
        if sw is not None:
            switch[code] = f"{bind(ns, sw, 'switch', code)}(q, v, p)"
            modes[code] = "True"
        if lin:
            linear[code] = "True"
    plant_fb.set_cases(fb)
    plant_switch.set_cases(switch)
    plant_has_modes.set_cases(modes)
    plant_linear.set_cases(linear)


@jit(inline=True)
def mode_of(s):
    return 1 if s >= 0.0 else 0
