"""n-joint robots in scenarios: a run prepared from the tables, simulated, measured, drawn.

A scenario whose ``[plant] type`` is an n-joint robot (``arm2``, ``urdf``:
:mod:`proxsmc.plants.joints`) takes vectors wherever a joint needs its own value: a TOML
array of ``n`` numbers gives one per joint, a number applies to every joint::

    [plant]
    type = "arm2"
    m2 = 1.0
    u_min = [-40.0, -15.0]        # N m, per joint (default -50 and 50 for every joint)
    u_max = [40.0, 15.0]

    [model]                       # the controller's nominal model: overrides of [plant]
    m2 = 1.2                      # a 20 % payload error on link 2

    [controller]
    type = "epsmc"                # any law; per joint, on the joint's double integrator
    KP = [400.0, 400.0]
    KD = 40.0
    H = 10.0
    Gamma = 60.0
    proxy = "box"                 # "box": |f_c,i| <= Gamma_i; "ball": ||f_c|| <= Gamma

    [reference]
    type = "sine"
    amplitude = [0.4, 0.3]        # rad
    offset = [0.2, -0.3]
    frequency = 0.5

    [simulation]
    duration = 4.0
    q0 = [0.2, -0.3]              # default: the reference at t = 0

How each joint's law reaches the plant (the model term, the limits, the ball) is
:mod:`proxsmc.engine.joints`.  ``[disturbance]`` gives a torque per joint [N m];
``[sensor]`` each joint's measurement (its keys per joint, as the scalar plants': noise on
the position [rad] and the velocity [rad/s], ``velocity = "true" | "difference" |
"filtered" | "levant"``; one ``seed``, joint ``i`` drawing its own stream ``[seed, i]``);
``[faults]`` each joint's faults (the scalar plants' kinds but the valve and the load
change; a sub-table's keys per joint where an array is given; one ``seed``, joint ``i``
drawing the stream ``[seed, 0x5EED, i]`` of it); ``[io]`` the rig's addresses
(``proxsmc rig`` / ``run``: the protocol's packets carry the n joints).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .controllers import CONTROLLERS, Controller, is_builtin
from .disturbances import DISTURBANCES, Disturbance
from .engine import controllers as L
from .engine import joints as LJ
from .engine import record as E
from .engine import sensors as LS
from .engine.disturbance import DYNAMIC
from .engine.disturbance import NONE as D_NONE
from .faults import Faults
from .params import ParameterError, ScenarioError, build, finite_number, suggest
from .plants import make_plant
from .plants.joints import JOINT_PLANTS, JointPlant
from .references import REFERENCES, Reference
from .result import SimulationResult
from .sensors import Sensor
from .tables import table_of, type_of

__all__ = ["JointRun", "JointResult", "build_joint_run", "JOINT_TABLES", "JOINT_SIM_KEYS",
           "joint_metrics", "execute_many", "sweep_rows"]

JOINT_TABLES = ("plant", "model", "controller", "reference", "simulation", "disturbance",
                "sensor", "faults", "io")
JOINT_FAULTLESS = ("valve", "load_change")  # fault kinds a robot does not take
JOINT_SIM_KEYS = {
    "duration": "simulated time [s], a whole number of sample periods",
    "q0": "initial joint positions [rad] (default: the reference at t = 0)",
    "qdot0": "initial joint velocities [rad/s] (default 0)",
    "substeps": "RK4 substeps per sample period (default 1)",
    "integrator": "the plant integrator: rk4 (the only one for robots; auto means rk4)",
    "settle_band": "settling band, fraction of each joint's step (default 0.02)",
}
PROXIES = ("box", "ball")
# RK4 steps per sample period: one meets the 1e-8-of-range contract with room (measured
# against 64 substeps: arm2-tracking 2e-12 / 1.7e-11 of the position / velocity range,
# arm2-recovery 3.8e-12 / 3e-11, the URDF three-link arm 2.4e-11 / 2e-10); the torque is held
# over the period, so the right-hand side is smooth within it
DEFAULT_SUBSTEPS = 1
MAX_SAMPLES = 50_000_000


def _split(table: dict, n: int, where: str) -> list[dict]:
    """One table per joint: an array of ``n`` values gives joint ``i`` its ``i``-th, any
    other value applies to every joint."""
    out = [{} for _ in range(n)]
    for key, value in table.items():
        if isinstance(value, list):
            if len(value) != n:
                raise ScenarioError(f"[{where}] {key} has {len(value)} values; give one value "
                                    f"or {n} (one per joint)")
            for i in range(n):
                out[i][key] = value[i]
        else:
            for i in range(n):
                out[i][key] = value
    return out


def _merge(dicts: list[dict]) -> dict:
    """The inverse of :func:`_split`: a value shared by every joint once, else the array."""
    out = {}
    for key in dicts[0]:
        values = [d.get(key) for d in dicts]
        same = all(v == values[0] for v in values)
        out[key] = values[0] if same else values
    return {k: v for k, v in out.items() if v is not None}


def _joint_vector(value, n: int, what: str, default) -> np.ndarray:
    if value is None:
        return np.array(default, dtype=float)
    items = value if isinstance(value, list) else [value] * n
    if len(items) != n:
        raise ScenarioError(f"[simulation] {what} has {len(items)} values; give one number or "
                            f"{n} (one per joint)")
    for x in items:
        if not finite_number(x):
            raise ScenarioError(f"[simulation] {what} must be finite numbers, got {x!r}")
    return np.array(items, dtype=float)


def _plant_from(table: dict, where: str) -> JointPlant:
    table = dict(table)
    kind = type_of(table, where, JOINT_PLANTS)
    return build(JOINT_PLANTS[kind], table, where)


@dataclass
class JointRun:
    """A prepared n-joint run: the robot and its model, one controller per joint (the same
    law), the references per joint, the initial state and the integrator's substeps."""

    plant: JointPlant
    model: JointPlant
    controllers: list[Controller]
    references: list[Reference]
    disturbances: list[Disturbance]
    proxy: str
    duration: float
    q0: np.ndarray
    qdot0: np.ndarray
    substeps: int
    settle_band: float
    N: int
    sensors: list[Sensor] = field(default_factory=list)  # one per joint; none: exact state
    faults: list[Faults] = field(default_factory=list)  # one per joint; none: no faults
    tables: dict = field(default_factory=dict)
    joints = True  # (a closed-loop Run of a scalar plant has no such attribute)

    @property
    def n(self) -> int:
        return self.plant.n

    @property
    def T(self) -> float:
        return self.controllers[0].T

    @property
    def law(self) -> type[Controller]:
        return type(self.controllers[0])

    @property
    def through_model(self) -> bool:
        """Whether the law's outputs are accelerations, mapped to torques by the model term
        (else they are torques: PID, PSMC output = "force", an estimator's law)."""
        c = self.controllers[0]
        return (c.uses_model and getattr(c, "estimator", "model") == "model"
                and getattr(c, "output", "model") == "model")

    def times(self) -> np.ndarray:
        return np.arange(self.N + 1) * self.T

    @property
    def disturbance_kind(self) -> int:
        """What the loop passes its disturbance call: NONE when no joint has one (the call is
        then skipped), else DYNAMIC (each joint's kind from its parameter row)."""
        return D_NONE if all(d.type_name == "none" for d in self.disturbances) else DYNAMIC

    def ref_array(self) -> np.ndarray:
        """(3, n, N + 1): ``qd, qd', qd''`` of each joint on the sample grid."""
        t = self.times()
        out = np.empty((3, self.n, self.N + 1))
        for i, r in enumerate(self.references):
            out[:, i, :] = np.stack(r.evaluate(t))
        return out

    def controller_arrays(self) -> np.ndarray:
        """(n, N_CPARAM): each joint's parameter vector, its header set for the joint loop:
        no position range; an acceleration command unlimited (the torque's limits act after
        the model term) with 0 as its safe value, a torque output limited to the joint's
        limits with the safe value ``u_safe`` (default 0 N m within them)."""
        C = np.empty((self.n, L.N_CPARAM))
        lo, hi = self.plant.limits
        accel = self.through_model
        for i, ctrl in enumerate(self.controllers):
            c = ctrl.to_array()
            c[L.C_QLO], c[L.C_QHI] = -math.inf, math.inf
            if accel:
                c[L.C_UMIN], c[L.C_UMAX], c[L.C_USAFE] = -math.inf, math.inf, 0.0
            else:
                c[L.C_UMIN], c[L.C_UMAX] = lo[i], hi[i]
                safe = ctrl.u_safe if ctrl.u_safe is not None else min(max(0.0, lo[i]), hi[i])
                c[L.C_USAFE] = safe
            C[i] = c
        return C

    def measure_arrays(self) -> dict[str, np.ndarray]:
        """The inputs of each joint's measurement chain
        (:class:`proxsmc.engine.joints.JointMeasure`): ``vel`` the velocity mode, ``SP`` the
        estimator's vector, ``NZ`` (n, 2, N + 1) the noise on the position and the velocity,
        the sensor's and the drawn faults' (a last size of 0: none), ``FP`` the fault
        vector."""
        n, K = self.n, self.N + 1
        t = self.times()
        noise = []
        for i in range(n):
            z = self.sensors[i].noise(K, stream=i) if self.sensors else np.zeros((2, 0))
            noise.append(self.faults[i].noise(z, t, stream=i) if self.faults else z)
        NZ = (np.zeros((n, 2, 0)) if all(z.shape[1] == 0 for z in noise)
              else np.stack([z if z.shape[1] else np.zeros((2, K)) for z in noise]))
        if self.sensors:
            vel = np.array([s.mode for s in self.sensors], dtype=np.int64)
            SP = np.stack([s.to_array(self.T) for s in self.sensors])
        else:
            vel, SP = np.full(n, LS.VEL_TRUE, dtype=np.int64), np.zeros((n, LS.N_SPARAM))
        FP = (np.stack([f.vector() for f in self.faults]) if self.faults
              else np.tile(E.no_faults(), (n, 1)))
        return dict(vel=vel, SP=SP, NZ=NZ, FP=FP)

    def arrays(self) -> dict[str, Any]:
        lo, hi = self.plant.limits
        law = self.law
        return dict(pp=self.plant.to_array(), mp=self.model.to_array(),
                    C=self.controller_arrays(), S=np.zeros((self.n, L.N_STATE)),
                    R=self.ref_array(), x0=np.concatenate([self.q0, self.qdot0]),
                    ulo=lo, uhi=hi, DP=np.stack([d.to_array() for d in self.disturbances]),
                    bound_at=int(law.proxy_bound) if self.proxy == "ball" else 0,
                    **self.measure_arrays())

    def loop_args(self, arrays: dict | None = None) -> tuple:
        """The arguments of :func:`proxsmc.engine.joints.joint_loop` for this run (``arrays``:
        its :meth:`arrays`, possibly changed; a fresh record ``traj`` last)."""
        a = self.arrays() if arrays is None else arrays
        traj = np.full((self.N + 1, LJ.N_JSIG, self.n), math.nan)
        jt = self.plant.jtype if self.plant.compiled else LJ.ROBOT
        mt = self.model.jtype if self.model.compiled else LJ.ROBOT_MODEL
        return (jt, mt, self.law.ctype, a["pp"], a["mp"], a["C"], a["S"], a["R"], a["x0"],
                self.T, self.N, self.substeps, a["ulo"], a["uhi"], self.disturbance_kind,
                a["DP"], self.through_model, self.proxy == "ball", a["bound_at"],
                LJ.joint_measure(a["vel"], a["SP"], a["NZ"], a["FP"]), traj)

    @property
    def compiled(self) -> bool:
        """Whether the compiled joint functions can run it (a built-in law, a compiled plant,
        model and disturbances); else their interpreted clones (:meth:`laws`)."""
        return (self.plant.compiled and self.model.compiled and is_builtin(self.law)
                and all(d.compiled for d in self.disturbances))

    def laws(self) -> dict:
        """The joint loop's functions for this run, by name (``_sample``, ``sense_joints``,
        ``measure_joints``, ``advance_joints``, ``joint_loop``...): the compiled ones of
        :mod:`proxsmc.engine.joints`, or their interpreted clones reaching a Python robot."""
        if self.compiled:
            return vars(LJ)
        from .engine.pyloop import python_laws

        return python_laws(robot=self.plant, robot_model=self.model)

    def kernel_key(self, arrays: dict | None = None):
        """The compile-time choices of this run's specialized kernel
        (:class:`proxsmc.engine.kernel_key.JointKey`; ``arrays``: its :meth:`arrays`)."""
        from .engine.kernel_key import JointKey

        a = self.arrays() if arrays is None else arrays
        vel = np.unique(a["vel"])
        est = np.unique(a["C"][:, L.X_EST])
        return JointKey(jtype=self.plant.jtype, mtype=self.model.jtype, ctype=self.law.ctype,
                        est=int(est[0]) if est.size == 1 else L.EST_ANY,
                        dk=self.disturbance_kind, vel=int(vel[0]) if vel.size == 1 else -1,
                        noise=a["NZ"].shape[2] > 0,
                        faults=E.any_fault(a["FP"]),
                        through_model=self.through_model, ball=self.proxy == "ball", n=self.n)

    def _runner(self, entry: str, lanes: int, key):
        """The call of ``entry`` (``joint_loop``, ``joint_lanes``) for ``lanes`` runs like
        this one, of kernel key ``key`` (:func:`proxsmc.engine.specialize.joint_runner`: its
        specialized kernel or the generic one, compiled or interpreted)."""
        from .engine.specialize import joint_runner

        return joint_runner(key, entry, lanes, self.N, self.substeps,
                            f"{self.plant.type_name}/{self.law.type_name}")

    def execute(self, arrays: dict | None = None) -> tuple[np.ndarray, int]:
        """Run the closed loop: ``(traj, dead)`` (see :func:`proxsmc.engine.joints.joint_loop`);
        ``arrays``: this run's :meth:`arrays` with entries changed (a sweep's plan)."""
        a = self.arrays() if arrays is None else arrays
        args = self.loop_args(a)
        traj = args[-1]
        if not self.compiled:
            dead = self.laws()["joint_loop"](*args)
        else:
            dead = self._runner("joint_loop", 1, self.kernel_key(a))(*args)
        return traj, int(dead)

    def simulate(self) -> JointResult:
        traj, dead = self.execute()
        return result_of(self, traj, dead)

    def to_dict(self) -> dict[str, Any]:
        """The resolved scenario: every table with its defaults, per joint where they
        differ (it loads back to the same run)."""
        ctrl = _merge([{k: v for k, v in c.to_dict().items() if k != "type"}
                       for c in self.controllers])
        for key in ("b_min", "on_invalid"):  # the joint's header, set by the joint loop
            ctrl.pop(key, None)
        ref = _merge([r.to_dict() for r in self.references])
        out = {"plant": self.plant.to_dict(),
               "controller": {"type": self.law.type_name, "proxy": self.proxy, **ctrl},
               "reference": ref,
               "simulation": {"duration": self.duration, "q0": self.q0.tolist(),
                              "qdot0": self.qdot0.tolist(), "substeps": self.substeps,
                              "integrator": "rk4", "settle_band": self.settle_band}}
        if "model" in self.tables:
            out["model"] = dict(self.tables["model"])
        if any(d.type_name != "none" for d in self.disturbances):
            out["disturbance"] = _merge([d.to_dict() for d in self.disturbances])
        if self.sensors:
            out["sensor"] = _merge([s.to_dict() for s in self.sensors])
        if self.faults:
            tables = [f.to_dict() for f in self.faults]
            out["faults"] = {k: v if k == "seed" else _merge([t[k] for t in tables])
                             for k, v in tables[0].items()}
        return out


