"""Validated, frozen parameter sets.

Every component of proxsmc (plant, controller, reference, disturbance, sensor)
declares its parameters once, as fields of a frozen dataclass made with
:func:`param`.  Each field carries its unit, a one-line description and its
admissible range; :func:`check_fields` validates an instance once, naming the
offending parameter.  Scenario files map one-to-one onto these fields.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import sys
from typing import Any

__all__ = ["ParameterError", "ScenarioError", "RangeWarning", "param", "check_fields",
           "field_specs", "suggest"]


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type, or out of its range."""

    def __init__(self, message="", *args):
        # one line, whatever a user's key names contain (newline, escape sequences...)
        text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(message))
        super().__init__(text, *args)


class ScenarioError(ParameterError):
    """A scenario file or table is malformed (unknown key, bad type, bad value...)."""


class RangeWarning(UserWarning):
    """A reference leaves the plant's operating range: it cannot be tracked there."""


class Checked(type):
    """Metaclass of the parameter dataclasses: unknown or missing keyword arguments raise
    a ParameterError naming them (with a "did you mean"), not a TypeError."""

    def __call__(cls, *args, **kwargs):
        if dataclasses.is_dataclass(cls) and not args:
            fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
            for key in kwargs:
                if key not in fields:
                    raise ParameterError(f"{cls.__name__}: unknown parameter '{key}'"
                                         + suggest(key, fields)
                                         + f"; known: {', '.join(fields)}")
            missing = [k for k, f in fields.items() if k not in kwargs
                       and f.default is dataclasses.MISSING
                       and f.default_factory is dataclasses.MISSING]
            if missing:
                raise ParameterError(f"{cls.__name__}: missing required parameter "
                                     f"'{missing[0]}'")
        return super().__call__(*args, **kwargs)


def param(
    unit: str,
    doc: str,
    default: Any = dataclasses.MISSING,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    kind: type = float,
    choices: tuple | None = None,
):
    """Declare one parameter field.

    Parameters
    ----------
    unit : str
        SI unit of the value ("m", "kPa", "1/s^2", "-" for dimensionless...).
    doc : str
        One-line description.
    default : optional
        Default value; omit for a parameter the user must choose consciously.
    lo, hi : float, optional
        Admissible closed range; ``lo_open`` makes the lower bound strict.
    kind : type
        ``float``, ``int``, ``bool`` or ``str``; ``tuple``: one float per joint of an
        n-joint robot (a number for every joint, or a list), each within the range.
    choices : tuple, optional
        Admissible values for a string parameter.
    """
    meta = dict(unit=unit, doc=doc, lo=lo, hi=hi, lo_open=lo_open, kind=kind, choices=choices)
    return dataclasses.field(default=default, metadata=meta)


def field_specs(cls) -> dict[str, dict]:
    """Name -> metadata (unit, doc, range, kind, required) of a parameter dataclass."""
    out = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        meta = dict(f.metadata)
        meta["required"] = (f.default is dataclasses.MISSING
                            and f.default_factory is dataclasses.MISSING)
        meta["default"] = None if meta["required"] else f.default
        out[f.name] = meta
    return out


def suggest(name: str, options) -> str:
    """A ' (did you mean 'x'?)' hint, or an empty string (case-insensitive match)."""
    lower = {str(o).lower(): str(o) for o in options}
    close = difflib.get_close_matches(str(name).lower(), list(lower), n=1, cutoff=0.6)
    return f" (did you mean '{lower[close[0]]}'?)" if close else ""


