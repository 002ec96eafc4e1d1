"""Fill the C templates for one controller and its nominal model.

The templates (``templates/*.c``, ``*.h``) restate the laws of
:mod:`proxsmc.engine.controllers` and :mod:`proxsmc.engine.plants` in C, one function per
law.  What varies between exports -- the names and values of the parameters, the state and
the signals -- is read here from the Python side (the parameter-vector layouts, the
controller's ``to_array()``, the model's ``layout``, ``SIGNALS``), so that the C struct
fields are the Python names and a change of layout cannot pass unnoticed.
"""

from __future__ import annotations

import math
import re
from importlib import resources
from string import Template

from ..controllers import Controller, SMCBoundaryLayer
from ..engine import controllers as L
from ..params import ParameterError, field_specs

__all__ = ["generate_c", "file_names", "PREFIX_RE"]

PREFIX_RE = re.compile(r"^[a-z][a-z0-9_]{0,30}$")

# the common header of the controller parameter vector: index -> (C name, unit, doc)
HEADER_FIELDS = {
    L.C_T: ("T", "s", "sample period"),
    L.C_UMIN: ("u_min", "u", "lowest output (the model's input limit)"),
    L.C_UMAX: ("u_max", "u", "highest output"),
    L.C_BSIGN: ("b_sign", "-", "expected sign of b_hat"),
    L.C_BMIN: ("b_min", "input-gain unit", "smallest |b_hat| divided by"),
    L.C_P0: ("p0", "q-unit", "initial proxy position (NaN: the first measured q)"),
    L.C_QLO: ("q_lo", "q-unit", "lowest accepted measured position"),
    L.C_QHI: ("q_hi", "q-unit", "highest accepted measured position"),
    L.C_ONINV: ("on_invalid", "-", f"on a refused measurement: {L.ON_INVALID_HOLD} hold the "
                "last output, "
                f"{L.ON_INVALID_SAFE} output u_safe"),
    L.C_USAFE: ("u_safe", "u", "the safe output"),
}
# the state vector: index -> (C name, doc)
STATE_FIELDS = {
    L.ST_P: ("p", "proxy position p_{k-1} [q-unit] (NaN: not yet started)"),
    L.ST_PDOT: ("p_dot", "proxy rate [q-unit/s] (stsmc implicit: the predicted next sigma_q)"),
    L.ST_A: ("a", "integral (PSMC: of p - q; PID: of the error) [q-unit s] (stsmc implicit: "
             "the perturbation estimate p_hat [q-unit/s^2])"),
    L.ST_ULAST: ("u_last", "last valid output [u] (NaN: none yet)"),
    L.ST_W: ("w", "super-twisting integral w [q-unit/s^2]"),
    L.ST_VPREV: ("v_prev", "TDE: velocity of the last valid sample [q-unit/s] (NaN: none)"),
    L.ST_TPREV: ("t_prev", "TDE: time of the last valid sample [s] (NaN: none)"),
    L.ST_FEST: ("f_est", "held (filtered) estimate of f + d [q-unit/s^2] (NaN: none)"),
}
# the RBF weights: one array after the scalars
RBF_FIELD = "rbf_w"
# the estimator block of the parameter vector: index -> (C name, unit, doc)
ESTIMATOR_FIELDS = {
    L.X_EST: ("estimator", "-", f"{L.EST_MODEL} model, {L.EST_TDE} tde, {L.EST_RBF} rbf"),
    L.X_BBAR: ("b_bar", "input-gain unit", "constant b_bar (NaN: the model's b_hat)"),
    L.X_CUT: ("tde_cutoff", "Hz", "low-pass cutoff of the tde estimate (0: none)"),
    L.X_NQ: ("rbf_nq", "-", "rbf centres along q"),
    L.X_NV: ("rbf_nv", "-", "rbf centres along q'"),
    L.X_QLO: ("rbf_q_min", "q-unit", "lowest rbf centre"),
    L.X_QHI: ("rbf_q_max", "q-unit", "highest rbf centre"),
    L.X_VMAX: ("rbf_v_max", "q-unit/s", "rbf centres span [-rbf_v_max, rbf_v_max] in q'"),
    L.X_GW: ("rbf_gain", "1/s^2", "adaptation gain Gamma_w"),
    L.X_WMAX: ("rbf_w_max", "q-unit/s^2", "projection radius of ||W||"),
    L.X_PRIOR: ("rbf_prior", "-", "1: f_hat = f_model + W'phi, 0: W'phi"),
    L.X_WIDTH: ("rbf_width", "-", "rbf widths / centre spacing"),
}
# the sliding variable of the RBF adaptation, per law (engine.controllers.adapt_sliding)
ADAPT_SLIDING_DEFAULT = "    return qd_d - v + c->H * (qd - q);"
SIGNAL_DOCS = {
    "p": "proxy position [q-unit]", "p_dot": "proxy rate [q-unit/s]",
    "sigma_p": "proxy sliding variable", "sigma_q": "plant sliding variable",
    "coupling": "coupling (bounded by Gamma or F)", "u_cmd": "command before the limits [u]",
    "saturated": "1 if the output was limited", "b_clamped": "1 if b_hat was clamped",
    "f_hat": "model f at the measurement", "b_hat": "model b (after the guard)",
    "invalid": "1 if the measurement (or the law's result) was refused",
    "w": "super-twisting integral w (after the step)", "w_norm": "||W|| of the rbf weights",
}
def _check_layouts():
    """The C side names every entry of the Python vectors; refuse to export otherwise."""
    missing = [i for i in range(L.N_HEADER) if i not in HEADER_FIELDS]
    if missing or len(HEADER_FIELDS) != L.N_HEADER:
        raise RuntimeError(f"proxsmc.codegen is out of date: controller header entries "
                           f"{missing} have no C name")
    if (sorted(STATE_FIELDS) != list(range(L.ST_RBF))
            or L.N_STATE != L.ST_RBF + L.N_RBF_MAX):
        raise RuntimeError("proxsmc.codegen is out of date: the state vector changed")
    if sorted(ESTIMATOR_FIELDS) != list(range(L.X_EST, L.N_CPARAM)):
        raise RuntimeError("proxsmc.codegen is out of date: the estimator block changed")
    if (L.ST_P, L.ST_PDOT, L.ST_A) != (0, 1, 2):
        raise RuntimeError("proxsmc.codegen is out of date: controller_step restores s[0..2]")
    unknown = [s for s in L.SIGNALS if s not in SIGNAL_DOCS]
    if unknown:
        raise RuntimeError(f"proxsmc.codegen is out of date: signals {unknown} undocumented")


