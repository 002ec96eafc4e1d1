"""The plant base class, the plants written in Python, and the registry of compiled plants.

Every compiled plant is a :class:`Plant` subclass in a module of its own (this package's
:mod:`~proxsmc.plants.pma`, :mod:`~proxsmc.plants.pendulum`, ...), holding its descriptor
and its compiled equations; :func:`register_plant` fills the compiled tables of
:mod:`proxsmc.engine.plants` from the registered classes.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .._jit import py
from ..engine import integrate as _I
from ..engine import plants as L
from ..engine import tier
from ..params import (
    Checked,
    ParameterError,
    check_fields,
    check_registrable,
    param,
    registered_code,
    source_hash,
    unregister,
)

__all__ = ["Plant", "CallablePlant", "UserPlant", "PLANTS", "make_plant", "register_plant",
           "unregister_plant", "is_builtin", "plant_source_hash"]


@dataclass(frozen=True, kw_only=True)
class Plant(metaclass=Checked):
    """Base class. Subclasses declare their parameters with :func:`proxsmc.params.param`.

    Every plant has input limits ``u_min``/``u_max`` (in its input unit) and
    declares ``units`` (position, input), the expected sign of ``b``
    (``b_sign``), the default minimum magnitude a controller may divide by
    (``b_min_default``), and the declared operating range of ``q``.
    """

    # the descriptor: what proxsmc knows of a compiled plant is declared on its class, and
    # the compiled tables, the CLI's lists and export-c read it from the registered classes
    # (register_plant)
    type_name: ClassVar[str] = ""  # its name in scenario files
    ptype: ClassVar[int] = L.USER  # its code in the compiled tables (given at registration)
    layout: ClassVar[tuple[str, ...]] = ()  # the parameter vector: field names, in order
    # its compiled equations: fb(<fb_args>) -> (f, b), fb_args some of "q, v, t, mode, p"
    # (proxsmc.engine.plants.FB_ARGS; p the parameter vector of ``layout``)
    fb_law: ClassVar[Callable | None] = None
    fb_args: ClassVar[str] = "q, v, t, mode, p"
    # the switching function s(q, v, p) whose sign selects the mode (None: no modes)
    switch_law: ClassVar[Callable | None] = None
    # q'' affine in (q, q') within a mode at a held input: the exact integrator applies
    linear: ClassVar[bool] = False
    c_model: ClassVar[str | None] = None  # its C template for export-c (None: none)
    # named parameter sets (a scenario's ``preset = "..."``): name -> field values
    presets: ClassVar[dict[str, dict[str, float]]] = {}
    units: ClassVar[dict[str, str]] = {"q": "m", "u": "-"}
    b_sign: ClassVar[float] = 1.0
    b_min_default: ClassVar[float] = 1e-9
    # the declared measurement range of q: a controller refuses positions outside it
    q_range: ClassVar[tuple[float, float]] = (-math.inf, math.inf)

    @classmethod
    def from_preset(cls, preset: str, **overrides) -> Plant:
        """The plant of the named parameter set, with ``overrides`` (e.g. ``mass=10.0``)."""
        if preset not in cls.presets:
            from ..params import suggest

            known = ", ".join(cls.presets) or "none"
            raise ParameterError(f"unknown {cls.type_name or cls.__name__} preset '{preset}'"
                                 + suggest(preset, cls.presets) + f"; known: {known}")
        return cls(**{**cls.presets[preset], **overrides})

    def __post_init__(self):
        check_fields(self)
        if not self.u_min < self.u_max:
            raise ParameterError(f"u_min must be < u_max, got u_min={self.u_min!r}, "
                                 f"u_max={self.u_max!r}")

    # -- parameters -----------------------------------------------------------------
    def to_array(self) -> np.ndarray:
        """The parameter vector read by the compiled law (layout ``self.layout``)."""
        return np.array([float(getattr(self, k)) for k in self.layout], dtype=np.float64)

    def replace(self, **changes) -> Plant:
        """A copy with some parameters changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        out = {"type": self.type_name}
        for f in dataclasses.fields(self):
            out[f.name] = getattr(self, f.name)
        return out

    @property
    def compiled(self) -> bool:
        """True when the plant's equations are compiled laws (fast path)."""
        return self.ptype >= 0

    # -- equations ------------------------------------------------------------------
    @functools.cached_property
    def _p(self) -> np.ndarray:
        return self.to_array()

    def mode(self, q: float, v: float) -> int:
        return int(L.mode_of(L.plant_switch(self.ptype, q, v, self._p)))

    def fb(self, q: float, v: float, t: float = 0.0) -> tuple[float, float]:
        """``(f, b)`` at the state ``(q, v)`` [f in q-unit/s^2, b in q-unit/(s^2 u-unit)]."""
        f, b = L.plant_fb(self.ptype, float(q), float(v), float(t), self.mode(q, v), self._p)
        return float(f), float(b)

    def accel(self, q: float, v: float, u: float, t: float = 0.0) -> float:
        """``q'' = f + b u`` (no disturbance)."""
        f, b = self.fb(q, v, t)
        return f + b * u

    def spectral_radius(self, q: float, v: float, p: np.ndarray | None = None,
                        u_lim: tuple[float, float] | None = None) -> float:
        """Largest ``|eigenvalue|`` of the state Jacobian over the input range and modes [1/s]
        (inputs and modes where the Jacobian is not finite, a singular state, are skipped).
        ``p`` and ``u_lim``: another parameter vector and input range of this plant type (a
        sweep's run, without building the plant)."""
        return _largest(_radius_2x2, self._jacobians(q, v, p, u_lim))

    def _jacobians(self, q, v, p=None, u_lim=None):
        """(dq''/dq, dq''/dq') at the input range's ends and middle, in both modes (finite
        ones only: else a singular state, the maglev at q = 0), by forward differences: one
        compiled call (:func:`proxsmc.engine.integrate.state_jacobians`)."""
        p = self.to_array() if p is None else p
        lo, hi = (self.u_min, self.u_max) if u_lim is None else u_lim
        out = np.empty((6, 2))
        args = (np.ascontiguousarray(p, dtype=np.float64), float(q), float(v), float(lo),
                float(hi), out)
        # a few evaluations: not worth numba's start (~0.5 s); a plant registered at run time
        # has no compiled Jacobians cached under its code (jacobians_of)
        if tier.interpreted_ok() or not is_builtin(type(self)):
            from ..engine.pyloop import builtin_laws

            builtin_laws()["plant_jacobians"](self.ptype, *args)
        else:
            with tier.compiling(f"jacobians-{self.ptype}",
                                f"the {self.type_name} integrator choice's Jacobians"):
                _I.jacobians_of(self.ptype)(*args)
        return _finite_pairs(out.tolist())

    @property
    def affine(self) -> bool:
        """Whether q'' is affine in (q, q') within a mode at a held input (PMA,
        mass-spring-damper): then the exact integrator applies."""
        return self.ptype >= 0 and bool(py(L.plant_linear)(self.ptype))

    def suggest_substeps(self, T: float, q: float, v: float = 0.0) -> int:
        """Substeps per sample period for the Radau integrator: h * rho <= 0.15, 1..2000
        (rho: spectral radius of the state Jacobian over the input range and modes). The
        error falls as h^5; 0.15 keeps the PMA 5x inside 1e-8 of the signal ranges."""
        return _substeps(T, self._finite_radius(T, q, v), RADAU_HRHO)

    def choose_integrator(self, T: float, q: float, v: float = 0.0, integrator: str = "auto",
                          substeps: int | None = None, p: np.ndarray | None = None,
                          u_lim: tuple[float, float] | None = None,
                          exact: bool = True) -> tuple[str, int]:
        """The integrator and substeps of a run of sample period T [s] from (q [q-unit],
        v [q-unit/s]): ``(method, substeps)``, method ``"exact"``, ``"rk4"`` or ``"radau"``.

        ``exact``: the run allows the exact step (a built-in disturbance).  ``"auto"``
        takes the exact step where it applies (an affine plant with an equilibrium over the
        whole input range: PMA, mass-spring-damper with k > 0), at :meth:`exact_substeps`
        or the given substeps; else explicit RK4 where the plant is not stiff: at its
        default substeps (h * rho <= RK4_HRHO, at most RK4_MAX_SUBSTEPS) or at the given
        ones (h * rho <= RK4_HRHO); else the L-stable Radau IIA (default substeps
        :meth:`suggest_substeps`).  ``"exact"``, ``"rk4"``,
        ``"radau"`` force a method; exact is refused where it does not apply, RK4 beyond its
        stability limit.  ``p``, ``u_lim``: as in :meth:`spectral_radius`."""
        if integrator not in INTEGRATORS:
            from ..params import suggest

            raise ParameterError(f"simulation.integrator must be one of "
                                 f"{', '.join(INTEGRATORS)}, got {integrator!r}"
                                 + suggest(str(integrator), INTEGRATORS))
        jac = self._jacobians(q, v, p, u_lim)  # once: a sweep chooses for every run
        rho = self._finite_radius(T, q, v, p, u_lim, jac)
        if integrator in ("auto", "exact"):
            why = self._exact_refusal(jac) if exact else "the run's disturbance is not built in"
            if why is None:
                return "exact", (substeps if substeps is not None
                                 else self.exact_substeps(T, q, v, jac=jac))
            if integrator == "exact":
                raise ParameterError(f"simulation.integrator = 'exact' does not apply: {why}; "
                                     f"use 'auto', 'rk4' or 'radau'")
        if integrator == "auto":
            if substeps is None:
                n = _substeps(T, rho, RK4_HRHO)
                if n <= RK4_MAX_SUBSTEPS:
                    return "rk4", n
                return "radau", _substeps(T, rho, RADAU_HRHO)
            return ("rk4" if T * rho / substeps <= RK4_HRHO else "radau"), substeps
        if integrator == "radau":
            return "radau", substeps if substeps is not None else _substeps(T, rho, RADAU_HRHO)
        n = substeps if substeps is not None else _substeps(T, rho, RK4_HRHO)
        if T * rho / n > RK4_STABLE_HRHO:
            raise ParameterError(f"simulation.integrator = 'rk4' is unstable for this plant at "
                                 f"{n} substeps (h * spectral radius = {T * rho / n:.3g} > "
                                 f"{RK4_STABLE_HRHO}); use 'radau' (stiff plant) or more "
                                 f"substeps")
        return "rk4", n

    def _exact_refusal(self, jac) -> str | None:
        """Why the exact step does not apply to this plant, its Jacobians ``jac`` (None: it
        does)."""
        if not self.affine:
            return f"the {self.type_name or 'user-defined'} plant is not affine in its state"
        jqs = [jq for jq, _ in jac]
        if not jqs or not (all(j < 0.0 for j in jqs) or all(j > 0.0 for j in jqs)):
            return "the plant has no equilibrium over the whole input range (dq''/dq = 0)"
        return None

    def exact_substeps(self, T: float, q: float, v: float = 0.0, p=None, u_lim=None,
                       jac=None) -> int:
        """Substeps per period of the exact step: it is exact over any length, so they only
        bound the phase the plant's own oscillation turns through in one (EXACT_PHASE rad,
        so a damping switch, where q' changes sign, is seen at the end of the substep it
        falls in): ``ceil(T * max |Im eigenvalue| / EXACT_PHASE)``, 1..2000.  ``jac``: the
        plant's Jacobians (:meth:`_jacobians`) when already computed."""
        jac = self._jacobians(q, v, p, u_lim) if jac is None else jac
        return _substeps(T, _largest(_oscillation_2x2, jac), EXACT_PHASE)

    def _finite_radius(self, T: float, q: float, v: float, p=None, u_lim=None,
                       jac=None) -> float:
        """The spectral radius (from the Jacobians ``jac`` if given), refused
        (ParameterError naming the plant's parameters) when it or T * rho is not finite: no
        integrator step can follow such a plant."""
        jac = self._jacobians(q, v, p, u_lim) if jac is None else jac
        rho = _largest(_radius_2x2, jac)
        if not (math.isfinite(rho) and math.isfinite(T * rho)):
            vals = [getattr(self, k) for k in self.layout] if p is None else list(p)
            values = ", ".join(f"{k}={x!r}" for k, x in zip(self.layout, vals, strict=True))
            raise ParameterError(f"plant ({self.type_name}): its dynamics are too fast to "
                                 f"integrate at q={q!r}, qdot={v!r} (spectral radius of the "
                                 f"state Jacobian {rho!r} 1/s); check the plant parameters "
                                 f"({values})")
        return rho

    def operating_range(self) -> tuple[float, float]:
        """Positions the plant can hold (default: the declared measurement range q_range)."""
        return self.q_range

    def check_range(self, q) -> tuple[float, float] | None:
        """The operating range if some of ``q`` leaves it, else None."""
        lo, hi = self.operating_range()
        q = np.asarray(q)
        if np.any(q < lo) or np.any(q > hi):
            return lo, hi
        return None


