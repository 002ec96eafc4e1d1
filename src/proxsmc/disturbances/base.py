"""The disturbances' base class :class:`Disturbance`, the zero and the Python-callable kinds,
and the registry of the kinds."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..engine import disturbance as L
from ..params import (
    ParameterError,
    check_fields,
    check_registrable,
    registered_code,
    unregister,
)


@dataclass(frozen=True, kw_only=True)
class Disturbance:
    """A disturbance kind's descriptor: its scenario name ``type_name``, its code ``dtype``,
    its parameters (the dataclass fields, with units), their places in the vector ``dp``
    (``layout``, from ``D_A0``), its compiled law ``law(t, dp)`` (None: d = 0) and whether
    the exact integrator has its forced response in closed form (``exact``: proxsmc's own
    kinds; a run with another kind steps RK4 or Radau).  A subclass becomes a scenario's
    ``[disturbance] type`` through
    :func:`register_disturbance`."""

    type_name: ClassVar[str] = ""
    dtype: ClassVar[int] = L.NONE
    layout: ClassVar[tuple[str, ...]] = ()
    law: ClassVar[Any] = None
    exact: ClassVar[bool] = True

    def __post_init__(self):
        check_fields(self)

    @property
    def compiled(self) -> bool:
        return True

    def to_array(self) -> np.ndarray:
        d = np.zeros(L.N_DPARAM)
        d[L.D_TYPE] = self.dtype
        for i, name in enumerate(self.layout):
            d[L.D_A0 + i] = getattr(self, name)
        return d

    def __call__(self, t: float) -> float:
        """d(t), by the kind's own compiled law [q-unit/s^2]."""
        law = type(self).law
        return 0.0 if law is None else float(law(float(t), self.to_array()))

    def to_dict(self) -> dict[str, Any]:
        out = {"type": self.type_name}
        out.update({f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        return out


@dataclass(frozen=True, kw_only=True)
class NoDisturbance(Disturbance):
    type_name: ClassVar[str] = "none"


@dataclass(frozen=True, kw_only=True)
class CallableDisturbance(Disturbance):
    """A user function ``d(t)``; runs on the pure-Python path."""

    type_name: ClassVar[str] = "callable"
    exact: ClassVar[bool] = False
    func: Callable = dataclasses.field(default=None, metadata={"internal": True})

    def __post_init__(self):
        if not callable(self.func):
            raise ParameterError("CallableDisturbance needs a callable func(t)")

    @property
    def compiled(self) -> bool:
        return False

    def to_array(self) -> np.ndarray:
        d = np.zeros(L.N_DPARAM)
        d[L.D_TYPE] = -1.0
        return d

    def __call__(self, t):
        return float(self.func(t))


DISTURBANCES: dict[str, type[Disturbance]] = {}  # type name -> class, in registration order
_BUILTIN = {"none": L.NONE, "constant": L.CONSTANT, "sine": L.SINE, "step": L.STEP}


def register_disturbance(cls: type[Disturbance]) -> type[Disturbance]:
    """Register a compiled disturbance kind (a :class:`Disturbance` subclass declaring
    ``type_name``, ``layout`` (at most four parameters) and ``law``): it is then a scenario's
    ``[disturbance] type``, and its law is compiled into the kernels that use it.  Returns
    the class (usable as a decorator).  A kind registered at run time gets the next free
    code; runs with it take their own kernels (keyed by its source)."""
    name = check_registrable(DISTURBANCES, cls, "disturbance")
    if len(cls.layout) > L.N_DPARAM - L.D_A0:
        raise ParameterError(f"{cls.__name__}: at most {L.N_DPARAM - L.D_A0} parameters "
                             f"in its vector, got {len(cls.layout)}")
    if name not in _BUILTIN and name not in DISTURBANCES:
        if cls.exact:
            raise ParameterError(f"{cls.__name__}: exact = True is for proxsmc's own kinds "
                                 "(the exact step's closed-form forced responses)")
        if cls.law is None:
            raise ParameterError(f"{cls.__name__}: no compiled law (the class attribute "
                                 "'law', d = law(t, dp))")
    cls.dtype = registered_code(DISTURBANCES, name, _BUILTIN, "dtype")
    DISTURBANCES[name] = cls
    _install()
    return cls


def unregister_disturbance(name: str) -> None:
    """Remove a disturbance kind registered at run time (proxsmc's own stay)."""
    unregister(DISTURBANCES, name, "disturbance", lambda c: c.type_name in _BUILTIN,
               _install)


def disturbance_source_hash(cls: type[Disturbance]) -> str:
    """"" for proxsmc's own kinds and for Python ones (not compiled), else the hash of the
    source of the kind's modules: what its kernels are keyed by."""
    if cls.type_name in _BUILTIN or cls.law is None:
        return ""
    from ..params import source_hash

    return source_hash(cls, (cls.law,))


def _install() -> None:
    L.install_disturbances([(c.dtype, c.law) for c in DISTURBANCES.values()])
    from ..engine import pyloop

    pyloop.forget()


def make_disturbance(type_name: str, **values) -> Disturbance:
    if type_name not in DISTURBANCES:
        from ..params import suggest

        raise ParameterError(f"unknown disturbance type '{type_name}'"
                             + suggest(type_name, DISTURBANCES)
                             + f"; known: {', '.join(DISTURBANCES)}")
    return DISTURBANCES[type_name](**values)
