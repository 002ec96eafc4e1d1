"""Output-error refinement: simulate the plant under the measured input, minimize the
position error over the free parameters and each record's initial state.

The optimizer is scipy's ``least_squares`` (trust-region reflective, bounds on
every unknown, optional robust loss).  Unknowns are scaled to order one; the
Jacobian is a forward difference computed by the parallel open-loop kernel, one
row of parameters per column; the one at the optimum, from which the covariance
and the rank come, is a central difference (about 1e-10 relative instead of 1e-7,
well below the rank threshold).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .model import Model

__all__ = ["Problem", "OutputErrorFit", "fit_output_error", "FitProgress"]

FD_STEP = 1e-7  # forward-difference step, relative to the scaled unknown (order one)
FD_STEP_CENTRAL = 1e-5  # central-difference step at the optimum (error ~ h^2 + eps / h)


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

    def jacobian(self, z, central: bool = False):
        """d residual / d z by finite differences: forward during the fit, central
        (error O(h^2)) at the optimum for the statistics; one-sided next to a bound."""
        theta, x0s = self.split(z * self.scale)
        p = self.n_theta
        blocks = []
        for i, (e, x0) in enumerate(zip(self.experiments, x0s, strict=True)):
            j0 = self.x0_columns(i)
            cols = list(range(p)) + ([j0, j0 + 1] if j0 is not None else [])
            offsets = self._offsets(z, cols, central)
            rows = [(None, 0.0)] + [(c, d) for c, ab in zip(cols, offsets, strict=True)
                                    for d in ab if d != 0.0]
            th_rows = np.tile(theta, (len(rows), 1))
            x0_rows = np.tile(np.asarray(x0, dtype=float), (len(rows), 1))
            for k, (c, d) in enumerate(rows[1:], start=1):
                if c < p:
                    th_rows[k, c] += d * self.scale[c]
                else:
                    x0_rows[k, c - j0] += d * self.scale[c]
            Q, _ = self.model.simulate_many(th_rows, x0_rows, e, self.nsub)
            Q = _finite(Q, [e])
            at = {row: k for k, row in enumerate(rows)}
            block = np.zeros((len(e), len(z)))
            for c, (a, b) in zip(cols, offsets, strict=True):
                qa, qb = (Q[at[(c, d)] if d != 0.0 else 0] for d in (a, b))
                block[:, c] = (qb - qa) / (b - a)
            blocks.append(block)
        return np.vstack(blocks)

    def _offsets(self, z, cols, central):
        """Per column the two points ``(a, b)`` of its difference quotient, in z."""
        out = []
        for c in cols:
            h = (FD_STEP_CENTRAL if central else FD_STEP) * max(1.0, abs(z[c]))
            up, down = z[c] + h <= self.upper[c], z[c] - h >= self.lower[c]
            if central and up and down:
                out.append((-h, h))
            else:
                out.append((0.0, h) if up else (0.0, -h))
        return out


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


class FitProgress:
    """``identify: 12 evaluations, 11 Jacobians (at most 60 evaluations), cost 1.2e-06, 00:34``
    on stderr: in place on a terminal, else one line every ``every`` seconds (a short fit
    prints nothing); ``close()`` ends the line."""

    def __init__(self, max_nfev: int | None, stream=None, every: float = 10.0):
        self.max_nfev, self.every = max_nfev, every
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.last = self.t0
        self.nfev = self.njev = 0
        self.cost = float("nan")
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.open = False

    def __call__(self, kind: str, cost: float | None = None) -> None:
        if kind == "residual":
            self.nfev += 1
            self.cost = self.cost if cost is None else cost
        else:
            self.njev += 1
        now = time.perf_counter()
        if now - self.last < (0.5 if self.tty else self.every):
            return
        self.last = now
        from ..batch.progress import _clock

        most = f" (at most {self.max_nfev} evaluations)" if self.max_nfev else ""
        line = (f"identify: {self.nfev} evaluations, {self.njev} Jacobians{most}, cost "
                f"{self.cost:.4g}, {_clock(now - self.t0)}  ")
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()
        self.open = self.tty

    def close(self) -> None:
        if self.open:
            self.stream.write("\n")
            self.stream.flush()
            self.open = False


def fit_output_error(problem: Problem, z0, loss: str = "linear", max_nfev: int | None = 60,
                     f_scale: float = 1.0, progress=None) -> OutputErrorFit:
    """Minimize the position error from the scaled start ``z0``; ``progress(kind, cost)``
    (e.g. a :class:`FitProgress`) after every residual (``kind = "residual"``) and
    Jacobian (``"jacobian"``) evaluation."""
    lo = problem.lower
    hi = problem.upper
    if not np.all(np.isfinite(z0)):
        from .data import IdentificationError

        raise IdentificationError("the fit's starting point is not finite (the data's scale "
                                  "overflows the plant's parameters?); check the records' "
                                  "units and --start")
    z0 = np.clip(z0, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
    fun, jac = problem.residual, problem.jacobian
    if progress is not None:
        def fun(z):
            r = problem.residual(z)
            progress("residual", 0.5 * float(r @ r))
            return r

        def jac(z):
            j = problem.jacobian(z)
            progress("jacobian")
            return j
    res = least_squares(fun, z0, jac=jac, bounds=(lo, hi),
                        method="trf", loss=loss, f_scale=f_scale, x_scale=1.0, xtol=1e-12,
                        ftol=1e-12, gtol=1e-12, max_nfev=max_nfev)
    x = res.x * problem.scale
    sims, fails = problem.simulate(x)
    resid = [e.q - s for s, e in zip(sims, problem.experiments, strict=True)]
    ok = res.status > 0 and fails == 0 and all(np.all(np.isfinite(s)) for s in sims)
    msg = res.message if fails == 0 else (f"{res.message}; the integrator did not converge "
                                          f"in {fails} sample periods at the result")
    return OutputErrorFit(x=x, z=res.x, residuals=resid, simulated=sims,
                          jac=problem.jacobian(res.x, central=True), converged=bool(ok),
                          message=msg,
                          nfev=int(res.nfev), njev=int(res.njev or 0),
                          integrator_failures=int(fails))