def build_joint_run(doc: dict, base_dir: Path | None = None) -> JointRun:
    """The :class:`JointRun` of a scenario's tables (an n-joint ``[plant]``; a relative URDF
    ``file`` is looked up next to the scenario, in ``base_dir``, first)."""
    for name in doc:
        if name not in JOINT_TABLES:
            if name == "input":
                raise ScenarioError(f"[{name}] is not available for n-joint robots yet "
                                    f"(robots take: {', '.join(JOINT_TABLES)})")
            raise ScenarioError(f"unknown table [{name}]" + suggest(name, JOINT_TABLES)
                                + f"; known tables: {', '.join(JOINT_TABLES)}")
    for name in ("plant", "controller", "reference", "simulation"):
        if name not in doc:
            raise ScenarioError(f"missing table [{name}]")
    plant_t = table_of(doc, "plant")
    f = plant_t.get("file")
    if base_dir is not None and isinstance(f, str) and not Path(f).is_absolute() \
            and (base_dir / f).is_file():
        plant_t["file"] = str(base_dir / f)
    plant = _plant_from(plant_t, "plant")
    n = plant.n
    model_t = table_of(doc, "model")
    if "type" in model_t and model_t["type"] != plant_t.get("type"):
        raise ScenarioError(f"[model] type must be the plant's ('{plant_t.get('type')}') for "
                            "a robot: give the model's differences as keys of [model]")
    model = _plant_from({**plant_t, **{k: v for k, v in model_t.items() if k != "type"}},
                        "model")
    if model.n != n:
        raise ScenarioError(f"[model] has {model.n} joints, the plant {n}")
    controllers, proxy = _controllers(table_of(doc, "controller"), plant, model)
    references = _references(table_of(doc, "reference"), n)
    dist_t = table_of(doc, "disturbance")
    dkind = type_of(dist_t, "disturbance", DISTURBANCES, default="none")
    disturbances = [build(DISTURBANCES[dkind], t, "disturbance")
                    for t in _split(dist_t, n, "disturbance")]
    sensors = _sensors(table_of(doc, "sensor"), n) if "sensor" in doc else []
    faults = _faults(table_of(doc, "faults"), n) if "faults" in doc else []
    sim = table_of(doc, "simulation")
    for key in sim:
        if key not in JOINT_SIM_KEYS:
            raise ScenarioError(f"[simulation] unknown key '{key}'" + suggest(key, JOINT_SIM_KEYS)
                                + f"; known keys: {', '.join(JOINT_SIM_KEYS)}")
    if "duration" not in sim:
        raise ScenarioError(f"[simulation] missing required key 'duration' "
                            f"({JOINT_SIM_KEYS['duration']})")
    integrator = sim.get("integrator", "rk4")
    if integrator not in ("rk4", "auto"):
        raise ScenarioError(f"[simulation] integrator: robots step rk4 (or auto), got "
                            f"{integrator!r}")
    substeps = sim.get("substeps", DEFAULT_SUBSTEPS)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise ScenarioError(f"[simulation] substeps must be a positive integer, got "
                            f"{substeps!r}")
    for key in ("duration", "settle_band"):
        if key in sim and not finite_number(sim[key]):
            raise ScenarioError(f"[simulation] {key} must be a finite number, got "
                                f"{sim[key]!r}")
    T = controllers[0].T
    for i, s in enumerate(sensors):
        try:
            s.check_period(T)
        except ParameterError as exc:
            raise ScenarioError(f"[sensor] {exc} (joint {i + 1})") from None
    duration = float(sim["duration"])
    steps = duration / T
    N = int(round(steps))
    if not duration > 0.0 or abs(steps - N) > 1e-9 * max(1.0, steps):
        raise ScenarioError(f"[simulation] duration ({duration!r} s) must be a positive whole "
                            f"number of sample periods (T = {T!r} s)")
    if N > MAX_SAMPLES:
        raise ScenarioError(f"[simulation] duration: {N} samples is more than {MAX_SAMPLES}")
    start = [float(r.evaluate(np.zeros(1))[0][0]) for r in references]
    q0 = _joint_vector(sim.get("q0"), n, "q0", start)
    qdot0 = _joint_vector(sim.get("qdot0"), n, "qdot0", np.zeros(n))
    band = float(sim.get("settle_band", 0.02))
    if not 0.0 < band < 1.0:
        raise ScenarioError(f"[simulation] settle_band must lie in (0, 1), got {band!r}")
    run = JointRun(plant=plant, model=model, controllers=controllers, references=references,
                   disturbances=disturbances, proxy=proxy, duration=duration, q0=q0,
                   qdot0=qdot0, substeps=substeps, settle_band=band, N=N, sensors=sensors,
                   faults=faults,
                   tables={k: dict(v) for k, v in doc.items() if isinstance(v, dict)})
    if getattr(controllers[0], "estimator", "model") == "tde":
        run = _with_tde_defaults(run)
    return run


