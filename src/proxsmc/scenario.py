"""Scenario files: TOML tables mapped one-to-one onto the components' parameters.

Tables: ``[plant]``, ``[model]`` (optional overrides of ``[plant]`` for the
controller's nominal model), ``[controller]``, ``[reference]``,
``[simulation]`` and the optional ``[disturbance]``, ``[sensor]``, ``[faults]`` and ``[io]``
(the rig link of ``proxsmc run``: :class:`proxsmc.rig.IoSettings`); or, for an
open-loop run, ``[input]`` in place of ``[controller]`` and ``[reference]``
(:mod:`proxsmc.openloop`).  Keys
are the parameter names of the classes (``proxsmc.plants``,
``proxsmc.controllers``...).  Unknown keys, wrong types and impossible values
are refused with a :class:`ScenarioError` naming the table and key.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ._files import to_toml
from .controllers import CONTROLLERS
from .disturbances import DISTURBANCES
from .faults import Faults
from .params import ParameterError, ScenarioError, build, finite_number, suggest
from .plants import INTEGRATORS, is_joint_type
from .references import REFERENCES
from .rig.protocol import IoSettings
from .sensors import Sensor
from .tables import plant_from, table_of, type_of

__all__ = ["Scenario", "load_scenario", "scenario_from_dict", "example_names", "example_path",
           "to_toml", "SIMULATION_KEYS"]

TABLES = ("plant", "model", "controller", "reference", "simulation", "disturbance", "sensor",
          "faults", "io", "input")
REQUIRED = ("plant", "controller", "reference", "simulation")
# [simulation] keys: name -> (doc, required)
SIMULATION_KEYS = {
    "duration": ("simulated time [s], a whole number of sample periods", True),
    "q0": ("initial position [q-unit] (default: the reference at t = 0)", False),
    "qdot0": ("initial velocity [q-unit/s] (default 0)", False),
    "substeps": ("integrator substeps per sample period (default: chosen from the plant)", False),
    "integrator": ("plant integrator: auto (exact for an affine plant with a held input, else "
                   "by stiffness), exact, rk4 or radau (default auto)", False),
    "settle_band": ("settling band, fraction of the step size (default 0.02)", False),
}


def example_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    d = resources.files("proxsmc") / "examples"
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def example_path(name: str) -> Path:
    p = resources.files("proxsmc") / "examples" / f"{name}.toml"
    if not p.is_file():
        raise ScenarioError(f"no scenario file or shipped example named '{name}'"
                            + suggest(name, example_names())
                            + f"; shipped examples: {', '.join(example_names())}")
    return Path(str(p))


@dataclass
class Scenario:
    """A validated scenario: its tables (as given) and the objects built from them."""

    tables: dict[str, dict[str, Any]]
    source: str = "<dict>"
    base_dir: Path = field(default_factory=Path.cwd)
    joints = False  # an n-joint robot (proxsmc.robot): its run is a JointRun

    def __post_init__(self):
        self.tables = copy.deepcopy(self.tables)
        self.build()

    # -- building ---------------------------------------------------------------
    def build(self):
        doc = self.tables
        if "input" in doc:  # open loop: an input file instead of controller and reference
            from .openloop import build_open_loop

            self._run = build_open_loop(self)
            return
        plant_t = doc.get("plant")
        if isinstance(plant_t, dict) and is_joint_type(plant_t.get("type")):
            from .robot import build_joint_run  # an n-joint robot: proxsmc.robot

            try:
                self._run = build_joint_run(doc, self.base_dir)
            except ScenarioError:
                raise
            except ParameterError as exc:
                raise ScenarioError(str(exc)) from None
            self.plant, self.model = self._run.plant, self._run.model
            self.controller = self._run.controllers[0]
            self.io = build(IoSettings, table_of(doc, "io"), "io")  # (proxsmc rig / run)
            self.joints = True
            return
        for name in doc:
            if name not in TABLES:
                raise ScenarioError(f"unknown table [{name}]" + suggest(name, TABLES)
                                    + f"; known tables: {', '.join(TABLES)}")
        for name in REQUIRED:
            if name not in doc:
                raise ScenarioError(f"missing table [{name}]")
        plant_t = table_of(doc, "plant")
        self.plant = plant_from(plant_t, "plant")
        model_t = table_of(doc, "model")
        if "type" in model_t and model_t["type"] != plant_t.get("type"):
            self.model = plant_from(model_t, "model")
        else:
            merged = {**plant_t, **{k: v for k, v in model_t.items() if k != "type"}}
            self.model = plant_from(merged, "model")
        ctrl_t = table_of(doc, "controller")
        kind = type_of(ctrl_t, "controller", CONTROLLERS)
        ctrl = build(CONTROLLERS[kind], ctrl_t, "controller")
        try:
            self.controller = ctrl.with_model(self.model)
        except ParameterError as exc:  # checks against the model (u_safe within its limits)
            raise ScenarioError(f"[controller] {exc}") from None
        ref_t = table_of(doc, "reference")
        rkind = type_of(ref_t, "reference", REFERENCES)
        if rkind == "csv" and "path" in ref_t and isinstance(ref_t["path"], str):
            p = Path(ref_t["path"])
            ref_t["path"] = str(p if p.is_absolute() else self.base_dir / p)
        self.reference = build(REFERENCES[rkind], ref_t, "reference")
        dist_t = table_of(doc, "disturbance")
        dkind = type_of(dist_t, "disturbance", DISTURBANCES, default="none")
        self.disturbance = build(DISTURBANCES[dkind], dist_t, "disturbance")
        self.sensor = build(Sensor, table_of(doc, "sensor"), "sensor")
        self.faults = Faults.from_table(table_of(doc, "faults"), self.plant)
        self.io = build(IoSettings, table_of(doc, "io"), "io")
        sim = table_of(doc, "simulation")
        for key in sim:
            if key not in SIMULATION_KEYS:
                raise ScenarioError(f"[simulation] unknown key '{key}'"
                                    + suggest(key, SIMULATION_KEYS)
                                    + f"; known keys: {', '.join(SIMULATION_KEYS)}")
        for key, (doc_, required) in SIMULATION_KEYS.items():
            if required and key not in sim:
                raise ScenarioError(f"[simulation] missing required key '{key}' ({doc_})")
        for key, value in sim.items():
            if key == "substeps":
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise ScenarioError(f"[simulation] substeps must be a positive integer, "
                                        f"got {value!r}")
            elif key == "integrator":
                if value not in INTEGRATORS:
                    raise ScenarioError(f"[simulation] integrator must be one of "
                                        f"{', '.join(INTEGRATORS)}, got {value!r}"
                                        + (suggest(value, INTEGRATORS)
                                           if isinstance(value, str) else ""))
            elif not finite_number(value):
                raise ScenarioError(f"[simulation] {key} must be a finite number, got {value!r}")
        self.simulation = sim
        try:
            self._run = self._prepare()
            self._check_estimator()
        except ScenarioError:
            raise
        except ParameterError as exc:
            msg = str(exc)
            if msg.startswith("simulation."):
                msg = "[simulation] " + msg[len("simulation."):]
            raise ScenarioError(msg) from None

    def _prepare(self):
        from .engine.closedloop import prepare

        sim = self.simulation
        return prepare(self.plant, self.controller, self.reference, duration=sim["duration"],
                       q0=sim.get("q0"), qdot0=sim.get("qdot0", 0.0),
                       disturbance=self.disturbance, sensor=self.sensor,
                       substeps=sim.get("substeps"), settle_band=sim.get("settle_band", 0.02),
                       integrator=sim.get("integrator", "auto"),
                       faults=self.faults)

    def _check_estimator(self):
        """The TDE condition ``0 < b / b_bar < 2`` of the true plant over the reference's
        range (an :class:`proxsmc.estimators.EstimatorWarning` where it fails)."""
        ctrl = self.controller
        if getattr(ctrl, "estimator", "model") != "tde":
            return
        ref = self._run.ref_array()
        q = np.linspace(float(np.min(ref[0])), float(np.max(ref[0])), 11)
        vmax = float(np.max(np.abs(ref[1])))
        v = np.linspace(-vmax, vmax, 5) if vmax > 0.0 else np.zeros(1)
        ctrl.check_tde_condition(self.plant, q, v, "the plant [plant]")

    def run(self):
        """The prepared :class:`proxsmc.simulate.Run`."""
        return self._run

    # -- editing ----------------------------------------------------------------
    def with_values(self, values: dict[str, Any]) -> Scenario:
        """A copy with dotted keys replaced, e.g. ``{"plant.mass": 8.0, "controller.KP": 1e4}``."""
        tables = copy.deepcopy(self.tables)
        for dotted, value in values.items():
            table, _, key = dotted.partition(".")
            if not key:
                raise ScenarioError(f"'{dotted}' is not a 'table.key' path")
            if table not in TABLES:
                raise ScenarioError(f"unknown table [{table}] in '{dotted}'"
                                    + suggest(table, TABLES))
            tables.setdefault(table, {})[key] = value
        return Scenario(tables, source=self.source, base_dir=self.base_dir)

    def with_controller(self, type_name: str, **gains) -> Scenario:
        """A copy with another controller (its table replaced by ``type`` + ``gains``)."""
        tables = copy.deepcopy(self.tables)
        tables["controller"] = {"type": type_name, **gains}
        return Scenario(tables, source=self.source, base_dir=self.base_dir)

    def resolved(self) -> dict[str, Any]:
        """Every table with its defaults filled in (what ``scenario.toml`` records)."""
        out = self._run.to_dict()
        if "io" in self.tables:
            out["io"] = self.io.to_dict()
        return out

    def to_toml(self) -> str:
        return to_toml(self.resolved())


def scenario_from_dict(doc: dict, source: str = "<dict>", base_dir: Path | None = None):
    if not isinstance(doc, dict):
        raise ScenarioError(f"a scenario must be a mapping of tables, got {type(doc).__name__}")
    return Scenario(doc, source=source, base_dir=base_dir or Path.cwd())


def load_scenario(path_or_name) -> Scenario:
    """Load and validate a scenario: a TOML file path, or the name of a shipped example."""
    if isinstance(path_or_name, Scenario):
        return path_or_name
    if isinstance(path_or_name, dict):
        return scenario_from_dict(path_or_name)
    p = Path(path_or_name)
    if not p.is_file():
        if p.suffix == "" and "/" not in str(path_or_name):
            p = example_path(str(path_or_name))
        else:
            raise ScenarioError(f"no such scenario file: '{path_or_name}'")
    raw = p.read_bytes()
    if not raw.strip():
        raise ScenarioError(f"{p}: the file is empty")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from None
    return scenario_from_dict(doc, source=str(p), base_dir=p.parent)


# ---------------------------------------------------------------------------------------
