"""Output-error refinement: simulate the plant under the measured input, minimize the
position error over the free parameters and each record's initial state.

The optimizer is scipy's ``least_squares`` (trust-region reflective, bounds on
every unknown, optional robust loss).  Unknowns are scaled to order one; the
Jacobian is a forward difference computed by the parallel open-loop kernel, one
row of parameters per column.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .model import Model

__all__ = ["Problem", "OutputErrorFit", "fit_output_error"]

FD_STEP = 1e-7  # forward-difference step, relative to the scaled unknown (order one)


@dataclass
class Problem:
    """Unknowns ``x = [theta, (q0, v0) of each record whose state is estimated]``, scaled:
    ``x = z * scale``."""

    model: Model
    experiments: list
    estimate_x0: list  # per record: True, or the given (q0, v0)
    nsub: int
    scale: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @property
    def n_theta(self) -> int:
        return len(self.model.free)

    def split(self, x):
        """(theta, [x0 of each record])."""
        p = self.n_theta
        theta = x[:p]
        x0s, j = [], p
        for est in self.estimate_x0:
            if est is True:
                x0s.append((x[j], x[j + 1]))
                j += 2
            else:
                x0s.append(tuple(est))
        return theta, x0s

    def x0_columns(self, i):
        """Column indices of record i's initial state (None when given)."""
        j = self.n_theta
        for k, est in enumerate(self.estimate_x0):
            if est is True:
                if k == i:
                    return j
                j += 2
        return None

    def simulate(self, x):
        theta, x0s = self.split(x)
        out, fails = [], 0
        for e, x0 in zip(self.experiments, x0s, strict=True):
            q, _, f = self.model.simulate(theta, e, x0, self.nsub)
            out.append(q)
            fails += abs(f)
        return out, fails

    def residual(self, z):
        sims, _ = self.simulate(z * self.scale)
        r = np.concatenate([s - e.q for s, e in zip(sims, self.experiments, strict=True)])
        return _finite(r, self.experiments)

    def jacobian(self, z):
        """d residual / d z by forward differences (steps away from the bounds)."""
        x = z * self.scale
        theta, x0s = self.split(x)
        p = self.n_theta
        blocks = []
        for i, (e, x0) in enumerate(zip(self.experiments, x0s, strict=True)):
            j0 = self.x0_columns(i)
            cols = list(range(p)) + ([j0, j0 + 1] if j0 is not None else [])
            h = np.array([FD_STEP * max(1.0, abs(z[c])) for c in cols])
            h = np.where(z[cols] + h > self.upper[cols], -h, h)
            th_rows = np.tile(theta, (len(cols) + 1, 1))
            x0_rows = np.tile(np.asarray(x0, dtype=float), (len(cols) + 1, 1))
            for k, c in enumerate(cols):
                step = h[k] * self.scale[c]
                if c < p:
                    th_rows[k + 1, c] += step
                else:
                    x0_rows[k + 1, c - j0] += step
            Q, _ = self.model.simulate_many(th_rows, x0_rows, e, self.nsub)
            Q = _finite(Q, [e])
            block = np.zeros((len(e), len(z)))
            block[:, cols] = ((Q[1:] - Q[0]) / h[:, None]).T
            blocks.append(block)
        return np.vstack(blocks)


def _finite(r, experiments):
    """A diverged simulation (NaN) as a large finite error, so the optimizer backs off."""
    if np.all(np.isfinite(r)):
        return r
    big = 1e3 * max(np.ptp(e.q) for e in experiments) + 1.0
    return np.where(np.isfinite(r), r, big)


@dataclass
class OutputErrorFit:
    x: np.ndarray
    z: np.ndarray
    residuals: list
    simulated: list
    jac: np.ndarray
    converged: bool
    message: str
    nfev: int
    njev: int
    integrator_failures: int


def fit_output_error(problem: Problem, z0, loss: str = "linear", max_nfev: int | None = 60,
                     f_scale: float = 1.0) -> OutputErrorFit:
    """Minimize the position error from the scaled start ``z0``."""
    lo = problem.lower
    hi = problem.upper
    z0 = np.clip(z0, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
    res = least_squares(problem.residual, z0, jac=problem.jacobian, bounds=(lo, hi),
                        method="trf", loss=loss, f_scale=f_scale, x_scale=1.0, xtol=1e-12,
                        ftol=1e-12, gtol=1e-12, max_nfev=max_nfev)
    x = res.x * problem.scale
    sims, fails = problem.simulate(x)
    resid = [e.q - s for s, e in zip(sims, problem.experiments, strict=True)]
    ok = res.status > 0 and fails == 0 and all(np.all(np.isfinite(s)) for s in sims)
    msg = res.message if fails == 0 else (f"{res.message}; the integrator did not converge "
                                          f"in {fails} sample periods at the result")
    return OutputErrorFit(x=x, z=res.x, residuals=resid, simulated=sims,
                          jac=problem.jacobian(res.x), converged=bool(ok), message=msg,
                          nfev=int(res.nfev), njev=int(res.njev or 0),
                          integrator_failures=int(fails))
