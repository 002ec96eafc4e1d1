"""The report of ``proxsmc reproduce``: text, tables and summary built from the run's numbers.

Every number printed here is read from the experiments' results (metrics of the
simulator, metrics derived from the trajectories, verify reports) or computed
from the scenario files' gains; the sentences are chosen by comparing those
numbers, never typed in.
"""

from __future__ import annotations

import math
import re
from typing import Any

from .document import Document
from .records import CONTROLLERS, LABELS, PROXY, ROBUSTNESS_CASES, SAFETY_CONTROLLERS

__all__ = ["mm", "num", "pct", "times", "tracking_section", "safety_section", "robustness_section",
           "theorems_section", "findings_section", "metrics_section", "summary_rows",
           "summary_text", "SUMMARY_HEADERS", "SECTIONS", "METRIC_COLUMNS"]

# the report's numbered sections (their anchors: document.slug of the title)
SECTIONS = {"tracking": "1. Tracking (the paper's Sect. 4, PMA model)",
            "safety": "2. Safety: recovery from a large error",
            "robustness": "3. Robustness: model error and disturbance",
            "theorems": "4. Theorems 1 and 2 on trajectories (`proxsmc verify`)",
            "modelfree": "5. Beyond the paper: model-free PSMC, super-twisting, velocity "
                         "from position",
            "tuning": "6. The paper's scenario tuned by `proxsmc tune`",
            "robot": "7. Beyond the paper: PSMC on a two-link robot arm",
            "metrics": "All metrics"}
PRINTED_GAINS = "Gains as printed"  # the subsection of section 1 on the paper's gains

# thresholds that choose the words (not results): what counts as overshoot, chatter...
OVERSHOOT_WORDS = 1e-3  # overshoot above 0.1 % of the step is called an overshoot
CHATTER_FACTOR = 10.0  # tv_u_per_s 10x the extended PSMC's is called chattering
SATURATED_WORDS = 1e-3  # pressure at a limit in more than 0.1 % of the samples
SHORT = {"controller": "extended PSMC", "exact_model": "exact model",
         "no_saturation": "no input saturation", "b_not_clamped": "b_hat not clamped",
         "exact_state": "exact state measured", "no_faults": "no faults",
         "finite": "finite run", "smooth_reference": "smooth reference", "d_zero": "d = 0"}


