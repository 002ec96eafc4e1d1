"""The controllers' base classes, :class:`Controller` and :class:`ModelBased`, and their
registry: every law is one module of this package declaring its descriptor (a registered
subclass) beside its compiled law."""

from __future__ import annotations

import dataclasses
import math
import numbers
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..engine import controllers as L
from ..estimators import ESTIMATOR_CLASSES, ESTIMATOR_KEYS, ESTIMATORS
from ..estimators.base import Estimator, EstimatorWarning
from ..estimators.rbf import RBFEstimator
from ..params import (
    Checked,
    ParameterError,
    check_fields,
    check_registrable,
    field_specs,
    param,
    registered_code,
    source_hash,
    unregister,
)
from ..plants import Plant

_STEP_ARGS = ("t", "q", "qdot", "qd", "qd_dot", "qd_ddot")


@dataclass(frozen=True, kw_only=True, eq=False)
class Controller(metaclass=Checked):
    """Base: sample period, nominal model, b guard. Subclasses add gains."""

    # the descriptor: everything proxsmc knows of a law is declared on its class, and every
    # registry (the compiled dispatch, compare's gains, tune --suggest, export-c, verify, the
    # CLI's lists) is read from the classes registered with register_controller
    type_name: ClassVar[str] = ""  # its name in scenario files and on the command line
    ctype: ClassVar[int] = -1  # its code in the compiled tables (given at registration)
    gains: ClassVar[dict[str, int]] = {}  # gain name -> index in the parameter vector
    uses_model: ClassVar[bool] = True
    is_proxy: ClassVar[bool] = False
    # a proxy law's implicit step as alpha (x - x0) in bound Sgn(xstar - x): a compiled
    # gap(q, v, qd, qd_d, qd_dd, c, s) -> (x0, xstar, alpha), and the index in c of the bound
    # (what the n-joint "ball" proxy couples, proxsmc.engine.joints.proxy_gap); None: no ball
    gap: ClassVar[Callable | None] = None
    proxy_bound: ClassVar[int | None] = None
    # the compiled law, f(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig) -> u (a proxsmc jit
    # function; proxsmc.engine.controllers.LAW_ARGS)
    law: ClassVar[Callable | None] = None
    # what the RBF estimator adapts on: (index of H in c, H is a time constant); None: S_H
    sliding: ClassVar[tuple[int, bool] | None] = None
    # plant type -> gains for compare (units of the class; T and b_min from the scenario)
    default_gains: ClassVar[dict[str, dict]] = {}
    # the C export: {"templates": (files in proxsmc/codegen/templates), "call": the law's
    # call in controller_step, "adapt_sliding": the body of adapt_sliding, "gap": the body of
    # the robot export's proxy gap (the C of ``gap``)}; None: none
    c_export: ClassVar[dict | None] = None
    verify_detail: ClassVar[str] = ""  # what verify says the law lacks for the theorems

    @staticmethod
    def tuning_rule(basis, controller) -> dict | None:
        """tune --suggest's start and range of each gain, {name: (start, lo, hi, rule)}
        from :class:`proxsmc.tuning.guidelines.Basis`; None: no guideline."""
        return None

    @staticmethod
    def tuning_held(basis, controller) -> dict:
        """Gains tune --suggest holds at a value (not tuned)."""
        return {}

    T: float = param("s", "sample period", lo=0.0, lo_open=True)
    model: Plant | None = dataclasses.field(default=None, metadata={"internal": True})
    b_min: float | None = param("input-gain unit", "smallest |b_hat| divided by "
                                "(default: the model's b_min_default)", None, lo=0.0,
                                lo_open=True)
    on_invalid: str = param("-", "on a refused measurement (non-finite, or outside the "
                            "model's q_range): 'hold' the last valid output or output "
                            "'safe' = u_safe", "hold", kind=str, choices=("hold", "safe"))
    u_safe: float | None = param("u", "the safe input (default: the model's u_min, e.g. the "
                                 "vented muscle)", None)

    def __post_init__(self):
        check_fields(self)
        if self.model is not None and not isinstance(self.model, Plant):
            raise ParameterError(f"model must be a Plant, got {type(self.model).__name__}")
        self._check()
        self._check_common()
        object.__setattr__(self, "_state", L.new_state())
        object.__setattr__(self, "_sig", L.new_signals())
        object.__setattr__(self, "_ready", False)
        if self.model is not None:
            self._bind()

    def _check(self):
        """Extra cross-parameter checks of a subclass."""

    def _check_common(self):
        if self.model is not None and self.u_safe is not None and not (
                self.model.u_min <= self.u_safe <= self.model.u_max):
            raise ParameterError(f"u_safe ({self.u_safe!r}) must lie within the model's input "
                                 f"limits [{self.model.u_min!r}, {self.model.u_max!r}]")

    def _bind(self):
        object.__setattr__(self, "_c", self.to_array())
        object.__setattr__(self, "_m", self.model.to_array())
        object.__setattr__(self, "_mtype", self.model.ptype)
        object.__setattr__(self, "_pylaws", None)
        if not self.model.compiled:
            from ..engine.pyloop import USER_MODEL, python_laws

            object.__setattr__(self, "_mtype", USER_MODEL)
            object.__setattr__(self, "_pylaws", python_laws(None, self.model))
        elif law_source_hash(type(self)) or _plant_source_hash(type(self.model)):
            # a law or model registered at run time: step() runs the laws interpreted (the
            # compiled step's tables, cached on disk, know proxsmc's own components only)
            from ..engine.pyloop import python_laws

            object.__setattr__(self, "_pylaws", python_laws())

    # -- configuration ----------------------------------------------------------
    def with_model(self, model: Plant) -> Controller:
        """A copy of this controller using ``model`` as its nominal model."""
        return dataclasses.replace(self, model=model)

    def replace(self, **changes) -> Controller:
        return dataclasses.replace(self, **changes)

    def to_array(self) -> np.ndarray:
        """Controller parameter vector (header + gains) read by the compiled law."""
        if self.model is None:
            raise ParameterError(f"{self.type_name}: no nominal model; use with_model(plant)")
        c = np.zeros(L.N_CPARAM)
        c[L.C_T] = self.T
        c[L.C_UMIN] = self.model.u_min
        c[L.C_UMAX] = self.model.u_max
        c[L.C_BSIGN] = self.model.b_sign
        c[L.C_BMIN] = self.b_min if self.b_min is not None else self.model.b_min_default
        c[L.C_P0] = math.nan
        c[L.C_QLO], c[L.C_QHI] = self.model.q_range
        c[L.C_ONINV] = L.ON_INVALID_SAFE if self.on_invalid == "safe" else L.ON_INVALID_HOLD
        c[L.C_USAFE] = self.u_safe if self.u_safe is not None else self.model.u_min
        for name, idx in self.gains.items():
            c[idx] = float(self._gain_value(name))
        return c

    def _gain_value(self, name):
        return getattr(self, name)

    def to_dict(self) -> dict[str, Any]:
        out = {"type": self.type_name}
        for f in dataclasses.fields(self):
            if f.name != "model" and getattr(self, f.name) is not None:
                out[f.name] = getattr(self, f.name)
        return out

    # -- running ------------------------------------------------------------------
    def reset(self, q0: float, qdot0: float = 0.0, p0: float | None = None) -> None:
        """Clear the state; the proxy starts at ``p0`` (default: the measured ``q0``)."""
        if self.model is None:
            raise ParameterError(f"{self.type_name}: no nominal model; use with_model(plant)")
        self._c[L.C_P0] = math.nan if p0 is None else float(p0)
        L.controller_reset(self.ctype, float(q0), float(qdot0), self._c, self._state)
        self._sig[:] = np.nan
        object.__setattr__(self, "_ready", True)

    def step(self, t: float, q: float, qdot: float, qd: float, qd_dot: float = 0.0,
             qd_ddot: float = 0.0) -> float:
        """One sample: measurement and reference at ``t`` -> input ``u``."""
        if not self._ready:
            raise RuntimeError(f"{self.type_name}: call reset(q0, qdot0) before step()")
        F = float
        if not (type(t) is F and type(q) is F and type(qdot) is F and type(qd) is F
                and type(qd_dot) is F and type(qd_ddot) is F):  # fast path: all floats
            args = (t, q, qdot, qd, qd_dot, qd_ddot)
            for name, x in zip(_STEP_ARGS, args, strict=True):
                if isinstance(x, bool) or not isinstance(x, numbers.Real):
                    raise ParameterError(f"{self.type_name}.step: {name} must be a real "
                                         f"number, got {x!r}")
            t, q, qdot, qd, qd_dot, qd_ddot = (float(x) for x in args)
        if self._pylaws is not None:
            step = self._pylaws["controller_step"]
        else:
            step = L.controller_step
        return step(self.ctype, t, q, qdot, qd, qd_dot, qd_ddot, self._mtype, self._m, self._c,
                    self._state, self._sig)

    @property
    def signals(self) -> dict[str, float]:
        """Internal signals of the last step (NaN where a law has no such signal)."""
        return {name: float(self._sig[i]) for i, name in enumerate(L.SIGNALS)}

    @property
    def state(self) -> np.ndarray:
        """A copy of the internal state vector (layout ``proxsmc.engine.controllers.ST_*``: proxy
        position, proxy rate, integral, last valid output, super-twisting w, the TDE's last
        valid sample, the held estimate of f + d, the RBF weights; the implicit stsmc keeps its
        predicted next sigma_q in the proxy rate's place and its perturbation estimate p_hat
        [q-unit/s^2] in the integral's)."""
        return self._state.copy()


