"""python-control bridge (optional extra ``proxsmc[control]``).

- :func:`to_nlsys` -- a proxsmc controller as a discrete ``NonlinearIOSystem`` (``dt = T``)
  with the controller's own states, inputs ``q, qdot, qd, qd_dot, qd_ddot`` and output ``u``.
  Its update and output functions call the compiled law
  :func:`proxsmc.engine.controllers.controller_step`; nothing is restated.
- :func:`initial_state` -- the state vector after ``reset(q0, qdot0)``.
- :func:`plant_to_nlsys` -- a proxsmc plant sampled with a zero-order hold: a discrete system
  whose update is one period of proxsmc's own integrator
  (:func:`proxsmc.engine.integrate.hold_interval`), input ``u``, states and outputs
  ``q, qdot``.  Closing the loop of the two in python-control reproduces
  :func:`proxsmc.simulate`.
- :func:`from_nlsys` -- a continuous python-control plant with states ``(q, qdot)`` and one
  input, affine in the input, as a :class:`proxsmc.CallablePlant`.

Example::

    import control as ct
    from proxsmc.interop.control import initial_state, plant_to_nlsys, to_nlsys

    ctrl = to_nlsys(controller, name="ctrl")        # controller.model must be set
    plant = plant_to_nlsys(plant, controller.T, substeps=4, name="plant")
    loop = ct.interconnect([ctrl, plant], inplist=["ctrl.qd", "ctrl.qd_dot", "ctrl.qd_ddot"],
                           inputs=["qd", "qd_dot", "qd_ddot"],
                           outlist=["plant.q", "plant.qdot", "ctrl.u"],
                           outputs=["q", "qdot", "u"],
                           connections=[["ctrl.q", "plant.q"], ["ctrl.qdot", "plant.qdot"],
                                        ["plant.u", "ctrl.u"]])
    x0 = [*initial_state(controller, q0, qdot0), q0, qdot0]
    resp = ct.input_output_response(loop, t, ref, x0)   # ref: (3, len(t)) qd, qd', qd''
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import control
import numpy as np

from ..controllers import Controller
from ..disturbances import Disturbance, NoDisturbance
from ..engine import controllers as L
from ..engine import integrate as I
from ..engine.disturbance import DYNAMIC
from ..params import ParameterError
from ..plants import CallablePlant, Plant

__all__ = ["to_nlsys", "initial_state", "plant_to_nlsys", "from_nlsys", "STATE_NAMES",
           "CONTROLLER_INPUTS"]

CONTROLLER_INPUTS = ("q", "qdot", "qd", "qd_dot", "qd_ddot")
# names of the controller state vector's entries (proxsmc.engine.controllers ST_*)
_NAMED = {L.ST_P: "p", L.ST_PDOT: "p_dot", L.ST_A: "integral", L.ST_ULAST: "u_last"}
STATE_NAMES = tuple(_NAMED.get(i, f"s{i}") for i in range(L.N_STATE))


def _bound_law(controller: Controller):
    """(step function, model type code, c, m) of a controller with a nominal model."""
    if not isinstance(controller, Controller):
        raise ParameterError(f"controller must be a proxsmc Controller, got "
                             f"{type(controller).__name__}")
    if controller.model is None:
        raise ParameterError(f"{controller.type_name}: no nominal model; use "
                             "controller.with_model(plant)")
    c = controller.to_array()
    m = controller.model.to_array()
    if controller.model.compiled:
        return L.controller_step, controller.model.ptype, c, m
    from ..engine.pyloop import USER_MODEL, python_laws

    return python_laws(None, controller.model)["controller_step"], USER_MODEL, c, m


def initial_state(controller: Controller, q0: float, qdot0: float = 0.0,
                  p0: float | None = None) -> np.ndarray:
    """The controller state after ``reset(q0, qdot0, p0)`` (order :data:`STATE_NAMES`).

    ``q0`` in the position unit, ``qdot0`` in q-unit/s; ``p0`` the initial proxy position
    (default: the measured ``q0``).
    """
    _, _, c, _ = _bound_law(controller)
    c[L.C_P0] = math.nan if p0 is None else float(p0)
    s = L.new_state()
    L.controller_reset(controller.ctype, float(q0), float(qdot0), c, s)
    return s


def to_nlsys(controller: Controller, *, name: str | None = None) -> control.NonlinearIOSystem:
    """The controller as a discrete python-control system with ``dt = controller.T``.

    Parameters
    ----------
    controller : proxsmc.Controller
        With its nominal model set (``controller.with_model(plant)``).  Its parameters are
        read once; the object's own state is not touched.
    name : str, optional
        System name (python-control's default otherwise).

    Returns
    -------
    control.NonlinearIOSystem
        States :data:`STATE_NAMES` (proxy position, proxy rate, integral, last valid output;
        start them from :func:`initial_state`), inputs ``q, qdot, qd, qd_dot, qd_ddot``
        (measurement and reference at ``t_k``), output ``u`` (inside the model's input
        limits).  ``x[k+1]`` and ``u[k]`` both come from one call of
        :func:`proxsmc.engine.controllers.controller_step` on a copy of ``x[k]``.
    """
    step, mtype, c, m = _bound_law(controller)
    ctype = controller.ctype

    def run(t, x, u):
        s = np.array(x, dtype=np.float64)  # the law updates its state in place
        sig = L.new_signals()
        out = step(ctype, float(t), float(u[0]), float(u[1]), float(u[2]), float(u[3]),
                   float(u[4]), mtype, m, c, s, sig)
        return out, s

    def update(t, x, u, params):
        return run(t, x, u)[1]

    def output(t, x, u, params):
        return np.array([run(t, x, u)[0]])

    kw = {} if name is None else {"name": name}
    return control.nlsys(update, output, inputs=list(CONTROLLER_INPUTS), outputs=["u"],
                         states=list(STATE_NAMES), dt=controller.T, **kw)


def plant_to_nlsys(plant: Plant, T: float, *, substeps: int,
                   disturbance: Disturbance | None = None,
                   name: str | None = None,
                   integrator: str = "radau") -> control.NonlinearIOSystem:
    """The plant sampled with a zero-order hold on its input: a discrete system, ``dt = T``.

    Parameters
    ----------
    plant : proxsmc.Plant
        Built-in or user-defined plant.
    T : float
        Sample period [s].
    substeps : int
        Integrator substeps per period (what ``simulate`` uses: ``Run.substeps``, or
        ``plant.choose_integrator(T, q)``).
    disturbance : proxsmc disturbance, optional
        Additive acceleration ``d(t)`` [q-unit/s^2] (default none).
    name : str, optional
        System name.
    integrator : str
        ``"radau"`` (default), ``"rk4"`` or ``"exact"`` (what ``simulate`` ran:
        ``Run.integrator``; ``docs/integrators.md``).

    Returns
    -------
    control.NonlinearIOSystem
        Input ``u`` (saturated to the plant's ``[u_min, u_max]`` like the simulator's
        actuator, then held over the period), states and outputs ``q, qdot``.  The update is
        :func:`proxsmc.engine.integrate.hold` over one period.
    """
    if not isinstance(plant, Plant):
        raise ParameterError(f"plant must be a proxsmc Plant, got {type(plant).__name__}")
    if isinstance(T, bool) or not isinstance(T, int | float) or not T > 0 or \
            not math.isfinite(T):
        raise ParameterError(f"T must be a positive sample period in s, got {T!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise ParameterError(f"substeps must be a positive integer, got {substeps!r}")
    if integrator not in I.METHODS:
        raise ParameterError(f"integrator must be one of {', '.join(I.METHODS)}, "
                             f"got {integrator!r}")
    method = I.METHODS[integrator]
    dist = disturbance if disturbance is not None else NoDisturbance()
    if not isinstance(dist, Disturbance):
        raise ParameterError(f"disturbance must be a proxsmc Disturbance, got "
                             f"{type(dist).__name__}")
    pp = plant.to_array()
    dp = dist.to_array()
    if plant.compiled and dist.compiled:
        hold, ptype = I.hold, plant.ptype
    else:
        from ..engine.pyloop import USER_PLANT, python_laws

        hold = python_laws(plant, None, dist)["hold"]
        ptype = plant.ptype if plant.compiled else USER_PLANT
    u_min, u_max = plant.u_min, plant.u_max
    T = float(T)

    def update(t, x, u, params):
        uk = min(max(float(u[0]), u_min), u_max)  # the simulator's actuator saturation
        q, v, _ = hold(method, ptype, DYNAMIC, pp, float(x[0]), float(x[1]), float(t), T,
                       substeps, uk, uk, 0.0, dp)
        return np.array([q, v])

    def output(t, x, u, params):
        return np.array([x[0], x[1]], dtype=np.float64)

    kw = {} if name is None else {"name": name}
    return control.nlsys(update, output, inputs=["u"], outputs=["q", "qdot"],
                         states=["q", "qdot"], dt=T, **kw)


def from_nlsys(sys: control.NonlinearIOSystem, *, u_min: float, u_max: float,
               params: dict | None = None,
               probes: Sequence[tuple[float, float]] = ((0.0, 0.0), (0.1, 0.1), (-0.1, 0.05)),
               rtol: float = 1e-9, q_unit: str = "m", u_unit: str = "-",
               sign: float | None = None, b_min: float = 1e-9) -> CallablePlant:
    """A continuous python-control plant ``x = (q, q')``, one input, as a proxsmc plant.

    The plant must be of the class ``q'' = f(q, q', t) + b(q, q', t) u``: ``f`` is
    ``xdot[1]`` at ``u = 0`` and ``b = xdot[1](u = 1) - f``, both from the system's
    ``updfcn``.  At every probe state the system must have ``xdot[0] = q'`` and be affine in
    ``u``: ``xdot[1](u)`` at ``u_min`` and ``u_max`` must equal ``f + b u`` within ``rtol``;
    otherwise a :class:`proxsmc.ParameterError` says which check failed where.

    Parameters
    ----------
    sys : control.NonlinearIOSystem
        Continuous time (``dt = 0``), two states ``(q, q')``, one input.
    u_min, u_max : float
        Input limits [u-unit].
    params : dict, optional
        Parameter values passed to ``updfcn`` (over the system's own ``params``).
    probes : sequence of (q, qdot)
        States [q-unit, q-unit/s] where the structure is checked, inside the plant's domain.
    rtol : float
        Relative tolerance of the affinity check.
    q_unit, u_unit : str
        Units, for labels and reports.
    sign : float, optional
        Expected sign of ``b`` (+1 or -1; default: the sign of ``b`` at the first probe).
    b_min : float
        Smallest ``|b|`` a model-based controller divides by [q-unit/(s^2 u-unit)].

    Returns
    -------
    proxsmc.CallablePlant
        Runs through the simulator's pure-Python path (same laws and integrator).
    """
    if not isinstance(sys, control.NonlinearIOSystem):
        raise ParameterError(f"from_nlsys needs a control.NonlinearIOSystem, got "
                             f"{type(sys).__name__}")
    if not sys.isctime(strict=True):
        raise ParameterError(f"from_nlsys needs a continuous-time system (dt = 0), got "
                             f"dt = {sys.dt!r}")
    if sys.nstates != 2 or sys.ninputs != 1:
        raise ParameterError(f"from_nlsys needs 2 states (q, qdot) and 1 input, got "
                             f"{sys.nstates} states and {sys.ninputs} inputs")
    p = {**sys.params, **(params or {})}
    updfcn = sys.updfcn

    def xdot(q, v, t, u):
        out = np.asarray(updfcn(t, np.array([q, v], dtype=np.float64), np.array([u]), p),
                         dtype=np.float64).reshape(-1)
        if out.shape != (2,):
            raise ParameterError(f"updfcn returned {out.shape[0]} values, expected 2")
        return out

    last = {}

    def fb(q, v, t):
        key = (q, v, t)
        if last.get("key") != key:
            x0 = xdot(q, v, t, 0.0)
            x1 = xdot(q, v, t, 1.0)
            last["key"] = key
            last["fb"] = (float(x0[1]), float(x1[1] - x0[1]))
        return last["fb"]

    if not probes:
        raise ParameterError("probes must hold at least one state (q, qdot)")
    b_first = None
    for q, v in probes:
        q, v = float(q), float(v)
        f, b = fb(q, v, 0.0)
        if not (math.isfinite(f) and math.isfinite(b)):
            raise ParameterError(f"probe (q={q!r}, qdot={v!r}): f = {f!r}, b = {b!r} are not "
                                 "finite; give probes inside the plant's domain")
        for u in (0.0, 1.0, u_min, u_max):
            x = xdot(q, v, 0.0, u)
            if not abs(x[0] - v) <= rtol * (abs(v) + abs(x[0])):
                raise ParameterError(f"state 0 must be q and state 1 its rate: at probe "
                                     f"(q={q!r}, qdot={v!r}), u={u!r}, xdot[0] = {x[0]!r} "
                                     f"!= qdot")
            pred = f + b * u
            scale = abs(x[1]) + abs(f) + abs(b * u)
            if not abs(x[1] - pred) <= rtol * scale:
                raise ParameterError(f"the plant is not affine in u (q'' = f + b u): at probe "
                                     f"(q={q!r}, qdot={v!r}), u={u!r}, q'' = {x[1]!r} but "
                                     f"f + b u = {pred!r}")
        if b_first is None:
            b_first = b
    if sign is None:
        if b_first == 0.0:
            raise ParameterError("b = 0 at the first probe: give sign=+1 or -1")
        sign = 1.0 if b_first > 0 else -1.0
    return CallablePlant(f_func=lambda q, v, t: fb(q, v, t)[0],
                         b_func=lambda q, v, t: fb(q, v, t)[1],
                         u_min=u_min, u_max=u_max, q_unit=q_unit, u_unit=u_unit,
                         sign=float(sign), b_min=b_min)