def num(x, digits: int = 3) -> str:
    """A number with ``digits`` significant digits ('n/a' when not finite)."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def times(x) -> str:
    """A ratio: two significant digits below 10 (trailing zero kept), whole above."""
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:#.2g}" if abs(x) < 9.95 else f"{x:.0f}"


def mm(x, digits: int = 3) -> str:
    """A length in m, written in mm."""
    return num(None if x is None else x * 1e3, digits)


def pct(x, digits: int = 3) -> str:
    """A fraction, written in %."""
    return num(None if x is None else x * 100.0, digits)


def _m(rec, key):
    return rec.metrics.get(key, math.nan)


# -- 1. tracking --------------------------------------------------------------------------
def tracking_section(doc: Document, ex, figures: dict[str, bytes]) -> None:
    doc.h(1, SECTIONS["tracking"])
    e0 = ex.get("tuned", "epsmc").result.scenario
    ref, plant = e0["reference"], e0["plant"]
    lo, hi = ex.info["band"]
    doc.p(f"Plant: PMA, Reynolds three-element model in the stable form of eq. (24)-(26), "
          f"load {num(plant['mass'])} kg, pressure {num(plant['u_min'])}-"
          f"{num(plant['u_max'])} kPa, exact nominal model. Reference: "
          f"{mm(ref['offset'])} mm +- {mm(ref['amplitude'])} mm at {num(ref['frequency'])} Hz, "
          f"{_inside(ref, lo, hi)} the static reachable band {mm(lo)}-{mm(hi)} mm; "
          f"{num(e0['simulation']['duration'])} s at T = {num(ex.info['tuned']['T'] * 1e3)} ms. "
          f"SMC runs with the same H and Gamma as the extended PSMC (EPSMC).")
    pr, tu = ex.info["printed"], ex.info["tuned"]
    ep, sp = ex.get("printed", "epsmc"), ex.get("printed", "smc")
    fine = ex.get("printed-fine-T", "epsmc")
    et, st = ex.get("tuned", "epsmc"), ex.get("tuned", "smc")
    doc.h(2, PRINTED_GAINS)
    doc.p(f"As printed: K_P = {num(pr['KP'])} 1/s^2, K_D = {num(pr['KD'])} 1/s, "
          f"H = {num(pr['H'])} 1/s, Gamma = {num(pr['Gamma'])} m/s^2 (the paper's F = "
          f"{pr['Gamma'] * 1e3:.0f} in mm/s^2). Computed from them: the proxy-to-muscle "
          f"coupling has damping ratio "
          f"zeta = (K_D + H) / (2 sqrt(K_P)) = {num(pr['zeta'], 2)} at sqrt(K_P)/(2 pi) = "
          f"{num(pr['f_coupling_hz'])} Hz, so a ringing decays with time constant "
          f"2 / (K_D + H) = {num(pr['ring_decay_s'])} s, and the proxy approaches the "
          f"reference with time constant 1/H = {num(pr['recovery_s'])} s.")
    doc.p(_printed_words(ep, sp, fine, et, pr))
    doc.h(2, "Tuned, well-damped gains")
    doc.p(f"Tuned: K_P = {num(tu['KP'])} 1/s^2 (coupling at {num(tu['f_coupling_hz'])} Hz), "
          f"K_D = {num(tu['KD'])} 1/s, H = {num(tu['H'])} 1/s, Gamma = {num(tu['Gamma'])} "
          f"m/s^2: zeta = {num(tu['zeta'])} (critically damped coupling), recovery time "
          f"constant 1/H = {num(tu['recovery_s'])} s, and Gamma about the acceleration the "
          f"muscle can add at mid band (see the comments of `reproduce-tracking-tuned.toml`).")
    doc.p(_tuned_words(et, st))
    rows = []
    for case, label in (("printed", "printed"), ("printed-fine-T", "printed, T = 0.1 ms"),
                        ("tuned", "tuned")):
        for c in ("epsmc", "smc"):
            try:
                r = ex.get(case, c)
            except KeyError:
                continue
            rows.append([label, LABELS[c], mm(_m(r, "rmse")), mm(_m(r, "max_abs_error")),
                         num(_m(r, "tv_u_per_s")), pct(_m(r, "saturated_fraction")),
                         num(_m(r, "ring_hz"))])
    doc.table(["gains", "controller", "RMS error [mm]", "max |e| [mm]",
               "`tv_u_per_s` [kPa/s]", "pressure at a limit [%]",
               "strongest error frequency above 3 f_ref [Hz]"],
              rows)
    for case in ("printed", "tuned"):
        doc.figure(f"tracking-{case}.png", figures[f"tracking-{case}"],
                   f"Tracking with the {case} gains: position (as Fig. 5), tracking error of "
                   f"both (as Fig. 6) and input pressure.")


def _inside(ref, lo, hi) -> str:
    a, b = ref["offset"] - abs(ref["amplitude"]), ref["offset"] + abs(ref["amplitude"])
    return "inside" if lo <= a and b <= hi else "leaving"


def _printed_words(ep, sp, fine, et, pr) -> str:
    sat, sat_f = _m(ep, "saturated_fraction"), _m(fine, "saturated_fraction")
    tv, tv_t = _m(ep, "tv_u_per_s"), _m(et, "tv_u_per_s")
    ring = _m(ep, "ring_hz")
    words = [f"What the printed gains do in simulation (T = 1 ms): EPSMC's tracking error "
             f"reaches {mm(_m(ep, 'max_abs_error'))} mm (RMS {mm(_m(ep, 'rmse'))} mm)"]
    if math.isfinite(ring):
        near = abs(ring - pr["f_coupling_hz"]) < 0.25 * pr["f_coupling_hz"]
        words.append(f" and rings at {num(ring)} Hz"
                     + (f", the lightly damped coupling's frequency ({num(pr['f_coupling_hz'])}"
                        f" Hz)" if near else ""))
    if sat > SATURATED_WORDS:
        words.append(f"; the oscillation drives the pressure into its limits in {pct(sat)} % "
                     f"of the samples, and the chattering index is {num(tv)} kPa/s, "
                     f"{times(tv / tv_t)} times the tuned set's")
    else:
        words.append(f"; the pressure stays inside its limits and the chattering index is "
                     f"{num(tv)} kPa/s ({times(tv / tv_t)} times the tuned set's)")
    words.append(f". With the same gains at T = 0.1 ms the error reaches "
                 f"{mm(_m(fine, 'max_abs_error'))} mm and the pressure is at a limit in "
                 f"{pct(sat_f)} % of the samples")
    if sat > SATURATED_WORDS and sat_f < 0.5 * sat:
        words.append(": finer sampling shrinks the oscillation, so the 1 ms sampling itself "
                     "feeds the nearly undamped coupling")
    s_sat = _m(sp, "saturated_fraction")
    words.append(f". SMC with H = {num(pr['H'])} and Gamma = {num(pr['Gamma'])} m/s^2 "
                 + ("switches the pressure between its limits" if s_sat > 0.5 else
                    "chatters on the pressure")
                 + f" ({pct(s_sat)} % of the samples at a limit, "
                 f"{num(_m(sp, 'tv_u_per_s'))} kPa/s) and misses the sine by up to "
                 f"{mm(_m(sp, 'max_abs_error'))} mm.")
    return "".join(words)


def _tuned_words(et, st) -> str:
    r_e, r_s = _m(et, "rmse"), _m(st, "rmse")
    tv_e, tv_s = _m(et, "tv_u_per_s"), _m(st, "tv_u_per_s")
    better = "smaller" if r_e < r_s else "larger"
    ratio = r_s / r_e if r_e < r_s else r_e / r_s
    txt = (f"With the tuned gains EPSMC tracks with RMS error {mm(r_e)} mm (max "
           f"{mm(_m(et, 'max_abs_error'))} mm) and a chattering index of {num(tv_e)} kPa/s; "
           f"SMC with the same H and Gamma: RMS {mm(r_s)} mm (max "
           f"{mm(_m(st, 'max_abs_error'))} mm), {num(tv_s)} kPa/s, pressure at a limit in "
           f"{pct(_m(st, 'saturated_fraction'))} % of the samples. EPSMC's RMS error is "
           f"{times(ratio)} times {better}")
    if tv_s > CHATTER_FACTOR * tv_e:
        txt += f", and SMC chatters: {times(tv_s / tv_e)} times EPSMC's input variation."
    else:
        txt += "."
    return txt


# -- 2. safety ----------------------------------------------------------------------------
def safety_section(doc: Document, ex, figures: dict[str, bytes]) -> None:
    doc.h(1, SECTIONS["safety"])
    info = ex.info
    lo, hi = info["reachable"]
    doc.p(f"The muscle starts at rest at {mm(info['q0'])} mm and the set point is "
          f"{mm(info['target'])} mm (reachable band {mm(lo)}-{mm(hi)} mm): a "
          f"{mm(abs(info['target'] - info['q0']))} mm error. Settling time: the last exit "
          f"from the band of {pct(info['band'])} % of the step. Peak load acceleration: "
          f"the largest `|q'_(k+1) - q'_k| / T` (times the {num(info['mass'])} kg load, the "
          f"peak net force).")
    rows = []
    for c in SAFETY_CONTROLLERS:
        r = ex.get("recovery", c)
        rows.append([LABELS[c], pct(_m(r, "overshoot")), num(_m(r, "peak_coupling")),
                     num(_m(r, "coupling_bound")), num(_m(r, "coupling_ratio"), 4),
                     num(_m(r, "settling_time")), num(_m(r, "peak_accel")),
                     pct(_m(r, "saturated_fraction")), num(_m(r, "tv_u_per_s"))])
    doc.table(["controller", "overshoot [%]", "peak coupling [m/s^2]", "bound [m/s^2]",
               "peak / bound", "settling time [s]", "peak load accel. [m/s^2]",
               "pressure at a limit [%]", "`tv_u_per_s` [kPa/s]"], rows)
    doc.p(_safety_words(ex))
    doc.figure("safety.png", figures["safety"],
               "Large-error recovery: position, coupling over its bound (proxy controllers), "
               "input pressure.")


def _safety_words(ex) -> str:
    ref = ex.get("recovery", "epsmc")
    out = []
    for c in PROXY:
        r = ex.get("recovery", c)
        ctrl = r.result.scenario["controller"]
        tau = 1.0 / ctrl["H"] if c == "epsmc" else ctrl["H"]
        design = math.log(1.0 / ex.info["band"]) * tau
        over = _m(r, "overshoot")
        shape = ("without overshoot" if over <= OVERSHOOT_WORDS
                 else f"with an overshoot of {pct(over)} %")
        ratio = _m(r, "coupling_ratio")
        held = ("never above its bound" if ratio <= 1.0 + 1e-12
                else "ABOVE its bound")
        out.append(f"{LABELS[c]} returns {shape}, its coupling {held} (peak "
                   f"{num(_m(r, 'peak_coupling'), 6)} m/s^2, bound {num(_m(r, 'coupling_bound'))}"
                   f" m/s^2), and settles in {num(_m(r, 'settling_time'))} s (the sliding "
                   f"surface's design value ln(1/band) x {num(tau)} s = {num(design)} s)")
        if _m(r, "saturated_fraction") > 0:
            out[-1] += (f"; its pressure touches a limit in {pct(_m(r, 'saturated_fraction'))} "
                        f"% of the samples")
        out[-1] += "."
    for c in SAFETY_CONTROLLERS:
        if c in PROXY:
            continue
        r = ex.get("recovery", c)
        notes = []
        if _m(r, "overshoot") > OVERSHOOT_WORDS:
            notes.append(f"overshoots by {pct(_m(r, 'overshoot'))} %")
        if _m(r, "tv_u_per_s") > CHATTER_FACTOR * _m(ref, "tv_u_per_s"):
            notes.append(f"chatters ({num(_m(r, 'tv_u_per_s'))} kPa/s, "
                         f"{times(_m(r, 'tv_u_per_s') / _m(ref, 'tv_u_per_s'))} times EPSMC's)")
        if not math.isfinite(_m(r, "settling_time")):
            notes.append(f"does not settle within the run (final error "
                         f"{mm(_m(r, 'final_abs_error'))} mm)")
        if _m(r, "saturated_fraction") > SATURATED_WORDS:
            notes.append(f"holds the pressure at a limit in {pct(_m(r, 'saturated_fraction'))} "
                         f"% of the samples")
        pa, pa_ref = _m(r, "peak_accel"), _m(ref, "peak_accel")
        notes.append(f"drives the load at up to {num(pa)} m/s^2 ({times(pa / pa_ref)} times "
                     f"EPSMC's {num(pa_ref)} m/s^2)")
        if _m(r, "overshoot") <= OVERSHOOT_WORDS:
            notes.append("does not overshoot here")
        settle = _m(r, "settling_time")
        if math.isfinite(settle):
            notes.append(f"settles in {num(settle)} s")
        out.append(f"{LABELS[c]}: " + ", ".join(notes) + ".")
    return " ".join(out)


# -- 3. robustness ------------------------------------------------------------------------
def robustness_section(doc: Document, ex, figures: dict[str, bytes]) -> None:
    doc.h(1, SECTIONS["robustness"])
    sc = ex.get("disturbance", "epsmc").result.scenario
    dist = sc.get("disturbance", {})
    doc.p(f"The tracking task of experiment 1 with the true load {num(sc['plant']['mass'])} kg; "
          f"the nominal model's load off by -20 % and +20 %, or an exact model with "
          f"d(t) = {num(dist.get('amplitude'))} m/s^2 sin(2 pi {num(dist.get('frequency'))} "
          f"Hz t). Controllers and gains as in experiment 2.")
    rows = []
    for case, label in ROBUSTNESS_CASES.items():
        for c in CONTROLLERS:
            r = ex.get(case, c)
            rows.append([label, LABELS[c], mm(_m(r, "rmse")), mm(_m(r, "max_abs_error")),
                         num(_m(r, "tv_u_per_s")), pct(_m(r, "saturated_fraction"))])
    doc.table(["case", "controller", "RMS error [mm]", "max |e| [mm]", "`tv_u_per_s` [kPa/s]",
               "pressure at a limit [%]"], rows)
    words = []
    for case, label in ROBUSTNESS_CASES.items():
        recs = [ex.get(case, c) for c in CONTROLLERS]
        best = min(recs, key=lambda r: _m(r, "rmse"))
        worst = max(recs, key=lambda r: _m(r, "rmse"))
        noisy = max(recs, key=lambda r: _m(r, "tv_u_per_s"))
        e = ex.get(case, "epsmc")
        words.append(f"{label}: smallest RMS error {LABELS[best.controller]} "
                     f"({mm(_m(best, 'rmse'))} mm), largest {LABELS[worst.controller]} "
                     f"({mm(_m(worst, 'rmse'))} mm), EPSMC {mm(_m(e, 'rmse'))} mm; largest "
                     f"input variation {LABELS[noisy.controller]} "
                     f"({num(_m(noisy, 'tv_u_per_s'))} kPa/s, EPSMC {num(_m(e, 'tv_u_per_s'))}).")
    doc.items(words)
    doc.figure("robustness.png", figures["robustness"],
               "RMS tracking error and chattering index per controller and case.")


# -- 4. theorems --------------------------------------------------------------------------
def theorems_section(doc: Document, ex, figures: dict[str, bytes]) -> None:
    doc.h(1, SECTIONS["theorems"])
    doc.p("V of eq. (12)-(15) is evaluated at every sample of the discrete run; its "
          "finite-difference rate is compared with the trapezoidal mean of the right-hand "
          "side of eq. (20) (with y d for eq. (23)) over each interval. The difference (the "
          "defect) is a discretisation error of the sampled loop; it is reported relative "
          "to the integrated size of the terms, at T and its halvings, with the fitted "
          "order. The continuous closed loop with the law (11), integrated by scipy's "
          "Radau, is the limit the discrete controller converges to.")
    for case, label in (("theorem1", "Theorem 1"), ("theorem2", "Theorem 2"),
                        ("saturated", "Outside the assumptions")):
        info = ex.info[case]
        rep = info["report"]
        doc.h(2, f"{label}: `{info['scenario']}`")
        periods = ", ".join(num(T * 1e3) for T in rep.periods)
        doc.p(f"Sample periods T = {periods} ms. Assumptions: "
              + "; ".join(f"{SHORT.get(k, k)}: {'yes' if a['holds'] else 'NO'}"
                          + (f" ({a['detail']})" if a["detail"] else "")
                          for k, a in rep.assumptions.items()) + ".")
        for w in info.get("warnings", []):
            doc.p(f"Scenario warning: {w}.")
        doc.table(["check", "status", "figures"],
                  [[c.title, c.status, c.reason] for c in rep.checks])
    doc.figure("theorem1-lyapunov.png", figures["theorem1-lyapunov"],
               "V(t) along the verify-default run at each T, and the terms of eq. (20).")
    doc.figure("theorem1-identity.png", figures["theorem1-identity"],
               "Residual of eq. (20): the rate of V against the right-hand side, the defect "
               "at each T, and how the defect and the distance to the continuous law shrink.")
    doc.figure("theorem2-passivity.png", figures["theorem2-passivity"],
               "Passivity balance on verify-disturbance: V(t) - V(0), the integral of y d, "
               "and the margin at each T.")


# -- 5. beyond the paper ------------------------------------------------------------------
def modelfree_section(doc: Document, ex, figures: dict[str, bytes]) -> None:
    from .modelfree import (
        ESTIMATOR_KEYS,
        MODELFREE_CASES,
        STSMC_GAINS,
        VARIANT_LABELS,
        VARIANTS,
        VELOCITY_CASES,
    )

    doc.h(1, SECTIONS["modelfree"])
    keys = "; ".join(f"{k}: " + ", ".join(f"{a} = {b}" for a, b in v.items())
                     for k, v in ESTIMATOR_KEYS.items())
    doc.p("Gains policy: every law keeps its gains of experiment 2 (as in experiment 3); "
          "the estimator variants of EPSMC keep EPSMC's gains and add only their estimator's "
          f"keys ({keys}); super-twisting takes the issue's gains "
          + ", ".join(f"{k} = {v:g}" for k, v in STSMC_GAINS.items())
          + " in both discretizations. The noisy cases have 2 um of position noise and no "
          "velocity sensor, for every controller. Scenario files: "
          + ", ".join(f"`{name}`" for name, _ in MODELFREE_CASES.values()) + ". (The "
          "issue's Targets, measured with `pma-tracking`'s gains instead, are in "
          "`docs/model-free.md` and `docs/velocity.md`.)")
    rows = []
    for case, (_, label) in MODELFREE_CASES.items():
        for v in VARIANTS:
            r = ex.get(case, v)
            rows.append([label, VARIANT_LABELS[v], mm(_m(r, "rmse")),
                         mm(_m(r, "max_abs_error")), num(_m(r, "tv_u_per_s")),
                         pct(_m(r, "saturated_fraction"))])
    doc.table(["case", "controller", "RMS error [mm]", "max |e| [mm]", "`tv_u_per_s` [kPa/s]",
               "pressure at a limit [%]"], rows)
    doc.items(_modelfree_words(ex, MODELFREE_CASES, VARIANTS, VARIANT_LABELS))
    doc.figure("modelfree.png", figures["modelfree"],
               "RMS tracking error and chattering index per controller variant and case.")
    doc.h(2, "Velocity from position: the shipped EPSMC gains with 2 um position noise")
    base = ex.get("velocity-difference", "epsmc")
    rows = []
    for vel, label in VELOCITY_CASES.items():
        r = ex.get(f"velocity-{vel}", "epsmc")
        rows.append([label, f"{_m(r, 'velocity_lag_s') * 1e3:.3g}", mm(_m(r, "rmse")),
                     num(_m(r, "rmse") / _m(base, "rmse")), num(_m(r, "tv_u_per_s")),
                     num(_m(base, "tv_u_per_s") / _m(r, "tv_u_per_s")),
                     pct(_m(r, "saturated_fraction"))])
    doc.p("`reproduce-noisy-sensor-{difference,filtered,levant}`: `pma-tracking` (KP = 4e4, "
          "KD = 400, H = 5, Gamma = 20, model 8 kg for 10 kg) with `noise_q = 2e-6`. The lag "
          "is the estimate's low-frequency delay behind q' (a quadratic position's steady "
          "error over q'').")
    doc.table(["velocity", "lag [ms]", "RMS error [mm]", "RMS / difference's",
               "`tv_u_per_s` [kPa/s]", "difference's tv / this", "pressure at a limit [%]"],
              rows)


def _modelfree_words(ex, cases, variants, labels) -> list[str]:
    words = []
    for case, (_, label) in cases.items():
        recs = [ex.get(case, v) for v in variants]
        best = min(recs, key=lambda r: _m(r, "rmse"))
        calm = [r for r in recs if _m(r, "saturated_fraction") == 0.0]
        limit = [labels[r.controller] for r in recs if _m(r, "saturated_fraction") > 0.0]
        e = ex.get(case, "epsmc")
        line = (f"{label}: smallest RMS error {labels[best.controller]} "
                f"({mm(_m(best, 'rmse'))} mm; EPSMC with its model {mm(_m(e, 'rmse'))} mm)")
        if calm:
            quiet = min(calm, key=lambda r: _m(r, "tv_u_per_s"))
            line += (f"; least input variation off the limits {labels[quiet.controller]} "
                     f"({num(_m(quiet, 'tv_u_per_s'))} kPa/s)")
        line += ("; at a pressure limit: " + "; ".join(limit)) if limit else \
            "; no controller at a pressure limit"
        words.append(line + ".")
    return words


# -- findings and all metrics ------------------------------------------------------------
def findings_section(doc: Document, found, overview: bytes | None) -> None:
    """The report's first screen: the findings (:mod:`.findings`) and the overview figure."""
    n = {v: sum(f.verdict == v for f in found) for v in ("agrees", "contradicts", "beyond")}
    doc.h(1, f"Findings: {n['agrees']} {'agrees' if n['agrees'] == 1 else 'agree'} with the "
             f"paper, {n['contradicts']} {'contradicts' if n['contradicts'] == 1 else 'contradict'}"
             f" it, {n['beyond']} {'goes' if n['beyond'] == 1 else 'go'} beyond it")
    doc.findings([(f.text, f.verdict) for f in found])
    if overview is not None:
        doc.figure("overview.png", overview,
                   "Every tracking run of experiments 1 and 3: RMS tracking error against input "
                   "variation (both log scales; lower left is better), colour by controller, "
                   "marker by case; an open marker: the pressure at a limit in more than 1 % "
                   "of the samples.")