_ALL_EST_KEYS = tuple(dict.fromkeys(k for ks in ESTIMATOR_KEYS.values() for k in ks))


@dataclass(frozen=True, kw_only=True, eq=False)
class ModelBased(Controller):
    """Base of the laws that compensate ``f``: the estimator of ``f + d`` they use."""

    estimator: str = param("-", "estimator of f + d: 'model' (the nominal model's f_hat), "
                           "'tde' (time-delay estimation) or 'rbf' (online RBF network)",
                           "model", kind=str, choices=tuple(ESTIMATORS))
    b_bar: float | None = param("input-gain unit", "constant b_bar of tde / rbf (default: the "
                                "model's b_hat at the measurement)", None)
    tde_cutoff: float | None = param("Hz", "cutoff of the first-order low-pass on the tde "
                                     "estimate (default: none)", None, lo=0.0, lo_open=True)
    rbf_nq: int | None = param("-", "rbf centres along q (default 7; rbf_nq * rbf_nv <= "
                               f"{L.N_RBF_MAX})", None, kind=int, lo=1, hi=L.N_RBF_MAX)
    rbf_nv: int | None = param("-", "rbf centres along q' (default 7)", None, kind=int, lo=1,
                               hi=L.N_RBF_MAX)
    rbf_q_min: float | None = param("q-unit", "lowest rbf centre (default: the model's "
                                    "operating range)", None)
    rbf_q_max: float | None = param("q-unit", "highest rbf centre (default: the model's "
                                    "operating range)", None)
    rbf_v_max: float | None = param("q-unit/s", "rbf centres span [-rbf_v_max, rbf_v_max] in "
                                    "q' (required for rbf)", None, lo=0.0, lo_open=True)
    rbf_width: float | None = param("-", "rbf widths as a multiple of the centre spacing "
                                    "(default 1)", None, lo=0.0, lo_open=True)
    rbf_gain: float | None = param("1/s^2", "adaptation gain Gamma_w of W' = -Gamma_w phi "
                                   "sigma (required for rbf)", None, lo=0.0)
    rbf_w_max: float | None = param("q-unit/s^2", "projection radius: ||W|| <= rbf_w_max "
                                    "(required for rbf)", None, lo=0.0, lo_open=True)
    rbf_prior: str | None = param("-", "'model': f_hat = f_model + W' phi; 'none': f_hat = "
                                  "W' phi (default model)", None, kind=str,
                                  choices=("model", "none"))

    def _check_common(self):
        super()._check_common()
        own = ESTIMATOR_KEYS.get(self.estimator, ())
        for key in _ALL_EST_KEYS:
            if key not in own and getattr(self, key) is not None:
                users = [e for e, ks in ESTIMATOR_KEYS.items() if key in ks]
                raise ParameterError(f"{key} is a parameter of estimator = "
                                     f"{' or '.join(repr(u) for u in users)}, not of "
                                     f"estimator = '{self.estimator}'")
        est = ESTIMATOR_CLASSES[self.estimator]
        for key in est.required:
            if getattr(self, key) is None:
                spec = field_specs(type(self))[key]
                raise ParameterError(f"estimator = '{est.name}' needs {key} ({spec['doc']}, "
                                     f"{spec['unit']})")
        if self.b_bar is not None and self.b_bar == 0.0:
            raise ParameterError("b_bar must not be 0 (the law divides by it)")
        if self.model is not None and self.b_bar is not None \
                and self.b_bar * self.model.b_sign < 0.0:
            raise ParameterError(f"b_bar ({self.b_bar!r}) must have the model's input "
                                 f"direction (sign {self.model.b_sign:+g})")
        est.check(self)

    def tde_ratio(self, plant: Plant, q, v) -> np.ndarray:
        """``b / b_bar`` of ``plant`` over the grid ``q x v`` (b_bar: the constant ``b_bar`` or
        this controller's guarded model b_hat at the same point)."""
        out = []
        bmin = self.b_min if self.b_min is not None else self.model.b_min_default
        for qi in np.atleast_1d(q):
            for vi in np.atleast_1d(v):
                b = plant.fb(float(qi), float(vi))[1]
                if self.b_bar is not None:
                    bb = self.b_bar
                else:
                    bb = self.model.fb(float(qi), float(vi))[1]
                    if self.model.b_sign * bb < bmin:
                        bb = self.model.b_sign * bmin
                out.append(b / bb)
        return np.array(out)

    def check_tde_condition(self, plant: Plant, q, v, what: str = "the plant") -> bool:
        """Warn (:class:`EstimatorWarning`) when ``0 < b / b_bar < 2`` fails on the grid;
        True when it holds everywhere."""
        r = self.tde_ratio(plant, q, v)
        ok = bool(np.all((r > 0.0) & (r < 2.0)))
        if not ok:
            warnings.warn(f"estimator = 'tde': b / b_bar of {what} spans [{np.min(r):.3g}, "
                          f"{np.max(r):.3g}] over q in [{np.min(q):.6g}, {np.max(q):.6g}], "
                          f"outside (0, 2): the condition |1 - b/b_bar| < 1 of the time-delay "
                          f"estimate fails there", EstimatorWarning, stacklevel=4)
        return ok

    def to_array(self) -> np.ndarray:
        c = super().to_array()
        est = ESTIMATOR_CLASSES[self.estimator]
        c[L.X_EST] = est.code
        c[L.X_BBAR] = math.nan if self.b_bar is None else self.b_bar
        c[L.X_CUT] = 0.0
        est.fill(self, c)
        return c

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        est = ESTIMATOR_CLASSES[self.estimator]
        for key in est.defaults:  # the defaults filled in, as the parameter vector has them
            out[key] = est.value(self, key)
        if est is RBFEstimator and self.model is not None:
            out["rbf_q_min"], out["rbf_q_max"] = RBFEstimator.q_range(self)
        return out

    @property
    def rbf_weights(self) -> np.ndarray:
        """The RBF weights (rbf_nq x rbf_nv, row i: centre i along q) of the last step."""
        if self.estimator != "rbf":
            raise ParameterError(f"{self.type_name}: estimator is '{self.estimator}', not 'rbf'")
        nq, nv = (RBFEstimator.value(self, k) for k in ("rbf_nq", "rbf_nv"))
        return self._state[L.ST_RBF:L.ST_RBF + nq * nv].reshape(nq, nv).copy()


