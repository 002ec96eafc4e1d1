"""The findings of ``proxsmc reproduce`` and the document they are written into, on synthetic
metrics (no simulation): each sentence carries the numbers it is given, changes when they
change, and flips its verdict (and its "contrary to the paper" wording) when the numbers
contradict the paper's claim; the document's anchors, links, folded and sortable tables.
"""

from __future__ import annotations

import copy
import re

import pytest

from proxsmc.reproduce.document import Document, slug
from proxsmc.reproduce.findings import VERDICTS, damping_words, findings
from proxsmc.reproduce.report import SECTIONS, plain_findings

TUNED = {"T": 0.001, "KP": 40000.0, "KD": 395.0, "H": 5.0, "Gamma": 5.0}
PRINTED = {"T": 0.001, "KP": 31000.0, "KD": 0.1, "H": 0.0005, "Gamma": 100.0}


def _r(experiment, case, controller, gains=None, **metrics):
    return {"experiment": experiment, "case": case, "controller": controller,
            "gains": dict(gains or {}), **metrics}


def _rows():
    """A complete synthetic set of metrics rows (invented numbers, the shape of metrics.csv)."""
    rows = [
        _r("tracking", "printed", "epsmc", PRINTED, rmse=7e-5, tv_u_per_s=1.1e4,
           saturated_fraction=0.23, ring_hz=26.0),
        _r("tracking", "printed", "smc", {"H": 0.0005}, rmse=1.5e-3, tv_u_per_s=2e5,
           saturated_fraction=1.0),
        _r("tracking", "tuned", "epsmc", TUNED, rmse=2e-6, tv_u_per_s=350.0,
           saturated_fraction=0.0),
        _r("tracking", "tuned", "smc", {"H": 5.0}, rmse=2e-4, tv_u_per_s=2e5,
           saturated_fraction=0.5),
        _r("tracking", "printed-fine-T", "epsmc", {**PRINTED, "T": 1e-4}, rmse=1.6e-5,
           tv_u_per_s=4e3, saturated_fraction=0.04),
    ]
    for c, over, sat in (("epsmc", 0.0, 0.004), ("psmc", 0.0, 0.007), ("smc", 0.0, 0.6),
                         ("smc-bl", 0.0, 0.0), ("pid", 0.0, 0.12), ("pid-windup", 0.18, 0.45)):
        rows.append(_r("safety", "recovery", c, rmse=1e-3, max_abs_error=0.006, overshoot=over,
                       settling_time=0.8, coupling_ratio=1.0 if c in ("epsmc", "psmc")
                       else float("nan"), coupling_bound=5.0, saturated_fraction=sat))
    rob = {"light-model": (6e-5, 2.1e-6, 2.5e-4, 8.8e-4, 1e-5),
           "heavy-model": (4e-5, 2.4e-6, 3.4e-4, 6.4e-4, 1e-5),
           "disturbance": (1.8e-5, 3.3e-6, 1.8e-4, 1.05e-4, 1.2e-5)}
    for case, vals in rob.items():
        for c, v in zip(("epsmc", "psmc", "smc", "smc-bl", "pid"), vals, strict=True):
            gains = TUNED if c == "epsmc" else {"KI": 4e7} if c in ("psmc", "pid") else {}
            rows.append(_r("robustness", case, c, gains, rmse=v, max_abs_error=1.04 * v
                           if c == "epsmc" else 1.5 * v, tv_u_per_s=360.0))
        rows.append(_r("modelfree", case, "epsmc-tde", TUNED, rmse=1.7e-6))
    statuses = {"theorem1": dict(theorem1_nonincreasing_status="pass",
                                 theorem1_identity_status="pass",
                                 theorem2_passivity_status="pass",
                                 continuous_convergence_status="pass"),
                "theorem2": dict(theorem1_nonincreasing_status="not applicable",
                                 theorem1_identity_status="not applicable",
                                 theorem2_passivity_status="pass",
                                 continuous_convergence_status="pass"),
                "saturated": dict(theorem2_passivity_status="not applicable")}
    for case, st in statuses.items():
        rows.append(_r("theorems", case, "epsmc", TUNED, identity20_order=1.07,
                       passivity_min_margin=0.12 if case != "saturated" else -0.005,
                       saturated_fraction=0.6 if case == "saturated" else 0.0, **st))
    for case in ("exact-model", "light-model", "heavy-model"):
        rows.append(_r("tuning", case, "hand-tuned", rmse=6e-5, tv_u_per_s=350.0))
        rows.append(_r("tuning", case, "proxsmc-tune", rmse=1.5e-5, tv_u_per_s=370.0))
    return rows


