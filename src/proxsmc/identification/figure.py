"""``fit.png``: measured and simulated position, and the residual, for each record."""

from __future__ import annotations


def plot_fit(res, path=None):
    """One column pair per record (estimation, then validation): position on top,
    residual below (in micrometres for a position in m); a record of a failed fit (below
    :data:`~proxsmc.identification.diagnostics.FIT_MIN_PERCENT`) says so in red."""
    import matplotlib

    if path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    recs = res.records + res.validation
    unit = res.plant.units["q"]
    k = 1e3 if unit == "m" else 1.0
    label = "mm" if unit == "m" else unit
    fig, axes = plt.subplots(2, len(recs), figsize=(5.2 * len(recs), 4.6), squeeze=False,
                             sharex="col", gridspec_kw={"height_ratios": [2, 1]})
    failed = {id(r) for r in res.failed_records}
    for j, r in enumerate(recs):
        top, bot = axes[0, j], axes[1, j]
        top.plot(r.t, r.q * k, lw=0.8, color="0.45", label="measured")
        top.plot(r.t, r.q_hat * k, lw=0.8, color="C0", ls="--", label="fitted model")
        bad = id(r) in failed
        top.set_title(f"{r.role}: {_short(r.source)}\nfit {r.fit_percent:.2f} %"
                      + (": A FAILED FIT" if bad else ""), fontsize=9,
                      color="tab:red" if bad else "black")
        top.set_ylabel(f"q [{label}]")
        top.legend(fontsize=8, loc="best")
        bot.plot(r.t, (r.q - r.q_hat) * k * 1e3, lw=0.5, color="C3")
        bot.set_ylabel(f"residual [{'um' if unit == 'm' else '1e-3 ' + unit}]")
        bot.set_xlabel("t [s]")
    fig.tight_layout()
    if path is not None:
        from ..io import atomic_write_bytes

        try:  # atomically: a crash leaves no half-written fit.png
            atomic_write_bytes(path, lambda fh: fig.savefig(fh, dpi=110, format="png"))
        finally:
            plt.close(fig)
    return fig


def _short(s: str) -> str:
    from pathlib import Path

    return "/".join(Path(s).parts[-2:]) if s != "<array>" else s
