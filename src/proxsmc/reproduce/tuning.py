"""Experiment 6 of ``proxsmc reproduce``: the paper's scenario tuned by ``proxsmc tune``.

The study starts from the printed gains and is robust over the report's model-error
cases (``reproduce-robustness-light-model`` and ``-heavy-model``: model load -20 % and
+20 %): it minimizes the worst RMS error and the worst input variation over both, with no
sample at a pressure limit and the worst input variation at most 1.1x the hand-tuned set's
(``reproduce-tracking-tuned``) on the same cases.  The tuned gains then run on the exact
model and on both cases, next to the printed and the hand-tuned gains.
"""

from __future__ import annotations

from ..scenario import load_scenario
from .records import Experiment, RunRecord, _gains, _shorten, coupling, derived_metrics

__all__ = ["run_tuning", "tuning_section", "left_out", "GAINS", "CASES", "TRIALS", "QUICK_TRIALS"]

TRIALS = 40  # the default trial budget (proxsmc reproduce --tune-trials)
QUICK_TRIALS = 12
SEED = 0
GAINS = {"printed": "reproduce-tracking-printed", "hand-tuned": "reproduce-tracking-tuned"}
CASES = {"exact-model": "reproduce-tracking-printed",
         "light-model": "reproduce-robustness-light-model",
         "heavy-model": "reproduce-robustness-heavy-model"}
STUDY_CASES = ("light-model", "heavy-model")
LABEL = "proxsmc-tune"


def left_out(trials: int | None) -> str | None:
    """Why the experiment is left out (``--tune-trials 0``, no Optuna), or None."""
    if trials == 0:
        return "left out (--tune-trials 0)"
    try:
        import optuna  # noqa: F401
    except ModuleNotFoundError:
        return "skipped (it needs Optuna: pip install 'proxsmc[tune]')"
    return None


def _with(sc, table: dict):
    t = dict(table)
    return sc.with_controller(t.pop("type"), **t)


def _record(case, sc, label, source) -> RunRecord:
    from ..simulate import simulate

    res = simulate(sc)
    ctrl = sc.run().controller
    return RunRecord("tuning", case, label, source, res, _gains(ctrl), derived_metrics(res, ctrl))


def run_tuning(quick: bool, say, trials: int | None = None) -> Experiment:
    """The study and the runs of the three gain sets on the three cases."""
    from ..tuning import tune

    trials = (QUICK_TRIALS if quick else TRIALS) if trials is None else trials
    ex = Experiment("tuning", "The paper's scenario tuned by proxsmc tune")
    tables = {k: dict(load_scenario(v).tables["controller"]) for k, v in GAINS.items()}
    cases = {c: _shorten(load_scenario(n), "robustness", quick) for c, n in CASES.items()}
    study = {c: _with(cases[c], tables["printed"]) for c in STUDY_CASES}
    hand = [_record(c, _with(cases[c], tables["hand-tuned"]), "hand-tuned", CASES[c])
            for c in STUDY_CASES]
    tv_bound = 1.1 * max(r.metrics["tv_u_per_s"] for r in hand)
    objectives = ["rmse:max", "tv_u_per_s:max"]
    constraints = ["saturated_fraction:max<=0", f"tv_u_per_s:max<={tv_bound!r}"]
    say(f"tuning: proxsmc tune, {trials} trials over {', '.join(STUDY_CASES)}")
    res = tune(study, objectives=objectives, constraints=constraints, trials=trials, seed=SEED)
    ex.info.update(result=res, trials=trials, objectives=objectives, constraints=constraints,
                   tv_bound=tv_bound, seed=SEED)
    sets = dict(tables)
    if res.chosen is not None:
        sets[LABEL] = {**tables["printed"], **{k.split(".", 1)[1]: v
                                               for k, v in res.chosen.params.items()}}
    for case, sc in cases.items():
        for label, table in sets.items():
            say(f"tuning: {case}, {label} gains")
            ex.records.append(_record(case, _with(sc, table), label, CASES[case]
                                      + f" (controller of {GAINS.get(label, 'proxsmc tune')})"))
    return ex


def tuning_section(doc, ex, figures: dict[str, bytes]) -> None:
    from .report import SECTIONS, mm, num, pct, times

    res = ex.info["result"]
    doc.h(1, SECTIONS["tuning"])
    doc.p(f"`proxsmc tune` (Optuna {_optuna_version()}, multi-objective TPE, seed "
          f"{ex.info['seed']}) started from the printed gains and the guideline's starting "
          f"point, {ex.info['trials']} trials (`proxsmc reproduce --tune-trials N` changes the "
          f"budget), each trial run on both model-error cases of experiment 3 (model load "
          f"-20 % and +20 %). Objectives: " + ", ".join(f"`{o}`" for o in ex.info["objectives"])
          + "; constraints: no sample at a pressure limit and the worst input variation at "
          f"most 1.1x the hand-tuned set's ({num(ex.info['tv_bound'])} kPa/s). "
          f"{int(res.trials['feasible'].sum())} of {len(res.trials)} trials met them; the "
          f"study took {res.elapsed:.1f} s.")
    if res.chosen is None:
        doc.p("No trial met the constraints: no tuned gains to show.")
    else:
        g = {k.split(".", 1)[1]: v for k, v in res.chosen.params.items()}
        cp = coupling(g["KP"], g["KD"], g["H"])
        doc.p(f"Chosen (trial {res.chosen.trial}, the smallest worst-case RMS error among "
              f"them): K_P = {num(g['KP'])} 1/s^2, K_D = {num(g['KD'])} 1/s, H = "
              f"{num(g['H'])} 1/s, Gamma = {num(g['Gamma'])} m/s^2 (damping ratio "
              f"{num(cp['zeta'], 2)}, coupling at {num(cp['f_coupling_hz'])} Hz).")
    rows = []
    for r in ex.records:
        rows.append([r.case, r.controller, mm(r.metrics["rmse"]),
                     mm(r.metrics["max_abs_error"]), num(r.metrics["tv_u_per_s"]),
                     pct(r.metrics["saturated_fraction"])])
    doc.table(["case", "gains", "RMS error [mm]", "max |e| [mm]", "`tv_u_per_s` [kPa/s]",
               "pressure at a limit [%]"], rows)
    if res.chosen is not None:
        words = []
        for case in CASES:
            t, h = ex.get(case, LABEL).metrics, ex.get(case, "hand-tuned").metrics
            words.append(f"{case}: RMS error {times(t['rmse'] / h['rmse'])}x the hand-tuned "
                         f"set's, input variation {times(t['tv_u_per_s'] / h['tv_u_per_s'])}x.")
        doc.items(words)
    if "tuning-pareto" in figures:
        doc.figure("tuning-pareto.png", figures["tuning-pareto"],
                   "The study's trials in the plane of its two objectives: the Pareto front, "
                   "the chosen point, the guideline's starting point and the printed gains.")


def _optuna_version() -> str:
    import optuna

    return optuna.__version__
