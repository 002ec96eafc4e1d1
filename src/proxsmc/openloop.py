"""Open-loop scenarios: a plant driven by an input file instead of a controller.

A scenario with an ``[input]`` table in place of ``[controller]`` and
``[reference]``::

    [plant]
    type = "pma"
    preset = "reynolds2003"
    mass = 10.0

    [input]
    file = "exc.csv"      # columns t [s] and u [u-unit], constant period; u held per sample
    column = "u"          # optional: the column holding the input

    [simulation]
    duration = 30.0       # optional: default the file's span (a whole number of periods)
    q0 = 0.0306           # optional for the PMA: default its equilibrium at u[0]
    qdot0 = 0.0           # optional, default 0
    substeps = 8          # optional: default chosen from the plant

    [sensor]              # optional: noise on q_meas, qdot_meas
    noise_q = 2e-6

    [faults]              # optional: only a valve lag over the whole run
    valve = { start = 0.0, tau = 0.005 }

``proxsmc simulate`` runs it with the closed loop's integrator
(:mod:`proxsmc.engine.openloop`); the result has the usual columns (the
controller's and the reference's are NaN).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .disturbances import DISTURBANCES, Disturbance
from .faults import Faults
from .params import ParameterError, ScenarioError, build, finite_number, suggest
from .sensors import Sensor

__all__ = ["OpenLoopRun", "INPUT_KEYS", "OPEN_LOOP_TABLES", "build_open_loop", "python_open_loop"]

INPUT_KEYS = {"file": "CSV file with columns t [s] and u [u-unit] (required)",
              "column": "the column holding the input (default 'u')"}
OPEN_LOOP_TABLES = ("plant", "input", "simulation", "disturbance", "sensor", "faults")
SIM_KEYS = ("duration", "q0", "qdot0", "substeps")
_TRACKING = ("rmse", "max_abs_error", "iae", "overshoot", "settling_time", "peak_coupling")


@dataclass
class OpenLoopRun:
    """A prepared open-loop run: the plant, its held input ``u`` (N + 1 samples at period
    ``T``; the last one is not applied), the initial state and the measurement model."""

    plant: object
    u: np.ndarray
    T: float
    q0: float
    qdot0: float
    substeps: int
    disturbance: Disturbance
    sensor: Sensor
    faults: Faults
    input_table: dict
    open_loop: bool = True
    settle_band: float = 0.02

    @property
    def N(self) -> int:
        return len(self.u) - 1

    @property
    def duration(self) -> float:
        return self.N * self.T

    @property
    def tau(self) -> float:
        v = self.faults.items.get("valve")
        return 0.0 if v is None else float(v.tau)

    def times(self) -> np.ndarray:
        return np.arange(self.N + 1) * self.T

    def metric_params(self) -> np.ndarray:
        return np.array([math.nan, 0.0, self.settle_band])

    def to_dict(self) -> dict:
        out = {"plant": self.plant.to_dict(), "input": dict(self.input_table),
               "simulation": {"duration": self.duration, "q0": self.q0, "qdot0": self.qdot0,
                              "substeps": self.substeps}}
        from .disturbances import NoDisturbance

        if not isinstance(self.disturbance, NoDisturbance):
            out["disturbance"] = self.disturbance.to_dict()
        out["sensor"] = self.sensor.to_dict()
        if self.faults.items:
            out["faults"] = self.faults.to_dict()
        return out

    def simulate(self):
        """Run it: a :class:`proxsmc.SimulationResult` with the usual columns."""
        from .engine import openloop as OL
        from .engine.closedloop import metrics_of
        from .engine.record import COLUMNS
        from .result import SimulationResult

        n = self.N + 1
        q, v = np.empty(n), np.empty(n)
        u = np.ascontiguousarray(self.u[:-1])
        dp = self.disturbance.to_array()
        if self.plant.compiled and self.disturbance.compiled:
            fails = OL.open_loop(self.plant.ptype, self.plant.to_array(), self.q0, self.qdot0,
                                 self.T, self.substeps, u, self.tau, 10, dp, q, v)
        else:
            fails = python_open_loop(self.plant, self.disturbance)(
                self.plant.ptype if self.plant.compiled else -1, self.plant.to_array(),
                self.q0, self.qdot0, self.T, self.substeps, u, self.tau, 10, dp, q, v)
        data = {c: np.full(n, np.nan) for c in COLUMNS}
        t = self.times()
        noise = self.sensor.noise(n)
        qm = q + noise[0] if noise.shape[1] == n else q.copy()
        vm = v + noise[1] if noise.shape[1] == n else v.copy()
        vm = self._velocity_measured(qm, vm)
        data.update(t=t, q=q, qdot=v, u=self.u.copy(), q_meas=qm, qdot_meas=vm,
                    u_plant=self._lagged(), faults=np.full(n, self._fault_bits()),
                    d=np.array([self.disturbance(float(x)) for x in t]))
        metrics = metrics_of(self, {"q": q, "qd": data["qd"], "u": self.u})
        for name in _TRACKING:  # no reference: no tracking error
            metrics[name] = math.nan
        metrics["integrator_failures"] = float(max(fails, 0))
        metrics["diverged"] = 1.0 if fails < 0 else 0.0
        units = {"t": "s", "q": self.plant.units["q"], "u": self.plant.units["u"]}
        return SimulationResult(data=data, metrics=metrics, scenario=self.to_dict(),
                                units=units)

    def _velocity_measured(self, qm: np.ndarray, vm: np.ndarray) -> np.ndarray:
        """The velocity the ``[sensor]`` reports at each sample: the closed loop's estimator
        (:func:`proxsmc.engine.sensors.velocity_measure`: true, difference, filtered or
        Levant) over the measured positions ``qm``, with the velocity channel ``vm``."""
        from .engine import sensors as S
        from .engine.pyloop import builtin_laws

        measure = builtin_laws()["velocity_measure"]  # a few us a sample: not worth a compile
        sp = self.sensor.to_array(self.T)
        ss = np.zeros(S.N_SSTATE)
        mode = self.sensor.mode
        return np.array([measure(k, mode, float(qm[k]), float(vm[k]), self.T, sp, ss)
                         for k in range(qm.shape[0])])

    def _lagged(self) -> np.ndarray:
        """The input reaching the plant at each sample (the valve's first-order lag)."""
        if self.tau <= 0.0:
            return self.u.copy()
        e = math.exp(-self.T / self.tau)
        up = np.empty_like(self.u)
        up[0] = self.u[0]
        for k in range(self.N):
            up[k + 1] = self.u[k] + (up[k] - self.u[k]) * e
        return up

    def _fault_bits(self) -> float:
        from .faults import FAULT_BITS

        return float(FAULT_BITS["valve"]) if self.tau > 0 else 0.0


def python_open_loop(plant, dist=None):
    """:func:`proxsmc.engine.openloop.open_loop` run as Python, its plant dispatch knowing a
    user ``plant`` (type -1) and its disturbance dispatch the callable ``dist``."""
    import types

    from ._jit import py
    from .engine import openloop as OL
    from .engine.pyloop import python_laws

    ns = python_laws(plant, None, dist)
    ns.setdefault("math", math)
    fn = py(OL.open_loop)
    return types.FunctionType(fn.__code__, ns, "open_loop", fn.__defaults__, fn.__closure__)


def _read_input(table: dict, base_dir: Path):
    for key in table:
        if key not in INPUT_KEYS:
            raise ScenarioError(f"[input] unknown key '{key}'" + suggest(key, INPUT_KEYS)
                                + f"; known keys: {', '.join(INPUT_KEYS)}")
    if "file" not in table:
        raise ScenarioError("[input] missing required key 'file' (" + INPUT_KEYS["file"] + ")")
    path, column = table["file"], table.get("column", "u")
    if not isinstance(path, str) or not isinstance(column, str):
        raise ScenarioError("[input] file and column must be strings")
    p = Path(path) if Path(path).is_absolute() else base_dir / path
    if not p.is_file():
        raise ScenarioError(f"[input] file: no such file '{path}'")
    import pandas as pd

    try:
        df = pd.read_csv(p, comment="#")
    except Exception as exc:  # noqa: BLE001 - any parse failure is a user error
        raise ScenarioError(f"[input] file: cannot read '{path}' as CSV: {exc}") from None
    for c in ("t", column):
        if c not in df.columns:
            raise ScenarioError(f"[input] file: no column '{c}' in '{path}' (columns: "
                                f"{', '.join(map(str, df.columns))})")
    t = pd.to_numeric(df["t"], errors="coerce").to_numpy(dtype=float)
    u = pd.to_numeric(df[column], errors="coerce").to_numpy(dtype=float)
    if len(t) < 2 or not (np.all(np.isfinite(t)) and np.all(np.isfinite(u))):
        raise ScenarioError(f"[input] file: '{path}' needs at least 2 rows of finite numbers")
    T = (t[-1] - t[0]) / (len(t) - 1)
    if not T > 0 or np.max(np.abs(np.diff(t) - T)) > 1e-6 * T:
        raise ScenarioError(f"[input] file: '{path}': the sample period must be constant")
    return float(T), u, p


def build_open_loop(sc) -> OpenLoopRun:
    """Validate an open-loop scenario's tables (``sc`` a :class:`proxsmc.Scenario`) and
    set its pieces; the run it returns is what ``sc.run()`` gives."""
    from .tables import plant_from, table_of, type_of

    doc = sc.tables
    for name in doc:
        if name not in OPEN_LOOP_TABLES:
            raise ScenarioError(f"table [{name}] does not go with [input] (an open-loop "
                                f"scenario has no controller or reference); allowed: "
                                f"{', '.join(OPEN_LOOP_TABLES)}")
    if "plant" not in doc:
        raise ScenarioError("missing table [plant]")
    sc.plant = sc.model = plant_from(table_of(doc, "plant"), "plant")
    sc.controller = sc.reference = None
    inp = table_of(doc, "input")
    T, u, path = _read_input(inp, sc.base_dir)
    inp["file"] = str(path.resolve())  # the resolved scenario loads from anywhere
    if np.any(u < sc.plant.u_min) or np.any(u > sc.plant.u_max):
        raise ScenarioError(f"[input] the input leaves the plant's limits [{sc.plant.u_min}, "
                            f"{sc.plant.u_max}] (min {float(u.min()):.6g}, "
                            f"max {float(u.max()):.6g})")
    dist_t = table_of(doc, "disturbance")
    dkind = type_of(dist_t, "disturbance", DISTURBANCES, default="none")
    sc.disturbance = build(DISTURBANCES[dkind], dist_t, "disturbance")
    sc.sensor = build(Sensor, table_of(doc, "sensor"), "sensor")
    sc.faults = _faults(table_of(doc, "faults"), sc.plant)
    sim = table_of(doc, "simulation")
    sc.simulation = sim
    return _run(sc, sim, inp, T, u)


def _faults(table, plant) -> Faults:
    f = Faults.from_table(table, plant)
    if set(f.items) - {"valve"} or f.load_change is not None:
        raise ScenarioError("[faults] an open-loop scenario takes only 'valve' (the others "
                            "act on a controller's measurement or command)")
    v = f.items.get("valve")
    if v is not None and (v.start != 0.0 or v.duration is not None):
        raise ScenarioError("[faults] valve: in an open-loop scenario the lag acts over the "
                            "whole run (start = 0, no duration)")
    return f


def _run(sc, sim, inp, T, u) -> OpenLoopRun:
    for key in sim:
        if key not in SIM_KEYS:
            raise ScenarioError(f"[simulation] unknown key '{key}'" + suggest(key, SIM_KEYS)
                                + "; known keys for an open-loop scenario: "
                                + ", ".join(SIM_KEYS))
    for key, value in sim.items():
        ok = (isinstance(value, int) and not isinstance(value, bool) and value >= 1) \
            if key == "substeps" else finite_number(value)
        if not ok:
            raise ScenarioError(f"[simulation] {key}: bad value {value!r}")
    duration = sim.get("duration", (len(u) - 1) * T)
    N = int(round(duration / T))
    if N < 1 or abs(N * T - duration) > 1e-9 * max(duration, T) or N > len(u) - 1:
        raise ScenarioError(f"[simulation] duration ({duration!r} s) must be a positive whole "
                            f"number of the input's periods ({T!r} s), at most its span "
                            f"{(len(u) - 1) * T!r} s")
    q0 = sim.get("q0")
    if q0 is None:
        if not hasattr(sc.plant, "static_contraction"):
            raise ScenarioError("[simulation] missing q0 (the initial position)")
        q0 = sc.plant.static_contraction(float(u[0]))
    qdot0 = float(sim.get("qdot0", 0.0))
    try:
        nsub = sim.get("substeps") or sc.plant.suggest_substeps(T, float(q0), qdot0)
    except ParameterError as exc:
        raise ScenarioError(f"[simulation] {exc}") from None
    return OpenLoopRun(plant=sc.plant, u=np.ascontiguousarray(u[:N + 1]), T=T, q0=float(q0),
                       qdot0=qdot0, substeps=int(nsub), disturbance=sc.disturbance,
                       sensor=sc.sensor, faults=sc.faults, input_table=dict(inp))