def check_estimators(estimators: dict[str, type[Estimator]]) -> None:
    """Refuse estimator descriptors whose keys are not :class:`ModelBased` fields (declared
    there with their units and ranges) or whose codes collide."""
    fields = field_specs(ModelBased)
    for name, cls in estimators.items():
        bad = [k for k in (*cls.keys, *cls.required, *cls.defaults) if k not in fields]
        if bad:
            raise TypeError(f"estimator '{name}': keys without a ModelBased field: {bad}")
        if not set(cls.required) | set(cls.defaults) <= set(cls.keys):
            raise TypeError(f"estimator '{name}': required and defaulted keys must be its own")
    codes = [c.code for c in estimators.values()]
    if len(set(codes)) != len(codes):
        raise TypeError(f"estimator codes collide: {codes}")


check_estimators(ESTIMATOR_CLASSES)


CONTROLLERS: dict[str, type[Controller]] = {}  # type name -> class, in registration order
_BUILTIN_CODES = {"epsmc": L.EPSMC, "psmc": L.PSMC, "smc": L.SMC, "smc-bl": L.SMC_BL,
                  "pid": L.PID, "stsmc": L.STSMC}  # the built-in laws' codes (fixed)


def register_controller(cls: type[Controller]) -> type[Controller]:
    """Register a control law (a :class:`Controller` subclass that declares its descriptor:
    ``type_name``, ``gains``, ``law`` and, where it has them, ``sliding``, ``default_gains``,
    ``tuning_rule``, ``c_export``, ``verify_detail``).  It is then reachable from every
    command: scenario files, ``simulate``, ``sweep``, ``compare``, ``tune --suggest``,
    ``verify``, and ``export-c`` (or refused there, naming it, without ``c_export``).  Use as a
    class decorator; returns the class.  A law registered at run time (not one of proxsmc's)
    gets the next free code; its runs compile in kernels of their own, keyed by the source of
    the law's module (:func:`law_source_hash`)."""
    if not (isinstance(cls, type) and issubclass(cls, Controller)) or cls is Controller:
        raise ParameterError(f"register_controller takes a Controller subclass, got {cls!r}")
    name = check_registrable(CONTROLLERS, cls, "controller")
    if cls.law is None:
        raise ParameterError(f"{cls.__name__}: no compiled law (the class attribute 'law')")
    if (cls.gap is None) != (cls.proxy_bound is None):
        raise ParameterError(f"{cls.__name__}: a proxy law declares both 'gap' and "
                             "'proxy_bound' (or neither)")
    bad = [g for g, i in cls.gains.items()
           if not (isinstance(i, int) and L.N_HEADER <= i < L.N_HEADER + L.N_LAW)]
    if bad:
        raise ParameterError(f"{cls.__name__}: gains {bad} must map to indices "
                             f"{L.N_HEADER}..{L.N_HEADER + L.N_LAW - 1} of the parameter vector")
    cls.ctype = registered_code(CONTROLLERS, name, _BUILTIN_CODES, "ctype")
    CONTROLLERS[name] = cls
    _install()
    return cls


