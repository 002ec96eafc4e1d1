"""Render RELIABILITY.md from the figures a test run recorded (``build/reliability.json``).

    PROXSMC_ENGINE=compiled PROXSMC_HYPOTHESIS_PROFILE=ci python -m pytest \\
        tests/test_safety.py tests/test_faults.py tests/test_fuzz_scenario.py \\
        tests/test_bad_input_tune_identify.py
    python tools/write_reliability.py [build/reliability.json] [RELIABILITY.md]

Every number in the output comes from the JSON file (see ``tests/reliability.py``); this
script only states the promises and lays the figures out.  It exits with status 1 when
the run it renders had failures or any guard violation, after writing the file anyway.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# PROXSMC_ENGINE=compiled: the random loops go through the compiled kernels (the default tier
# would interpret the small ones; tests/test_tier.py holds the two to the same bits)
TEST_COMMAND = ("PROXSMC_ENGINE=compiled PROXSMC_HYPOTHESIS_PROFILE=ci python -m pytest "
                "tests/test_safety.py tests/test_faults.py tests/test_fuzz_scenario.py "
                "tests/test_bad_input_tune_identify.py")
RENDER_COMMAND = "python tools/write_reliability.py"

# the paths through which the controllers were exercised: column header, description
PATHS = {
    "simulate": ("simulate", "random closed loops through `proxsmc.simulate` (compiled loop)"),
    "batch": ("batch", "random batches of runs through the batch engine "
              "(`batch.kernel.simulate_runs`), each replayed through `Controller.step` and "
              "compared bit for bit with its single run"),
    "lockstep": ("lockstep batches", "random batches of 24-64 runs through the lockstep "
                 "kernel (`batch.kernel.simulate_runs`), with and without faults, every "
                 "sample checked with numpy (no scalar replay)"),
    "specialized": ("specialized lockstep", "random batches of 24-64 PMA runs (EPSMC, "
                    "PSMC) through the SPECIALIZED lockstep kernels (forced for any batch "
                    "size; thorough profile only), with and without noise and faults"),
    "scalar": ("Controller.step", "random measurement sequences through `Controller.step` "
               "from Python (scalar path)"),
    "python_path": ("pure Python", "user-defined plants and models (pure-Python loop), the "
                    "model's f turning NaN in a region"),
    "fault_matrix": ("fault matrix", "every fault x every law x both policies, PMA tracking"),
    "recovery_checks": ("NaN bursts", "50 ms NaN bursts on PMA tracking, every law, policy "
                        "and velocity sensor"),
}
# counters: label, and whether a non-zero value is a violation
LABELS = {
    "runs": "runs", "sequences": "sequences", "cases": "cases", "samples": "samples checked",
    "nonfinite_outputs": "non-finite outputs", "out_of_range_outputs": "outputs outside limits",
    "refused_measurements": "invalid measurements (NaN, inf, out of range)",
    "invalid_samples": "samples refused (flag `invalid`)",
    "law_nonfinite": "refused because the law's output was non-finite",
    "unflagged_invalid": "invalid measurements not refused",
    "policy_violations": "refused samples with an output other than hold/safe",
    "state_corruptions": "refused samples that changed the controller state",
    "metric_mismatches": "runs whose `invalid_samples` metric disagrees",
    "b_clamped": "samples with `b_hat` clamped", "b_guard_violations": "`b_hat` guard errors",
    "bound_checked": "samples with a bounded coupling (EPSMC m_p = 0, PSMC)",
    "coupling_violations": "coupling bound violations",
    "replay_mismatches": "samples where loop and scalar replay differ",
    "batch_vs_single_mismatches": "batch runs differing from their single run",
    "fault_samples": "samples with a fault active", "fault_log_errors": "fault-log errors",
    "changed_before_start": "columns changed before a fault started",
    "escaped_exceptions": "exceptions escaping a run",
    "refused_setups": "random setups refused before running with a clear `ParameterError` "
                      "(e.g. a maglev starting at the magnet: b infinite)",
    "diverged": "runs that diverged (plant state non-finite; reported in the metrics)",
    "integrator_failures": "sample intervals where the integrator did not converge",
    "excluded_known_bug": "examples skipped: known bug (xfail test)",
    "saturated": "saturated samples",
    "with_faults": "runs with a fault schedule", "batches": "batches",
}
VIOLATIONS = ("nonfinite_outputs", "out_of_range_outputs", "unflagged_invalid",
              "policy_violations", "state_corruptions", "metric_mismatches",
              "b_guard_violations", "coupling_violations", "replay_mismatches",
              "batch_vs_single_mismatches", "fault_log_errors", "changed_before_start",
              "escaped_exceptions")

PROMISES = [
    ("Outputs are finite and inside `[u_min, u_max]`",
     "Whatever the measurements, every controller's output (and the input the plant sees, "
     "behind rate limit and valve lag) is finite and inside the input limits, at every "
     "sample, on every path.",
     ("runs", "sequences", "samples", "nonfinite_outputs", "out_of_range_outputs")),
    ("Invalid measurements never reach the output",
     "A non-finite or out-of-range measurement (NaN, inf, a position outside the plant's "
     "declared range) is refused: the law does not run, the output is the last valid one "
     "(`on_invalid = \"hold\"`) or `u_safe` (`\"safe\"`, default the model's `u_min`), the "
     "sample is flagged and counted in `invalid_samples`, and the controller state is left "
     "exactly as it was.",
     ("refused_measurements", "invalid_samples", "law_nonfinite", "unflagged_invalid",
      "policy_violations", "state_corruptions", "metric_mismatches")),
    ("`b_hat` of the wrong sign or near zero is clamped and counted",
     "The nominal input gain is clamped to the model's sign and at least `b_min` (the PMA's "
     "b changes sign near 45 mm of contraction) exactly when needed, flagged `b_clamped` and "
     "counted in `b_clamped_fraction`; checked against the model's own `b` at every sample.",
     ("samples", "b_clamped", "b_guard_violations")),
    ("The coupling bounds hold at every step, faults included",
     "`|K_P (p-q) + K_D (p'-q')| <= Gamma` (EPSMC, massless proxy; the logged coupling is "
     "also recomputed from p, p', q, q') and `|tau| <= F` (PSMC).",
     ("bound_checked", "coupling_violations")),
    ("Scalar, loop and batch paths agree",
     "Every simulated run is replayed through `Controller.step` on its logged measurements: "
     "same outputs and signals bit for bit; every batch run equals its single run.",
     ("runs", "replay_mismatches", "batch_vs_single_mismatches")),
    ("Faults are injected and logged",
     "Noise bursts, spikes, dropouts, stuck sensor, delay, quantization, rate limit, valve "
     "lag and load change, each with a start and a duration: the `faults` column logs each "
     "while (and only while) it is active, nothing changes before it starts.",
     ("cases", "fault_samples", "fault_log_errors", "changed_before_start")),
    ("No exception escapes a run",
     "Random plants, gains, references, initial states and fault schedules: every run "
     "completes (a diverging plant is reported by the `diverged` metric, not raised).",
     ("runs", "escaped_exceptions", "refused_setups", "diverged", "integrator_failures",
      "excluded_known_bug")),
]
INPUTS = {
    "bad_scenarios": "bad scenario tables (every kind the issue lists, every table)",
    "bad_files": "files that are not scenarios (not TOML, not UTF-8, empty, missing...)",
    "bad_api": "bad API arguments (simulate, prepare, classes, with_values...)",
    "fuzz_documents": "fuzz: random TOML documents",
    "fuzz_mutations": "fuzz: mutated shipped examples",
    "fuzz_api": "fuzz: random Python mappings (`scenario_from_dict`)",
}

# bad input on the commands tune, identify, compare (tests/test_bad_input_tune_identify.py)
CLI_INPUTS = {
    "cli_cases": "the cases of issue 23 (tracebacks, misleading results) and their kin",
    "fuzz_tune_flags": "fuzz: random malformed `tune` flags",
    "fuzz_study_folders": "fuzz: study folders (empty, text, random bytes, a folder, another "
                          "program's SQLite, a truncated study, a file as `--out`...)",
    "fuzz_identify_flags": "fuzz: random malformed `identify` flags (and `--design`)",
    "fuzz_identify_data": "fuzz: malformed data files (random text, wrong columns, NaN, "
                          "units off by 1e3, irregular, short, constant)",
}
CLI_VIOLATIONS = ("escaped_exceptions", "tracebacks", "half_written", "other_status")




def _engine_words(doc: dict) -> str:
    """Which tier ran the loops (proxsmc.engine.tier): a run without PROXSMC_ENGINE=compiled
    interprets its small calls (the same bits: tests/test_tier.py)."""
    if doc.get("engine", "auto") == "compiled":
        return "the compiled engine"
    return (f"the engine's `{doc.get('engine', 'auto')}` tier (small calls interpreted, the "
            "same bits as compiled)")

def _cell(figures: dict, name: str, key: str) -> str:
    fig = figures.get(name)
    if fig is None:
        return "not run"
    v = fig["counts"].get(key, 0)
    return f"{v:,}" if isinstance(v, int) else f"{v:.3g}"


def _table(figures: dict, keys: tuple[str, ...]) -> list[str]:
    names = [n for n in PATHS if n in figures and any(k in figures[n]["counts"] for k in keys)]
    if not names:
        return ["(no figures recorded)"]
    head = "| | " + " | ".join(PATHS[n][0] for n in names) + " |"
    rows = [head, "|---" * (len(names) + 1) + "|"]
    for k in keys:
        if not any(k in figures[n]["counts"] for n in names) and k not in VIOLATIONS:
            continue
        label = LABELS.get(k, k) + (" **(must be 0)**" if k in VIOLATIONS else "")
        rows.append(f"| {label} | " + " | ".join(
            _cell(figures, n, k) if (k in figures[n]["counts"] or k in VIOLATIONS) else "-"
            for n in names) + " |")
    return rows


def violations(figures: dict) -> dict[str, int]:
    """Non-zero violation counters (figures of known-bug tests excluded: they fail by
    design, see the expected-failure list)."""
    out = {}
    for name, fig in figures.items():
        if name.startswith("known_bug"):
            continue
        for k in VIOLATIONS:
            v = fig["counts"].get(k, 0)
            if v:
                out[f"{name}.{k}"] = v
    for name in ("atomic_writes",):
        v = figures.get(name, {}).get("counts", {}).get("files_left_wrong", 0)
        if v:
            out[f"{name}.files_left_wrong"] = v
    for name in INPUTS:
        v = figures.get(name, {}).get("counts", {}).get("escaped_exceptions", 0)
        if v:
            out[f"{name}.escaped_exceptions"] = v
    for name in CLI_INPUTS:
        for k in CLI_VIOLATIONS:
            v = figures.get(name, {}).get("counts", {}).get(k, 0)
            if v:
                out[f"{name}.{k}"] = v
    return out


def _cli_section(f: dict) -> list[str]:
    """The table of bad input on tune, identify and compare."""
    if not any(n in f for n in CLI_INPUTS):
        return []
    L = ["## Bad input on `tune`, `identify` and `compare`", "",
         "Flags, data files and study folders: every case is refused with one line naming "
         "the input and exit status 2, or handled (exit 0, or 1 for a study without a "
         "feasible trial); never a traceback, and nothing half-written (no temporary "
         "files; a refused command writes no results and leaves no folder it made). "
         "Implausible records (times in ms, positions in mm, a column that is not the "
         "position) are refused before a fit; a fit below 50 % on a record writes nothing "
         "unless forced. A second `tune` on a study that one runs is refused by a lock.", "",
         "| inputs | tried | refused (exit 2) | handled (exit 0/1) | escaped **(must be 0)** "
         "| tracebacks **(must be 0)** | half-written files **(must be 0)** |",
         "|---|---|---|---|---|---|---|"]
    for name, label in CLI_INPUTS.items():
        c = f.get(name, {}).get("counts")
        if c is None:
            L.append(f"| {label} | not run | | | | | |")
            continue
        L.append(f"| {label} | {c.get('inputs', 0):,} | {c.get('refused', 0):,} | "
                 f"{c.get('handled', 0):,} | {c.get('escaped_exceptions', 0):,} | "
                 f"{c.get('tracebacks', 0):,} | {c.get('half_written', 0):,} |")
    odd = sum(f.get(n, {}).get("counts", {}).get("other_status", 0) for n in CLI_INPUTS)
    if odd:
        L += ["", f"Exit statuses other than 0, 1, 2 and 130: **{odd}**."]
    return L + [""]


def render(doc: dict) -> str:
    f = doc["figures"]
    outcomes = doc["outcomes"]
    tally = Counter(o["outcome"] for o in outcomes.values())
    bad = violations(f)
    failed = [k for k, o in outcomes.items() if o["outcome"] in ("failed", "error", "xpassed")]
    ok = not bad and not failed and doc["exitstatus"] == 0
    L = ["# Reliability", "",
         "What proxsmc promises under faults and bad input, and the figures of the test run "
         "that checks it. Generated, not typed: every number below was counted by the tests "
         "(`tests/reliability.py`) and rendered by `tools/write_reliability.py`.", "",
         "Regenerate with:", "", "```sh", TEST_COMMAND, RENDER_COMMAND, "```", "",
         "(`PROXSMC_HYPOTHESIS_PROFILE=thorough` runs "
         "the same properties with many more random examples.)", "",
         "## This run", "",
         f"- command: `PROXSMC_ENGINE={doc.get('engine', 'auto')} "
         f"PROXSMC_HYPOTHESIS_PROFILE={doc['profile']} {doc['command']}`",
         f"- wall time: {doc['wall_s'] / 60:.1f} min" if "wall_s" in doc else
         "- wall time: not recorded",
         f"- date: {doc['created']}; commit {doc['commit'] or 'unknown'}",
         f"- hypothesis profile `{doc['profile']}` (base max_examples {doc['max_examples']} "
         f"per property, scaled per test), hypothesis {doc['hypothesis']}, "
         f"Python {doc['python']}, proxsmc {doc['proxsmc']}",
         "- tests: " + ", ".join(f"{n} {k}" for k, n in sorted(tally.items()))
         + f"; pytest exit status {doc['exitstatus']}", ""]
    if ok:
        xfailed = [k for k, o in outcomes.items() if o.get("outcome") == "xfailed"]
        tail = (", apart from the known bugs listed at the end (expected-failure tests)"
                if xfailed else "")
        L += ["**Verdict: no run produced a non-finite or out-of-range output, a guard "
              "violation or an escaped exception; every bad input was refused with a "
              "`ScenarioError`/`ParameterError` (CLI: exit status 2, one line)"
              + tail + ".**", ""]
    else:
        L += ["**Verdict: THIS RUN FAILED.**", ""]
        L += [f"- violation `{k}`: {v}" for k, v in bad.items()]
        L += [f"- test `{k}`: {outcomes[k]['outcome']}" for k in failed]
        L.append("")
    sim = f.get("simulate", {}).get("counts", {})
    fm = f.get("fault_matrix", {}).get("counts", {})
    L += ["## Guards in every controller", "",
          f"Random scenarios: {sim.get('runs', 0):,} closed loops through `simulate`, "
          f"{f.get('batch', {}).get('counts', {}).get('runs', 0):,} runs in "
          f"{f.get('batch', {}).get('counts', {}).get('batches', 0):,} batches, "
          f"{f.get('scalar', {}).get('counts', {}).get('sequences', 0):,} measurement "
          f"sequences through `Controller.step`, "
          f"{f.get('python_path', {}).get('counts', {}).get('runs', 0):,} pure-Python runs; "
          f"plants of every built-in type (PMA, pendulum, maglev, mass-spring-damper), every "
          f"law (EPSMC, PSMC, SMC, SMC-BL, PID), random gains, limits, policies, model "
          f"errors, references, initial states, sensors and fault schedules. Fault cases: "
          f"{fm.get('cases', 0):,} in the fault matrix.", ""]
    lock = f.get("lockstep", {}).get("counts", {})
    if lock:
        spec = f.get("specialized", {}).get("counts", {})
        total = sim.get("runs", 0) + f.get("batch", {}).get("counts", {}).get("runs", 0) \
            + lock.get("runs", 0) + spec.get("runs", 0)
        L += [f"Lockstep batches: {lock.get('runs', 0):,} runs in {lock.get('batches', 0):,} "
              f"batches ({lock.get('with_faults', 0):,} of them with a fault schedule), "
              f"{lock.get('samples', 0):,} samples; through the specialized kernels: "
              f"{spec.get('runs', 0):,} runs in {spec.get('batches', 0):,} batches. Random "
              f"closed loops through {_engine_words(doc)} (`simulate`, the batch engine, the "
              f"generic and the specialized lockstep kernels) in all: **{total:,}**.", ""]
    L += ["Columns of the tables below:", ""]
    L += [f"- **{head}**: {text}" for name, (head, text) in PATHS.items() if name in f]
    L.append("")
    for title, text, keys in PROMISES:
        L += [f"### {title}", "", text, ""] + _table(f, keys) + [""]
    rec = f.get("recovery", {})
    if rec:
        c, p = rec["counts"], rec["peaks"]
        L += ["### Recovery after a NaN burst", "",
              f"{c.get('runs', 0)} runs (every law x hold/safe x true/difference velocity) "
              f"with a 50 ms dropout burst ({c.get('burst_samples', 0):,} NaN samples in "
              f"all, {c.get('refused_samples', 0):,} refused: with a difference velocity the "
              f"first sample after the burst is refused too). After the burst the run "
              f"converges back onto the fault-free run: the largest late gap (t >= 2.5 s) is "
              f"{p.get('late_gap_over_peak_gap', float('nan')):.3g} of the gap during the "
              f"burst, and the late tracking error is at most "
              f"{p.get('late_error_over_fault_free', float('nan')):.3g} times the fault-free "
              f"one. The proxy state after the burst equals the state before it (exact).", ""]
    pu, bu = f.get("policy_unit", {}).get("counts", {}), f.get("b_guard_unit", {})
    if pu:
        L += [f"Single bad samples (NaN, +-inf, above and below the range) in the middle of "
              f"a run, every law and policy: {pu.get('bad_samples', 0)} cases, each giving "
              f"the hold/safe output, an untouched state, and afterwards exactly the "
              f"outputs of a controller that never saw the sample.", ""]
    if bu:
        L += [f"PMA past 45 mm (b_hat < 0): {bu['counts'].get('clamped_samples', 0):,} "
              f"clamped samples, each flagged and counted in `b_clamped_fraction`.", ""]
    lc = f.get("fault_matrix", {}).get("peaks", {}).get("load_change_replay_error_m")
    if lc is not None:
        L += [f"Load change: a scipy Radau replay with the mass switched per sample interval "
              f"matches the simulated positions to {lc:.2g} m.", ""]
    L += ["## Bad input is refused clearly", "",
          "Scenario files and API arguments: unknown keys (with a \"did you mean\"), wrong "
          "types, NaN or inf, non-positive `T`/`duration`, negative gains, "
          "`u_min >= u_max`, `T` not dividing `duration`, missing keys and tables, files "
          "that are not TOML, not UTF-8 or empty. Each is refused with a `ScenarioError` "
          "(a `ValueError`) naming the table and the key; `proxsmc simulate` exits with "
          "status 2 and that message on one line, no traceback, no files. Fuzzed inputs "
          "either load or are refused that way; loaded ones that are short are simulated.",
          "", "| inputs | tried | refused | loaded | CLI exit 2 checked | escaped "
          "**(must be 0)** | known bug |", "|---|---|---|---|---|---|---|"]
    known_cases = {"bad_scenarios": "known_bug_scenarios", "bad_api": "known_bug_api"}
    for name, label in INPUTS.items():
        c = f.get(name, {}).get("counts")
        if c is None:
            L.append(f"| {label} | not run | | | | | |")
            continue
        tried = c.get("inputs", c.get("cases", 0))
        refused = c.get("refused", c.get("refused_api", 0))
        cli_n = "-" if name in ("bad_api", "fuzz_api") else f"{c.get('cli_exit_2', 0):,}"
        known = c.get("known_bug", 0)
        if name in known_cases:  # separate expected-failure cases, not among 'tried'
            kc = f.get(known_cases[name], {}).get("counts", {}).get("cases", 0)
            known = f"{kc} more (xfail)" if kc else 0
        L.append(f"| {label} | {tried:,} | {refused:,} | {c.get('loaded', 0):,} | {cli_n} | "
                 f"{c.get('escaped_exceptions', 0):,} | {known} |")
    kb = Counter()
    for name in INPUTS:
        kb.update(f.get(name + "_known_bugs", {}).get("counts", {}))
    if kb:
        L += ["", "Fuzzed inputs that hit a known bug: "
              + ", ".join(f"{why} ({n})" for why, n in kb.most_common()) + "."]
    big = {name: f.get(name, {}).get("counts", {}).get("skipped_too_big", 0) for name in INPUTS}
    if any(big.values()):
        L += ["", "Not tried (a run of more than 1e7 samples: loading one allocates arrays of "
              "that size, see the known bug `astronomic-N`): "
              + ", ".join(f"{INPUTS[n]} {v}" for n, v in big.items() if v) + "."]
    rw = f.get("bad_api", {}).get("counts", {}).get("range_warnings", 0)
    if rw:
        L += ["", "A reference leaving the plant's operating range (the PMA: its reachable "
              "band) gets a `RangeWarning` naming the range; one inside does not."]
    L += [""] + _cli_section(f)
    aw = f.get("atomic_writes", {}).get("counts", {})
    L += ["## Output files are written atomically", "",
          f"{aw.get('crash_cases', 0)} crashes (Ctrl-C, disk full, an exception) injected "
          f"in the middle of writing `trajectory.csv`/`.json`/`.npz` and `metrics.json`, "
          f"directly and through `proxsmc simulate --out`: files left half-written, "
          f"temporary or changed: {aw.get('files_left_wrong', 0)}.", ""]
    xf = {k: o["reason"] for k, o in outcomes.items() if o["outcome"] == "xfailed"}
    if xf:
        L += ["## Known bugs (expected-failure tests)", "",
              "Found by these tests and reported with their fix; each test is marked "
              "`xfail(strict=True)` and will fail as soon as the bug is fixed, to be "
              "unmarked then.", ""]
        L += [f"- `{k}`: {why}" for k, why in xf.items()]
        L.append("")
    return "\n".join(L)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    src = Path(argv[0]) if argv else ROOT / "build" / "reliability.json"
    dst = Path(argv[1]) if len(argv) > 1 else ROOT / "RELIABILITY.md"
    if not src.is_file():
        print(f"write_reliability: no {src}; run the tests first:\n  {TEST_COMMAND}",
              file=sys.stderr)
        return 2
    doc = json.loads(src.read_text())
    dst.write_text(render(doc))
    failed = violations(doc["figures"]) or doc["exitstatus"] != 0
    print(f"wrote {dst}" + (" (the run had failures)" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
