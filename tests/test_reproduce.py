"""proxsmc reproduce, end to end in quick mode: files, numbers from the runs, figures.

Guards: every file is written and non-empty, the HTML is self-contained; metrics.csv has one
row per (experiment, case, controller) and its numbers are those of the shipped scenario
files simulated again; the report and the terminal summary print those numbers (not typed
in); progress goes to stderr; the figures have the expected axes and legends.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import re

import matplotlib
import numpy as np
import pytest

import proxsmc
from proxsmc.cli import main
from proxsmc.reproduce import figures as F
from proxsmc.reproduce.document import slug
from proxsmc.reproduce.experiments import (
    CONTROLLERS,
    LABELS,
    QUICK,
    ROBUSTNESS_CASES,
    SAFETY_CONTROLLERS,
    run_safety,
    run_theorems,
    run_tracking,
)
from proxsmc.reproduce.findings import findings
from proxsmc.reproduce.modelfree import MODELFREE_CASES, VARIANTS, VELOCITY_CASES
from proxsmc.reproduce.report import SECTIONS, mm, num

matplotlib.use("Agg")
PNG = b"\x89PNG\r\n\x1a\n"
FIGURES = ("overview", "tracking-printed", "tracking-tuned", "safety", "robustness",
           "theorem1-lyapunov", "theorem1-identity", "theorem2-passivity", "modelfree", "robot")
try:
    import optuna  # noqa: F401

    FIGURES += ("tuning-pareto",)  # experiment 6, proxsmc tune, needs optuna
except ModuleNotFoundError:
    pass


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = main(["reproduce", "--quick", "--out", str(out)])
    with open(out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return dict(rc=rc, out=out, stdout=so.getvalue(), stderr=se.getvalue(), rows=rows,
                md=(out / "report.md").read_text(), html=(out / "report.html").read_text())


def test_files_exist_and_are_not_empty(report):
    assert report["rc"] == 0, report["stderr"]
    out = report["out"]
    for name in ("report.html", "report.md", "metrics.csv", "verify.json", "summary.txt"):
        assert (out / name).stat().st_size > 0, name
    for name in FIGURES:
        data = (out / f"{name}.png").read_bytes()
        assert data[:8] == PNG and len(data) > 10_000, name


def test_html_is_self_contained(report):
    html = report["html"]
    srcs = re.findall(r'src="([^"]*)"', html)
    assert len(srcs) == len(FIGURES)
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
    assert "<link" not in html and "http" not in html
    # the one script: the sorting of the all-metrics tables, inline
    assert html.count("<script") == 1 and "<script>" in html and "<script src" not in html


def test_metrics_rows_and_columns(report):
    rows = report["rows"]
    keys = {(r["experiment"], r["case"], r["controller"]) for r in rows}
    assert len(keys) == len(rows)
    for c in SAFETY_CONTROLLERS:
        assert ("safety", "recovery", c) in keys
    for c in CONTROLLERS:
        for case in ROBUSTNESS_CASES:
            assert ("robustness", case, c) in keys
    for case in ("printed", "tuned"):
        assert {("tracking", case, "epsmc"), ("tracking", case, "smc")} <= keys
    assert sum(r["experiment"] == "theorems" for r in rows) == 3
    for case in MODELFREE_CASES:
        for v in VARIANTS:
            assert ("modelfree", case, v) in keys
    for vel in VELOCITY_CASES:
        assert ("modelfree", f"velocity-{vel}", "epsmc") in keys
    for m in proxsmc.METRICS + ("peak_accel", "coupling_ratio"):
        assert m in rows[0]


def _row(rows, experiment, case, controller):
    return next(r for r in rows if (r["experiment"], r["case"], r["controller"])
                == (experiment, case, controller))


@pytest.mark.parametrize("controller", ["epsmc", "pid", "smc"])
def test_csv_numbers_are_the_shipped_scenarios_simulated(report, controller):
    sc = proxsmc.load_scenario(f"reproduce-safety-{controller}").with_values(
        {"simulation.duration": QUICK["safety"]})
    m = proxsmc.simulate(sc).metrics
    row = _row(report["rows"], "safety", "recovery", controller)
    for key in ("rmse", "tv_u_per_s", "saturated_fraction", "peak_coupling"):
        assert float(row[key]) == m[key] or (math.isnan(m[key]) and row[key] == "nan"), key


def test_safety_proxy_family_overdamped_where_plain_pid_winds_up():
    """The safety claim on the full-length shipped scenarios: the PSMC family returns without
    overshoot, its coupling at most its bound; the PID without anti-windup overshoots."""
    for c in ("epsmc", "psmc"):
        sc = proxsmc.load_scenario(f"reproduce-safety-{c}")
        r = proxsmc.simulate(sc)
        bound = sc.run().controller.Gamma if c == "epsmc" else sc.run().controller.F
        assert r.metrics["overshoot"] <= 1e-3, c
        assert np.nanmax(np.abs(r["coupling"])) <= bound, c
        assert math.isfinite(r.metrics["settling_time"]), c
    windup = proxsmc.simulate(proxsmc.load_scenario("reproduce-safety-pid-windup")).metrics
    assert windup["overshoot"] > 0.05


def test_report_and_summary_print_the_runs_numbers(report):
    md, stdout = report["md"], report["stdout"]
    for r in report["rows"]:
        if r["experiment"] == "theorems":
            continue
        if r["experiment"] == "robot":  # in mrad (the arm's joints)
            rmse = f"{1e3 * float(r['rmse']):.3g}"
            assert rmse in md and rmse in stdout, (r["case"], r["controller"])
            continue
        rmse = mm(float(r["rmse"]))
        assert rmse in md and rmse in stdout, (r["experiment"], r["case"], r["controller"])
    pid = _row(report["rows"], "safety", "recovery", "pid")
    assert num(float(pid["peak_accel"])) in md
    printed = _row(report["rows"], "tracking", "printed", "epsmc")
    assert f"{float(printed['saturated_fraction']) * 100:.3g} %" in md
    assert "What the printed gains do in simulation" in md
    assert "generated (UTC)" in md and "processor" in md and "run time" in md
    for status in ("pass", "not applicable"):
        assert status in stdout


def test_first_screen_findings_then_overview_then_sections_then_all_metrics(report):
    """report.html and report.md in the same order: title, findings, the overview figure,
    the sections 1-6, all metrics (folded in HTML, one sortable table per experiment); no
    table before section 1."""
    html, md = report["html"], report["md"]
    keys = ("tracking", "safety", "robustness", "theorems", "modelfree", "tuning")
    h_at = [html.index(f'<h2 id="{slug(SECTIONS[k])}">') for k in keys]
    at = [html.index("<h1>"), html.index('<h2 id="findings'), html.index('<ol class="findings">'),
          html.index('<img alt="Every tracking run'), *h_at,
          html.index(f'<h2 id="{slug(SECTIONS["metrics"])}">'), html.index("<details>")]
    assert at == sorted(at)
    assert "<table" not in html[:h_at[0]]
    folded = html[html.index("<details>"):html.index("</details>")]
    experiments = 6 if "tuning-pareto" in FIGURES else 5  # tuning needs optuna
    assert folded.count('<table class="sortable">') == experiments + 1  # and verify's checks
    assert "RMS error [mm]" in folded and "`tv_u_per_s` [kPa/s]" not in folded
    assert "<code>tv_u_per_s</code> [kPa/s]" in folded and "settling time [s]" in folded
    m_at = [md.index("\n## Findings"), md.index("\n1. "), md.index("](overview.png)"),
            *(md.index(f"\n## {SECTIONS[k]}\n") for k in keys),
            md.index(f"\n## {SECTIONS['metrics']}\n")]
    assert m_at == sorted(m_at)
    assert not re.search(r"^\|", md[:m_at[3]], flags=re.M)
    # every link in the page lands on an anchor of the page
    ids = set(re.findall(r' id="([^"]+)"', html))
    hrefs = re.findall(r'href="#([^"]+)"', html)
    assert len(hrefs) >= 7 and set(hrefs) <= ids


def test_findings_are_generated_from_metrics_csv(report):
    """The report's findings are those of its metrics.csv, and follow it when it changes."""
    found = findings(report["rows"])
    assert 5 <= len(found) <= 8
    for i, f in enumerate(found, start=1):
        assert f"\n{i}. {f.text}\n" in report["md"]
    assert report["stdout"].startswith("Findings\n1. ")
    rows = [dict(r) for r in report["rows"]]
    r = _row(rows, "tracking", "tuned", "epsmc")
    old = mm(float(r["rmse"]))
    r["rmse"] = repr(float(r["rmse"]) * 3.0)
    first, again = found[0].text, findings(rows)[0].text
    assert first != again and f"{old} mm RMS error" in first
    assert f"{mm(float(r['rmse']))} mm RMS error" in again