def _controllers(table: dict, plant: JointPlant, model: JointPlant):
    kind = type_of(table, "controller", CONTROLLERS)
    cls = CONTROLLERS[kind]
    proxy = table.pop("proxy", "box")
    if proxy not in PROXIES:
        raise ScenarioError(f"[controller] proxy must be one of {', '.join(PROXIES)}, got "
                            f"{proxy!r}" + (suggest(proxy, PROXIES) if isinstance(proxy, str)
                                            else ""))
    if proxy == "ball":
        if getattr(cls, "proxy_bound", None) is None:
            raise ScenarioError(f"[controller] proxy = 'ball' needs a proxy law with one "
                                f"coupling bound (epsmc, psmc), not '{kind}'")
        arrays = [k for k, v in table.items() if isinstance(v, list)]
        if arrays:
            raise ScenarioError(f"[controller] proxy = 'ball' takes scalar gains (one "
                                f"isotropic bound): {arrays[0]} is an array")
    if table.get("estimator") == "rbf":
        raise ScenarioError("[controller] estimator = 'rbf' is not available for robots yet "
                            "(model and tde are)")
    n = plant.n
    lo, hi = plant.limits
    out = []
    for i, t in enumerate(_split(table, n, "controller")):
        unit = make_plant("msd", m=1.0, c=0.0, k=0.0, u_min=float(lo[i]), u_max=float(hi[i]))
        try:
            ctrl = build(cls, t, "controller").with_model(unit)
        except ScenarioError as exc:
            raise ScenarioError(f"{exc} (joint {i + 1})") from None
        except ParameterError as exc:
            raise ScenarioError(f"[controller] {exc} (joint {i + 1})") from None
        out.append(ctrl)
    return out, proxy