def plain_findings(found) -> str:
    """The findings as numbered plain-text lines (links to sections as their names)."""
    link = re.compile(r"\[([^\]]+)\]\(#[^)]*\)")
    return "\n".join(f"{i}. " + link.sub(r"\1", f.text) for i, f in enumerate(found, start=1))


def _num4(x) -> str:
    return num(x, 4)


# the columns of the all-metrics tables: header (with its unit), metric, format
METRIC_COLUMNS = (("RMS error [mm]", "rmse", mm), ("max |e| [mm]", "max_abs_error", mm),
                  ("`tv_u_per_s` [kPa/s]", "tv_u_per_s", num),
                  ("pressure at a limit [%]", "saturated_fraction", pct),
                  ("overshoot [%]", "overshoot", pct),
                  ("settling time [s]", "settling_time", num),
                  ("peak coupling / bound [-]", "coupling_ratio", _num4),
                  ("peak load accel. [m/s^2]", "peak_accel", num))


def metric_tables(experiments) -> list[tuple[str, list[str], list[list[str]]]]:
    """One table per experiment: (title, headers, rows); a column that is 'n/a' in every
    row of an experiment is left out of its table."""
    out = []
    for ex in experiments:
        if not ex.records or ex.key == "robot":  # (its own tables, in its section)
            continue
        cols = [c for c in METRIC_COLUMNS
                if any(math.isfinite(_m(r, c[1])) for r in ex.records)]
        rows = [[r.case, r.controller] + [fmt(_m(r, key)) for _, key, fmt in cols]
                for r in ex.records]
        out.append((f"{ex.title} (`{ex.key}`)", ["case", "controller"] + [c[0] for c in cols],
                    rows))
    return out