def _set(rows, experiment, case, controller, **values):
    rows = copy.deepcopy(rows)
    for r in rows:
        if (r["experiment"], r["case"], r["controller"]) == (experiment, case, controller):
            r.update(values)
            return rows
    raise KeyError((experiment, case, controller))


def _by_key(rows):
    return {f.key: f for f in findings(rows)}


ANCHORS = {slug(t) for t in SECTIONS.values()} | {slug("Gains as printed")}


def test_five_to_eight_one_sentence_findings_with_links_to_sections():
    found = findings(_rows())
    assert 5 <= len(found) <= 8
    assert len({f.key for f in found}) == len(found)
    for f in found:
        assert f.verdict in VERDICTS
        assert f.text.endswith(").") and (f.text[0].isupper() or f.text[0] == "`"), f.text
        # one sentence: no full stop followed by a new sentence inside it
        assert not re.search(r"\.\s+[A-Z]", f.text), f.text
        links = re.findall(r"\]\(#([^)]+)\)", f.text)
        assert links and set(links) <= ANCHORS, f.text
    # the contradiction the synthetic numbers carry (printed gains at a limit 23 %) is said
    f = _by_key(_rows())["printed"]
    assert f.verdict == "contradicts" and "contrary to" in f.text and "23 %" in f.text


def test_sentence_carries_and_follows_the_numbers():
    base = _by_key(_rows())["tracking"].text
    assert "0.002 mm RMS error against SMC's 0.2 mm" in base and "100 times smaller" in base
    changed = _by_key(_set(_rows(), "tracking", "tuned", "epsmc", rmse=4e-6))["tracking"].text
    assert changed != base
    assert "0.004 mm RMS error" in changed and "50 times smaller" in changed
    # metrics.csv's text gives the same findings as the numbers
    as_text = [{k: (";".join(f"{a}={b!r}" for a, b in v.items()) if k == "gains" else str(v))
                for k, v in r.items()} for r in _rows()]
    assert [f.text for f in findings(as_text)] == [f.text for f in findings(_rows())]


def test_tracking_flips_when_smc_tracks_better():
    assert _by_key(_rows())["tracking"].verdict == "agrees"
    f = _by_key(_set(_rows(), "tracking", "tuned", "epsmc", rmse=3e-4))["tracking"]
    assert f.verdict == "contradicts"
    assert "contrary to the paper" in f.text and "1.5 times larger" in f.text
    assert "as the paper claims" not in f.text


def test_printed_gains_flip_when_they_stay_off_the_limits():
    rows = _set(_rows(), "tracking", "printed", "epsmc", saturated_fraction=0.0,
                tv_u_per_s=700.0)
    f = _by_key(rows)["printed"]
    assert f.verdict == "agrees" and "in line with" in f.text and "contrary" not in f.text
    assert "keeps the pressure inside its limits" in f.text
    # the damping words come from the gains: zeta = (KD + H) / (2 sqrt(KP)) computed here
    assert "almost undamped (zeta = 0.00029)" in f.text
    damped = _set(_rows(), "tracking", "printed", "epsmc", gains={**PRINTED, "KD": 352.0})
    assert "critically damped (zeta = 1)" in _by_key(damped)["printed"].text


@pytest.mark.parametrize(("zeta", "words"), [(0.0003, "almost undamped"),
                                             (0.2, "lightly damped"), (0.7, "well damped"),
                                             (1.0, "critically damped"), (3.0, "overdamped")])
def test_damping_words(zeta, words):
    assert damping_words(zeta) == words


def test_gains_without_kp_give_unknown_damping_not_an_error():
    rows = _set(_rows(), "tracking", "printed", "epsmc", gains={"H": 0.0005})
    assert "of unknown damping (zeta = n/a)" in _by_key(rows)["printed"].text