def unregister_controller(name: str) -> None:
    """Remove a law registered at run time (proxsmc's own stay)."""
    unregister(CONTROLLERS, name, "controller", is_builtin, _install)


def _install() -> None:
    from ..engine import joints

    L.install_laws([(c.ctype, c.law, c.sliding) for c in CONTROLLERS.values()])
    joints.install_proxy_gaps([(c.ctype, c.gap) for c in CONTROLLERS.values()
                               if c.gap is not None])
    from ..engine import pyloop

    pyloop.forget()  # the interpreted tier's namespace is built again with the new tables


def _plant_source_hash(cls) -> str:
    from ..plants import plant_source_hash

    return plant_source_hash(cls)


def is_builtin(cls: type[Controller]) -> bool:
    """Whether ``cls`` is one of proxsmc's own laws (its source hashed into the compile
    cache's folder name; a law registered from elsewhere is keyed by its own source)."""
    return (_BUILTIN_CODES.get(cls.type_name) == cls.ctype
            and cls.__module__.rsplit(".", 1)[0] == __package__)


def law_source_hash(cls: type[Controller]) -> str:
    """"" for proxsmc's own laws, else the hash of the source of the law's modules
    (:func:`proxsmc.params.source_hash`): what its kernels are keyed by."""
    return "" if is_builtin(cls) else source_hash(cls, (cls.law,))


def make_controller(type_name: str, **values) -> Controller:
    """Build a registered controller by its scenario name."""
    if type_name not in CONTROLLERS:
        from ..params import suggest

        raise ParameterError(f"unknown controller type '{type_name}'"
                             + suggest(type_name, CONTROLLERS)
                             + f"; known: {', '.join(CONTROLLERS)}")
    return CONTROLLERS[type_name](**values)
