"""Discrete-time controllers: the paper's EPSMC, Kikuuwe's PSMC, SMC, boundary-layer SMC, PID.

Each controller is a frozen dataclass of validated gains plus its own state.
``reset(q0, qdot0)`` before the first ``step``; ``step(t, q, qdot, qd, qd_dot,
qd_ddot)`` returns the input ``u`` (inside the model's limits) and updates
``signals`` (``p``, ``p_dot``, ``sigma_p``, ``sigma_q``, ``coupling``, ``u_cmd``,
``saturated``, ``b_clamped``, ``f_hat``, ``b_hat``).  The law itself is the
compiled function in :mod:`proxsmc.laws.controllers`, shared with the
simulator and the batch engine.

The nominal model (``model``) is a plant object: the controller evaluates
``f_hat, b_hat`` from it at the measured state.  ``b_hat`` is clamped to the
model's expected sign and to magnitude ``b_min`` (default: the plant's
``b_min_default``); the clamp is flagged in ``signals["b_clamped"]``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .laws import controllers as L
from .params import Checked, ParameterError, check_fields, param
from .plants import Plant

__all__ = ["Controller", "EPSMC", "PSMC", "SMC", "SMCBoundaryLayer", "PID", "CONTROLLERS",
           "make_controller"]

_STEP_ARGS = ("t", "q", "qdot", "qd", "qd_dot", "qd_ddot")


@dataclass(frozen=True, kw_only=True, eq=False)
class Controller(metaclass=Checked):
    """Base: sample period, nominal model, b guard. Subclasses add gains."""

    type_name: ClassVar[str] = ""
    ctype: ClassVar[int] = -1
    gains: ClassVar[dict[str, int]] = {}
    uses_model: ClassVar[bool] = True
    is_proxy: ClassVar[bool] = False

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
        if not self.model.compiled:
            from .pyloop import USER_MODEL, python_laws

            object.__setattr__(self, "_mtype", USER_MODEL)
            object.__setattr__(self, "_pylaws", python_laws(None, self.model))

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
        if self._mtype < 0:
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
        """A copy of the internal state vector (proxy position, proxy rate, integral, -)."""
        return self._state.copy()


@dataclass(frozen=True, kw_only=True, eq=False)
class EPSMC(Controller):
    """Extended model-based PSMC of the paper, eq. (2)-(7), backward-Euler proxy.

    The coupling ``K_P (p-q) + K_D (p'-q')`` is bounded by ``Gamma`` at every
    sample (``m_p = 0``): the safety property.
    """

    type_name: ClassVar[str] = "epsmc"
    ctype: ClassVar[int] = L.EPSMC
    gains: ClassVar[dict[str, int]] = {"KP": L.E_KP, "KD": L.E_KD, "H": L.E_H,
                                       "Gamma": L.E_GAMMA, "m_p": L.E_MP}
    is_proxy: ClassVar[bool] = True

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
class PSMC(Controller):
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


@dataclass(frozen=True, kw_only=True, eq=False)
class SMC(Controller):
    """Model-based SMC: ``u = (qd'' - f_hat + H (qd' - q') + Gamma sgn(sigma_q)) / b_hat``."""

    type_name: ClassVar[str] = "smc"
    ctype: ClassVar[int] = L.SMC
    gains: ClassVar[dict[str, int]] = {"H": L.S_H, "Gamma": L.S_GAMMA}

    H: float = param("1/s", "sliding-surface slope H", lo=0.0, lo_open=True)
    Gamma: float = param("q-unit/s^2", "switching gain", lo=0.0)


@dataclass(frozen=True, kw_only=True, eq=False)
class SMCBoundaryLayer(Controller):
    """SMC with a boundary layer: ``sgn(sigma_q)`` replaced by ``sat(sigma_q / phi)``."""

    type_name: ClassVar[str] = "smc-bl"
    ctype: ClassVar[int] = L.SMC_BL
    gains: ClassVar[dict[str, int]] = {"H": L.S_H, "Gamma": L.S_GAMMA, "phi": L.S_PHI}

    H: float = param("1/s", "sliding-surface slope H", lo=0.0, lo_open=True)
    Gamma: float = param("q-unit/s^2", "switching gain", lo=0.0)
    phi: float = param("q-unit/s", "boundary-layer thickness", lo=0.0, lo_open=True)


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


CONTROLLERS: dict[str, type[Controller]] = {c.type_name: c for c in (EPSMC, PSMC, SMC,
                                                                    SMCBoundaryLayer, PID)}


def make_controller(type_name: str, **values) -> Controller:
    """Build a registered controller by its scenario name."""
    if type_name not in CONTROLLERS:
        from .params import suggest

        raise ParameterError(f"unknown controller type '{type_name}'"
                             + suggest(type_name, CONTROLLERS)
                             + f"; known: {', '.join(CONTROLLERS)}")
    return CONTROLLERS[type_name](**values)
