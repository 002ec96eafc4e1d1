"""Figures of ``proxsmc reproduce`` (matplotlib, Agg backend; imported only to draw).

Each function takes the experiment's results and returns a matplotlib Figure;
:func:`save` writes it as PNG and returns the bytes.  Positions are drawn in
mm, pressures in kPa.
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .records import CONTROLLERS, LABELS, PROXY, ROBUSTNESS_CASES, SAFETY_CONTROLLERS  # noqa: E402

__all__ = ["fig_overview", "fig_tracking", "fig_safety", "fig_robustness", "fig_lyapunov",
           "fig_identity", "fig_passivity", "fig_modelfree", "save", "OVERVIEW_CASES"]

MM = 1e3
COLORS = {"epsmc": "C0", "psmc": "C2", "smc": "C3", "smc-bl": "C1", "pid": "C4",
          "pid-windup": "C5"}


def envelope(t, y, bins: int = 1500):
    """A polyline with the min and max of ``y`` in each of ``bins`` time bins, in time order.

    Drawn at figure resolution it looks exactly like the full series (chattering keeps
    its band) while drawing a few thousand points instead of tens of thousands.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(t)
    m = -(-n // bins)  # samples per bin; the bins then cover all but fewer than m samples
    if m < 3:
        return t, y
    bins = n // m
    body = np.where(np.isfinite(y[:bins * m]), y[:bins * m], np.nan).reshape(bins, m)
    ok = ~np.all(np.isnan(body), axis=1)
    filled = np.where(np.isnan(body), 0.0, body)
    lo = np.argmin(np.where(np.isnan(body), np.inf, filled), axis=1)
    hi = np.argmax(np.where(np.isnan(body), -np.inf, filled), axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    base = np.arange(bins) * m
    idx = np.stack([base + first, base + second], axis=1)[ok].ravel()
    idx = np.concatenate([idx, np.arange(bins * m, n)])
    return t[idx], y[idx]


def _plot(ax, t, y, *args, **kwargs):
    return ax.plot(*envelope(t, y), *args, **kwargs)


def _semilogy(ax, t, y, *args, **kwargs):
    return ax.semilogy(*envelope(t, y), *args, **kwargs)


def _limits(ax, plant_dict):
    for key in ("u_min", "u_max"):
        if key in plant_dict:
            ax.axhline(plant_dict[key], color="0.6", lw=0.8, ls=":")


# the runs of the overview: (experiment, case) -> (legend label, marker)
OVERVIEW_CASES = {("tracking", "tuned"): ("exact model, tuned gains", "o"),
                  ("tracking", "printed"): ("exact model, printed gains", "s"),
                  ("robustness", "light-model"): ("model load -20 %", "^"),
                  ("robustness", "heavy-model"): ("model load +20 %", "v"),
                  ("robustness", "disturbance"): ("disturbance d(t)", "D")}
SATURATED_OPEN = 0.01  # an open marker: the pressure at a limit in more than 1 % of samples


def fig_overview(experiments):
    """Every tracking run of experiments 1 and 3 in one plane: RMS tracking error [mm]
    against input variation ``tv_u_per_s`` [kPa/s], both log scales; colour by controller,
    marker by case, an open marker where the pressure sat at a limit in more than 1 % of
    the samples."""
    from matplotlib.lines import Line2D

    ex = {e.key: e for e in experiments}
    fig, ax = plt.subplots(figsize=(10.4, 3.7), layout="constrained")
    seen = []
    for (key, case), (_, marker) in OVERVIEW_CASES.items():
        for r in (ex[key].records if key in ex else []):
            if r.case != case:
                continue
            m = r.metrics
            col = COLORS.get(r.controller, "0.4")
            sat = m["saturated_fraction"] > SATURATED_OPEN
            ax.loglog(m["tv_u_per_s"], m["rmse"] * MM, marker=marker, ls="none", ms=8,
                      mec=col, mfc="none" if sat else col, mew=1.6)
            if r.controller not in seen:
                seen.append(r.controller)
    ax.set_xlabel("input variation tv_u_per_s [kPa/s]")
    ax.set_ylabel("RMS tracking error [mm]")
    ax.set_title("Tracking error against input variation, every controller and case "
                 "(lower left is better)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ctrl = [Line2D([], [], color=COLORS.get(c, "0.4"), marker="o", ls="none", label=LABELS[c])
            for c in CONTROLLERS if c in seen]
    cases = [Line2D([], [], color="0.3", marker=mk, ls="none", label=lab)
             for lab, mk in OVERVIEW_CASES.values()]
    cases.append(Line2D([], [], color="0.3", marker="o", mfc="none", ls="none",
                        label="pressure at a limit > 1 %"))
    leg = ax.legend(handles=ctrl, title="controller", fontsize=8, title_fontsize=8,
                    loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.add_artist(leg)
    ax.legend(handles=cases, title="case", fontsize=8, title_fontsize=8, loc="lower left",
              bbox_to_anchor=(1.01, 0.0))
    return fig


def fig_tracking(ex, case: str):
    """Fig. 5 (tracking), Fig. 6 (error of both) and the input pressure, one gain set."""
    e, s = ex.get(case, "epsmc"), ex.get(case, "smc")
    fig, axes = plt.subplots(3, 1, figsize=(8, 8.5), sharex=True, layout="constrained")
    t = e.result["t"]
    a0, a1, a2 = axes
    _plot(a0, t, e.result["qd"] * MM, "k--", lw=1.2, label="reference")
    for r in (s, e):  # SMC first: its chattering would hide EPSMC
        lab, col = LABELS[r.controller], COLORS[r.controller]
        _plot(a0, r.result["t"], r.result["q"] * MM, color=col, lw=0.9, label=lab, zorder=3)
        _plot(a1, r.result["t"], r.result["e"] * MM, color=col, lw=0.8, label=lab)
        _plot(a2, r.result["t"], r.result["u"], color=col, lw=0.6, label=lab,
                alpha=0.45 if r is s else 1.0)
    _limits(a2, e.result.scenario.get("plant", {}))
    a0.set_ylabel("position q [mm]")
    a0.set_title(f"Tracking (as Fig. 5), {case} gains")
    a1.set_ylabel("tracking error qd - q [mm]")
    a1.set_title("Tracking error of both (as Fig. 6)")
    a2.set_ylabel("input pressure u [kPa]")
    a2.set_title("Input pressure (chattering shows here)")
    a2.set_xlabel("time t [s]")
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    return fig


def fig_safety(ex):
    """Large-error recovery: position, coupling over its bound, input pressure."""
    fig, (a0, a1, a2) = plt.subplots(3, 1, figsize=(8, 8.5), sharex=True, layout="constrained")
    first = ex.records[0].result
    _plot(a0, first["t"], first["qd"] * MM, "k--", lw=1.2, label="set point")
    order = ["smc"] + [c for c in SAFETY_CONTROLLERS if c != "smc"]
    for c in order:  # SMC first and faint: its chattering would hide the others
        r = ex.get("recovery", c)
        t = r.result["t"]
        _plot(a0, t, r.result["q"] * MM, color=COLORS[c], lw=1.0, label=LABELS[c])
        _plot(a2, t, r.result["u"], color=COLORS[c], lw=0.7, label=LABELS[c],
                alpha=0.35 if c == "smc" else 1.0)
        if c in PROXY:
            _plot(a1, t, r.result["coupling"] / r.extra["coupling_bound"], color=COLORS[c],
                    lw=1.0, label=f"{LABELS[c]}")
    a1.axhline(1.0, color="k", lw=0.8, ls=":", label="bound (Gamma, F)")
    a1.axhline(-1.0, color="k", lw=0.8, ls=":")
    _limits(a2, first.scenario.get("plant", {}))
    a0.set_ylabel("position q [mm]")
    a0.set_title("Recovery from a large error")
    a1.set_ylabel("coupling / bound [-]")
    a1.set_title("Coupling of the proxy controllers over its bound")
    a2.set_ylabel("input pressure u [kPa]")
    a2.set_xlabel("time t [s]")
    for ax in (a0, a1, a2):
        ax.legend(loc="best", fontsize=8)
        ax.grid(alpha=0.3)
    return fig


def fig_robustness(ex):
    """RMS error and chattering index per controller and case (grouped bars, log scale)."""
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(10, 4.2), layout="constrained")
    cases = list(ROBUSTNESS_CASES)
    x = np.arange(len(CONTROLLERS))
    w = 0.8 / len(cases)
    for i, case in enumerate(cases):
        rmse = [ex.get(case, c).metrics["rmse"] * MM for c in CONTROLLERS]
        tv = [ex.get(case, c).metrics["tv_u_per_s"] for c in CONTROLLERS]
        a0.bar(x + (i - (len(cases) - 1) / 2) * w, rmse, w, label=ROBUSTNESS_CASES[case])
        a1.bar(x + (i - (len(cases) - 1) / 2) * w, tv, w, label=ROBUSTNESS_CASES[case])
    for ax, lab in ((a0, "RMS tracking error [mm]"), (a1, "chattering tv_u_per_s [kPa/s]")):
        ax.set_yscale("log")
        ax.set_xticks(x, [LABELS[c] for c in CONTROLLERS], rotation=20, fontsize=8)
        ax.set_ylabel(lab)
        ax.set_xlabel("controller")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    a0.set_title("Tracking error")
    a1.set_title("Total variation of the input per second")
    return fig


def fig_modelfree(ex):
    """Experiment 5: RMS error and chattering index per variant and case (grouped bars, log
    scale; a hatched bar: the pressure sat at a limit in more than 1 % of the samples)."""
    from .modelfree import MODELFREE_CASES, VARIANT_LABELS, VARIANTS

    fig, (a0, a1) = plt.subplots(2, 1, figsize=(11, 7.5), layout="constrained")
    cases = list(MODELFREE_CASES)
    x = np.arange(len(VARIANTS))
    w = 0.8 / len(cases)
    for i, case in enumerate(cases):
        recs = [ex.get(case, v) for v in VARIANTS]
        rmse = [r.metrics["rmse"] * MM for r in recs]
        tv = [r.metrics["tv_u_per_s"] for r in recs]
        hatch = ["//" if r.metrics["saturated_fraction"] > 0.01 else "" for r in recs]
        pos = x + (i - (len(cases) - 1) / 2) * w
        for ax, y in ((a0, rmse), (a1, tv)):
            bars = ax.bar(pos, y, w, color=f"C{i}")
            for b, h in zip(bars, hatch, strict=True):
                b.set_hatch(h)
    for ax, lab in ((a0, "RMS tracking error [mm]"), (a1, "chattering tv_u_per_s [kPa/s]")):
        ax.set_yscale("log")
        ax.set_xticks(x, [VARIANT_LABELS[v] for v in VARIANTS], fontsize=8)
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3, axis="y")
    from matplotlib.patches import Patch

    handles = [Patch(color=f"C{i}", label=MODELFREE_CASES[c][1]) for i, c in enumerate(cases)]
    handles.append(Patch(facecolor="white", edgecolor="black", hatch="//",
                         label="pressure at a limit in > 1 % of the samples"))
    fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=8)
    a0.set_title("Tracking error")
    a1.set_title("Total variation of the input per second")
    return fig