INTEGRATORS = ("auto", "exact", "rk4", "radau")
EXACT_PHASE = 0.5  # exact step: radians of the plant's oscillation per substep, at most
RADAU_HRHO = _I.RADAU_HRHO  # Radau IIA substep: h * rho
RK4_HRHO = _I.RK4_HRHO  # RK4 substep: h * rho
RK4_MAX_SUBSTEPS = _I.RK4_MAX_SUBSTEPS  # beyond, the plant counts as stiff: Radau
RK4_STABLE_HRHO = 2.5  # RK4's real stability limit is 2.785


def _substeps(T: float, rho: float, hrho: float) -> int:
    """ceil(T rho / hrho) in 1..2000 (T rho finite: see Plant._finite_radius)."""
    return int(min(max(math.ceil(T * rho / hrho), 1), _I.MAX_SUBSTEPS))


def _finite_pairs(pairs) -> list[tuple[float, float]]:
    return [(jq, jv) for jq, jv in pairs if math.isfinite(jq) and math.isfinite(jv)]


def _largest(fn, jac) -> float:
    """The largest ``fn(jq, jv)`` over the Jacobians (0 if none)."""
    return max((fn(jq, jv) for jq, jv in jac), default=0.0)


def _oscillation_2x2(jq: float, jv: float) -> float:
    """|Im| of the eigenvalues of [[0, 1], [jq, jv]] (0 for real ones) [1/s]."""
    disc = jv * jv + 4.0 * jq
    return 0.5 * math.sqrt(-disc) if disc < 0.0 else 0.0


