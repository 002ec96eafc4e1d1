"""Plant equations ``q'' = f(q, q', t) + b(q, q', t) u``, each written once.

A plant law returns ``(f, b)`` at ``(q, v, t)`` in a given *mode*.  Modes
exist for plants whose equations switch on the state (the PMA switches its
damping between inflation and deflation on the sign of the contraction
velocity); :func:`plant_switch` returns the switching function whose sign
selects the mode, so that the integrator can locate the switch exactly.

The plants' own equations live with their descriptors (:mod:`proxsmc.plants`, a module
each); this module holds their codes and the tables the registered plants fill.
"""

from __future__ import annotations

import math  # noqa: F401  (the tables' cases and defaults use it)

from .._jit import bind, dispatch, jit

PMA, PENDULUM, MAGLEV, MSD = 0, 1, 2, 3
USER = -1

FB_ARGS = "q, v, t, mode, p"  # what a plant's fb may take, in this order

# the tables over the plant types: empty here, filled from the registered plants by
# install_plants (proxsmc.plants registers the built-in ones on import)
plant_fb = dispatch(globals(), "plant_fb", "ptype, " + FB_ARGS, {}, "(math.nan, math.nan)",
                    "Registry dispatch: ``(f, b)`` of plant ``ptype`` in ``mode``.",
                    inline="constant")
plant_switch = dispatch(globals(), "plant_switch", "ptype, q, v, p", {}, "1.0",
                        "Switching function: its sign (>= 0 -> mode 1) selects the plant's "
                        "mode (1.0 for a plant without modes).", inline="always")
# a user's Python plant (ptype < 0, proxsmc.engine.pyloop) may switch: its switches are located
plant_has_modes = dispatch(globals(), "plant_has_modes", "ptype", {}, "ptype < 0",
                           "Whether the plant's equations switch on the state (then switches "
                           "are located).", inline="always")
plant_linear = dispatch(globals(), "plant_linear", "ptype", {}, "False",
                        "Whether q'' = f + b u is affine in (q, q') within a mode at a held u "
                        "(the PMA, the mass-spring-damper): then the exact integrator applies "
                        "(engine.integrate.exact_step).", inline="always")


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