def metrics_section(doc: Document, experiments) -> None:
    """Every run, one table per experiment (sortable in HTML), folded; then verify's checks."""
    tables = metric_tables(experiments)
    doc.h(1, SECTIONS["metrics"])
    doc.p("Every run of this report, one row each, grouped by experiment (in the HTML page a "
          "click on a column header sorts the table by it). `metrics.csv` holds these and "
          "every other metric of every run; `verify.json` the full reports of `proxsmc "
          "verify`.")
    doc.details(f"{sum(len(t[2]) for t in tables)} runs in {len(tables)} tables, and the "
                f"checks of `proxsmc verify`")
    for title, headers, rows in tables:
        doc.h(2, title)
        doc.table(headers, rows, sortable=True)
    doc.h(2, "Checks of `proxsmc verify`")
    doc.table(["scenario", "check", "status"], verify_rows(experiments), sortable=True)
    doc.end_details()


# -- summary (terminal) -------------------------------------------------------------------
SUMMARY_HEADERS = ["experiment", "case", "controller", "RMS e [mm]", "max|e| [mm]",
                   "tv_u [kPa/s]", "overshoot [%]", "coupl./bound", "at limit [%]"]


def summary_rows(experiments) -> list[list[str]]:
    """The terminal's summary table: every run of experiments 1-3, 5, 6, one line each."""
    rows = []
    for ex in experiments:
        if ex.key in ("theorems", "robot"):  # (the robot's: robot_summary_rows)
            continue
        for r in ex.records:
            rows.append([ex.key, r.case, r.controller, mm(_m(r, "rmse")),
                         mm(_m(r, "max_abs_error")), num(_m(r, "tv_u_per_s")),
                         pct(_m(r, "overshoot")), num(_m(r, "coupling_ratio"), 4),
                         pct(_m(r, "saturated_fraction"))])
    return rows


def verify_rows(experiments) -> list[list[str]]:
    rows = []
    for ex in experiments:
        if ex.key != "theorems":
            continue
        for _case, info in ex.info.items():
            for c in info["report"].checks:
                rows.append([info["scenario"], c.name, c.status])
    return rows


def summary_text(experiments, found=()) -> str:
    """Fixed-width summary for the terminal: the findings, then the tables."""
    def table(headers, rows):
        widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
        line = "  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True))
        body = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
        return "\n".join([line, "-" * len(line), *body])

    head = f"Findings\n{plain_findings(found)}\n\n" if found else ""
    robot = ""
    for ex in experiments:
        if ex.key == "robot" and ex.records:
            from .robot import robot_summary

            robot = "\n\nThe two-link arm (experiment 7)\n" + table(*robot_summary(ex))
    return (head + table(SUMMARY_HEADERS, summary_rows(experiments)) + robot + "\n\n"
            + table(["scenario", "check", "status"], verify_rows(experiments)))


def machine_lines(meta: dict[str, Any]) -> list[str]:
    return [f"{k}: {v}" for k, v in meta.items()]
