"""A run prepared and executed: the arrays the kernel reads, and one call of it.

:func:`prepare` validates a run's pieces and resolves its defaults (the integrator from the
plant's stiffness); :func:`execute` runs the lockstep kernel of :mod:`proxsmc.engine.lockstep`
with one lane, compiled or interpreted (:mod:`proxsmc.engine.tier`).  Below the scenario layer:
nothing here reads a scenario file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..controllers import Controller
from ..disturbances import Disturbance, NoDisturbance
from ..faults import Faults
from ..params import ParameterError, finite_number
from ..plants import Plant
from ..references import Reference
from ..result import SimulationResult
from ..sensors import Sensor
from . import record as E
from .controllers import SIGNALS, X_EST

__all__ = ["Run", "prepare", "execute", "kernel_key", "metrics_of", "result_from",
           "exact_allowed", "MAX_SAMPLES"]


@dataclass
class Run:
    """A fully prepared run: the arrays the kernel reads (for simulate, sweep, analysis)."""

    plant: Plant
    model: Plant
    controller: Controller
    reference: Reference
    disturbance: Disturbance
    sensor: Sensor
    duration: float
    q0: float
    qdot0: float
    substeps: int
    settle_band: float
    N: int
    faults: Faults = field(default_factory=Faults)
    integrator: str = "radau"  # the resolved method: "exact", "rk4" or "radau"

    @property
    def T(self) -> float:
        return self.controller.T

    @property
    def compiled(self) -> bool:
        return self.plant.compiled and self.model.compiled and self.disturbance.compiled

    def times(self) -> np.ndarray:
        return np.arange(self.N + 1) * self.T

    def ref_array(self) -> np.ndarray:
        """(3, N+1): qd, qd', qd'' on the sample grid (not kept: a sweep holds many runs)."""
        qd, qdd, qddd = self.reference.evaluate(self.times())
        return np.ascontiguousarray(np.stack([qd, qdd, qddd]), dtype=np.float64)

    def metric_params(self) -> np.ndarray:
        sp = self.reference.setpoint()
        if sp is None:
            return np.array([math.nan, 0.0, self.settle_band])
        return np.array([sp, sp - self.q0, self.settle_band])

    def arrays(self) -> dict[str, Any]:
        noise = self.faults.noise(self.sensor.noise(self.N + 1), self.times())
        return dict(pp=self.plant.to_array(), mp=self.model.to_array(),
                    cp=self.controller.to_array(), dp=self.disturbance.to_array(),
                    sp=self.sensor.to_array(self.T),
                    ref=self.ref_array(), noise=noise, met_par=self.metric_params(),
                    fp=self.faults.vector(), pp_load=self.faults.load_plant(self.plant).to_array())

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario: every table with its defaults filled in."""
        plant = self.plant.to_dict()
        model = self.model.to_dict()
        out = {"plant": plant}
        if model["type"] != plant["type"]:
            out["model"] = model  # another plant type: every key, or defaults would creep in
        else:
            diff = {k: v for k, v in model.items() if plant.get(k) != v}
            if diff:
                out["model"] = diff
        out["controller"] = self.controller.to_dict()
        out["reference"] = self.reference.to_dict()
        out["simulation"] = {"duration": self.duration, "q0": self.q0, "qdot0": self.qdot0,
                             "substeps": self.substeps, "integrator": self.integrator,
                             "settle_band": self.settle_band}
        if not isinstance(self.disturbance, NoDisturbance):
            out["disturbance"] = self.disturbance.to_dict()
        out["sensor"] = self.sensor.to_dict()
        if self.faults.items or self.faults.load_change:
            out["faults"] = self.faults.to_dict()
        return out


MAX_SAMPLES = 10**8  # samples per run: beyond, the arrays of one run do not fit in memory


def prepare(plant: Plant, controller: Controller, reference: Reference, *, duration: float,
            q0: float | None = None, qdot0: float = 0.0, disturbance: Disturbance | None = None,
            sensor: Sensor | None = None, substeps: int | None = None,
            settle_band: float = 0.02, faults: Faults | None = None,
            integrator: str = "auto") -> Run:
    """Validate a run's pieces and resolve defaults (exact model, q0 on the reference, the
    integrator and its substeps from the plant's stiffness: see
    :meth:`proxsmc.plants.Plant.choose_integrator`)."""
    if not isinstance(plant, Plant):
        raise ParameterError(f"plant must be a Plant, got {type(plant).__name__}")
    if not isinstance(controller, Controller):
        raise ParameterError(f"controller must be a Controller, got {type(controller).__name__}")
    if not isinstance(reference, Reference):
        raise ParameterError(f"reference must be a Reference, got {type(reference).__name__}")
    if controller.model is None:
        controller = controller.with_model(plant)
    disturbance = disturbance if disturbance is not None else NoDisturbance()
    sensor = sensor if sensor is not None else Sensor()
    if not isinstance(disturbance, Disturbance):
        raise ParameterError(f"disturbance must be a Disturbance, got "
                             f"{type(disturbance).__name__}")
    if not isinstance(sensor, Sensor):
        raise ParameterError(f"sensor must be a Sensor, got {type(sensor).__name__}")
    for name, value in (("duration", duration), ("qdot0", qdot0), ("settle_band", settle_band)):
        if not finite_number(value):
            raise ParameterError(f"simulation.{name} must be a finite number, got {value!r}")
    if duration <= 0:
        raise ParameterError(f"simulation.duration must be > 0 s, got {duration!r}")
    if not 0 < settle_band < 1:
        raise ParameterError(f"simulation.settle_band must be in (0, 1), got {settle_band!r}")
    T = controller.T
    sensor.check_period(T)
    ratio = duration / T
    if not math.isfinite(ratio) or ratio > MAX_SAMPLES:
        raise ParameterError(f"simulation.duration ({duration!r} s) is {ratio:.3g} sample "
                             f"periods T = {T:.6g} s; a run has at most {MAX_SAMPLES:.0e}")
    N = int(round(ratio))
    if N < 1 or abs(N * T - duration) > 1e-9 * duration:
        raise ParameterError(f"simulation.duration ({duration!r} s) must be a whole number of "
                             f"sample periods T = {T:.6g} s")
    if q0 is None:
        q0 = float(reference.evaluate(np.array([0.0]))[0][0])
    if not finite_number(q0):
        raise ParameterError(f"simulation.q0 must be a finite number, got {q0!r}")
    if substeps is not None and (isinstance(substeps, bool) or not isinstance(substeps, int)
                                 or substeps < 1):
        raise ParameterError(f"simulation.substeps must be a positive integer, got {substeps!r}")
    if faults is not None and not isinstance(faults, Faults):
        raise ParameterError(f"faults must be a Faults schedule, got {type(faults).__name__}")
    method, substeps = plant.choose_integrator(T, float(q0), float(qdot0), integrator, substeps,
                                               exact=exact_allowed(disturbance))
    qd = reference.evaluate(np.arange(N + 1) * T)[0]
    bad = plant.check_range(qd)
    if bad is not None:
        import warnings

        from ..params import RangeWarning

        unit = plant.units["q"]
        warnings.warn(f"reference spans [{np.min(qd):.6g}, {np.max(qd):.6g}] {unit}, outside the "
                      f"plant's operating range [{bad[0]:.6g}, {bad[1]:.6g}] {unit}",
                      RangeWarning, stacklevel=3)
    return Run(plant=plant, model=controller.model, controller=controller, reference=reference,
               disturbance=disturbance, sensor=sensor, duration=float(duration), q0=float(q0),
               qdot0=float(qdot0), substeps=int(substeps), settle_band=float(settle_band), N=N,
               faults=faults if faults is not None else Faults(), integrator=method)


def exact_allowed(disturbance: Disturbance) -> bool:
    """Whether a run allows the exact step: a disturbance whose forced response it has in
    closed form (its descriptor's ``exact``: proxsmc's own kinds; behind a valve lag it steps
    Radau, see :func:`proxsmc.engine.integrate.radau_by_radius`)."""
    return type(disturbance).exact


def kernel_key(run: Run, noise: np.ndarray):
    """The compile-time choices of ``run``'s kernel (see :mod:`proxsmc.engine.specialize`)."""
    from ..controllers import law_source_hash
    from ..disturbances import disturbance_source_hash
    from ..plants import plant_source_hash
    from .integrate import METHODS
    from .specialize import KernelKey

    fp = run.faults.vector()
    return KernelKey(ptype=run.plant.ptype, mtype=run.model.ptype, ctype=run.controller.ctype,
                     dtype=int(run.disturbance.to_array()[0]), method=METHODS[run.integrator],
                     vel=run.sensor.mode, noise=bool(noise.shape[1]),
                     faults=E.any_fault(fp),
                     est=int(run.controller.to_array()[X_EST]),
                     source=_sources(law_source_hash(type(run.controller)),
                                     plant_source_hash(type(run.plant)),
                                     plant_source_hash(type(run.model)),
                                     disturbance_source_hash(type(run.disturbance))))