def _sensors(table: dict, n: int) -> list[Sensor]:
    """Each joint's :class:`proxsmc.sensors.Sensor` (its keys per joint; one seed, each
    joint its own stream of it)."""
    if isinstance(table.get("seed"), list):
        raise ScenarioError("[sensor] seed is one number for the robot (joint i draws the "
                            "stream [seed, i] of it)")
    out = []
    for i, t in enumerate(_split(table, n, "sensor")):
        try:
            out.append(build(Sensor, t, "sensor"))
        except ScenarioError as exc:
            raise ScenarioError(f"{exc} (joint {i + 1})") from None
    return out


def _faults(table: dict, n: int) -> list[Faults]:
    """Each joint's :class:`proxsmc.faults.Faults`: a sub-table's keys per joint (an array
    of n values, or one for every joint), one seed."""
    for key in JOINT_FAULTLESS:
        if key in table:
            raise ScenarioError(f"[faults] {key} is not available for robots (it changes a "
                                "scalar plant's input or parameters); a robot takes the "
                                "measurement faults and rate_limit")
    per_joint: list[dict] = [{"seed": table["seed"]} if "seed" in table else {}
                             for _ in range(n)]
    for key, value in table.items():
        if key == "seed":
            continue
        parts = _split(value, n, f"faults.{key}") if isinstance(value, dict) else [value] * n
        for i in range(n):
            per_joint[i][key] = parts[i]
    out = []
    for i, t in enumerate(per_joint):
        try:
            out.append(Faults.from_table(t, None))
        except ScenarioError as exc:
            raise ScenarioError(f"{exc} (joint {i + 1})") from None
    return out