def _radius_2x2(jq: float, jv: float) -> float:
    """Spectral radius of [[0, 1], [jq, jv]] (the integrator's own rule, as Python: the
    same arithmetic, nothing to compile)."""
    return float(py(_I.radius_2x2)(jq, jv))


# ---------------------------------------------------------------------------------------
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class UserPlant(Plant):
    """Subclass and define ``f(self, q, v, t)`` and ``b(self, q, v, t)``.

    Give the subclass fields for its parameters with :func:`proxsmc.params.param`
    and ``u_min``/``u_max``; set the ClassVars ``units``, ``b_sign``,
    ``b_min_default`` and ``q_range`` as needed.

    Equations that switch on the state (like the PMA's damping on the sign of the
    velocity): also define ``switch(self, q, v)``, whose sign selects the mode (>= 0:
    mode 1), and give ``f`` and ``b`` a fourth argument ``mode``; the integrator then
    keeps the mode frozen over a substep and locates the switching instant exactly.
    """

    type_name: ClassVar[str] = "user"

    def f(self, q: float, v: float, t: float) -> float:
        raise NotImplementedError

    def b(self, q: float, v: float, t: float) -> float:
        raise NotImplementedError

    def switch(self, q: float, v: float) -> float:
        """Switching function (default: none, always mode 1)."""
        return 1.0

    @property
    def switches(self) -> bool:
        return type(self).switch is not UserPlant.switch

    def to_array(self) -> np.ndarray:
        return np.zeros(0)

    def mode(self, q, v):
        return 1 if self.switch(q, v) >= 0.0 else 0

    def fb_mode(self, q, v, t, mode):
        """``(f, b)`` in a given mode (what the simulation loop calls)."""
        if self.switches:
            return float(self.f(q, v, t, mode)), float(self.b(q, v, t, mode))
        return float(self.f(q, v, t)), float(self.b(q, v, t))

    def fb(self, q, v, t=0.0):
        return self.fb_mode(q, v, t, self.mode(q, v))

    def _jacobians(self, q, v, p=None, u_lim=None):
        """As :meth:`Plant._jacobians` (the same differences), from the Python equations."""
        lo, hi = (self.u_min, self.u_max) if u_lim is None else u_lim
        dq = 1e-7 * (1.0 + abs(q))
        dv = 1e-7 * (1.0 + abs(v))
        out = []
        for u in (lo, hi, 0.5 * (lo + hi)):
            for mode in (0, 1):
                a0 = self._accel_mode(q, v, u, mode)
                out.append(((self._accel_mode(q + dq, v, u, mode) - a0) / dq,
                            (self._accel_mode(q, v + dv, u, mode) - a0) / dv))
        return _finite_pairs(out)

    def _accel_mode(self, q, v, u, mode):
        f, b = self.fb_mode(q, v, 0.0, mode)
        return f + b * u


