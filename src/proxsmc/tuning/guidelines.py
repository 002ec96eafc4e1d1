"""Theory-derived starting gains and search ranges for every controller type.

Everything is computed from what a designer knows before tuning: the sample period
``T``, the nominal model (its input gain ``b_hat`` and input limits) and the reference.
The rules (sources in ``docs/tuning.md``):

- coupling bandwidth ``w_c``: a tenth of the Nyquist frequency, ``w_c T = pi / 10``
  (Astrom & Wittenmark, *Computer-Controlled Systems*: ``w_c h`` about 0.15-0.5);
  searched over ``w_c T`` in ``[pi/50, pi/4]``;
- extended PSMC: damping ratio 1, ``(K_D + H)^2 = 4 K_P`` (the error dynamics
  ``e'' + (K_D + H) e' + K_P e = 0`` when the proxy slides on the reference);
  Kikuuwe's PSMC and PID: a triple pole at ``-w_c`` (``K_D = 3 w_c``, ``K_P = 3 w_c^2``,
  ``K_I = w_c^3``);
- ``H`` (slope of the sliding surface, 1/s) twice the reference's RMS frequency
  ``w_ref = sqrt(mean(qd'^2) / var(qd))`` (at least one cycle per run): the error decays
  faster than the reference moves, far below ``w_c`` (overdamped slow recovery);
  Kikuuwe's ``H`` is a time constant, ``1 / (2 w_ref)``;
- ``Gamma`` (and Kikuuwe's ``F``): the acceleration the model can add at mid input,
  ``|b_hat(q_op, 0)| (u_max - u_min) / 2`` at the reference's mean position ``q_op``;
- PID gains (input units) are the acceleration gains divided by ``|b_hat(q_op, 0)|``;
  the boundary layer ``phi = Gamma / w_c`` (the layer's linear gain at ``w_c``);
- Kikuuwe's PSMC with ``output = "force"`` (``u = u0 + tau``, ``|tau| <= F``): its gains
  divided by ``|b_hat|``, ``F = (u_max - u_min) / 2`` and, unless the scenario sets ``u0``,
  ``u0 = (u_max + u_min) / 2`` held: ``u0 +- F`` spans the input range (with ``u0 = 0`` the
  output could reach only the lower half of it, and a PMA that needs more pressure would
  sit at a limit);
- super-twisting (``stsmc``): ``k2 > L`` is necessary, ``L`` a bound on the rate of the
  perturbation ``p`` of the sliding variable (docs/model-free.md).  Designer's bound: the
  model may be wrong by the acceleration it can add at mid input (the ``Gamma`` rule),
  changing at the reference's frequency, ``L = |b_hat| (u_max - u_min) / 2 * w_ref``; then
  Levant's rule of thumb ``k1 = 1.5 sqrt(L)``, ``k2 = 1.1 L``; ``H`` as for the SMCs.

A gain ``g(w_c)`` is searched log-uniformly over ``[g(w_lo) / 2, 2 g(w_hi)]``, the
extended PSMC's ``K_D`` over ``[w_lo, 4 w_hi]`` (damping ratios ``K_D / (2 sqrt(K_P))``
of 0.5 to 2 at every ``K_P`` of the band); ``H`` of the extended PSMC over
``[w_ref / 5, 10 w_ref]``, of the SMCs (and ``stsmc``) over ``[w_ref / 5, w_hi]``;
``Gamma``, ``F``, ``phi``, Kikuuwe's ``H``, ``k1`` and ``k2`` over a factor 10 either side of
their start.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from ..batch.distributions import Distribution
from ..params import ParameterError
from ..scenario import load_scenario

__all__ = ["Basis", "Suggestion", "suggest_gains", "check_start", "closed_loop", "RULES",
           "WC_START", "WC_RANGE"]

WC_START = math.pi / 10.0  # w_c T at the start
WC_RANGE = (math.pi / 50.0, math.pi / 4.0)  # w_c T searched


@dataclass(frozen=True)
class Basis:
    """What the rules are computed from (SI units of the plant)."""

    T: float  # sample period [s]
    w_nyquist: float  # pi / T [rad/s]
    w_c: float  # starting coupling bandwidth [rad/s]
    w_lo: float  # searched bandwidths [rad/s]
    w_hi: float
    w_ref: float  # the reference's RMS frequency [rad/s]
    q_op: float  # operating position: the reference's mean [q-unit]
    b_op: float  # |b_hat(q_op, 0)| of the nominal model [q-unit/(s^2 u-unit)]
    u_half: float  # (u_max - u_min) / 2 [u-unit]

    u_mid: float = math.nan  # (u_max + u_min) / 2 [u-unit]

    @property
    def accel(self) -> float:
        """The acceleration the model can add at mid input [q-unit/s^2]."""
        return self.b_op * self.u_half

    @property
    def perturbation_rate(self) -> float:
        """The super-twisting's ``L``: :attr:`accel` changing at ``w_ref`` [q-unit/s^3]."""
        return self.accel * self.w_ref

    @property
    def h_slope(self) -> float:
        """The starting sliding slope H [1/s]: twice the reference's frequency, at most a
        tenth of the coupling bandwidth."""
        return min(2.0 * self.w_ref, self.w_c / 10.0)

    def band(self, g: Callable[[float], float], text: str):
        """A coupling gain g(w_c): start g(w_c), range [g(w_lo) / 2, 2 g(w_hi)]."""
        return g(self.w_c), 0.5 * g(self.w_lo), 2.0 * g(self.w_hi), text

    @staticmethod
    def decade(start: float, text: str):
        """A gain known to a decade: start, range [start / 10, 10 start]."""
        return start, start / 10.0, start * 10.0, text

    def to_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__} | {
            "accel": self.accel, "perturbation_rate": self.perturbation_rate}


