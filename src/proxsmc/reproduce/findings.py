"""The findings that open the report of ``proxsmc reproduce``, generated from its metrics.

:func:`findings` reads nothing but the rows of ``metrics.csv`` (one per experiment, case
and controller; values as numbers or as the strings the CSV holds) and returns five to
seven :class:`Finding`: one sentence each, with this run's numbers, a link to the report's
section and a verdict: whether the run agrees with the paper's claim the finding is checked
against (``"agrees"``), contradicts it (``"contradicts"``, and the sentence says so), or
goes beyond the paper (``"beyond"``).  The words are chosen by comparing the numbers with
the thresholds below (the report's own, :mod:`.report`), never typed in: when a number
changes, the sentence changes, and so does its verdict.

The paper's claims (Ding, Huang & Cao, Sect. 1, 3-5): the extended PSMC tracks better than
SMC, whose chattering is obvious, and causes no chattering itself (Figs. 5-6, with the
gains printed there); it recovers from a large error overdamped (the safety problem); it
keeps its accuracy under disturbances and parameter uncertainty; Theorems 1 (Lyapunov) and
2 (passivity) hold.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from .document import slug
from .records import PROXY, ROBUSTNESS_CASES, SAFETY_CONTROLLERS, coupling
from .report import (
    CHATTER_FACTOR,
    OVERSHOOT_WORDS,
    PRINTED_GAINS,
    SATURATED_WORDS,
    SECTIONS,
    mm,
    num,
    pct,
    times,
)

__all__ = ["Finding", "findings", "damping_words", "VERDICTS"]

VERDICTS = ("agrees", "contradicts", "beyond")
# thresholds that choose the words (not results)
OFFSET_WORDS = 1.15  # max |e| below 1.15 x RMS: |e| almost constant, an offset (a sine: 1.41)
MODEL_ERROR_CASES = ("light-model", "heavy-model")
# the robustness cases (experiments 3 and 6) as a list in a sentence names them
CASE_WORDS = {"light-model": "model load -20 %", "heavy-model": "+20 %",
              "disturbance": "a disturbance"}
# the controllers as a sentence names them
NAMES = {"epsmc": "EPSMC", "psmc": "Kikuuwe's PSMC", "smc": "SMC",
         "smc-bl": "SMC with a boundary layer", "pid": "the PID",
         "pid-windup": "the PID without anti-windup"}


@dataclass(frozen=True)
class Finding:
    """One finding: ``key`` names it, ``text`` is one Markdown sentence (links
    ``[section N](#anchor)``), ``verdict`` one of :data:`VERDICTS`."""

    key: str
    text: str
    verdict: str


class _Missing(Exception):
    """A finding's rows are not in the metrics (an experiment left out)."""


def _float(v) -> float:
    """A number, or one of metrics.csv's texts ('' where absent: NaN)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _gain_dict(g) -> dict[str, float]:
    """The gains of a row: a dict, or metrics.csv's ``k=v;k=v`` text."""
    if isinstance(g, Mapping):
        items = g.items()
    else:
        items = (kv.split("=", 1) for kv in str(g or "").split(";") if "=" in kv)
    return {k: _float(v) for k, v in items}


class _Runs:
    def __init__(self, rows: Iterable[Mapping[str, Any]]):
        self.rows = {}
        for r in rows:
            self.rows[(str(r["experiment"]), str(r["case"]), str(r["controller"]))] = r

    def has(self, experiment, case, controller) -> bool:
        return (experiment, case, controller) in self.rows

    def row(self, experiment, case, controller) -> Mapping[str, Any]:
        try:
            return self.rows[(experiment, case, controller)]
        except KeyError:
            raise _Missing((experiment, case, controller)) from None

    def m(self, experiment, case, controller, key) -> float:
        return _float(self.row(experiment, case, controller).get(key))

    def gains(self, experiment, case, controller) -> dict[str, float]:
        return _gain_dict(self.row(experiment, case, controller).get("gains"))

    def controllers(self, experiment, case) -> list[str]:
        return [c for (e, k, c) in self.rows if e == experiment and k == case]


def _link(key: str, anchor: str | None = None) -> str:
    title = SECTIONS[key]
    return f"[section {title.split('.', 1)[0]}](#{anchor or slug(title)})"


def damping_words(zeta: float) -> str:
    """Words for a damping ratio [-]."""
    if not math.isfinite(zeta):
        return "of unknown damping"
    if zeta < 0.05:
        return "almost undamped"
    if zeta < 0.4:
        return "lightly damped"
    if zeta < 0.95:
        return "well damped"
    if zeta <= 1.05:
        return "critically damped"
    return "overdamped"


def _ratio(a: float, b: float, small: str, large: str) -> str:
    """'N times small' when a < b, else 'N times large' (a, b > 0)."""
    return f"{times(b / a)} times {small}" if a < b else f"{times(a / b)} times {large}"


def _cases(keys) -> str:
    words = [CASE_WORDS.get(k, k) for k in keys]
    if words and words[0].startswith("+"):
        words[0] = "model load " + words[0]
    return ", ".join(words[:-1]) + (" and " if len(words) > 1 else "") + words[-1]


def _span(values: list[float], fmt=mm) -> str:
    lo, hi = min(values), max(values)
    return fmt(lo) if fmt(lo) == fmt(hi) else f"{fmt(lo)}-{fmt(hi)}"


# -- the findings -------------------------------------------------------------------------
def _tracking(R: _Runs) -> Finding:
    """Experiment 1, tuned gains: EPSMC against SMC with the same H and Gamma."""
    r_e, r_s = R.m("tracking", "tuned", "epsmc", "rmse"), R.m("tracking", "tuned", "smc", "rmse")
    tv_e = R.m("tracking", "tuned", "epsmc", "tv_u_per_s")
    tv_s = R.m("tracking", "tuned", "smc", "tv_u_per_s")
    damp = damping_words(_zeta(R, "tuned"))
    agrees = r_e < r_s and tv_e < tv_s
    text = (f"With {damp} (tuned) gains EPSMC tracks the paper's sine with {mm(r_e)} mm RMS error "
            f"against SMC's {mm(r_s)} mm (same H and Gamma), "
            f"{_ratio(r_e, r_s, 'smaller', 'larger')}, at "
            f"{_ratio(tv_e, tv_s, 'less', 'more')} input variation ({num(tv_e)} against "
            f"{num(tv_s)} kPa/s), "
            + ("as the paper claims" if agrees else
               "contrary to the paper, where PSMC tracks better than SMC and without its "
               "chattering")
            + f" ({_link('tracking')}).")
    return Finding("tracking", text, "agrees" if agrees else "contradicts")


def _printed(R: _Runs) -> Finding:
    """Experiment 1, the gains printed in the paper: damping, ringing, pressure limits."""
    zeta = _zeta(R, "printed")
    sat = R.m("tracking", "printed", "epsmc", "saturated_fraction")
    tv = R.m("tracking", "printed", "epsmc", "tv_u_per_s")
    tv_t = R.m("tracking", "tuned", "epsmc", "tv_u_per_s")
    ring = R.m("tracking", "printed", "epsmc", "ring_hz")
    chatters = sat > SATURATED_WORDS or tv > CHATTER_FACTOR * tv_t
    words = [f"The paper's printed gains are {damping_words(zeta)} "
             f"(zeta = {num(zeta, 2)}): in simulation EPSMC "]
    if math.isfinite(ring):
        words.append(f"rings at {num(ring)} Hz and ")
    if sat > SATURATED_WORDS:
        words.append(f"holds the pressure at a limit in {pct(sat)} % of the samples")
    else:
        words.append("keeps the pressure inside its limits")
    if R.has("tracking", "printed-fine-T", "epsmc"):
        T = R.gains("tracking", "printed-fine-T", "epsmc").get("T", math.nan)
        words.append(f" ({pct(R.m('tracking', 'printed-fine-T', 'epsmc', 'saturated_fraction'))}"
                     f" % at T = {num(T * 1e3)} ms)")
    words.append(f", with {times(tv / tv_t)} times the input variation of the "
                 f"{damping_words(_zeta(R, 'tuned'))} gains, ")
    words.append("contrary to the chattering-free tracking the paper reports with them"
                 if chatters else
                 "in line with the chattering-free tracking the paper reports with them")
    words.append(f" ({_link('tracking', slug(PRINTED_GAINS))}).")
    return Finding("printed", "".join(words), "contradicts" if chatters else "agrees")


def _zeta(R: _Runs, case: str) -> float:
    """The damping ratio of experiment 1's EPSMC gains in ``case`` (NaN without them)."""
    g = R.gains("tracking", case, "epsmc")
    KP, KD, H = (g.get(k, math.nan) for k in ("KP", "KD", "H"))
    return coupling(KP, KD, H)["zeta"] if KP >= 0 else math.nan  # NaN fails KP >= 0 too


def _safety(R: _Runs) -> Finding:
    """Experiment 2: the proxy controllers recover overdamped, their coupling bounded."""
    step = R.m("safety", "recovery", "epsmc", "max_abs_error")
    faults = []
    for c in PROXY:
        over = R.m("safety", "recovery", c, "overshoot")
        ratio = R.m("safety", "recovery", c, "coupling_ratio")
        if not over <= OVERSHOOT_WORDS:
            faults.append(f"{NAMES[c]} overshoots by {pct(over)} %")
        if not ratio <= 1.0 + 1e-12:
            faults.append(f"{NAMES[c]}'s coupling reaches {num(ratio, 4)} times its bound")
        if not math.isfinite(R.m("safety", "recovery", c, "settling_time")):
            faults.append(f"{NAMES[c]} does not settle within the run")
    others = [c for c in SAFETY_CONTROLLERS if c not in PROXY
              and R.has("safety", "recovery", c)]
    worst = max(others, key=lambda c: R.m("safety", "recovery", c, "overshoot"), default=None)
    w_over = R.m("safety", "recovery", worst, "overshoot") if worst else math.nan
    if faults:
        text = (f"Recovering from a {mm(step)} mm error, " + " and ".join(faults)
                + ", contrary to the paper's overdamped, force-limited recovery")
    else:
        bound = R.m("safety", "recovery", "epsmc", "coupling_bound")
        settle = [R.m("safety", "recovery", c, "settling_time") for c in PROXY]
        text = (f"Recovering from a {mm(step)} mm error, EPSMC and Kikuuwe's PSMC return "
                f"without overshoot in {_span(settle, num)} s, their coupling never above its "
                f"bound ({num(bound)} m/s^2 for EPSMC), as the paper claims")
        if worst and w_over > OVERSHOOT_WORDS:
            text += f", where {NAMES.get(worst, worst)} overshoots by {pct(w_over)} %"
        elif worst:
            text += ", and no other controller overshoots here either"
    return Finding("safety", text + f" ({_link('safety')}).",
                   "contradicts" if faults else "agrees")


def _model_error(R: _Runs) -> Finding:
    """Experiment 3 (and 5): what model error costs EPSMC, and what TDE gives back."""
    case = max(MODEL_ERROR_CASES, key=lambda k: R.m("robustness", k, "epsmc", "rmse"))
    rmse = R.m("robustness", case, "epsmc", "rmse")
    peak = R.m("robustness", case, "epsmc", "max_abs_error")
    shape = ("an almost steady offset of " if peak < OFFSET_WORDS * rmse else "")
    text = (f"With the {ROBUSTNESS_CASES[case]} EPSMC's error becomes {shape}{mm(rmse)} mm "
            f"RMS")
    if (R.has("tracking", "tuned", "epsmc")
            and R.gains("tracking", "tuned", "epsmc") == R.gains("robustness", case, "epsmc")):
        exact = R.m("tracking", "tuned", "epsmc", "rmse")
        text += f", {times(rmse / exact)} times its {mm(exact)} mm with the exact model"
    text += f" ({_link('robustness')})"
    if R.has("modelfree", case, "epsmc-tde"):
        tde = R.m("modelfree", case, "epsmc-tde", "rmse")
        text += (f"; estimating f + d by time-delay estimation (TDE, beyond the paper) "
                 f"{'brings it down to' if tde < rmse else 'leaves it at'} {mm(tde)} mm "
                 f"({_link('modelfree')})")
    return Finding("model-error", text + ".", "beyond")


def _robustness(R: _Runs) -> Finding:
    """Experiment 3: EPSMC against both SMC variants in every case; who does better."""
    cases = [k for k in ROBUSTNESS_CASES if R.has("robustness", k, "epsmc")]
    if not cases:
        raise _Missing("robustness")
    e = [R.m("robustness", k, "epsmc", "rmse") for k in cases]
    smc = [min(R.m("robustness", k, c, "rmse") for c in ("smc", "smc-bl")) for k in cases]
    lost = [k for k, a, b in zip(cases, e, smc, strict=True) if not a < b]
    ctrls = [c for c in R.controllers("robustness", cases[0])
             if c not in ("epsmc", "smc", "smc-bl")]
    better = [c for c in ctrls if all(R.m("robustness", k, c, "rmse") < a
                                      for k, a in zip(cases, e, strict=True))]
    n = {1: "the", 2: "both", 3: "all three"}.get(len(cases), f"all {len(cases)}")
    if lost:
        text = (f"In {len(lost)} of the {len(cases)} robustness cases ("
                + ", ".join(ROBUSTNESS_CASES[k] for k in lost)
                + f") EPSMC's RMS error is not below that of SMC or SMC with a boundary layer "
                f"({_span([a for k, a in zip(cases, e, strict=True) if k in lost])} against "
                f"{_span([b for k, b in zip(cases, smc, strict=True) if k in lost])} mm), "
                f"contrary to the paper's claim of accuracy under disturbance and model error")
    else:
        text = (f"In {n} robustness cases ({_cases(cases)}) EPSMC's RMS "
                f"error ({_span(e)} mm) stays below SMC's with or without a boundary layer "
                f"({_span(smc)} mm), as the paper claims")
    if better:
        integral = all(_gain_dict(R.row("robustness", cases[0], c).get("gains")).get("KI", 0)
                       > 0 for c in better)
        text += (", but " + " and ".join(
            f"{NAMES.get(c, c)} ({_span([R.m('robustness', k, c, 'rmse') for k in cases])} mm)"
            for c in better) + (", the controllers with integral action," if integral and
                                len(better) > 1 else
                                ", with its integral action," if integral else "")
            + " track better in every case")
    return Finding("robustness", text + f" ({_link('robustness')}).",
                   "contradicts" if lost else "agrees")


_STATUS = "_status"


def _theorems(R: _Runs) -> Finding:
    """Experiment 4: every applicable check of verify passes inside the assumptions."""
    inside = [k for k in ("theorem1", "theorem2") if R.has("theorems", k, "epsmc")]
    if not inside:
        raise _Missing("theorems")
    status = {}
    for k in inside:
        row = R.row("theorems", k, "epsmc")
        for col, v in row.items():
            if col.endswith(_STATUS) and v not in ("", None, "not applicable"):
                status[(k, col[:-len(_STATUS)])] = str(v)
    failed = [f"{name.replace('_', '.', 1)} on {k}" for (k, name), v in status.items()
              if v != "pass"]
    order = R.m("theorems", "theorem1", "epsmc", "identity20_order") \
        if "theorem1" in inside else math.nan
    if failed or not status:
        text = (f"{len(failed)} of {len(status)} applicable checks of `proxsmc verify` fail "
                f"on trajectories inside the theorems' assumptions (" + ", ".join(failed)
                + "), contrary to the paper's Theorems 1 and 2")
    else:
        text = (f"Inside their assumptions Theorems 1 and 2 hold on the simulated trajectories:"
                f" all {len(status)} applicable checks of `proxsmc verify` pass")
        extra = []
        if math.isfinite(order):
            extra.append(f"the defect of eq. (20) shrinks at order {num(order, 2)} in T")
        if "theorem2" in inside:
            margin = R.m("theorems", "theorem2", "epsmc", "passivity_min_margin")
            if math.isfinite(margin):
                extra.append(f"passivity margin at least {num(margin)}")
        if extra:
            text += " (" + "; ".join(extra) + ")"
        text += ", as the paper proves"
    if R.has("theorems", "saturated", "epsmc"):
        m = R.m("theorems", "saturated", "epsmc", "passivity_min_margin")
        sat = R.m("theorems", "saturated", "epsmc", "saturated_fraction")
        text += (f"; outside them (pressure at a limit in {pct(sat)} % of the samples) "
                 + (f"the passivity margin turns negative, to {num(m)}"
                    if m < 0 else "the checks do not apply"))
    return Finding("theorems", text + f" ({_link('theorems')}).",
                   "contradicts" if failed or not status else "agrees")


def _tuning(R: _Runs) -> Finding:
    """Experiment 6: what ``proxsmc tune`` found against the hand-tuned gains."""
    from .tuning import LABEL, STUDY_CASES

    if not R.has("tuning", STUDY_CASES[0], "hand-tuned"):
        raise _Missing("tuning")
    if not R.has("tuning", STUDY_CASES[0], LABEL):
        return Finding("tuning", "`proxsmc tune` (beyond the paper) found no gains that meet "
                       f"its constraints within its trial budget ({_link('tuning')}).",
                       "beyond")
    rm = [R.m("tuning", k, LABEL, "rmse") / R.m("tuning", k, "hand-tuned", "rmse")
          for k in STUDY_CASES]
    tv = [R.m("tuning", k, LABEL, "tv_u_per_s") / R.m("tuning", k, "hand-tuned", "tv_u_per_s")
          for k in STUDY_CASES]
    text = (f"`proxsmc tune` (beyond the paper), tuning over the {_cases(STUDY_CASES)} cases, "
            f"found gains with {_span(rm, times)} times the RMS error of the hand-tuned gains "
            f"on those cases at {_span(tv, times)} times their input variation "
            f"({_link('tuning')}).")
    return Finding("tuning", text, "beyond")


BUILDERS = (_tracking, _printed, _safety, _robustness, _model_error, _theorems, _tuning)


def findings(rows: Iterable[Mapping[str, Any]]) -> list[Finding]:
    """The report's findings from the rows of metrics.csv (dicts with ``experiment``,
    ``case``, ``controller``, ``gains`` and the metric columns; numbers or their text).

    A finding whose rows are missing (an experiment left out) is left out.
    """
    R = _Runs(rows)
    out = []
    for build in BUILDERS:
        try:
            out.append(build(R))
        except _Missing:
            continue
    return out