def file_names(prefix: str) -> tuple[str, str, str]:
    """(header, source, harness) file names for ``prefix``."""
    return f"{prefix}.h", f"{prefix}.c", f"{prefix}_harness.c"


def c_double(x: float) -> str:
    """A C99 literal that reads back as exactly ``x``."""
    x = float(x)
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    return repr(x)


def _template(name: str) -> Template:
    text = (resources.files("proxsmc.codegen") / "templates" / name).read_text("utf-8")
    return Template(text)


def _fill(name: str, values: dict) -> str:
    return _template(name).substitute(values)


def _field_lines(fields) -> str:
    """``double name; /* doc */`` lines from (name, doc) pairs."""
    width = max(len(n) for n, _ in fields)
    return "\n".join(f"    double {n};{' ' * (width - len(n))} /* {d} */" for n, d in fields)


def _param_fields(controller: Controller):
    """[(C name, vector index, unit, doc)] of the controller's parameter vector."""
    out = [(n, i, u, d) for i, (n, u, d) in sorted(HEADER_FIELDS.items())]
    gains = dict(controller.gains)
    if controller.ctype == L.SMC:
        gains.update(SMCBoundaryLayer.gains)  # one law for both: phi is read only by smc-bl
    specs = field_specs(type(controller))
    for name, idx in gains.items():
        spec = specs.get(name) or field_specs(SMCBoundaryLayer)[name]
        doc = spec["doc"]
        if name == "output":
            doc = "0: u = (tau + qd'' - f_hat)/b_hat (model), 1: u = u0 + tau (force)"
        elif name == "discretization":
            doc = ("1: implicit (closed-form backward Euler of the switching terms, with the "
                   "perturbation estimate), 0: explicit")
        elif spec.get("kind") is bool:
            doc = f"1: {doc}; 0: not"
        if controller.ctype == L.SMC and name not in controller.gains:
            doc = "unused by smc (boundary layer of smc-bl)"
        out.append((name, idx, spec["unit"], doc))
    out.extend((n, i, u, d) for i, (n, u, d) in sorted(ESTIMATOR_FIELDS.items()))
    return out