@dataclass(frozen=True)
class Suggestion:
    """Starting values and search ranges of a controller's gains (dotted scenario keys)."""

    controller: str
    start: dict[str, float]
    ranges: dict[str, Distribution]
    rules: dict[str, str]
    basis: Basis
    held: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"controller": self.controller, "basis": self.basis.to_dict(),
                "start": dict(self.start),
                "ranges": {k: d.describe() for k, d in self.ranges.items()},
                "rules": dict(self.rules), "held": dict(self.held)}

    def to_text(self) -> str:
        b = self.basis
        lines = [f"controller {self.controller}: T = {b.T:g} s, Nyquist {b.w_nyquist:.4g} rad/s, "
                 f"coupling bandwidth w_c = {b.w_c:.4g} rad/s (searched {b.w_lo:.4g}-"
                 f"{b.w_hi:.4g}), reference w_ref = {b.w_ref:.4g} rad/s, |b_hat| = "
                 f"{b.b_op:.4g} at q = {b.q_op:.4g}, acceleration at mid input {b.accel:.4g}"]
        rows = [(k, f"{v:.5g}", "{}:{:.4g}:{:.4g}".format(self.ranges[k].kind,
                                                         *self.ranges[k].args), self.rules[k])
                for k, v in self.start.items()]
        rows += [(k, f"{v:.5g}", "(held)", "not tuned unless --param names it")
                 for k, v in self.held.items()]
        rows.insert(0, ("key", "start", "search range", "rule"))
        wk, ws, wr = (max(len(r[i]) for r in rows) for i in range(3))
        lines += [f"{k:<{wk}}  {v:>{ws}}  {r:<{wr}}  {t}" for k, v, r, t in rows]
        return "\n".join(lines)


def _w_ref(run) -> float:
    ref = run.ref_array()
    qd, qdd = ref[0], ref[1]
    var = float(np.var(qd))
    w = math.sqrt(float(np.mean(qdd ** 2)) / var) if var > 0 else 0.0
    return max(w, 2.0 * math.pi / (run.N * run.T))


def closed_loop(scenario, what: str = "tune"):
    """The loaded scenario; ParameterError for an open-loop one (an ``[input]`` file: no
    controller to tune)."""
    sc = load_scenario(scenario)
    name = sc.source if sc.source != "<dict>" else "the scenario"
    if sc.controller is None:
        raise ParameterError(f"{what}: '{name}' is an open-loop scenario ([input] file): "
                             "there is no controller to tune; give a scenario with a "
                             "[controller] and a [reference]")
    return sc


def basis_of(scenario) -> Basis:
    """The quantities the rules use, from a scenario (its model, T and reference)."""
    sc = closed_loop(scenario)
    run = sc.run()
    if sc.joints:
        return _robot_basis(run)
    T = float(run.T)
    q_op = float(np.mean(run.ref_array()[0]))
    _, b = run.model.fb(q_op, 0.0, 0.0)
    b_op = abs(b)
    if not (math.isfinite(b_op) and b_op > 0):
        raise ParameterError(f"tune: the nominal model's input gain b_hat is {float(b):.4g} at "
                             f"the reference's mean position q = {q_op:g}: no guideline; give "
                             "every tuned range with --param")
    u_half = 0.5 * (run.model.u_max - run.model.u_min)
    if not math.isfinite(u_half):
        raise ParameterError("tune: the nominal model's input limits are not finite: no "
                             "guideline for Gamma; give its range with --param")
    wn = math.pi / T
    return Basis(T=T, w_nyquist=wn, w_c=WC_START / T, w_lo=WC_RANGE[0] / T,
                 w_hi=WC_RANGE[1] / T, w_ref=_w_ref(run), q_op=q_op, b_op=b_op, u_half=u_half,
                 u_mid=0.5 * (run.model.u_max + run.model.u_min))