def _sources(*hashes: str) -> str:
    """One key of the hashes of a run's components registered at run time ("": none)."""
    import hashlib

    parts = [h for h in hashes if h]
    if not parts:
        return ""
    return hashlib.sha256(":".join(hashes).encode()).hexdigest()[:12]


def execute(run: Run, record: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Run the kernel of one prepared run; returns (trajectory (N+1, n_col), metrics)."""
    a = run.arrays()
    traj = np.empty((1 if record else 0, E.N_COL, run.N + 1))
    met = np.empty((1, E.N_MET))
    key = kernel_key(run, a["noise"])
    if run.compiled:
        from .specialize import runner

        fn = runner(key, run.integrator, lanes=1, N=run.N, nsub=run.substeps)
        kind = key.kind()
    else:
        from .pyloop import python_kernel, user_kind

        fn = python_kernel(run, key)
        kind = user_kind(run, key)
    x0 = np.array([[run.q0, run.qdot0]])
    ulim = np.array([[run.plant.u_min, run.plant.u_max]])
    fn(kind, a["pp"][None], a["mp"][None], a["cp"][None], a["dp"][None], a["sp"][None],
       a["ref"][None], x0, run.T, run.N, run.substeps, a["noise"][None], ulim,
       a["met_par"][None], a["fp"][None], a["pp_load"][None], traj, met)
    return (traj[0].T if record else np.empty((0, E.N_COL))), met[0]


def metrics_of(run: Run, data: dict[str, np.ndarray]) -> dict[str, float]:
    """The metrics of a trajectory recorded elsewhere (a Gym rollout, a measured run) for
    ``run``'s reference and limits: ``data`` holds ``q``, ``qd``, ``u`` and the controller
    signals (:data:`proxsmc.SIGNALS`; missing ones count as NaN), k = 0..N."""
    n = len(data["q"])
    sig = np.full((n, len(SIGNALS)), np.nan)
    for i, name in enumerate(SIGNALS):
        if name in data:
            sig[:, i] = data[name]
    for name in ("b_clamped", "invalid"):
        if name not in data:
            sig[:, SIGNALS.index(name)] = 0.0
    met = np.empty(E.N_MET)
    f = np.ascontiguousarray
    E.trajectory_metrics(f(data["q"], dtype=float), f(data["qd"], dtype=float),
                         f(data["u"], dtype=float), sig, run.T, run.plant.u_min,
                         run.plant.u_max, run.metric_params(), met)
    return {name: float(met[i]) for i, name in enumerate(E.METRICS)}


def result_from(run: Run, traj: np.ndarray, met: np.ndarray) -> SimulationResult:
    # each signal a contiguous array (the kernel records them so: no copy then)
    data = {name: np.ascontiguousarray(traj[:, i]) for i, name in enumerate(E.COLUMNS)}
    metrics = {name: float(met[i]) for i, name in enumerate(E.METRICS)}
    units = {"t": "s", "q": run.plant.units["q"], "u": run.plant.units["u"]}
    return SimulationResult(data=data, metrics=metrics, scenario=run.to_dict(), units=units)
