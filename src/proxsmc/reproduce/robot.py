"""Experiment 7 of ``proxsmc reproduce``: PSMC on the two-link arm (Kikuuwe et al. 2010).

Three cases, each a shipped scenario run under several laws (the others with their
documented ``arm2`` gains, as ``proxsmc compare`` gives them):

- ``recovery`` (``arm2-recovery``): the arm held 1 rad from its set point on each joint and
  released.  Kikuuwe's safety argument: the proxy returns it slowly (time constant ``1/H``)
  and without overshoot, its coupling bounded, while PID overshoots and saturates;
- ``payload`` (``arm2-tracking``): a joint-space sine with the model's payload on link 2
  20 % heavier than the arm's, EPSMC against SMC and PID;
- ``encoders`` (``arm2-encoders``): the same on 12-bit encoders (the velocity their
  filtered difference, 10 lost samples): what the quantization does to each law's torque.

Every number of the section comes from these runs.
"""

from __future__ import annotations

import math

import numpy as np

from ..scenario import load_scenario
from .records import Experiment, Progress, RunRecord, _gains

__all__ = ["run_robot", "fig_robot", "robot_section", "robot_summary", "ROBOT_CASES"]

ROBOT_CASES = {"recovery": ("arm2-recovery", ("epsmc", "epsmc-box", "psmc", "smc-bl", "pid")),
               "payload": ("arm2-tracking", ("epsmc", "smc", "pid")),
               "encoders": ("arm2-encoders", ("epsmc", "smc", "pid"))}
QUICK_S = 1.5
LABELS = {"epsmc": "EPSMC", "epsmc-box": "EPSMC, box proxy", "psmc": "PSMC (Kikuuwe)",
          "smc": "SMC", "smc-bl": "SMC, boundary layer", "pid": "PID"}


def _scenario(base, name: str):
    from ..cli.compare import controller_table

    if name == "epsmc-box":
        return base.with_values({"controller.proxy": "box"})
    own = base.tables["controller"].get("type")
    if name == own:
        return base
    return base.with_controller(name, **controller_table(base, name, {}))


def _bound(run) -> float:
    c = run.controllers[0]
    return float(getattr(c, {"epsmc": "Gamma", "psmc": "F"}.get(c.type_name, ""), math.nan))


def run_robot(quick: bool, say: Progress) -> Experiment:
    """The robot's runs, interpreted or compiled by the budget rule of :mod:`proxsmc.engine.tier`
    (not the report's heavy scope: their joint kernel is none of the report's others, and
    its compile, about 25 s, costs more than the eight runs interpreted)."""
    from ..engine import tier

    with tier.light():
        return _run_robot(quick, say)


def _run_robot(quick: bool, say: Progress) -> Experiment:
    ex = Experiment("robot", "The two-link arm: recovery from a large error, payload error, "
                    "encoders")
    for case, (source, laws) in ROBOT_CASES.items():
        base = load_scenario(source)
        if quick:
            base = base.with_values({"simulation.duration": QUICK_S})
        for name in laws:
            say(f"robot: {case}, {name}")
            sc = _scenario(base, name)
            from ..simulate import simulate

            res = simulate(sc)
            run = sc.run()
            b = _bound(run)
            extra = {"coupling_bound": b,
                     "coupling_ratio": res.metrics["peak_coupling_norm"] / b
                     if math.isfinite(b) and run.proxy == "ball" else math.nan}
            gains = {**_gains(run.controllers[0]), "proxy": run.proxy}
            ex.records.append(RunRecord("robot", case, name, source, res, gains, extra))
    return ex