def _with_tde_defaults(run: JointRun) -> JointRun:
    """TDE with a constant ``M_bar``: ``b_bar = 1 / M_bar`` per joint, by default
    ``M_bar = lambda_min(M_hat(q_0)) I / 2``, half the smallest eigenvalue of the model's
    inertia at the start.  The time-delay estimate converges where
    ``||I - M(q)^-1 M_bar|| < 1`` (Youcef-Toumi & Ito 1990; Hsia 1989); the diagonal of
    ``M`` itself fails it on a two-link arm, whose inertia is far from diagonal, while
    ``lambda_min I / 2`` keeps every eigenvalue of ``M^-1 M_bar`` in (0, 1/2] at q_0, a
    margin for the configurations the arm moves through (on ``arm2-tracking``, measured:
    ``diag M_hat(q_0)`` keeps the torques at a limit 95 % of the time, ``lambda_min I`` 54 %,
    the default never; docs/robots.md)."""
    m_bar = 0.5 * float(np.linalg.eigvalsh(run.model.mass(run.q0))[0])
    ctrls = [c if c.b_bar is not None else c.replace(b_bar=1.0 / m_bar)
             for c in run.controllers]
    return dataclasses.replace(run, controllers=ctrls)


def _references(table: dict, n: int) -> list[Reference]:
    kind = type_of(table, "reference", REFERENCES)
    if kind == "csv":
        raise ScenarioError("[reference] type = 'csv' is not available for robots yet")
    return [build(REFERENCES[kind], t, "reference") for t in _split(table, n, "reference")]


# -- the result -----------------------------------------------------------------------------
@dataclass
class JointResult(SimulationResult):
    """An n-joint run: ``result["q"]`` is (N + 1, n), the flat columns ``q_1 .. q_n``
    (``result.data``, ``to_pandas()``, the trajectory files) hold each joint's signals."""

    n: int = 0

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.data:
            return self.data[name]
        if f"{name}_1" in self.data:
            return np.column_stack([self.data[f"{name}_{i + 1}"] for i in range(self.n)])
        raise KeyError(name)

    def plot(self, path=None, title: str | None = None):
        from .plotting import plot_joints

        return plot_joints(self, path=path, title=title)