def test_progress_on_stderr(report):
    err = report["stderr"]
    keys = ("tracking", "safety", "robustness", "theorems", "modelfree") + (
        ("tuning",) if "tuning-pareto" in FIGURES else ()) + ("robot",)
    for i, key in enumerate(keys, start=1):
        assert f"[{i}/{len(keys)}] {key}:" in err
    assert "[figures 10/10]" in err
    assert f"[1/{len(keys)}]" not in report["stdout"]


def _legend(ax):
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg else []


def test_figures_have_axes_and_legends():
    quiet = lambda line: None  # noqa: E731
    tr = run_tracking(True, quiet)
    fig = F.fig_tracking(tr, "printed")
    a0, a1, a2 = fig.axes
    assert a0.get_ylabel() == "position q [mm]" and a2.get_xlabel() == "time t [s]"
    assert a1.get_ylabel().startswith("tracking error") and "pressure" in a2.get_ylabel()
    assert set(_legend(a0)) == {LABELS["smc"], LABELS["epsmc"], "reference"}
    assert set(_legend(a1)) == {LABELS["smc"], LABELS["epsmc"]}
    fig = F.fig_overview([tr])
    (ax,) = fig.axes
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert ax.get_xlabel() == "input variation tv_u_per_s [kPa/s]"
    assert ax.get_ylabel() == "RMS tracking error [mm]"
    shown = [r for key in F.OVERVIEW_CASES for r in tr.records if ("tracking", r.case) == key]
    points = ax.get_lines()
    assert len(points) == len(shown) == 4
    for line, r in zip(points, shown, strict=True):
        assert line.get_xdata()[0] == r.metrics["tv_u_per_s"]
        assert line.get_ydata()[0] == r.metrics["rmse"] * 1e3
        assert (line.get_markerfacecolor() == "none") == (
            r.metrics["saturated_fraction"] > F.SATURATED_OPEN)
    sa = run_safety(True, quiet)
    fig = F.fig_safety(sa)
    a0, a1, a2 = fig.axes
    assert set(_legend(a0)) == {LABELS[c] for c in SAFETY_CONTROLLERS} | {"set point"}
    assert set(_legend(a1)) == {LABELS["epsmc"], LABELS["psmc"], "bound (Gamma, F)"}
    assert a1.get_ylabel() == "coupling / bound [-]"
    # the coupling curves stay within the bound lines drawn
    for line in a1.get_lines()[:2]:
        assert max(abs(y) for y in line.get_ydata()) <= 1.0 + 1e-12
    th = run_theorems(True, quiet)
    rep1, rep2 = th.info["theorem1"]["report"], th.info["theorem2"]["report"]
    fig = F.fig_identity(rep1)
    assert fig.axes[2].get_xscale() == "log" and fig.axes[2].get_yscale() == "log"
    assert any("order" in t for t in _legend(fig.axes[2]))
    assert fig.axes[2].get_xlabel() == "sample period T [ms]"
    fig = F.fig_lyapunov(rep1)
    assert fig.axes[0].get_yscale() == "log" and fig.axes[0].get_ylabel() == "V [m^2/s^2]"
    assert "V, continuous law (11)" in _legend(fig.axes[0])
    fig = F.fig_passivity(rep2)
    assert set(_legend(fig.axes[0])) == {"V(t) - V(0)", "integral of y d, y = -sigma_q"}
    import matplotlib.pyplot as plt

    plt.close("all")