def fig_robot(ex: Experiment):
    """Recovery: each law's joint positions against the set point, and the end-effector
    paths; payload: the error norm ``||e||`` of each law."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 7.0), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(3, 2, width_ratios=(2.0, 1.0))
    a1 = fig.add_subplot(grid[0, 0])
    a2 = fig.add_subplot(grid[1, 0], sharex=a1)
    a3 = fig.add_subplot(grid[2, 0])
    ap = fig.add_subplot(grid[:2, 1])
    rec = [r for r in ex.records if r.case == "recovery"]
    for i, r in enumerate(rec):
        d = r.result.data
        c = f"C{i}"
        a1.plot(d["t"], d["q_1"], color=c, lw=1.1, label=LABELS.get(r.controller, r.controller))
        a2.plot(d["t"], d["q_2"], color=c, lw=1.1)
        ap.plot(d["x"], d["y"], color=c, lw=1.1)
    if rec:
        d = rec[0].result.data
        a1.plot(d["t"], d["qd_1"], "k--", lw=0.8, label="set point")
        a2.plot(d["t"], d["qd_2"], "k--", lw=0.8)
        ap.plot(d["xd"][-1:], d["yd"][-1:], "k*", ms=9, label="set point")
        ap.plot(d["x"][:1], d["y"][:1], "ko", ms=4, label="released here")
    a1.set_ylabel("$q_1$ [rad]")
    a2.set_ylabel("$q_2$ [rad]")
    a2.set_xlabel("time [s]")
    a1.set_title("recovery: held 1 rad away on each joint, released at t = 0", fontsize=9)
    a1.legend(fontsize=7, ncol=3)
    ap.set_aspect("equal", adjustable="datalim")
    ap.set_xlabel("x [m]")
    ap.set_ylabel("y [m]")
    ap.set_title("end-effector paths (recovery)", fontsize=9)
    ap.legend(fontsize=7)
    for r in (r for r in ex.records if r.case == "payload"):
        E = r.result["e"]
        a3.semilogy(r.result.time, np.maximum(np.sqrt(np.sum(E * E, axis=1)), 1e-9),
                    lw=0.9, label=LABELS.get(r.controller, r.controller))
    a3.set_ylabel("$||e||$ [rad]")
    a3.set_xlabel("time [s]")
    a3.set_title("tracking with the model's payload 20 % heavy", fontsize=9)
    a3.legend(fontsize=7, ncol=3)
    for ax in (a1, a2, a3, ap):
        ax.grid(True, lw=0.3)
    return fig


def _f(v: float, digits: int = 3) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:.{digits}g}"


def robot_section(doc, ex: Experiment, png: dict, title: str) -> None:
    doc.h(1, title)
    doc.p("PSMC was made for robot arms (Kikuuwe et al. 2010). The planar two-link arm of "
          "Spong et al. (section 7.4) in a vertical plane, 1 kg links of 0.5 m, torques "
          "limited to 30 and 15 N m, runs each law on each joint through the arm's model "
          "(computed torque; `docs/robots.md`). Scenarios `arm2-recovery` and "
          "`arm2-tracking`; the other laws take their documented `arm2` gains.")
    rec = {r.controller: r for r in ex.records if r.case == "recovery"}
    pay = {r.controller: r for r in ex.records if r.case == "payload"}
    rows = []
    for name, r in rec.items():
        m = r.metrics
        rows.append([LABELS.get(name, name), _f(1e3 * m["rmse"]), _f(m["overshoot_1"]),
                     _f(m["overshoot_2"]), _f(m["settling_time"]), _f(m["peak_coupling_norm"]),
                     _f(m["u_peak"]), f"{100.0 * m['saturated_fraction']:.1f}"])
    doc.h(2, "Recovery from a large error")
    doc.table(["law", "RMS e [mrad]", "overshoot q1 [share of step]", "overshoot q2",
               "settling [s]", "peak ||f_c||", "peak |u| [N m]", "at a limit [%]"], rows)
    ep, pid = rec.get("epsmc"), rec.get("pid")
    if ep and pid:
        m, p = ep.metrics, pid.metrics
        doc.p(f"With the ball proxy the coupling's norm peaked at "
              f"{_f(m['peak_coupling_norm'], 6)} for a bound of "
              f"{_f(ep.extra['coupling_bound'])} rad/s^2, overshoot {_f(m['overshoot'])} of "
              f"the step, settled in {_f(m['settling_time'])} s. PID overshot by "
              f"{_f(p['overshoot'])} of the step and held a torque limit on "
              f"{100.0 * p['saturated_fraction']:.1f} % of the samples.")
    if "robot" in png:
        doc.figure("robot.png", png["robot"], "Recovery of each law, end-effector paths, and the "
                  "tracking error under the payload error.")
    rows = []
    for name, r in pay.items():
        m = r.metrics
        rows.append([LABELS.get(name, name), _f(1e3 * m["rmse"]), _f(1e3 * m["max_error_norm"]),
                     _f(1e3 * m["tip_max_error"]), _f(m["tv_u"]), _f(m["u_peak"]),
                     f"{100.0 * m['saturated_fraction']:.1f}"])
    doc.h(2, "Tracking with a 20 % payload error")
    doc.table(["law", "RMS e [mrad]", "max ||e|| [mrad]", "max tip error [mm]",
               "torque variation [N m/s]", "peak |u| [N m]", "at a limit [%]"], rows)
    enc = {r.controller: r for r in ex.records if r.case == "encoders"}
    if not enc:
        return
    rows = [[LABELS.get(name, name), _f(1e3 * r.metrics["rmse"]),
             _f(1e3 * r.metrics["max_error_norm"]), _f(r.metrics["tv_u"]),
             _f(r.metrics["u_peak"]), f"{100.0 * r.metrics['saturated_fraction']:.1f}"]
            for name, r in enc.items()]
    doc.h(2, "Tracking on 12-bit encoders")
    doc.p("Scenario `arm2-encoders`: the payload case read through 12-bit encoders "
          "(2 pi / 4096 rad a count), each joint's velocity the encoder's difference "
          "through a 50 Hz Butterworth low-pass, 10 samples lost at 2 s (the law holds its "
          "command, the model term the last valid measurement).")
    doc.table(["law", "RMS e [mrad]", "max ||e|| [mrad]", "torque variation [N m/s]",
               "peak |u| [N m]", "at a limit [%]"], rows)
    ep, pay_ep = enc.get("epsmc"), pay.get("epsmc")
    if ep and pay_ep:
        doc.p(f"EPSMC's torque varies by {_f(ep.metrics['tv_u'])} N m/s on the encoders "
              f"against {_f(pay_ep.metrics['tv_u'])} N m/s with the exact state: the "
              f"quantization, not the law, moves it.")


SUMMARY_HEADERS = ["case", "law", "RMS e [mrad]", "max ||e|| [mrad]", "overshoot [-]",
                   "peak ||f_c||", "tv_u [N m/s]", "at a limit [%]"]


def robot_summary(ex: Experiment) -> tuple[list[str], list[list[str]]]:
    """The terminal's table of the robot experiment: (headers, rows)."""
    rows = []
    for r in ex.records:
        m = r.metrics
        rows.append([r.case, LABELS.get(r.controller, r.controller), _f(1e3 * m["rmse"]),
                     _f(1e3 * m["max_error_norm"]), _f(m["overshoot"]),
                     _f(m["peak_coupling_norm"]), _f(m["tv_u"]),
                     f"{100.0 * m['saturated_fraction']:.1f}"])
    return SUMMARY_HEADERS, rows