@dataclass(frozen=True, kw_only=True)
class CallablePlant(UserPlant):
    """A plant from two callables ``f(q, v, t)`` and ``b(q, v, t)``.

    Parameters
    ----------
    f_func, b_func : callable
        ``f(q, v, t)`` in q-unit/s^2, ``b(q, v, t)`` in q-unit/(s^2 u-unit); with a
        ``switch_func``, ``f(q, v, t, mode)`` and ``b(q, v, t, mode)``.
    switch_func : callable, optional
        ``s(q, v)``: its sign selects the mode (>= 0: mode 1), for equations that switch
        on the state; the integrator locates the switching instants.
    u_min, u_max : float
        Input limits in the plant's input unit.
    q_unit, u_unit : str
        Units, for labels and reports.
    b_sign : float
        Expected sign of b (+1 or -1) for the model-based controllers' guard.
    b_min : float
        Smallest ``|b|`` a controller may divide by (input-gain unit).
    """

    type_name: ClassVar[str] = "callable"

    f_func: Callable = dataclasses.field(default=None, metadata={"internal": True})
    b_func: Callable = dataclasses.field(default=None, metadata={"internal": True})
    switch_func: Callable | None = dataclasses.field(default=None, metadata={"internal": True})
    u_min: float = param("u", "lowest input")
    u_max: float = param("u", "highest input")
    q_unit: str = param("-", "position unit", "m", kind=str)
    u_unit: str = param("-", "input unit", "-", kind=str)
    sign: float = param("-", "expected sign of b", 1.0)
    b_min: float = param("u", "smallest |b| a controller divides by", 1e-9, lo=0.0,
                         lo_open=True)

    def __post_init__(self):
        super().__post_init__()
        if not callable(self.f_func) or not callable(self.b_func):
            raise ParameterError("CallablePlant needs callables f_func(q, v, t) and "
                                 "b_func(q, v, t)")
        if self.sign not in (1.0, -1.0):
            raise ParameterError(f"sign must be +1 or -1, got {self.sign!r}")

    @property
    def units(self):  # type: ignore[override]
        return {"q": self.q_unit, "u": self.u_unit}

    @property
    def b_sign(self):  # type: ignore[override]
        return self.sign

    @property
    def b_min_default(self):  # type: ignore[override]
        return self.b_min

    @property
    def switches(self) -> bool:
        return self.switch_func is not None

    def switch(self, q, v):
        return 1.0 if self.switch_func is None else float(self.switch_func(q, v))

    def f(self, q, v, t, *mode):
        return self.f_func(q, v, t, *mode)

    def b(self, q, v, t, *mode):
        return self.b_func(q, v, t, *mode)