def generate_c(controller: Controller, *, prefix: str = "psmc",
               source: str = "a proxsmc controller") -> dict[str, str]:
    """The C files of ``controller`` and its nominal model: {file name: text}.

    Parameters
    ----------
    controller : proxsmc.Controller
        With its nominal model set; the model must be a built-in plant.
    prefix : str
        C identifier prefix of the types and functions (lower case, <= 31 characters).
    source : str
        Where the controller came from, for the files' headers.
    """
    from .. import __version__

    _check_layouts()
    if not isinstance(controller, Controller):
        raise ParameterError(f"controller must be a proxsmc Controller, got "
                             f"{type(controller).__name__}")
    if not isinstance(prefix, str) or not PREFIX_RE.match(prefix):
        raise ParameterError(f"prefix must be a lower-case C identifier of at most 31 "
                             f"characters (letters, digits, _), got {prefix!r}")
    model = controller.model
    if model is None:
        raise ParameterError(f"{controller.type_name}: no nominal model; use "
                             "controller.with_model(plant)")
    if type(model).c_model is None:
        raise ParameterError(f"model type '{model.type_name}' cannot be exported to C: its "
                             "class declares no C model (c_model); the plants that can: "
                             f"{', '.join(_builtin_names())}")
    export = type(controller).c_export
    if export is None:
        raise ParameterError(f"controller type '{controller.type_name}' cannot be exported to "
                             "C: its class declares no C template (c_export)")
    c = controller.to_array()
    m = model.to_array()
    pfields = _param_fields(controller)
    mspecs = field_specs(type(model))
    mfields = [(name, i, mspecs[name]["unit"], mspecs[name]["doc"])
               for i, name in enumerate(model.layout)]
    law_files, law_call = export["templates"], export["call"]
    q_unit, u_unit = model.units["q"], model.units["u"]
    P = {"P": prefix}
    values = {
        "P": prefix, "GUARD": f"{prefix.upper()}_H", "version": __version__,
        "source": source.replace("*/", "* /"), "ctype": controller.type_name,
        "mtype": model.type_name, "q_unit": q_unit, "u_unit": u_unit,
        "param_fields": _field_lines([(n, f"{d} [{u}]") for n, _, u, d in pfields]),
        "model_fields": _field_lines([(n, f"{d} [{u}]") for n, _, u, d in mfields]),
        "state_fields": _field_lines([STATE_FIELDS[i] for i in range(L.ST_RBF)]
                                     + [(f"{RBF_FIELD}[{L.N_RBF_MAX}]", "rbf weights, row-major "
                                         "(i along q, j along q') [q-unit/s^2]")]),
        "signal_fields": _field_lines([(s, SIGNAL_DOCS[s]) for s in L.SIGNALS]),
        "signal_names": ",".join(L.SIGNALS),
        "model_code": _fill(type(model).c_model, P),
        "law_code": "\n".join(_fill(f, P) for f in law_files),
        "law_call": Template(law_call).substitute(P),
        "estimator_code": _fill("estimator.c", {
            **P, "EST_TDE": c_double(L.EST_TDE), "EST_RBF": c_double(L.EST_RBF),
            "adapt_sliding_body": export.get("adapt_sliding", ADAPT_SLIDING_DEFAULT)}),
        "EST_MODEL": c_double(L.EST_MODEL),
        "ON_INVALID_HOLD": c_double(L.ON_INVALID_HOLD),
        "clear_signals": "\n".join(f"    sig->{s} = NAN;" for s in L.SIGNALS),
        "init_params": "\n".join(f"    c->par.{n} = {c_double(c[i])};" for n, i, _, _ in pfields),
        "init_model": "\n".join(f"    c->model.{n} = {c_double(m[i])};" for n, i, _, _ in mfields),
        "zero_state": _zero_state("c->state."),
        "zero_state_s": _zero_state("s->"),
        "print_signals": "\n".join(f'    printf(",%.17g", c->sig.{s});' for s in L.SIGNALS),
    }
    header, src, harness = file_names(prefix)
    return {header: _fill("header.h", values), src: _fill("source.c", values),
            harness: _fill("harness.c", values)}


def _zero_state(ref: str) -> str:
    """C lines setting every state entry to 0 (``ref``: ``c->state.`` or ``s->``)."""
    lines = [f"    {ref}{STATE_FIELDS[i][0]} = 0.0;" for i in range(L.ST_RBF)]
    lines.append(f"    {{\n        int i;\n        for (i = 0; i < {L.N_RBF_MAX}; i++) {{\n"
                 f"            {ref}{RBF_FIELD}[i] = 0.0;\n        }}\n    }}")
    return "\n".join(lines)


def _builtin_names():
    from ..plants import PLANTS

    return [cls.type_name for cls in PLANTS.values() if cls.c_model is not None]
