"""Discrete-time controllers: the paper's EPSMC, Kikuuwe's PSMC, SMC, boundary-layer SMC,
super-twisting SMC, PID.

Each controller is a frozen dataclass of validated gains plus its own state.
``reset(q0, qdot0)`` before the first ``step``; ``step(t, q, qdot, qd, qd_dot,
qd_ddot)`` returns the input ``u`` (inside the model's limits) and updates
``signals`` (``p``, ``p_dot``, ``sigma_p``, ``sigma_q``, ``coupling``, ``u_cmd``,
``saturated``, ``b_clamped``, ``f_hat``, ``b_hat``).  The law itself is the
compiled function in :mod:`proxsmc.engine.controllers`, shared with the
simulator and the batch engine.

The nominal model (``model``) is a plant object: the controller evaluates
``f_hat, b_hat`` from it at the measured state.  ``b_hat`` is clamped to the
model's expected sign and to magnitude ``b_min`` (default: the plant's
``b_min_default``); the clamp is flagged in ``signals["b_clamped"]``.

The model-based laws (all but PID) take ``estimator``: ``"model"`` (default) uses the
model's ``f_hat``; ``"tde"`` a time-delay estimate of ``f + d`` and ``"rbf"`` an online RBF
network (docs/model-free.md), both with ``b_hat = b_bar``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .engine import controllers as L
from .params import (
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
from .plants import Plant

__all__ = ["Controller", "EPSMC", "PSMC", "SMC", "SMCBoundaryLayer", "STSMC", "PID",
           "CONTROLLERS", "make_controller", "EstimatorWarning", "ESTIMATOR_KEYS",
           "Estimator", "ESTIMATOR_CLASSES", "register_controller", "unregister_controller"]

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
    # the index in c of the coupling's bound of a proxy law whose implicit step
    # proxsmc.engine.joints.proxy_gap knows (the n-joint "ball" proxy); None: no ball
    proxy_bound: ClassVar[int | None] = None
    # the compiled law, f(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig) -> u (a proxsmc jit
    # function; proxsmc.engine.controllers.LAW_ARGS)
    law: ClassVar[Callable | None] = None
    # what the RBF estimator adapts on: (index of H in c, H is a time constant); None: S_H
    sliding: ClassVar[tuple[int, bool] | None] = None
    # plant type -> gains for compare (units of the class; T and b_min from the scenario)
    default_gains: ClassVar[dict[str, dict]] = {}
    # the C export: {"templates": (files in proxsmc/codegen/templates), "call": the law's
    # call in controller_step, "adapt_sliding": the body of adapt_sliding}; None: none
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
            from .engine.pyloop import USER_MODEL, python_laws

            object.__setattr__(self, "_mtype", USER_MODEL)
            object.__setattr__(self, "_pylaws", python_laws(None, self.model))
        elif law_source_hash(type(self)) or _plant_source_hash(type(self.model)):
            # a law or model registered at run time: step() runs the laws interpreted (the
            # compiled step's tables, cached on disk, know proxsmc's own components only)
            from .engine.pyloop import python_laws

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


class EstimatorWarning(UserWarning):
    """The time-delay estimator's condition ``0 < b / b_bar < 2`` fails somewhere in the
    operating range (docs/model-free.md): the estimation error may grow instead of decay."""


class Estimator:
    """An estimator's descriptor: how a model-based law gets ``f + d`` (docs/model-free.md).

    ``name`` (the controller key ``estimator``), ``code`` (``X_EST``), ``keys`` (the
    controller keys it owns, declared with their units on :class:`ModelBased`; refused with
    any other estimator), ``required`` (those it cannot do without), ``defaults`` (what the
    others default to), ``law`` (compiled: ``(f_hat + d_hat, b_hat) = law(ctype, t, q, v, qd,
    qd', f_model, b_model, c, s, sig)``, :data:`proxsmc.engine.controllers.EST_ARGS`; None for
    the nominal model itself), :meth:`check` (the checks of a controller with it) and
    :meth:`fill` (its entries of the parameter vector).  :data:`ESTIMATORS`,
    :data:`ESTIMATOR_KEYS`, the ``estimator`` key's choices and the compiled table are built
    from the descriptors (the C export's ``estimator.c`` restates the tde and rbf laws)."""

    name: ClassVar[str] = ""
    code: ClassVar[int] = -1
    keys: ClassVar[tuple[str, ...]] = ()
    required: ClassVar[tuple[str, ...]] = ()
    defaults: ClassVar[dict[str, Any]] = {}
    law: ClassVar[Any] = None

    @classmethod
    def value(cls, ctrl, key):
        """The controller's ``key``, or this estimator's default for it."""
        v = getattr(ctrl, key)
        return cls.defaults.get(key) if v is None else v

    @classmethod
    def check(cls, ctrl) -> None:
        """Refuse what this estimator cannot do with ``ctrl`` (its model may be None)."""

    @classmethod
    def fill(cls, ctrl, c: np.ndarray) -> None:
        """Write this estimator's entries of ``ctrl``'s parameter vector ``c``."""


class ModelEstimator(Estimator):
    """The nominal model's ``f_hat`` (the paper's law)."""

    name = "model"
    code = L.EST_MODEL


class TimeDelayEstimator(Estimator):
    """Time-delay estimation: ``a_hat_{k-1} - b_bar u_{k-1}``, optionally low-passed."""

    name = "tde"
    code = L.EST_TDE
    keys = ("b_bar", "tde_cutoff")
    law = L.tde_law

    @classmethod
    def check(cls, ctrl) -> None:
        if ctrl.tde_cutoff is not None and not ctrl.tde_cutoff < 0.5 / ctrl.T:
            raise ParameterError(f"tde_cutoff ({ctrl.tde_cutoff:g} Hz) must be below the "
                                 f"Nyquist frequency 1 / (2 T) = {0.5 / ctrl.T:g} Hz of T = "
                                 f"{ctrl.T:g} s")
        if ctrl.model is not None and ctrl.b_bar is not None:
            lo, hi = ctrl.model.operating_range()
            if math.isfinite(lo) and math.isfinite(hi):
                qs = np.linspace(lo, hi, 21)
                ctrl.check_tde_condition(ctrl.model, qs, np.zeros(1), "the nominal model")

    @classmethod
    def fill(cls, ctrl, c: np.ndarray) -> None:
        c[L.X_CUT] = 0.0 if ctrl.tde_cutoff is None else ctrl.tde_cutoff


class RBFEstimator(Estimator):
    """An online RBF network ``f_hat = [f_model +] W' phi(q, q')`` with projection."""

    name = "rbf"
    code = L.EST_RBF
    keys = ("b_bar", "rbf_nq", "rbf_nv", "rbf_q_min", "rbf_q_max", "rbf_v_max", "rbf_width",
            "rbf_gain", "rbf_w_max", "rbf_prior")
    required = ("rbf_v_max", "rbf_gain", "rbf_w_max")
    defaults = {"rbf_nq": 7, "rbf_nv": 7, "rbf_width": 1.0, "rbf_prior": "model"}
    law = L.rbf_law

    @classmethod
    def q_range(cls, ctrl) -> tuple[float, float]:
        lo, hi = ctrl.model.operating_range()
        return (lo if ctrl.rbf_q_min is None else ctrl.rbf_q_min,
                hi if ctrl.rbf_q_max is None else ctrl.rbf_q_max)

    @classmethod
    def check(cls, ctrl) -> None:
        nq, nv = cls.value(ctrl, "rbf_nq"), cls.value(ctrl, "rbf_nv")
        if nq * nv > L.N_RBF_MAX:
            raise ParameterError(f"rbf_nq * rbf_nv must be <= {L.N_RBF_MAX}, got {nq} * {nv}")
        if ctrl.model is not None:
            lo, hi = cls.q_range(ctrl)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ParameterError(f"rbf_q_min ({lo!r}) must be finite and below rbf_q_max "
                                     f"({hi!r}); set both for a model without a finite "
                                     "operating range")

    @classmethod
    def fill(cls, ctrl, c: np.ndarray) -> None:
        c[L.X_NQ] = cls.value(ctrl, "rbf_nq")
        c[L.X_NV] = cls.value(ctrl, "rbf_nv")
        c[L.X_QLO], c[L.X_QHI] = cls.q_range(ctrl)
        c[L.X_VMAX] = ctrl.rbf_v_max
        c[L.X_GW] = ctrl.rbf_gain
        c[L.X_WMAX] = ctrl.rbf_w_max
        c[L.X_PRIOR] = 1.0 if cls.value(ctrl, "rbf_prior") == "model" else 0.0
        c[L.X_WIDTH] = cls.value(ctrl, "rbf_width")


ESTIMATOR_CLASSES: dict[str, type[Estimator]] = {
    c.name: c for c in (ModelEstimator, TimeDelayEstimator, RBFEstimator)}
ESTIMATORS = {name: c.code for name, c in ESTIMATOR_CLASSES.items()}  # name -> X_EST code
# the keys owned by each estimator (refused with the others)
ESTIMATOR_KEYS = {name: c.keys for name, c in ESTIMATOR_CLASSES.items() if c.keys}
_ALL_EST_KEYS = tuple(dict.fromkeys(k for ks in ESTIMATOR_KEYS.values() for k in ks))
L.install_estimators([(c.code, c.law) for c in ESTIMATOR_CLASSES.values()])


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


@dataclass(frozen=True, kw_only=True, eq=False)
class EPSMC(ModelBased):
    """Extended model-based PSMC of the paper, eq. (2)-(7), backward-Euler proxy.

    The coupling ``K_P (p-q) + K_D (p'-q')`` is bounded by ``Gamma`` at every
    sample (``m_p = 0``): the safety property.
    """

    type_name: ClassVar[str] = "epsmc"
    ctype: ClassVar[int] = L.EPSMC
    gains: ClassVar[dict[str, int]] = {"KP": L.E_KP, "KD": L.E_KD, "H": L.E_H,
                                       "Gamma": L.E_GAMMA, "m_p": L.E_MP}
    is_proxy: ClassVar[bool] = True
    law = L.epsmc_law
    proxy_bound = L.E_GAMMA
    sliding = (L.E_H, False)
    default_gains = {
        "pma": {"KP": 40000.0, "KD": 400.0, "H": 5.0, "Gamma": 20.0},
        "arm2": {"KP": 2500.0, "KD": 100.0, "H": 5.0, "Gamma": 60.0},  # per joint, rad/s^2
        "pendulum": {"KP": 10000.0, "KD": 200.0, "H": 10.0, "Gamma": 20.0},
        "maglev": {"KP": 40000.0, "KD": 400.0, "H": 10.0, "Gamma": 5.0},
        "msd": {"KP": 10000.0, "KD": 200.0, "H": 10.0, "Gamma": 20.0},
    }
    c_export = {"templates": ("proxy.c", "law_epsmc.c"),
                "call": "${P}_epsmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, par, s, sig)"}

    @staticmethod
    def tuning_rule(b, controller):
        h = b.h_slope
        return {
            "KP": b.band(lambda w: w * w, "K_P = w_c^2 (coupling bandwidth pi/(10 T))"),
            "KD": (2.0 * b.w_c - h, b.w_lo, 4.0 * b.w_hi,
                   "K_D = 2 sqrt(K_P) - H (damping ratio (K_D + H) / (2 sqrt(K_P)) = 1)"),
            "H": (h, b.w_ref / 5.0, 10.0 * b.w_ref, "H = 2 w_ref (reference RMS frequency)"),
            "Gamma": b.decade(b.accel, "Gamma = |b_hat| (u_max - u_min) / 2 (model at mid "
                            "input)"),
        }

    @staticmethod
    def tuning_held(b, controller):
        return {"m_p": 0.0}

    KP: float = param("1/s^2", "virtual-coupling stiffness K_P", lo=0.0)
    KD: float = param("1/s", "virtual-coupling damping K_D", lo=0.0)
    H: float = param("1/s", "sliding-surface slope H (1/H: time constant of the slow recovery)",
                     lo=0.0, lo_open=True)
    Gamma: float = param("q-unit/s^2", "switching gain: bound of the coupling acceleration",
                         lo=0.0)
    m_p: float = param("-", "proxy mass (0: massless proxy)", 0.0, lo=0.0)

    def _check(self):
        if self.KP + self.KD / self.T <= 0.0:
            raise ParameterError("KP and KD cannot both be 0")


@dataclass(frozen=True, kw_only=True, eq=False)
class PSMC(ModelBased):
    """Kikuuwe et al. (2010) PSMC: PID coupling, massless proxy, force limit F.

    ``tau = K_P (p-q) + K_I a + K_D (p'-q')``, ``tau in F Sgn((qd - p) + H (qd' - p'))``.
    ``output = "model"``: ``u = (tau + qd'' - f_hat) / b_hat`` (tau an acceleration);
    ``output = "force"``: ``u = u0 + tau`` (tau in the input unit).
    """

    type_name: ClassVar[str] = "psmc"
    ctype: ClassVar[int] = L.PSMC
    gains: ClassVar[dict[str, int]] = {"KP": L.K_KP, "KI": L.K_KI, "KD": L.K_KD, "H": L.K_H,
                                       "F": L.K_F, "output": L.K_OUT, "u0": L.K_U0}
    is_proxy: ClassVar[bool] = True
    law = L.psmc_law
    proxy_bound = L.K_F
    sliding = (L.K_H, True)
    default_gains = {
        "pma": {"KP": 40000.0, "KI": 100000.0, "KD": 400.0, "H": 0.2, "F": 20.0,
                "output": "model"},
        "arm2": {"KP": 2700.0, "KI": 27000.0, "KD": 90.0, "H": 0.2, "F": 60.0,
                 "output": "model"},
        "pendulum": {"KP": 10000.0, "KI": 20000.0, "KD": 200.0, "H": 0.1, "F": 20.0,
                     "output": "model"},
        "maglev": {"KP": 40000.0, "KI": 100000.0, "KD": 400.0, "H": 0.1, "F": 5.0,
                   "output": "model"},
        "msd": {"KP": 10000.0, "KI": 20000.0, "KD": 200.0, "H": 0.1, "F": 20.0,
                "output": "model"},
    }
    c_export = {"templates": ("proxy.c", "law_psmc.c"),
                "call": "${P}_psmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, par, s, sig)",
                "adapt_sliding": "    return qd_d - v + (qd - q) / c->H;"}

    @staticmethod
    def tuning_rule(b, controller):
        force = getattr(controller, "output", "model") == "force"
        s = 1.0 / b.b_op if force else 1.0
        unit = " / |b_hat|" if force else ""
        return {
            "KP": b.band(lambda w: 3.0 * w * w * s, f"K_P = 3 w_c^2{unit} (triple pole at "
                       "-w_c)"),
            "KI": b.band(lambda w: w ** 3 * s, f"K_I = w_c^3{unit} (triple pole at -w_c)"),
            "KD": b.band(lambda w: 3.0 * w * s, f"K_D = 3 w_c{unit} (triple pole at -w_c)"),
            "H": b.decade(1.0 / b.h_slope, "H = 1 / (2 w_ref): time constant of the recovery"),
            "F": b.decade(b.u_half if force else b.accel,
                        "F = (u_max - u_min) / 2 (force output)" if force else
                        "F = |b_hat| (u_max - u_min) / 2 (model at mid input)"),
        }

    @staticmethod
    def tuning_held(b, controller):
        # u0 +- F spans the input range (only where the scenario leaves u0 at 0)
        return ({"u0": b.u_mid} if getattr(controller, "output", "model") == "force"
                and getattr(controller, "u0", 0.0) == 0.0 else {})

    KP: float = param("1/s^2 (model) or u/q-unit (force)", "PID proportional gain", lo=0.0)
    KI: float = param("1/s^3 (model) or u/(q-unit s) (force)", "PID integral gain", 0.0, lo=0.0)
    KD: float = param("1/s (model) or u s/q-unit (force)", "PID derivative gain", lo=0.0)
    H: float = param("s", "time constant of the overdamped recovery from large errors",
                     lo=0.0, lo_open=True)
    F: float = param("q-unit/s^2 (model) or u (force)", "bound of the coupling tau", lo=0.0)
    output: str = param("-", "how tau reaches the plant", "model", kind=str,
                        choices=("model", "force"))
    u0: float = param("u", "input offset in force mode", 0.0)

    def _gain_value(self, name):
        if name == "output":
            return 0.0 if self.output == "model" else 1.0
        return getattr(self, name)

    def _check(self):
        if self.KP + self.KI * self.T + self.KD / self.T <= 0.0:
            raise ParameterError("KP, KI and KD cannot all be 0")
        if self.output == "force" and self.estimator != "model":
            raise ParameterError(f"estimator = '{self.estimator}' needs output = 'model' (with "
                                 "output = 'force' the law uses no f_hat)")


@dataclass(frozen=True, kw_only=True, eq=False)
class SMC(ModelBased):
    """Model-based SMC: ``u = (qd'' - f_hat + H (qd' - q') + Gamma sgn(sigma_q)) / b_hat``."""

    type_name: ClassVar[str] = "smc"
    ctype: ClassVar[int] = L.SMC
    gains: ClassVar[dict[str, int]] = {"H": L.S_H, "Gamma": L.S_GAMMA}
    law = L.smc_plain_law
    sliding = (L.S_H, False)
    default_gains = {"pma": {"H": 5.0, "Gamma": 20.0}, "pendulum": {"H": 10.0, "Gamma": 20.0},
                     "arm2": {"H": 20.0, "Gamma": 20.0},
                     "maglev": {"H": 10.0, "Gamma": 5.0}, "msd": {"H": 10.0, "Gamma": 20.0}}
    c_export = {"templates": ("law_smc.c",),
                "call": "${P}_smc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, par, s, sig, 0)"}

    @staticmethod
    def tuning_rule(b, controller):
        return {"H": (b.h_slope, b.w_ref / 5.0, b.w_hi,
                      "H = 2 w_ref (reference RMS frequency), up to the coupling range"),
                "Gamma": b.decade(b.accel, "Gamma = |b_hat| (u_max - u_min) / 2")}

    H: float = param("1/s", "sliding-surface slope H", lo=0.0, lo_open=True)
    Gamma: float = param("q-unit/s^2", "switching gain", lo=0.0)


@dataclass(frozen=True, kw_only=True, eq=False)
class SMCBoundaryLayer(ModelBased):
    """SMC with a boundary layer: ``sgn(sigma_q)`` replaced by ``sat(sigma_q / phi)``."""

    type_name: ClassVar[str] = "smc-bl"
    ctype: ClassVar[int] = L.SMC_BL
    gains: ClassVar[dict[str, int]] = {"H": L.S_H, "Gamma": L.S_GAMMA, "phi": L.S_PHI}
    law = L.smc_bl_law
    sliding = (L.S_H, False)
    default_gains = {"pma": {"H": 5.0, "Gamma": 20.0, "phi": 0.01},
                     "pendulum": {"H": 10.0, "Gamma": 20.0, "phi": 0.1},
                     "maglev": {"H": 10.0, "Gamma": 5.0, "phi": 0.01},
                     "msd": {"H": 10.0, "Gamma": 20.0, "phi": 0.1},
                     "arm2": {"H": 20.0, "Gamma": 20.0, "phi": 0.5}}
    c_export = {"templates": ("law_smc.c",),
                "call": "${P}_smc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, par, s, sig, 1)"}

    @staticmethod
    def tuning_rule(b, controller):
        out = SMC.tuning_rule(b, controller)
        out["phi"] = b.decade(b.accel / b.w_c, "phi = Gamma / w_c (linear gain of the layer w_c)")
        return out

    H: float = param("1/s", "sliding-surface slope H", lo=0.0, lo_open=True)
    Gamma: float = param("q-unit/s^2", "switching gain", lo=0.0)
    phi: float = param("q-unit/s", "boundary-layer thickness", lo=0.0, lo_open=True)


@dataclass(frozen=True, kw_only=True, eq=False)
class STSMC(ModelBased):
    """Super-twisting SMC (Levant 1993) on the sliding variable s = sigma_q of eq. (3):
    ``u = (qd'' - f_hat + H (qd' - q') + k1 |s|^(1/2) sgn(s) + w) / b_hat``, ``w' = k2 sgn(s)``.

    ``discretization = "implicit"`` (Brogliato, Polyakov & Efimov 2020: the set-valued terms at
    the new sample, closed form, with the perturbation the last period showed; no steady
    offset, docs/model-free.md) or ``"explicit"`` (Euler); ``p_cutoff`` low-passes the implicit
    form's perturbation estimate (for a noisy velocity); ``anti_windup`` holds w while the
    command is beyond an input limit and w would push it further.  w and the estimate start at
    0 on ``reset`` and are held on a refused sample.
    """

    type_name: ClassVar[str] = "stsmc"
    ctype: ClassVar[int] = L.STSMC
    gains: ClassVar[dict[str, int]] = {"H": L.W_H, "k1": L.W_K1, "k2": L.W_K2,
                                       "discretization": L.W_IMPL, "anti_windup": L.W_AW,
                                       "p_cutoff": L.W_PCUT}
    law = L.stsmc_law
    sliding = (L.W_H, False)
    # docs/model-free.md's gains on the PMA (H 1/s, k1 (m/s)^(1/2)/s, k2 m/s^3)
    default_gains = {"pma": {"H": 20.0, "k1": 20.0, "k2": 400.0}}
    c_export = {"templates": ("law_stsmc.c",),
                "call": "${P}_stsmc_law(t, q, v, qd, qd_d, qd_dd, fh, bh, par, s, sig)"}
    verify_detail = ("super-twisting SMC: no proxy, and V of eq. (12)-(15) is not its "
                     "Lyapunov function (Moreno & Osorio's is)")

    @staticmethod
    def tuning_rule(b, controller):
        import math


        lr = b.perturbation_rate
        text = "L = |b_hat| (u_max - u_min) / 2 w_ref (model error at mid input, at w_ref)"
        return {"H": (b.h_slope, b.w_ref / 5.0, b.w_hi,
                      "H = 2 w_ref (reference RMS frequency), up to the coupling range"),
                "k1": b.decade(1.5 * math.sqrt(lr), f"k1 = 1.5 sqrt(L) (Levant), {text}"),
                "k2": b.decade(1.1 * lr, "k2 = 1.1 L (k2 > L is necessary; Levant)")}

    H: float = param("1/s", "sliding-surface slope H", lo=0.0, lo_open=True)
    k1: float = param("(q-unit/s)^(1/2)/s", "gain of the |s|^(1/2) sgn(s) term (k1 > 0: "
                      "without it the law is no super-twisting)", lo=0.0, lo_open=True)
    k2: float = param("q-unit/s^3", "gain of the integral term, w' = k2 sgn(s) (k2 > L, the "
                      "perturbation's rate, is necessary)", lo=0.0, lo_open=True)
    discretization: str = param("-", "'implicit' (closed-form backward Euler of the switching "
                                "terms) or 'explicit' (forward Euler)", "implicit", kind=str,
                                choices=("implicit", "explicit"))
    anti_windup: bool = param("-", "hold w while the command is beyond an input limit and w "
                              "pushes further", True, kind=bool)
    p_cutoff: float = param("Hz", "implicit: first-order low-pass cutoff of the perturbation "
                            "estimate (0: none, the exact one-step estimate)", 0.0, lo=0.0)

    def _check(self):
        super()._check()
        if self.discretization == "explicit" and self.p_cutoff != 0.0:
            raise ParameterError("p_cutoff is a parameter of discretization = 'implicit', not "
                                 "of discretization = 'explicit'")

    def _gain_value(self, name):
        if name == "discretization":
            return 1.0 if self.discretization == "implicit" else 0.0
        if name == "anti_windup":
            return 1.0 if self.anti_windup else 0.0
        return getattr(self, name)


@dataclass(frozen=True, kw_only=True, eq=False)
class PID(Controller):
    """Discrete PID ``u = u0 + s (KP e + KI sum(T e) + KD (qd' - q'))`` with conditional-
    integration anti-windup at the model's input limits; ``s`` is the model's ``b_sign``
    (the input's direction: -1 for the maglev), the only thing PID takes from the model."""

    type_name: ClassVar[str] = "pid"
    ctype: ClassVar[int] = L.PID
    gains: ClassVar[dict[str, int]] = {"KP": L.P_KP, "KI": L.P_KI, "KD": L.P_KD, "u0": L.P_U0,
                                       "anti_windup": L.P_AW}
    uses_model: ClassVar[bool] = False
    law = L.pid_std_law
    # force-type gains: kPa/m... on the PMA, N m/rad... on the pendulum, N/m... on the msd; no
    # maglev: b < 0 and PID gains are >= 0 with u = u0 + KP e + ..., which destabilises
    default_gains = {"pma": {"KP": 2e5, "KI": 1e6, "KD": 2000.0, "u0": 400.0},
                     "pendulum": {"KP": 400.0, "KI": 1000.0, "KD": 20.0, "u0": 0.0},
                     "msd": {"KP": 2000.0, "KI": 10000.0, "KD": 60.0, "u0": 0.0},
                     "arm2": {"KP": 400.0, "KI": 400.0, "KD": 20.0, "u0": 0.0}}  # N m/rad
    c_export = {"templates": ("law_pid.c",),
                "call": "${P}_pid_law(t, q, v, qd, qd_d, qd_dd, par, s, sig)",
                "adapt_sliding": "    (void)q;\n    (void)v;\n    (void)qd;\n    (void)qd_d;\n"
                                 "    (void)c;\n    return 0.0; /* pid has no estimator */"}

    @staticmethod
    def tuning_rule(b, controller):
        s = 1.0 / b.b_op
        return {
            "KP": b.band(lambda w: 3.0 * w * w * s, "K_P = 3 w_c^2 / |b_hat| (triple pole)"),
            "KI": b.band(lambda w: w ** 3 * s, "K_I = w_c^3 / |b_hat| (triple pole)"),
            "KD": b.band(lambda w: 3.0 * w * s, "K_D = 3 w_c / |b_hat| (triple pole)"),
        }

    KP: float = param("u/q-unit", "proportional gain", lo=0.0)
    KI: float = param("u/(q-unit s)", "integral gain", 0.0, lo=0.0)
    KD: float = param("u s/q-unit", "derivative gain", 0.0, lo=0.0)
    u0: float = param("u", "input offset (feed-forward bias)", 0.0)
    anti_windup: bool = param("-", "hold the integral while the output is at a limit and the "
                              "error pushes further (false: the plain PID that winds up)",
                              True, kind=bool)

    def _gain_value(self, name):
        if name == "anti_windup":
            return 1.0 if self.anti_windup else 0.0
        return getattr(self, name)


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
    L.install_laws([(c.ctype, c.law, c.sliding) for c in CONTROLLERS.values()])
    from .engine import pyloop

    pyloop.forget()  # the interpreted tier's namespace is built again with the new tables


def _plant_source_hash(cls) -> str:
    from .plants import plant_source_hash

    return plant_source_hash(cls)


def is_builtin(cls: type[Controller]) -> bool:
    """Whether ``cls`` is one of proxsmc's own laws (its source hashed into the compile
    cache's folder name; a law registered from elsewhere is keyed by its own source)."""
    return _BUILTIN_CODES.get(cls.type_name) == cls.ctype and cls.__module__ == __name__


def law_source_hash(cls: type[Controller]) -> str:
    """"" for proxsmc's own laws, else the hash of the source of the law's modules
    (:func:`proxsmc.params.source_hash`): what its kernels are keyed by."""
    return "" if is_builtin(cls) else source_hash(cls, (cls.law,))


for _cls in (EPSMC, PSMC, SMC, SMCBoundaryLayer, STSMC, PID):
    register_controller(_cls)
del _cls


def make_controller(type_name: str, **values) -> Controller:
    """Build a registered controller by its scenario name."""
    if type_name not in CONTROLLERS:
        from .params import suggest

        raise ParameterError(f"unknown controller type '{type_name}'"
                             + suggest(type_name, CONTROLLERS)
                             + f"; known: {', '.join(CONTROLLERS)}")
    return CONTROLLERS[type_name](**values)