def _column(traj, j, i):
    return np.ascontiguousarray(traj[:, j, i])


def result_of(run: JointRun, traj: np.ndarray, dead: int) -> JointResult:
    n = run.n
    data = {"t": run.times()}
    for j, name in enumerate(LJ.JOINT_SIGNALS):
        for i in range(n):
            data[f"{name}_{i + 1}"] = _column(traj, j, i)
    for i in range(n):
        data[f"e_{i + 1}"] = data[f"qd_{i + 1}"] - data[f"q_{i + 1}"]
    xy = run.plant.tips(traj[:, LJ.J_Q, :])
    if xy is not None:
        xyd = run.plant.tips(traj[:, LJ.J_QD, :])
        data["x"], data["y"] = xy[:, 0].copy(), xy[:, 1].copy()
        data["xd"], data["yd"] = xyd[:, 0].copy(), xyd[:, 1].copy()
    units = {"t": "s"}
    for i in range(n):
        for name, unit in (("q", "rad"), ("qdot", "rad/s"), ("qd", "rad"), ("qd_dot", "rad/s"),
                           ("u", "N m"), ("p", "rad"), ("p_dot", "rad/s"), ("e", "rad"),
                           ("d", "N m"), ("q_meas", "rad"), ("qdot_meas", "rad/s"),
                           ("faults", "-"),
                           ("a", "rad/s^2" if run.through_model else "N m")):
            units[f"{name}_{i + 1}"] = unit
    for name in ("x", "y", "xd", "yd"):
        if name in data:
            units[name] = "m"
    metrics = joint_metrics(run, traj, dead)
    return JointResult(data=data, metrics=metrics, scenario=run.to_dict(), units=units, n=n)


def execute_many(runs: list, threads: int | None = None) -> list[tuple]:
    """:meth:`JointRun.execute` of many runs (each a JointRun, or ``(run, arrays)``: the run
    with its arrays changed), ``threads`` at a time (default: the CPUs; the compiled loop
    releases the GIL), compiled from the first run (a heavy job:
    :func:`proxsmc.engine.tier.heavy`): ``[(traj, dead), ...]`` in order."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    from .engine import tier

    if not runs:
        return []
    threads = threads or min(len(runs), os.cpu_count() or 1)

    def one(item):
        return item[0].execute(item[1]) if isinstance(item, tuple) else item.execute()

    with tier.heavy():
        first = one(runs[0])  # (compiles, or loads, the kernel once)
        if threads == 1 or len(runs) == 1:
            return [first] + [one(r) for r in runs[1:]]
        with ThreadPoolExecutor(threads) as pool:
            return [first] + list(pool.map(one, runs[1:]))


def _lane_group(item) -> tuple:
    """What runs must share to be lanes of one :func:`proxsmc.engine.joints.joint_lanes`
    call: the kernel, the sample grid, the arrays' shapes."""
    run, a = item
    shapes = tuple((k, v.shape) for k, v in a.items() if isinstance(v, np.ndarray))
    return (run.kernel_key(a), run.T, run.N, run.substeps, run.settle_band, a["bound_at"],
            shapes)


def _setpoints(run: JointRun) -> np.ndarray:
    return np.array([math.nan if (v := r.setpoint()) is None else float(v)
                     for r in run.references])


def _shared(arrays: list, name: str) -> tuple[np.ndarray, np.ndarray]:
    """One array stacked per distinct object (a plan's runs share the base run's read-only
    arrays: the references, the noise) and each run's index into it."""
    firsts: dict = {}
    for a in arrays:
        firsts.setdefault(id(a[name]), a[name])
    order = {key: g for g, key in enumerate(firsts)}
    return (np.stack(list(firsts.values())),
            np.array([order[id(a[name])] for a in arrays], dtype=np.int64))


# the arrays lane_columns takes one row per run (the reference and the noise: one per
# distinct array, indexed)
LANE_ROWS = ("pp", "mp", "C", "x0", "ulo", "uhi", "DP", "vel", "SP", "FP")


def _sweep_lanes(items: list, key, threads: int) -> list[dict]:
    """The metrics of runs of one lane group (:func:`_lane_group`; ``key``: their kernel
    key): :func:`lane_columns` of their arrays stacked, one dict per run."""
    run0 = items[0][0]
    arrays = [a for _, a in items]
    A = {name: np.stack([a[name] for a in arrays]) for name in LANE_ROWS}
    A["R"], A["ri"] = _shared(arrays, "R")
    A["NZ"], A["zi"] = _shared(arrays, "NZ")
    A["SETP"] = np.stack([_setpoints(r) for r, _ in items])
    cols = lane_columns(run0, A, arrays[0]["bound_at"], key, threads)
    return [{k: float(v[b]) for k, v in cols.items()} for b in range(len(items))]