def finite_number(value) -> bool:
    """An int or float (not bool) that is finite as a float (huge ints are not)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    if isinstance(value, int):
        return abs(value) <= sys.float_info.max
    return math.isfinite(value)


def _coerce(where: str, name: str, value: Any, meta: dict) -> Any:
    kind = meta.get("kind", float)
    label = f"{where}.{name}" if where else name
    if kind is list:  # a list of names
        if not isinstance(value, list | tuple) or not all(isinstance(x, str) for x in value):
            raise ParameterError(f"{label} must be a list of strings, got {value!r}")
        return tuple(value)
    if kind is tuple:  # one value per joint: a number (every joint) or a list of numbers
        items = list(value) if isinstance(value, list | tuple) else [value]
        if not items:
            raise ParameterError(f"{label} must be a number or a non-empty list of numbers, "
                                 f"got {value!r}")
        one = {**meta, "kind": float}
        return tuple(_coerce(where, f"{name}[{i}]", x, one) for i, x in enumerate(items))
    if kind is bool:
        if not isinstance(value, bool):
            raise ParameterError(f"{label} must be true or false, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ParameterError(f"{label} must be a string, got {value!r}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ParameterError(
                f"{label} must be one of {', '.join(map(str, choices))}; got {value!r}"
                + suggest(value, choices)
            )
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        try:
            import numpy as np

            if isinstance(value, np.integer | np.floating) and not isinstance(value, np.bool_):
                value = value.item()
            else:
                raise TypeError
        except TypeError:
            raise ParameterError(f"{label} must be a number, got {value!r}") from None
    if kind is int:
        if isinstance(value, float):
            if not value.is_integer():
                raise ParameterError(f"{label} must be an integer, got {value!r}")
            value = int(value)
    elif isinstance(value, int) and abs(value) > sys.float_info.max:
        raise ParameterError(f"{label} must be finite, got an integer of "
                             f"{len(str(abs(value)))} digits")
    else:
        value = float(value)
    if not finite_number(value):
        raise ParameterError(f"{label} must be finite, got {value!r}")
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = meta.get("unit", "")
    unit = "" if unit in ("-", None) else " " + unit  # "-": dimensionless, no unit to print
    if lo is not None:
        if meta.get("lo_open") and not value > lo:
            raise ParameterError(f"{label} must be > {lo:g}{unit}, got {value!r}")
        if not meta.get("lo_open") and not value >= lo:
            raise ParameterError(f"{label} must be >= {lo:g}{unit}, got {value!r}")
    if hi is not None and not value <= hi:
        raise ParameterError(f"{label} must be <= {hi:g}{unit}, got {value!r}")
    return value


def check_fields(obj, where: str = "") -> None:
    """Validate and normalise (in place, frozen-safe) every declared field of ``obj``."""
    for f in dataclasses.fields(obj):
        if not f.metadata or "unit" not in f.metadata:
            continue
        value = getattr(obj, f.name)
        if value is None and f.default is None:
            continue
        object.__setattr__(obj, f.name, _coerce(where, f.name, value, f.metadata))


def build(cls, values: dict, where: str, extra_ok: tuple = ()):
    """Instantiate parameter dataclass ``cls`` from a mapping, refusing unknown keys."""
    specs = {k: m for k, m in field_specs(cls).items() if not m.get("internal")}
    for key in values:
        if key not in specs and key not in extra_ok:
            raise ScenarioError(
                f"[{where}] unknown key '{key}'" + suggest(key, list(specs) + list(extra_ok))
                + f"; known keys: {', '.join(specs)}"
            )
    missing = [k for k, m in specs.items() if m["required"] and k not in values]
    if missing:
        raise ScenarioError(f"[{where}] missing required key '{missing[0]}'"
                            f" ({specs[missing[0]]['doc']}, {specs[missing[0]]['unit']})")
    kwargs = {k: v for k, v in values.items() if k in specs}
    try:
        return cls(**kwargs)
    except ScenarioError:
        raise
    except ParameterError as exc:
        raise ScenarioError(f"[{where}] {exc}") from None


# -- registries of compiled components (plants, control laws, disturbance kinds) -----------
def check_registrable(registry: dict, cls, what: str) -> str:
    """The ``type_name`` of ``cls``, refused when it is not a name or another class holds it
    in ``registry`` (``what``: "plant", "controller", "disturbance")."""
    name = cls.type_name
    if not isinstance(name, str) or not name or name != name.strip():
        raise ParameterError(f"{cls.__name__}: type_name must be a non-empty name, got "
                             f"{name!r}")
    if name in registry and registry[name] is not cls:
        raise ParameterError(f"{what} type '{name}' is already registered "
                             f"({registry[name].__qualname__})")
    return name


def registered_code(registry: dict, name: str, builtin_codes: dict, attr: str) -> int:
    """The code a component registered under ``name`` gets in the compiled tables: its own
    for proxsmc's components (``builtin_codes``), the one it has if it is registered
    already, else the next free one (``attr``: the class attribute holding the code)."""
    if name in builtin_codes:
        return builtin_codes[name]
    if name in registry:
        return getattr(registry[name], attr)
    used = {getattr(c, attr) for c in registry.values()} | set(builtin_codes.values())
    return max(used) + 1


def unregister(registry: dict, name: str, what: str, builtin, install) -> None:
    """Remove the component registered at run time under ``name`` and rebuild the tables
    (``install()``); proxsmc's own (``builtin(cls)``) stay."""
    cls = registry.get(name)
    if cls is None:
        raise ParameterError(f"no {what} type '{name}' is registered")
    if builtin(cls):
        raise ParameterError(f"'{name}' is one of proxsmc's own {what}s: it stays registered")
    del registry[name]
    install()


def source_hash(cls, functions=()) -> str:
    """A short hash of the source of the modules that define ``cls`` and ``functions``
    (compiled or not): what the kernels of a component registered at run time are keyed by
    (:mod:`proxsmc.engine.kernel_key`), so that an edited component compiles afresh."""
    import hashlib
    import inspect
    import sys

    h = hashlib.sha256(cls.__qualname__.encode())
    mods = {cls.__module__} | {getattr(getattr(f, "py_func", f), "__module__", cls.__module__)
                               for f in functions}
    for mod in sorted(mods):
        try:
            h.update(inspect.getsource(sys.modules[mod]).encode())
        except (OSError, TypeError, KeyError):  # no source file (a REPL, exec): the functions'
            for f in functions:
                h.update(getattr(f, "py_func", f).__code__.co_code)
    return h.hexdigest()[:12]