def _robot_basis(run) -> Basis:
    """A robot's basis: each joint's law seen on the joint's worst case as a scalar plant,
    the largest diagonal inertia of the model at the references' start, ``M_max``, and the
    smallest half torque range, ``u_half``: ``b_op = 1 / M_max`` [1/(kg m^2)], so that
    ``accel = u_half / M_max`` [rad/s^2] is the acceleration every joint can be given
    (the coupling bound's rule); ``w_ref`` the fastest joint's."""
    T = float(run.T)
    M = run.model.mass(run.q0)
    lo, hi = run.model.limits
    R = run.ref_array()
    w_ref = max(_w_ref(_OneJoint(R[:, i, :], run.N, T)) for i in range(run.n))
    wn = math.pi / T
    return Basis(T=T, w_nyquist=wn, w_c=WC_START / T, w_lo=WC_RANGE[0] / T,
                 w_hi=WC_RANGE[1] / T, w_ref=w_ref, q_op=float(np.mean(R[0])),
                 b_op=1.0 / float(np.max(np.diag(M))), u_half=float(np.min(0.5 * (hi - lo))),
                 u_mid=0.0)


@dataclass(frozen=True)
class _OneJoint:
    """One joint's reference as :func:`_w_ref` reads a run."""

    ref: np.ndarray
    N: int
    T: float

    def ref_array(self) -> np.ndarray:
        return self.ref


# -- one rule per gain: (start, lo, hi, text) ------------------------------------------------
class _Rules(Mapping):
    """Controller type -> its tuning rule (``tuning_rule`` of the registered class, see
    proxsmc.controllers.Controller), for the types that have one."""

    def __init__(self, attr: str):
        self._attr = attr

    def _table(self) -> dict:
        from ..controllers import CONTROLLERS, Controller

        base = Controller.tuning_rule
        return {n: getattr(c, self._attr) for n, c in CONTROLLERS.items()
                if self._attr != "tuning_rule" or c.tuning_rule is not base}

    def __getitem__(self, name):
        return self._table()[name]

    def __iter__(self):
        return iter(self._table())

    def __len__(self):
        return len(self._table())


RULES = _Rules("tuning_rule")
HELD = _Rules("tuning_held")


def suggest_gains(scenario) -> Suggestion:
    """The guideline for the scenario's controller: start values and log-uniform ranges of
    its gains as dotted keys (``controller.KP``...), with the rule of each."""
    sc = closed_loop(scenario)
    ctrl = sc.controller  # (a robot's: its first joint's, the law's scalar copy)
    kind = ctrl.type_name
    if kind not in RULES:
        raise ParameterError(f"tune: no guideline for controller type '{kind}' (known: "
                             f"{', '.join(RULES)}); give the tuned ranges with --param")
    b = basis_of(sc)
    start, ranges, rules = {}, {}, {}
    for name, (v, lo, hi, text) in RULES[kind](b, ctrl).items():
        key = f"controller.{name}"
        start[key] = float(v)
        ranges[key] = Distribution("log-uniform", (float(lo), float(hi)))
        rules[key] = text
    held = {f"controller.{k}": float(v)
            for k, v in HELD[kind](b, ctrl).items()}
    return Suggestion(controller=kind, start=start, ranges=ranges, rules=rules, basis=b,
                      held=held)


def check_start(scenario, suggestion: Suggestion | None = None) -> dict:
    """Run the scenario once at the suggestion's start (held keys included) and say whether
    it is a working controller: ``{"metrics": {...}, "working": bool, "text": str}`` (the
    text names why not: a diverged run, the input at a limit nearly all the time)."""
    from ..batch.plan import scenario_with
    from ..simulate import simulate

    sc = closed_loop(scenario)
    s = suggestion or suggest_gains(sc)
    m = simulate(scenario_with(sc, {**s.held, **s.start})).metrics
    keys = ("rmse", "max_abs_error", "saturated_fraction", "diverged")
    metrics = {k: float(m[k]) for k in keys}
    pooled = {"diverged:max": metrics["diverged"],
              "saturated_fraction:mean": metrics["saturated_fraction"]}
    note = start_note(pooled)
    qu = sc.plant.units.get("q", "q-unit")
    head = (f"start checked on the scenario: rmse {metrics['rmse']:.4g} {qu}, max |error| "
            f"{metrics['max_abs_error']:.4g} {qu}, input at a limit in "
            f"{100 * metrics['saturated_fraction']:.1f} % of the samples")
    text = head + (f"\nwarning: the starting point {note}" if note else "")
    return {"metrics": {k: (v if math.isfinite(v) else None) for k, v in metrics.items()},
            "working": note is None, "text": text}


NOT_WORKING_SATURATED = 0.99  # a start at an input limit in this share of the samples


def start_note(pooled: dict) -> str | None:
    """Why a starting point is not a working controller (None if it is), from the pooled
    metrics of its runs: diverged, or the input at a limit nearly all the time."""
    if pooled.get("diverged:max", 0.0) > 0.0:
        return "is not a working controller: a run diverged"
    sat = pooled.get("saturated_fraction:mean", 0.0)
    if sat >= NOT_WORKING_SATURATED:
        return (f"is not a working controller: the input is at a limit in {100 * sat:.0f} % "
                "of the samples (saturated_fraction)")
    return None