def lane_rows(run: JointRun, A: dict | None, threads: int | None = None
              ) -> dict[str, np.ndarray] | None:
    """:func:`sweep_rows` of runs given as lanes of ``run`` (``A``: their arrays stacked, as
    :meth:`proxsmc.batch.joints.JointPlan.lanes` gives them), without a run object or a
    dictionary per run; None where they cannot go as one group (``A`` None, a run of the
    interpreted joint functions, rows of different kernel keys): then :func:`sweep_rows`."""
    import os

    if A is None or not run.compiled:
        return None
    key = lane_key(run, A)
    if key is None:
        return None
    return lane_columns(run, {**A, "SETP": np.repeat(_setpoints(run)[None], len(A["pp"]), 0)},
                        A["bound_at"], key, threads or os.cpu_count() or 1)


def lane_key(run: JointRun, A: dict):
    """The kernel key of lanes like ``run`` whose arrays are stacked in ``A`` (one row per
    run, as :func:`lane_columns` takes them): :meth:`JointRun.kernel_key` of them all, None
    where their rows do not share one (an estimator or a velocity mode that differs)."""
    a = {"vel": A["vel"].ravel(), "C": A["C"].reshape(-1, A["C"].shape[-1]),
         "NZ": A["NZ"][0], "FP": A["FP"]}  # (the distinct noises share one shape)
    key = run.kernel_key(a)
    one = run.kernel_key({**a, "C": a["C"][:1], "vel": a["vel"][:1]})
    return key if key == one else None


def lane_columns(run0: JointRun, A: dict, bound_at: int, key, threads: int
                 ) -> dict[str, np.ndarray]:
    """The metric columns (:func:`metric_columns`) of ``B`` runs like ``run0`` (its law,
    plant and model kinds, sample grid, shapes; kernel key ``key``) whose arrays are stacked
    in ``A``: ``pp``, ``mp``, ``C``, ``x0``, ``ulo``, ``uhi``, ``DP``, the measurement's
    ``vel``, ``SP``, ``FP`` one row per run, ``R`` and ``NZ`` one per distinct array with
    each run's index ``ri``, ``zi``, and ``SETP`` each joint's set point per run.  Their
    loops and metrics in :func:`proxsmc.engine.joints.joint_lanes`, the runs split over
    ``threads`` threads (no record kept: the same metrics, bit for bit, as a run's
    :func:`joint_metrics`)."""
    from concurrent.futures import ThreadPoolExecutor

    from .engine import tier

    B, n = A["pp"].shape[0], run0.n
    MET = np.empty((B, n, LJ.N_JM))
    RMET = np.empty((B, LJ.N_JR))
    DEAD = np.zeros(B, dtype=np.int64)
    args = (run0.plant.jtype, run0.model.jtype, run0.law.ctype, A["pp"], A["mp"], A["C"],
            np.zeros((B, n, L.N_STATE)), A["R"], A["ri"], A["x0"], run0.T, run0.N,
            run0.substeps, A["ulo"], A["uhi"], run0.disturbance_kind, A["DP"],
            run0.through_model, run0.proxy == "ball", bound_at, A["vel"], A["SP"], A["NZ"],
            A["zi"], A["FP"], A["SETP"], run0.settle_band, MET, RMET, DEAD)
    with tier.heavy():
        fn = run0._runner("joint_lanes", B, key)
        fn(0, 0, *args)  # (compiles, or loads, the kernel once: no run)
        cuts = np.linspace(0, B, min(threads, B) + 1).astype(int)
        if len(cuts) == 2:
            fn(0, B, *args)
        else:
            with ThreadPoolExecutor(len(cuts) - 1) as pool:
                list(pool.map(lambda lo_hi: fn(lo_hi[0], lo_hi[1], *args),
                              zip(cuts[:-1], cuts[1:], strict=True)))
    return metric_columns(run0, MET, RMET, DEAD, run0.N + 1)


def sweep_rows(runs: list, threads: int | None = None) -> dict[str, np.ndarray]:
    """The metric columns of a sweep's runs (:func:`joint_metrics`, one row per run; a run
    as :func:`execute_many` takes it).  Runs of the compiled joint functions go through
    :func:`proxsmc.engine.joints.joint_lanes` by groups of the same kernel and shapes (no
    record kept: the same metrics, bit for bit); the others (a URDF robot, a Python law)
    one by one through :meth:`JointRun.execute`."""
    import os

    threads = threads or os.cpu_count() or 1
    items = [r if isinstance(r, tuple) else (r, r.arrays()) for r in runs]
    rows: list = [None] * len(items)
    groups: dict = {}
    single = []
    for i, (run, a) in enumerate(items):
        if run.compiled:
            groups.setdefault(_lane_group((run, a)), []).append(i)
        else:
            single.append(i)
    for group, idx in groups.items():
        for i, row in zip(idx, _sweep_lanes([items[i] for i in idx], group[0], threads),
                          strict=True):
            rows[i] = row
    if single:
        done = execute_many([items[i] for i in single], threads)
        for i, (traj, dead) in zip(single, done, strict=True):
            rows[i] = joint_metrics(items[i][0], traj, dead, arrays=items[i][1])
    return {k: np.array([r[k] for r in rows]) for k in rows[0]} if rows else {}


