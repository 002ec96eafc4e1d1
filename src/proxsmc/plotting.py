"""Figures of simulated runs (matplotlib, Agg, imported only when a figure is drawn).

:func:`plot_result` draws one run: position and reference, tracking error,
input (with the actuator limits when the scenario records them) and, for a
proxy-based controller, the proxy ``p`` beside the position ``q``.
:func:`plot_compare` overlays several runs of one scenario, one labelled line
per controller.  Both return the ``matplotlib.figure.Figure`` (not registered
with pyplot, so nothing leaks) and save it atomically when given a path.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["plot_result", "plot_compare", "plot_joints"]


def _figure(n_axes: int, title: str | None):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 1.9 * n_axes + 0.8), layout="constrained")
    FigureCanvasAgg(fig)  # the Agg canvas, whatever pyplot's backend is
    axes = fig.subplots(n_axes, 1, sharex=True, squeeze=False)[:, 0]
    if title:
        fig.suptitle(title)
    return fig, list(axes)


def _save(fig, path) -> None:
    """Save as the format of the suffix (png by default), atomically."""
    from ._files import atomic_write_bytes

    fmt = Path(path).suffix[1:].lower() or "png"
    atomic_write_bytes(path, lambda fh: fig.savefig(fh, format=fmt, dpi=120))


def _units(result) -> tuple[str, str, str]:
    u = result.units
    return u.get("t", "s"), u.get("q", "-"), u.get("u", "-")


def _has_proxy(result) -> bool:
    p = result.data.get("p")
    return p is not None and bool(np.any(np.isfinite(p)))


def _limits(result) -> tuple[float, float] | None:
    plant = result.scenario.get("plant", {}) if result.scenario else {}
    lo, hi = plant.get("u_min"), plant.get("u_max")
    if isinstance(lo, int | float) and isinstance(hi, int | float) and \
            math.isfinite(lo) and math.isfinite(hi):
        return float(lo), float(hi)
    return None


def _title(result, title):
    if title is not None:
        return title
    sc = result.scenario or {}
    ctrl = sc.get("controller", {}).get("type")
    plant = sc.get("plant", {}).get("type")
    return f"{ctrl} on {plant}" if ctrl and plant else None


def plot_result(result, path=None, title: str | None = None):
    """Stacked axes: position & reference, error, input u, proxy p vs q (proxy controllers).

    Parameters
    ----------
    result : SimulationResult
        The run to draw (its ``units`` label the axes).
    path : str or Path, optional
        Save the figure there (format from the suffix, default png).
    title : str, optional
        Figure title (default: "<controller> on <plant>").

    Returns
    -------
    matplotlib.figure.Figure
    """
    tu, qu, uu = _units(result)
    proxy = _has_proxy(result)
    fig, axes = _figure(4 if proxy else 3, _title(result, title))
    d = result.data
    t = d["t"]
    ax = axes[0]
    ax.plot(t, d["qd"], "k--", lw=1.0, label="reference $q_d$")
    ax.plot(t, d["q"], lw=1.2, label="position $q$")
    ax.set_ylabel(f"position [{qu}]")
    ax = axes[1]
    ax.plot(t, d["e"], lw=1.0, color="tab:red", label="error $e = q_d - q$")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_ylabel(f"error [{qu}]")
    ax = axes[2]
    ax.plot(t, d["u"], lw=0.8, color="tab:green", label="input $u$")
    lim = _limits(result)
    if lim is not None:
        for i, y in enumerate(lim):
            ax.axhline(y, color="0.5", ls=":", lw=0.8, label="input limits" if i == 0 else None)
    ax.set_ylabel(f"input [{uu}]")
    if proxy:
        ax = axes[3]
        ax.plot(t, d["q"], lw=1.2, label="position $q$")
        ax.plot(t, d["p"], lw=1.0, ls="--", color="tab:purple", label="proxy $p$")
        ax.set_ylabel(f"proxy [{qu}]")
    for ax in axes:
        ax.legend(loc="best", fontsize="small").set_zorder(100)
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel(f"time [{tu}]")
    if path is not None:
        _save(fig, path)
    return fig


def plot_compare(results: dict, path=None, title: str | None = None):
    """Overlay runs of one scenario: position & reference, error, input; one line per run.

    Parameters
    ----------
    results : dict[str, SimulationResult]
        Label (e.g. the controller name) -> run. The reference is drawn from the first.
    path : str or Path, optional
        Save the figure there (format from the suffix, default png).
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not results:
        raise ValueError("plot_compare needs at least one result")
    first = next(iter(results.values()))
    if getattr(first, "n", 0):  # an n-joint robot's runs
        return _compare_joints(results, path, title)
    tu, qu, uu = _units(first)
    fig, axes = _figure(3, title)
    axes[0].plot(first.time, first["qd"], "k--", lw=1.0, label="reference",
                 zorder=3 + len(results))
    n = len(results)
    for i, (label, r) in enumerate(results.items()):
        z = 2 + n - i  # the first listed run on top: a chattering input hides nothing under it
        axes[0].plot(r.time, r["q"], lw=1.0, label=label, zorder=z)
        axes[1].plot(r.time, r["e"], lw=1.0, label=label, zorder=z)
        axes[2].plot(r.time, r["u"], lw=0.7, alpha=0.8, label=label, zorder=z)
    axes[0].set_ylabel(f"position [{qu}]")
    axes[1].set_ylabel(f"error [{qu}]")
    axes[2].set_ylabel(f"input [{uu}]")
    axes[1].axhline(0.0, color="0.6", lw=0.6)
    for ax in axes:
        ax.legend(loc="best", fontsize="small").set_zorder(100)
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel(f"time [{tu}]")
    if path is not None:
        _save(fig, path)
    return fig