PLANTS: dict[str, type[Plant]] = {}  # type name -> class, in registration order
_BUILTIN_CODES = {"pma": L.PMA, "pendulum": L.PENDULUM, "maglev": L.MAGLEV, "msd": L.MSD}


def register_plant(cls: type[Plant]) -> type[Plant]:
    """Register a compiled plant (a :class:`Plant` subclass that declares its descriptor:
    ``type_name``, ``layout``, ``fb_law`` and ``fb_args``, and where it has them
    ``switch_law``, ``linear``, ``c_model``).  It is then reachable from scenario files and
    every command (``export-c`` refuses it, naming it, without ``c_model``).  Use as a class
    decorator; returns the class.  A plant registered at run time (not one of proxsmc's)
    gets the next free code; its runs compile in kernels of their own, keyed by the source
    of its module.  (A plant written in Python, :class:`UserPlant`, is not registered.)"""
    if not (isinstance(cls, type) and issubclass(cls, Plant)) or cls is Plant or (
            issubclass(cls, UserPlant)):
        raise ParameterError(f"register_plant takes a compiled Plant subclass, got {cls!r}")
    name = check_registrable(PLANTS, cls, "plant")
    if cls.fb_law is None:
        raise ParameterError(f"{cls.__name__}: no compiled equations (the class attribute "
                             "'fb_law')")
    args = [a.strip() for a in cls.fb_args.split(",")]
    known = [a.strip() for a in L.FB_ARGS.split(",")]
    if not args or any(a not in known for a in args):
        raise ParameterError(f"{cls.__name__}: fb_args {cls.fb_args!r} must name some of "
                             f"{L.FB_ARGS!r}")
    fields = {f.name for f in dataclasses.fields(cls)}
    if not cls.layout or any(k not in fields for k in cls.layout):
        raise ParameterError(f"{cls.__name__}: layout {cls.layout!r} must name its fields")
    cls.ptype = registered_code(PLANTS, name, _BUILTIN_CODES, "ptype")
    PLANTS[name] = cls
    _install()
    return cls