def joint_metrics(run: JointRun, traj: np.ndarray, dead: int, arrays: dict | None = None
                  ) -> dict[str, float]:
    """Per joint (suffix ``_i``) and overall: ``rmse`` [rad] (overall: over every joint and
    sample), ``max_abs_error`` [rad] (overall: the largest joint's), ``max_error_norm``
    ``max_k ||e_k||`` [rad], ``iae`` [rad s] (overall: the sum), ``overshoot`` past a
    set point as a share of the step (NaN for a moving reference; overall: the largest;
    :data:`proxsmc.metricinfo.JOINT_METRIC_INFO`), ``settling_time``
    [s] into ``settle_band`` of the step (overall: the last joint's), ``u_rms``, ``u_peak``
    [N m], ``tv_u`` the torque's total variation per second [N m/s] (chattering; overall:
    the sum), ``peak_coupling`` [law unit] (overall ``peak_coupling_norm`` ``max_k ||f_c||``),
    ``saturated_fraction`` (of the samples; overall: any joint), ``tip_max_error`` [m] (the
    end effector, where the plant knows it), ``diverged`` (1: the state went non-finite).
    From the loop's ``traj`` (N + 1, N_JSIG, n); ``arrays``: the run's arrays where a
    sweep's plan changed them (its initial state and plant parameters)."""
    n = run.n
    q0 = run.q0 if arrays is None else arrays["x0"][:n]
    pp = run.plant.to_array() if arrays is None else arrays["pp"]
    M = np.empty((n, LJ.N_JM))
    Rm = np.empty(LJ.N_JR)
    from .engine import tier
    from .engine.pyloop import builtin_laws

    # compiled once a compiled kernel has run in this process, else interpreted (a first
    # simulate does not wait for a compile: proxsmc.engine.tier)
    sums = (builtin_laws()["joint_metric_sums"] if tier.interpreted_ok()
            else LJ.joint_metric_sums)
    jt = run.plant.jtype if run.plant.compiled else LJ.ROBOT
    sums(traj, run.T, _setpoints(run), np.ascontiguousarray(q0), run.settle_band, jt,
         np.ascontiguousarray(pp, dtype=float), M, Rm)
    return _metric_dict(run, M, Rm, dead, traj.shape[0])


def metric_columns(run: JointRun, M: np.ndarray, Rm: np.ndarray, dead: np.ndarray, K: int
                   ) -> dict[str, np.ndarray]:
    """:func:`joint_metrics` of ``B`` runs like ``run`` as columns, from the sums of
    :func:`proxsmc.engine.joints.joint_metric_sums` (``M`` (B, n, N_JM), ``Rm`` (B, N_JR),
    ``dead`` (B,); ``K`` samples).  The sums over joints add the joints in order (the same
    bits for one run and for many)."""
    n = run.n
    B = M.shape[0]
    m: dict[str, np.ndarray] = {}
    for i in range(n):
        k = f"_{i + 1}"
        for name, j in (("rmse", LJ.JM_RMSE), ("max_abs_error", LJ.JM_MAXE),
                        ("iae", LJ.JM_IAE), ("overshoot", LJ.JM_OVER),
                        ("settling_time", LJ.JM_SETTLE), ("u_rms", LJ.JM_URMS),
                        ("u_peak", LJ.JM_UPEAK), ("tv_u", LJ.JM_TV),
                        ("peak_coupling", LJ.JM_PEAKC), ("saturated_fraction", LJ.JM_SAT)):
            m[name + k] = M[:, i, j].copy()

    def total(j):
        out = M[:, 0, j].copy()
        for i in range(1, n):
            out += M[:, i, j]
        return out

    over, settle = M[:, :, LJ.JM_OVER], M[:, :, LJ.JM_SETTLE]
    some = np.isfinite(over).any(axis=1)
    m["rmse"] = np.sqrt(Rm[:, LJ.JR_SE] / (K * n))
    m["max_abs_error"] = np.max(M[:, :, LJ.JM_MAXE], axis=1)
    m["max_error_norm"] = Rm[:, LJ.JR_MAXNORM].copy()
    m["iae"] = total(LJ.JM_IAE)
    m["overshoot"] = np.full(B, math.nan)
    m["overshoot"][some] = np.nanmax(over[some], axis=1)
    m["settling_time"] = np.where(np.isfinite(settle).all(axis=1), np.max(settle, axis=1),
                                  math.nan)
    m["u_peak"] = np.max(M[:, :, LJ.JM_UPEAK], axis=1)
    m["tv_u"] = total(LJ.JM_TV)
    m["peak_coupling_norm"] = Rm[:, LJ.JR_PEAKCNORM].copy()
    m["saturated_fraction"] = Rm[:, LJ.JR_ANYSAT].copy()
    if run.plant.compiled and run.plant.jtype in LJ.tip_error.cases:
        m["tip_max_error"] = Rm[:, LJ.JR_TIP].copy()
    m["diverged"] = np.where(np.asarray(dead) != 0, 1.0, 0.0)
    return m


def _metric_dict(run: JointRun, M: np.ndarray, Rm: np.ndarray, dead: int, K: int
                 ) -> dict[str, float]:
    """:func:`metric_columns` of one run, as a dictionary."""
    cols = metric_columns(run, M[None], Rm[None], np.array([dead]), K)
    return {k: float(v[0]) for k, v in cols.items()}