def _positive(y):
    y = np.asarray(y, dtype=float)
    return np.where(y > 0, y, np.nan)


def fig_lyapunov(rep):
    """V(t) along the run at each T, and the three terms of eq. (20) at the scenario's T."""
    s = rep.series
    fig, (a0, a1) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, layout="constrained")
    for T, tm in zip(s["periods"], s["terms"], strict=True):
        _semilogy(a0, tm.t, _positive(tm.V), lw=1.0, label=f"V, T = {T * 1e3:g} ms")
    if "continuous" in s:
        from ..analysis.lyapunov import lyapunov_terms

        cv = lyapunov_terms(s["continuous"].data, s["gains"]).V
        _semilogy(a0, s["continuous"].data["t"], _positive(cv), "k:", lw=1.0,
                    label="V, continuous law (11)")
    vmax = max(float(np.nanmax(tm.V)) for tm in s["terms"])
    a0.set_ylim(vmax * 1e-12, vmax * 10.0)  # the continuous V falls to rounding level
    tm = s["terms"][0]
    _semilogy(a1, tm.t, _positive(tm.switching), lw=1.0, label="Gamma |sigma_p|")
    _semilogy(a1, tm.t, _positive(tm.damping), lw=1.0, label="K_D (p' - q')^2")
    _semilogy(a1, tm.t, _positive(tm.stiffness), lw=1.0, label="H K_P (p - q)^2")
    a0.set_ylabel("V [m^2/s^2]")
    a0.set_title("Lyapunov function V of eq. (12)-(15) along the run")
    a1.set_ylabel("dissipation terms of (20) [m^2/s^3]")
    a1.set_xlabel("time t [s]")
    a1.set_title(f"Terms of eq. (20) at T = {s['periods'][0] * 1e3:g} ms")
    for ax in (a0, a1):
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    return fig


