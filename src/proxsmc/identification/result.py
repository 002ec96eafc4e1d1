"""The result of an identification and the files it writes."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from ..plants import Plant
from .data import IdentificationError

__all__ = ["FitResult", "RecordFit"]


FIT_MIN_PERCENT = 50.0  # a record fitted worse than this: a failed fit (nothing written)


@dataclass
class RecordFit:
    """One record's fit: its initial state ``x0`` (estimated or given), fit percentage,
    residual whiteness test, and the measured and simulated positions."""

    source: str
    sha256: str | None
    n: int
    T: float
    x0: tuple
    fit_percent: float
    whiteness: dict
    t: np.ndarray
    q: np.ndarray
    q_hat: np.ndarray
    role: str

    def to_dict(self) -> dict:
        return {"source": self.source, "sha256": self.sha256, "samples": self.n,
                "period_s": self.T, "q0": self.x0[0], "v0": self.x0[1],
                "fit_percent": self.fit_percent, "whiteness": self.whiteness}


@dataclass
class FitResult:
    """A fitted plant and what the data say about it.

    ``values``, ``se`` (inf: not identifiable), ``half_width`` (95 % interval
    ``values +- half_width``) and ``corr`` are in the order of ``free``, in the
    parameters' own units. ``records`` and ``validation`` hold each record's fit;
    ``warnings`` what a user must know (non-white residual, unidentifiable parameters,
    data that never leave one damping mode...). ``converged`` False: do not use it.
    """

    plant: Plant
    free: tuple
    values: np.ndarray
    se: np.ndarray
    half_width: np.ndarray
    corr: np.ndarray
    rank: int
    n_unknowns: int
    sigma: float
    records: list
    validation: list
    converged: bool
    message: str
    nfev: int
    elapsed_s: float
    loss: str
    equation_error: dict | None
    equation_error_note: str
    lower: np.ndarray
    upper: np.ndarray
    substeps: int
    warnings: list = field(default_factory=list)

    @property
    def failed_records(self) -> list:
        """Records (estimation and validation) the model explains worse than
        :data:`~proxsmc.identification.diagnostics.FIT_MIN_PERCENT`: a failed fit."""

        return [r for r in self.records + self.validation
                if not r.fit_percent >= FIT_MIN_PERCENT]

    @property
    def identifiable(self) -> bool:
        return bool(np.all(np.isfinite(self.se)))

    @property
    def interval(self) -> dict:
        """``{name: (low, high)}``, the 95 % confidence intervals."""
        return {n: (float(v - h), float(v + h))
                for n, v, h in zip(self.free, self.values, self.half_width, strict=True)}

    # -- text -------------------------------------------------------------------------
    def summary(self) -> str:
        units = _units(self.plant)
        lines = [f"proxsmc identify: {self.plant.type_name}, {len(self.free)} free parameters, "
                 f"{len(self.records)} record(s), "
                 f"{'converged' if self.converged else 'DID NOT CONVERGE'} "
                 f"({self.nfev} evaluations, {self.elapsed_s:.1f} s)"]
        lines.append(f"{'parameter':<10} {'value':>14} {'std. error':>11} {'95 % interval':>31}"
                     f"  unit")
        for n, v, s, h in zip(self.free, self.values, self.se, self.half_width, strict=True):
            ci = (f"[{v - h:.6g}, {v + h:.6g}]" if np.isfinite(s) else "not identifiable")
            lines.append(f"{n:<10} {v:>14.7g} {s:>11.3g} {ci:>31}  {units.get(n, '')}")
        for r in self.records + self.validation:
            w = r.whiteness
            wt = ("n/a (no noise)" if w["white"] is None else
                  f"{'white' if w['white'] else 'NOT white'} (p = {w['p_value']:.2g})")
            lines.append(f"{r.role:<10} {r.source}: fit {r.fit_percent:.3f} %, residual "
                         f"{'rms ' + format(w['rms'], '.3g')}, {wt}")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """What ``fit.json`` holds."""
        params = {}
        for i, n in enumerate(self.free):
            ok = bool(np.isfinite(self.se[i]))
            params[n] = {"value": float(self.values[i]), "se": _num(self.se[i]),
                         "ci95": [_num(self.values[i] - self.half_width[i]),
                                  _num(self.values[i] + self.half_width[i])],
                         "identifiable": ok, "bounds": [_num(self.lower[i]),
                                                        _num(self.upper[i])]}
        return {"converged": self.converged, "failed_fit": bool(self.failed_records),
                "message": self.message, "plant": _table(self),
                "free": list(self.free), "parameters": params,
                "correlation": [[_num(x) for x in row] for row in self.corr],
                "jacobian_rank": self.rank, "unknowns": self.n_unknowns,
                "residual_std": self.sigma, "loss": self.loss, "evaluations": self.nfev,
                "elapsed_s": self.elapsed_s, "substeps": self.substeps,
                "equation_error": self.equation_error,
                "equation_error_note": self.equation_error_note,
                "estimation": [r.to_dict() for r in self.records],
                "validation": [r.to_dict() for r in self.validation],
                "warnings": list(self.warnings)}

    def to_json(self) -> str:
        """``fit.json``'s text (NaN and infinities as null)."""
        from ..simulate import _jsonable

        return json.dumps(_jsonable(self.to_dict()), indent=2, allow_nan=False)

    def to_toml(self) -> str:
        """``identified.toml``: a ``[plant]`` table with every parameter."""
        from ..scenario import to_toml

        head = [f"# identified by proxsmc identify from "
                f"{', '.join(r.source for r in self.records)}"]
        for r in self.records + self.validation:
            head.append(f"#   {r.role} {r.source}: fit {r.fit_percent:.3f} %")
        head += [f"# warning: {w}" for w in self.warnings]  # e.g. values the data do not fix
        head.append("# usable as the [plant] or the [model] table of a scenario")
        return "\n".join(head) + "\n" + to_toml({"plant": _table(self)})

    # -- files ------------------------------------------------------------------------
    def write(self, out, figure: bool = True, force: bool = False) -> list:
        """Write ``identified.toml``, ``fit.json`` and ``fit.png`` into folder ``out``;
        refused for a fit that did not converge, and (unless ``force``) for a failed fit
        (:attr:`failed_records`)."""
        from pathlib import Path

        from ..simulate import atomic_write

        if not self.converged:
            raise IdentificationError(f"the fit did not converge ({self.message}); nothing "
                                      f"written")
        if self.failed_records and not force:
            raise IdentificationError(self.failed_text() + "; nothing written (--force "
                                      "writes it anyway)")
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        toml, doc = self.to_toml(), self.to_json()
        atomic_write(out / "identified.toml", lambda fh: fh.write(toml))
        atomic_write(out / "fit.json", lambda fh: fh.write(doc + "\n"))
        written = [out / "identified.toml", out / "fit.json"]
        if figure:
            from .figure import plot_fit

            plot_fit(self, out / "fit.png")
            written.append(out / "fit.png")
        return written

    def failed_text(self) -> str:
        """One line on the failed records (empty when none)."""

        bad = self.failed_records
        if not bad:
            return ""
        worst = min(bad, key=lambda r: r.fit_percent if r.fit_percent == r.fit_percent
                    else -math.inf)
        return (f"a failed fit: the model explains {worst.fit_percent:.1f} % of {worst.source} "
                f"(at least {FIT_MIN_PERCENT:g} % expected"
                + (f"; {len(bad)} records below" if len(bad) > 1 else "")
                + "): check the plant type, the units and the records")

    def plot(self, path=None):
        from .figure import plot_fit

        return plot_fit(self, path)


def _table(res: FitResult) -> dict:
    d = res.plant.to_dict()
    return {k: v for k, v in d.items() if v is not None and not callable(v)}


def _units(plant) -> dict:
    import dataclasses

    return {f.name: f.metadata.get("unit", "") for f in dataclasses.fields(plant)}


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None
