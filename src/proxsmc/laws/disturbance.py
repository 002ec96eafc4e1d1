"""Additive disturbance ``d(t)`` of eq. (1), an acceleration in m/s^2 (rad/s^2 for joints)."""

from __future__ import annotations

import math

from .._jit import dispatch, jit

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


disturbance_kind = dispatch(globals(), "disturbance_kind", "kind, t, dp", {
    CONSTANT: "dp[D_A0]",
    SINE: "sine_value(math.sin(sine_phase(t, dp)), dp)",
    STEP: "dp[D_A2] if t >= dp[D_A0] else dp[D_A1]",
}, "0.0", "d(t). constant: a0; sine: a0 sin(2 pi a1 t + a2) + a3; step: a1 before t = a0, "
   "a2 after; none (or an unknown kind): 0.")

disturbance_at = dispatch(globals(), "disturbance_at", "kind, t, dp", {
    DYNAMIC: "disturbance_kind(dp[D_TYPE], t, dp)",
}, "disturbance_kind(kind, t, dp)",
    "d(t) for a kernel specialized on ``kind`` (a compile-time constant; DYNAMIC: the kind "
    "the vector names, the only way a user-defined disturbance is reached).")