def fig_identity(rep, zoom: float = 0.1):
    """Residual of eq. (20): rate and right-hand side, the defect at each T, its order."""
    s = rep.series
    fig = plt.figure(figsize=(9, 8), layout="constrained")
    a0 = fig.add_subplot(3, 1, 1)
    a1 = fig.add_subplot(3, 1, 2)
    a2 = fig.add_subplot(3, 2, 5)
    a3 = fig.add_subplot(3, 2, 6)
    tm, d = s["terms"][0], s["defect20"][0]
    tmid = 0.5 * (tm.t[1:] + tm.t[:-1])
    _plot(a0, tmid, d["dV"], lw=1.0, label="(V_{k+1} - V_k) / T")
    _plot(a0, tmid, d["mean_rhs"], "--", lw=1.0, label="rhs of (20), trapezoid mean")
    a0.set_xlim(0.0, min(zoom, tm.t[-1]))
    a0.set_ylabel("rate of V [m^2/s^3]")
    a0.set_title(f"Eq. (20) at T = {s['periods'][0] * 1e3:g} ms (first {zoom:g} s)")
    for T, tmj, dj in zip(s["periods"], s["terms"], s["defect20"], strict=True):
        mid = 0.5 * (tmj.t[1:] + tmj.t[:-1])
        _semilogy(a1, mid, _positive(np.abs(dj["residual"]) / dj["scale_max"]), lw=0.8,
                    label=f"T = {T * 1e3:g} ms")
    a1.set_ylabel("|defect| / max terms [-]")
    a1.set_xlabel("time t [s]")
    a1.set_title("Defect of (20) between samples")
    T = np.array(s["periods"])
    ident = rep.check("theorem1.identity").values
    inc = rep.check("theorem1.nonincreasing").values
    a2.loglog(T * 1e3, ident["residual_l1"], "o-", label=f"defect of (20), order "
              f"{ident['order']:.2f}")
    a2.loglog(T * 1e3, _positive(inc["worst_increase"]), "s-",
              label=f"worst increase of V, order {inc['order']:.2f}")
    a2.set_xlabel("sample period T [ms]")
    a2.set_ylabel("relative to the terms [-]")
    a2.set_title("Shrinking with T")
    try:
        conv = rep.check("continuous.convergence").values
    except KeyError:
        conv = {}
    if conv.get("max_error_q"):
        a3.loglog(T * 1e3, np.array(conv["max_error_q"]) * MM, "o-",
                  label=f"max |q_T - q_cont|, order {conv['order']:.2f}")
        a3.loglog(T * 1e3, np.array(conv["max_error_p"]) * MM, "s-",
                  label=f"max |p_T - p_cont|, order {conv['order_p']:.2f}")
    a3.set_xlabel("sample period T [ms]")
    a3.set_ylabel("difference to law (11) [mm]")
    a3.set_title("Discrete -> continuous law")
    for ax in (a0, a1, a2, a3):
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    return fig