def test_safety_flips_on_overshoot_or_a_coupling_above_its_bound():
    f = _by_key(_rows())["safety"]
    assert f.verdict == "agrees" and "without overshoot" in f.text
    assert "the PID without anti-windup overshoots by 18 %" in f.text
    f = _by_key(_set(_rows(), "safety", "recovery", "epsmc", overshoot=0.05))["safety"]
    assert f.verdict == "contradicts" and "EPSMC overshoots by 5 %" in f.text
    assert "contrary to the paper" in f.text
    f = _by_key(_set(_rows(), "safety", "recovery", "psmc", coupling_ratio=1.25))["safety"]
    assert f.verdict == "contradicts" and "1.25 times its bound" in f.text


def test_robustness_flips_when_smc_wins_a_case():
    f = _by_key(_rows())["robustness"]
    assert f.verdict == "agrees" and "all three robustness cases" in f.text
    # both controllers with a KI gain beat EPSMC in every case here
    assert "the controllers with integral action" in f.text
    rows = _set(_rows(), "robustness", "disturbance", "epsmc", rmse=2e-4)
    f = _by_key(rows)["robustness"]
    assert f.verdict == "contradicts"
    assert "In 1 of the 3 robustness cases (disturbance d(t), exact model)" in f.text


def test_model_error_finding_offset_and_tde():
    f = _by_key(_rows())["model-error"]
    # the worse model-error case, max |e| close to RMS: an offset; exact model from tracking
    assert f.verdict == "beyond"
    assert "model load -20 % (8 kg)" in f.text and "almost steady offset of 0.06 mm" in f.text
    assert "30 times its 0.002 mm with the exact model" in f.text
    assert "brings it down to 0.0017 mm" in f.text
    rows = _set(_rows(), "robustness", "light-model", "epsmc", max_abs_error=1.41 * 6e-5)
    assert "offset" not in _by_key(rows)["model-error"].text


def test_theorems_flip_when_a_check_fails():
    f = _by_key(_rows())["theorems"]
    assert f.verdict == "agrees" and "all 6 applicable checks" in f.text
    assert "passivity margin turns negative, to -0.005" in f.text
    f = _by_key(_set(_rows(), "theorems", "theorem1", "epsmc",
                     theorem1_identity_status="fail"))["theorems"]
    assert f.verdict == "contradicts"
    assert "1 of 6 applicable checks" in f.text and "theorem1.identity on theorem1" in f.text
    assert "contrary to the paper's Theorems 1 and 2" in f.text


def test_a_left_out_experiment_leaves_its_finding_out():
    rows = [r for r in _rows() if r["experiment"] != "tuning"]
    assert "tuning" not in _by_key(rows) and len(findings(rows)) == len(findings(_rows())) - 1
    rows = [r for r in _rows() if r["experiment"] not in ("tuning", "theorems")]
    assert len(findings(rows)) == 5
    rows = [r for r in _rows() if r["controller"] != "proxsmc-tune"]
    assert "found no gains" in _by_key(rows)["tuning"].text


def test_plain_findings_drop_the_link_syntax():
    text = plain_findings(findings(_rows()))
    assert text.startswith("1. ") and "(section 1)" in text and "](#" not in text


def test_document_anchors_links_details_and_sortable_tables():
    assert slug("4. Theorems 1 and 2 on trajectories (`proxsmc verify`)") == \
        "4-theorems-1-and-2-on-trajectories-proxsmc-verify"
    doc = Document("t")
    anchor = doc.h(1, "2. Safety: recovery")
    assert anchor == "2-safety-recovery"
    doc.findings([(f"see [section 2](#{anchor}) and `a [b](#c)`", "contradicts")])
    doc.details("all of it")
    doc.table(["x [mm]"], [["1"], ["n/a"]], sortable=True)
    doc.end_details()
    doc.table(["y"], [["2"]])
    html, md = doc.to_html(), doc.to_markdown()
    assert f'<h2 id="{anchor}">' in html
    assert f'<a href="#{anchor}">section 2</a>' in html
    assert "<code>a [b](#c)</code>" in html  # no link inside code
    assert '<li class="contradicts">' in html
    assert html.index("<details><summary>all of it</summary>") < html.index(
        '<table class="sortable">') < html.index("</details>") < html.index("<table><thead>")
    assert "<script>" in html and 'querySelectorAll("table.sortable")' in html
    assert f"1. see [section 2](#{anchor})" in md and "**all of it**" in md
    assert "<script>" not in Document("plain").to_html()