def unregister_plant(name: str) -> None:
    """Remove a plant registered at run time (proxsmc's own stay)."""
    unregister(PLANTS, name, "plant", is_builtin, _install)


def is_builtin(cls: type[Plant]) -> bool:
    """Whether ``cls`` is one of proxsmc's own compiled plants."""
    return (_BUILTIN_CODES.get(cls.type_name) == cls.ptype
            and cls.__module__.rsplit(".", 1)[0] == __package__)


def plant_source_hash(cls: type[Plant]) -> str:
    """"" for proxsmc's own plants and for Python plants (which are not compiled), else the
    hash of the source of the plant's modules: what its kernels are keyed by."""
    if cls.ptype < 0 or is_builtin(cls):
        return ""
    return source_hash(cls, tuple(f for f in (cls.fb_law, cls.switch_law) if f is not None))


def _install() -> None:
    L.install_plants([(c.ptype, c.fb_law, c.fb_args, c.switch_law, c.linear)
                      for c in PLANTS.values()])
    from ..engine import pyloop

    pyloop.forget()  # the interpreted tier's namespace is built again with the new tables


def make_plant(type_name: str, **values) -> Plant:
    """Build a registered plant by its scenario name (``preset`` understood by ``pma``)."""
    if type_name not in PLANTS:
        from ..params import suggest

        raise ParameterError(f"unknown plant type '{type_name}'" + suggest(type_name, PLANTS)
                             + f"; known: {', '.join(PLANTS)}")
    cls = PLANTS[type_name]
    preset = values.pop("preset", None)
    if preset is not None:
        if not cls.presets:
            raise ParameterError(f"plant type '{type_name}' has no presets")
        return cls.from_preset(preset, **values)
    return cls(**values)