def fig_passivity(rep):
    """Passivity balance of Theorem 2: stored energy, supplied energy, margin."""
    s = rep.series
    fig, (a0, a1) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, layout="constrained")
    b, tm = s["balance"][0], s["terms"][0]
    _plot(a0, tm.t, b["stored"], lw=1.0, label="V(t) - V(0)")
    _plot(a0, tm.t, b["supplied"], lw=1.0, label="integral of y d, y = -sigma_q")
    a0.set_ylabel("energy [m^2/s^2]")
    a0.set_title(f"Storage balance of Theorem 2 at T = {s['periods'][0] * 1e3:g} ms")
    for T, bj, tmj in zip(s["periods"], s["balance"], s["terms"], strict=True):
        _plot(a1, tmj.t, bj["margin"] / bj["scale_l1"], lw=0.9, label=f"T = {T * 1e3:g} ms")
    a1.axhline(0.0, color="k", lw=0.8, ls=":")
    a1.set_ylabel("margin / integrated terms [-]")
    a1.set_xlabel("time t [s]")
    a1.set_title("Margin: integral of y d - (V(t) - V(0)), must be >= 0")
    for ax in (a0, a1):
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    return fig


def save(fig, path) -> bytes:
    """Write the figure as PNG to ``path`` (a pathlib.Path) and return the PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    data = buf.getvalue()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)
    return data