def _compare_joints(results: dict, path, title):
    """:func:`plot_compare` of robots: each joint's position against its reference, the
    error norm ``||e||`` (log scale), each joint's torque; a colour per run."""
    first = next(iter(results.values()))
    n = first.n
    fig, axes = _figure(2 * n + 1, title)
    t = first.time
    for i in range(n):
        axes[i].plot(t, first.data[f"qd_{i + 1}"], "k--", lw=1.0, label="reference",
                     zorder=3 + len(results))
    for j, (label, r) in enumerate(results.items()):
        c = f"C{j % 10}"
        z = 2 + len(results) - j
        for i in range(n):
            axes[i].plot(r.time, r.data[f"q_{i + 1}"], color=c, lw=1.0, label=label, zorder=z)
            axes[n + 1 + i].plot(r.time, r.data[f"u_{i + 1}"], color=c, lw=0.7, alpha=0.8,
                                 label=label, zorder=z)
        E = r["e"]
        axes[n].semilogy(r.time, np.maximum(np.sqrt(np.sum(E * E, axis=1)), 1e-12), color=c,
                         lw=1.0, label=label, zorder=z)
    u = first.units
    for i in range(n):
        axes[i].set_ylabel(f"$q_{i + 1}$ [{u.get(f'q_{i + 1}', 'rad')}]")
        axes[n + 1 + i].set_ylabel(f"$u_{i + 1}$ [{u.get(f'u_{i + 1}', 'N m')}]")
    axes[n].set_ylabel("$||e||$ [rad]")
    for ax in axes:
        ax.legend(loc="best", fontsize="x-small", ncol=2).set_zorder(100)
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel("time [s]")
    if path is not None:
        _save(fig, path)
    return fig


def plot_joints(result, path=None, title: str | None = None, path_axes: bool = True):
    """An n-joint run (:class:`proxsmc.robot.JointResult`): each joint's position and
    reference, the errors, the torques with their limits, the proxies' couplings; and, for
    a plant that knows its end effector (``arm2``), its path in the plane beside the
    reference's.  Returns the figure; saved if ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    d = result.data
    n = result.n
    t = d["t"]
    tip = path_axes and "x" in d
    fig = Figure(figsize=(11.0 if tip else 8.0, 8.4), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(4, 2 if tip else 1, width_ratios=(2.2, 1.0) if tip else None)
    axes = [fig.add_subplot(grid[0, 0])]
    axes += [fig.add_subplot(grid[i, 0], sharex=axes[0]) for i in range(1, 4)]
    colors = [f"C{i}" for i in range(n)]
    plant = result.scenario.get("plant", {}) if result.scenario else {}
    for i in range(n):
        k = f"_{i + 1}"
        c = colors[i]
        axes[0].plot(t, d["qd" + k], "--", color=c, lw=0.9)
        axes[0].plot(t, d["q" + k], color=c, lw=1.2,
                     label=f"$q_{i + 1}$ (dashed: $q_{{d,{i + 1}}}$)")
        axes[1].plot(t, d["e" + k], color=c, lw=1.0, label=f"$e_{i + 1}$")
        axes[2].plot(t, d["u" + k], color=c, lw=0.8, label=f"$u_{i + 1}$")
        fc = d["coupling" + k]
        if np.isfinite(fc).any():
            axes[3].plot(t, fc, color=c, lw=0.9, label=f"$f_{{c,{i + 1}}}$")
        for key in ("u_min", "u_max"):
            lim = plant.get(key)
            if isinstance(lim, list) and len(lim) == n:
                lim = lim[i]
            if isinstance(lim, int | float) and math.isfinite(lim):
                axes[2].axhline(lim, color=c, lw=0.6, ls=":")
    axes[0].set_ylabel("joint position [rad]")
    axes[1].set_ylabel("error [rad]")
    axes[1].axhline(0.0, color="0.6", lw=0.6)
    axes[2].set_ylabel("torque [N m]")
    axes[3].set_ylabel("coupling $f_c$")
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        ax.legend(loc="upper right", fontsize=7, ncol=n)
        ax.grid(True, lw=0.3)
    if tip:
        ax = fig.add_subplot(grid[:, 1])
        ax.plot(d["xd"], d["yd"], "k--", lw=0.9, label="reference")
        ax.plot(d["x"], d["y"], color="C3", lw=1.2, label="end effector")
        ax.plot(d["x"][:1], d["y"][:1], "o", color="C3", ms=4, label="start")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title("end-effector path", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(True, lw=0.3)
    sc = result.scenario or {}
    label = title if title is not None else (
        f"{sc.get('controller', {}).get('type')} ({sc.get('controller', {}).get('proxy')} proxy)"
        f" on {plant.get('type')}")
    fig.suptitle(label)
    if path is not None:
        _save(fig, path)
    return fig
