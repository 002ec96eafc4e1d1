"""Independent oracles shared by the tests (not part of the package)."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp


def radau_replay(plant, result, disturbance=None, rtol=1e-10, atol=1e-12):
    """Integrate the plant with scipy's Radau interval by interval on the logged held inputs.

    The vector field is the plant's own ``fb`` with the mode chosen from the state
    at each evaluation (the true switching field), plus ``disturbance(t)``.
    """
    t = result["t"]
    u = result["u"]
    x = np.array([result["q"][0], result["qdot"][0]])
    out = np.empty((len(t), 2))
    out[0] = x
    d = disturbance or (lambda s: 0.0)
    for k in range(len(t) - 1):
        uk = u[k]

        def rhs(s, y, uk=uk):
            f, b = plant.fb(y[0], y[1], s)
            return [y[1], f + b * uk + d(s)]

        sol = solve_ivp(rhs, (t[k], t[k + 1]), x, method="Radau", rtol=rtol, atol=atol)
        x = sol.y[:, -1]
        out[k + 1] = x
    return out