def test_out_is_a_file_is_a_usage_error(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["reproduce", "--quick", "--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err


@pytest.mark.parametrize("vel", ["difference", "levant"])
def test_velocity_rows_are_the_shipped_noisy_scenarios(report, vel):
    sc = proxsmc.load_scenario(f"reproduce-noisy-sensor-{vel}").with_values(
        {"simulation.duration": QUICK["robustness"]})
    m = proxsmc.simulate(sc).metrics
    row = _row(report["rows"], "modelfree", f"velocity-{vel}", "epsmc")
    for key in ("rmse", "tv_u_per_s", "saturated_fraction"):
        assert float(row[key]) == m[key], key
    assert float(row["velocity_lag_s"]) == sc.run().sensor.lag(sc.run().T)
    assert "Gains policy" in report["md"] and "k2 = 400" in report["md"]


def test_modelfree_rows_run_each_variant_on_the_case(report):
    """The variant's controller is the one of its row: TDE on the -30 % case equals a
    direct simulation with EPSMC's gains of experiment 2 plus the estimator keys."""
    from proxsmc.reproduce.modelfree import ESTIMATOR_KEYS

    base = proxsmc.load_scenario("reproduce-modelfree-heavy-error").with_values(
        {"simulation.duration": QUICK["robustness"]})
    t = dict(proxsmc.load_scenario("reproduce-safety-epsmc").tables["controller"])
    t.pop("type")
    m = proxsmc.simulate(base.with_controller("epsmc", **t, **ESTIMATOR_KEYS["tde"])).metrics
    row = _row(report["rows"], "modelfree", "heavy-error", "epsmc-tde")
    assert float(row["rmse"]) == m["rmse"]
    assert "estimator=tde" in row["gains"]
