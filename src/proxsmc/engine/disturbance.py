"""Additive disturbance ``d(t)`` of eq. (1), an acceleration in m/s^2 (rad/s^2 for joints)."""

from __future__ import annotations

import math

from .._jit import bind, dispatch, jit

NONE, CONSTANT, SINE, STEP = 0, 1, 2, 3
DYNAMIC = -2  # "read the kind from the vector": for kernels not specialized on the kind
# vector layout: [type, a0, a1, a2, a3]
D_TYPE, D_A0, D_A1, D_A2, D_A3 = range(5)
N_DPARAM = 5


@jit(inline=True)
def disturbance(t, dp):
    """d(t) of the kind the vector names (see :func:`disturbance_kind`)."""
    return disturbance_kind(dp[D_TYPE], t, dp)


@jit(inline=True)
def sine_phase(t, dp):
    """The sine's phase at t: 2 pi a1 t + a2 (shared by runs with one frequency and phase)."""
    return 2.0 * math.pi * dp[D_A1] * t + dp[D_A2]


@jit(inline=True)
def sine_value(s, dp):
    """The sine disturbance from s = sin(phase): a0 s + a3."""
    return dp[D_A0] * s + dp[D_A3]


DIST_ARGS = "t, dp"  # the signature of every disturbance's law

# filled from the registered disturbances by install_disturbances (proxsmc.disturbances)
disturbance_kind = dispatch(globals(), "disturbance_kind", "kind, " + DIST_ARGS, {}, "0.0",
                            "d(t) of the disturbance kind ``kind`` (none, or an unknown "
                            "kind: 0).")


def install_disturbances(kinds) -> None:
    """Build :func:`disturbance_kind` from the registered disturbances: ``(code, law)``
    each, ``law(t, dp)`` compiled (named as :func:`proxsmc._jit.bind` says)."""
    ns = globals()
    disturbance_kind.set_cases({code: f"{bind(ns, fn, 'dist', code)}({DIST_ARGS})"
                                for code, fn in kinds if fn is not None})


disturbance_at = dispatch(globals(), "disturbance_at", "kind, t, dp", {
    DYNAMIC: "disturbance_kind(dp[D_TYPE], t, dp)",
}, "disturbance_kind(kind, t, dp)",
    "d(t) for a kernel specialized on ``kind`` (a compile-time constant; DYNAMIC: the kind "
    "the vector names, the only way a user-defined disturbance is reached).")
