"""The Markdown tables of a ``benchmarks/run.py`` result (every number from the result)."""

from __future__ import annotations

from pathlib import Path

BEGIN = "<!-- BEGIN proxsmc benchmarks (benchmarks/run.py) -->"
END = "<!-- END proxsmc benchmarks -->"
BATCH_TARGET, BATCH_AIM, PC_TARGET = 0.5, 0.8, 300.0


def _load(loads) -> str:
    return " -> ".join(f"{x[0]:.2f}" for x in loads)


def _cpu(m) -> str:
    """The processor's name, short ("AMD EPYC", "Intel Xeon")."""
    return " ".join(m["cpu"].replace("(R)", "").replace("Processor", "").split())


def _pct(x) -> str:
    return "-" if x is None or x != x else f"{100 * x:.0f} %"


def _si(x: float) -> str:
    for unit, f in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if abs(x) >= f:
            return f"{x / f:.3g} {unit}"
    return f"{x:.3g}"


def _verdict(value, target, fmt="{:.2f}") -> str:
    if value >= target:
        return "met"
    return f"**missed** by {fmt.format(target - value)} ({100 * (1 - value / target):.0f} % short)"


def _header(res) -> list[str]:
    m = res["machine"]
    return [BEGIN, "", "## Yardstick, batch sweeps, one simulation, stiff sweep, scaling, "
            "first start", "",
            f"Machine: {m['cpu']}, {m['cores']} cores ({m['numba_threads']} numba threads, "
            f"{m['threading']} layer), {m['memory_gib']} GiB; Python {m['python']}, numba "
            f"{m['numba']}, numpy {m['numpy']}, python-control {m['control']}; commit "
            f"{m['commit']}; {m['date']}. One run of `{res['command'].strip()}` (profile "
            f"`{res['profile_name']}`), {res['seconds'] / 60:.1f} min in all. The machine is "
            "shared with other work: the 1-minute load average before -> after each part (2 "
            "cores: above 2, the runs shared the cores) and the CPU steal of each part (the "
            "share of the cores' time the hypervisor gave to other machines, /proc/stat) are "
            f"given with it; over the whole run load {_load(res['load_start_end'])}, steal "
            f"{_pct(res.get('steal'))}.", ""]


def _accuracy(a) -> list[str]:
    L = ["### 1. The yardstick and its accuracy", "",
         "`benchmarks/yardstick.py` is a hand-written numba kernel of this one closed loop "
         "(PMA, Reynolds coefficients, under `epsmc` with a massless proxy, the input "
         "saturated and held, a sine disturbance): explicit RK4 with a fixed number of "
         "substeps, the state of a chunk of runs as structure of arrays with the batch loop "
         "innermost inside each substep (LLVM vectorizes the controller, metric and RK4 "
         "loops), the inflation/deflation damping picked by arithmetic on (v >= 0), the "
         "disturbance's sine computed once per stage time for the whole chunk, every "
         "constant a scalar, the runs split over the cores in chunks of 1024. Where v "
         f"changes sign inside a substep (rare), that substep is redone in {a['fine']} RK4 "
         "steps: without this, each damping switch costs about 3e-8 of the velocity's range "
         "and the error falls only as h, not h^4.", "",
         f"Its accuracy, against scipy `solve_ivp(Radau, rtol=1e-10, atol=1e-12)` replaying "
         f"each run's held inputs period by period (the contract proxsmc's own integrator "
         f"is held to), over {a['duration']:g} s runs of `pma-tracking` with the sine "
         "disturbance, for loads of 8 and 12 kg and amplitudes 0 and 2 m/s^2: the largest "
         "|yardstick - Radau| / range of the signal over the cases.", "",
         "| RK4 substeps | q | q' | q, largest absolute | within 1e-8 |",
         "| --- | --- | --- | --- | --- |"]
    for r in a["rows"]:
        qa = max(c["q_abs"] for c in r["cases"])
        ok = "q and q'" if max(r["q"], r["qdot"]) <= 1e-8 else ("q only" if r["q"] <= 1e-8
                                                                  else "no")
        L.append(f"| {r['ns']} | {r['q']:.2e} | {r['qdot']:.2e} | {qa:.1e} m | {ok} |")
    cl = a["closed_loop"]
    hr = ", ".join(f"{float(k):g} kg {v:.3f}" for k, v in a["h_rho"].items())
    L += ["", f"The yardstick runs at **{a['chosen']} substeps**, the fewest that keep both "
          f"q and q' within 1e-8 of their range"
          + ("" if a["met"] else " (NOT reached in the tried range: the last tried)")
          + f" (h * spectral radius: {hr}); positions alone meet 1e-8 from "
          f"{a['positions']} substeps, the velocity needs more. The whole closed loop once "
          f"more, independently (proxsmc's `Controller.step` and scipy Radau per period, "
          f"{cl['mass']:g} kg, amplitude {cl['amplitude']:g}): q {cl['q']:.1e}, q' "
          f"{cl['qdot']:.1e}, u {cl['u']:.1e} of their ranges (the loop's gains amplify "
          f"integrator differences into u). CPU steal {_pct(a.get('steal'))}.", ""]
    return L


def _batch(b, res) -> list[str]:
    t, n, N = b["t"], b["runs"], b["N"]
    k = b["kernel_runs"]

    def row(what, secs, runs, ratio):
        return (f"| {what} | {secs:.2f} s | {runs / secs:.0f} | {_si(runs * N / secs)} | "
                f"{ratio} |")

    gaps = ", ".join(f"{name} {v:.1e}" for name, v in b["gaps"].items())
    choice = ", ".join(f"{v} x {k2}" for k2, v in b["engine_choice"].items())
    assumed = ("" if "accuracy" in res else
               " (given with --yard-substeps: the accuracy part did not run)")
    L = ["### 2. Batch throughput (metrics only)", "",
         f"{n} runs of 10 s at 1 kHz ({N} control steps each) of `pma-tracking` plus a sine "
         f"disturbance (2 Hz), varying `plant.mass` uniform 8..12 kg and "
         f"`disturbance.amplitude` uniform 0..2 m/s^2, in {res['profile']['rounds']} "
         "interleaved rounds (in each: the sweep, the yardstick on its runs at both "
         "settings, the kernel alone on one sweep chunk of them, grouped as the sweep groups "
         "it, and the yardstick on those; times "
         f"summed over the rounds). The yardstick at {b['ns']} substeps{assumed}. "
         f"proxsmc's engine chose (integrator x substeps, 40 sampled runs): {choice}.", "",
         "| what | time | runs/s | control steps/s | yardstick / this |",
         "| --- | --- | --- | --- | --- |",
         row("`proxsmc.sweep` (end to end: spec, arrays, kernel, table)", t["sweep"], n,
             f"**{b['ratio']:.2f}**"),
         row(f"yardstick, same runs, {b['ns']} substeps (q and q' within 1e-8)", t["yard"], n,
             "1"),
         row(f"yardstick, same runs, {b['ns_pos']} substeps (q alone within 1e-8)",
             t["yard_pos"], n, f"{b['ratio_pos']:.2f} of this one vs the sweep"),
         row(f"proxsmc kernel alone (`run_group`, arrays ready), {k} runs", t["kernel"], k,
             f"**{b['kernel_ratio']:.2f}**"),
         row(f"yardstick, same {k} runs, {b['ns']} substeps", t["ykernel"], k, "1"), "",
         f"Target: `proxsmc.sweep` at least {BATCH_TARGET} of the yardstick's throughput "
         f"(aim {BATCH_AIM}): measured **{b['ratio']:.2f}**, "
         f"{_verdict(b['ratio'], BATCH_TARGET)}"
         + ("" if b["ratio"] < BATCH_TARGET else
            f"; the aim {_verdict(b['ratio'], BATCH_AIM)}") + f". The kernel alone: "
         f"{b['kernel_ratio']:.2f}. Against the yardstick at the positions-only setting "
         f"({b['ns_pos']} substeps) the sweep does {b['ratio_pos']:.2f}.", "",
         _limits(b), "",
         f"The yardstick reproduces the sweep's metrics (largest relative difference over "
         f"all runs): {gaps}; samples where the measurement guard would have been needed "
         f"(position out of range): {b['out_of_range']}. Load {_load(b['loads'])}; CPU "
         f"steal {_pct(b.get('steal'))}.", ""]
    return L


def _profile(pr) -> list[str]:
    L = ["#### Profile of one sweep", "",
         f"cProfile of `proxsmc.sweep` of {pr['runs']} of those runs ({pr['wall']:.2f} s "
         "wall with the profiler on), the entries with the most own time:", "",
         "| function | calls | own time | with callees |", "| --- | --- | --- | --- |"]
    for r in pr["top"]:
        L.append(f"| `{r['where']}` | {r['calls']} | {r['tottime']:.3f} s | "
                 f"{r['cumtime']:.3f} s |")
    return L + ["", f"Load {_load(pr['loads'])}; CPU steal {_pct(pr.get('steal'))}.", ""]


def _limits(b) -> str:
    """Where the sweep's time goes, from the measured parts (generated, not typed)."""
    t, n, k = b["t"], b["runs"], b["kernel_runs"]
    kernel_share = (t["kernel"] / k) / (t["sweep"] / n)
    counts = {}
    for key, v in b["engine_choice"].items():
        method, sub = key.split(" x ")
        counts.setdefault(method, []).extend([int(sub)] * v)
    subs = [x for v in counts.values() for x in v]
    mean_sub = sum(subs) / len(subs) if subs else float("nan")
    methods = "/".join(sorted(counts))
    plant = (f"the engine steps {methods} with {mean_sub:.1f} substeps a period on average "
             f"where the yardstick needs {b['ns']} RK4 substeps for the same accuracy")
    if methods == "exact":
        plant = (f"the engine takes the exact step ({mean_sub:.1f} substeps a period: no "
                 f"truncation error) where the yardstick needs {b['ns']} RK4 substeps for "
                 "1e-8")
    return (f"Where the time goes: the kernel alone takes {100 * kernel_share:.0f} % of the "
            f"sweep's time per run (the rest is building the runs, their substep choice and "
            f"the table: see the profile below); {plant}; the kernel alone does "
            f"{b['kernel_ratio']:.2f} of the yardstick's throughput.")


def _simulate(s) -> list[str]:
    L = ["### 3. One simulation", "",
         f"`pma-tracking` as shipped (10 s, {s['N']} steps); proxsmc's engine chose "
         f"{s['engine'][0]} x {s['engine'][1]} substeps. python-control and the plain loop "
         f"use proxsmc's controller and a pure-Python RK4 plant with {s['ns']} substeps "
         "(the engine's own count where it steps RK4, else the yardstick's; "
         "`benchmarks/python_loops.py`, as a user of those tools writes it). Median of "
         "repeated runs.", "",
         "| what | time for one 10 s run | vs `simulate` | trajectory vs `simulate` (of range) |",
         "| --- | --- | --- | --- |",
         f"| `proxsmc.simulate` (scenario to result) | {s['t_sim'] * 1e3:.2f} ms | 1 | - |",
         f"| its kernel alone (`execute`, trajectory recorded) | {s['t_exec'] * 1e3:.2f} ms | "
         f"{s['t_exec'] / s['t_sim']:.2f} | - |"]
    if "t_pc" in s:
        L.append(f"| python-control {s['pc_version']} `input_output_response`, discrete "
                 f"`nlsys` controller and pure-Python RK4 plant | {s['t_pc']:.2f} s | "
                 f"**{s['pc_ratio']:.0f}x slower** | q {s['pc_q_rel']:.1e}, "
                 f"u {s['pc_u_rel']:.1e} |")
    L += [f"| plain Python loop (`controller.step` + pure-Python RK4 plant) | "
          f"{s['t_loop'] * 1e3:.0f} ms | {s['loop_ratio']:.0f}x slower | "
          f"q {s['loop_q_rel']:.1e}, u {s['loop_u_rel']:.1e} |", ""]
    if "t_pc" in s:
        L += [f"Target: `simulate` at least {PC_TARGET:.0f}x faster than python-control: "
              f"**{s['pc_ratio']:.0f}x**, {_verdict(s['pc_ratio'], PC_TARGET, '{:.0f}x')}. "
              f"Target: about 2 ms a run: {s['t_sim'] * 1e3:.2f} ms."]
    L += [f"Load {_load(s['loads'])}; CPU steal {_pct(s.get('steal'))}.", ""]
    return L


def _stiff(st) -> list[str]:
    gaps = ", ".join(f"{k} {v:.1e}" for k, v in st["gaps"].items())
    return ["### 4. The stiff PMA (0.2 kg load) against the old engine", "",
            f"`pma-tracking` with a 0.2 kg load and model (fast pole near -1.9e4 1/s), the "
            f"reference moved into its operating band (40.2 +- 1.2 mm), a sine disturbance; "
            f"{st['runs']} runs of {st['duration']:g} s varying `disturbance.amplitude` "
            f"0..2 m/s^2 and `controller.KP` 3e4..5e4; `proxsmc.sweep` in a fresh process, "
            f"compiled kernel loaded before timing, {st['rounds']} rounds each, "
            f"interleaved. The old engine is `src/` of commit {st['commit'][:10]} "
            "(`git archive`).", "",
            "| engine | integrator x substeps | time | runs/s |", "| --- | --- | --- | --- |",
            f"| this tree | {st['new_choice'][0]} x {st['new_choice'][1]} | {st['t_new']:.2f} s "
            f"| {st['runs'] * st['rounds'] / st['t_new']:.1f} |",
            f"| old engine | {st['old_choice'][0]} x {st['old_choice'][1]} | "
            f"{st['t_old']:.2f} s | {st['runs'] * st['rounds'] / st['t_old']:.1f} |", "",
            f"This tree / old: **{st['speedup']:.2f}x** the throughput"
            + (" (no regression)." if st["speedup"] >= 0.95 else " (a REGRESSION).")
            + f" Metrics, largest relative difference between the two: {gaps}. Load "
            f"{_load(st['loads'])}; CPU steal {_pct(st.get('steal'))}.", ""]


def _step(st) -> list[str]:
    return ["### 5. `controller.step` from Python", "",
            f"EPSMC of `pma-tracking`, fed the 10 001 samples of a simulated run, "
            f"{st['calls']} calls timed one by one (`perf_counter_ns`, which itself costs "
            f"{st['timer_ns']:.0f} ns).", "",
            "| median | 90 % | 99 % | mean in a plain loop |", "| --- | --- | --- | --- |",
            f"| **{st['median_us']:.2f} us** | {st['p90_us']:.2f} us | {st['p99_us']:.2f} us |"
            f" {st['loop_mean_us']:.2f} us |", "",
            f"Load {_load(st['loads'])}; CPU steal {_pct(st.get('steal'))}.", ""]


def _scaling(sc) -> list[str]:
    br = sc["by_runs"]
    L = ["### 6. Scaling", "",
         "`proxsmc.sweep` of `pma-tracking` with the sine disturbance, varying "
         "`disturbance.amplitude` and `controller.KP` (column path), metrics only, each "
         "point in a fresh process after loading the compiled kernel; memory is the growth "
         "of the peak resident set during the sweep over the resident set before it (Linux "
         f"`VmHWM` after `clear_refs`), the returned DataFrame ({br[-1]['columns']} columns) "
         "included.", "", f"Number of runs ({br[0]['duration']:g} s each):", "",
         "| runs | time | per run | peak RSS growth | per run | load |",
         "| --- | --- | --- | --- | --- | --- |"]
    for d in br:
        dm = max(d["rss1_kb"] - d["rss0_kb"], 0) / 1024
        L.append(f"| {d['runs']:,} | {d['seconds']:.3g} s | "
                 f"{d['seconds'] / d['runs'] * 1e3:.3g} ms | {dm:.1f} MiB | "
                 f"{dm * 2**20 / d['runs']:.0f} B | {_load(d['loads'])} |")
    big = [d for d in br if d["runs"] >= 10**4]
    if len(big) >= 2:
        a, b = big[0], big[-1]
        per = (b["seconds"] / b["runs"]) / (a["seconds"] / a["runs"])
        L += ["", f"From {a['runs']:,} to {b['runs']:,} runs the time per run changes by a "
              f"factor {per:.2f} (1 = linear)."]
    L += ["", f"Duration ({sc['by_duration'][0]['runs']} runs):", "",
          "| duration | time | per run and simulated second | peak RSS growth | load |",
          "| --- | --- | --- | --- | --- |"]
    for d in sc["by_duration"]:
        dm = max(d["rss1_kb"] - d["rss0_kb"], 0) / 1024
        L.append(f"| {d['duration']:g} s | {d['seconds']:.3g} s | "
                 f"{d['seconds'] / d['runs'] / d['duration'] * 1e3:.3g} ms | {dm:.1f} MiB |"
                 f" {_load(d['loads'])} |")
    L += ["", f"CPU steal during the scaling runs: {_pct(sc.get('steal'))}.", ""]
    return L


def _first(fs) -> list[str]:
    rounds = fs.get("rounds", 1)
    L = ["### 7. First start", "",
         "Wall time of each command in a fresh process with its own empty compile cache "
         "(`PROXSMC_CACHE_DIR` a new folder) and proxsmc's sources without bytecode, as a "
         "fresh clone has them (`benchmarks/userenv.py`), then the same command again "
         "(caches loaded)"
         + (f"; beside it the same for the engine of commit {fs['commit'][:7]}, measured "
            "right after this one, command by command" if "old_first" in fs else "")
         + (f"; {rounds} such rounds, the faster of each (every time below the table)"
            if rounds > 1 else "") + ".", ""]
    if "old_first" in fs:
        L += ["| command | first start | cached start | old engine: first | "
              "old: cached | first start, new / old |", "| --- | --- | --- | --- | --- | --- |"]
    else:
        L += ["| command | first start | cached start |", "| --- | --- | --- |"]
    for k, cmd in fs["commands"].items():
        row = (f"| `{cmd}{' DIR' if cmd.endswith('--out') else ''}` | "
               f"{fs['first'][k]:.1f} s | {fs['cached'][k]:.1f} s |")
        if "old_first" in fs:
            row += (f" {fs['old_first'][k]:.1f} s | {fs['old_cached'][k]:.1f} s | "
                    f"{fs['first'][k] / fs['old_first'][k]:.2f} |")
        L.append(row)
    L.append("")
    if "all_first" in fs and rounds > 1:
        for k in fs["commands"]:
            times = "; ".join(
                f"{eng} " + ", ".join(f"{x:.1f}" for x in fs["all_first"][eng][k]) + " s"
                for eng in ("new", "old"))
            L.append(f"Every first start of `{k}`, round by round: {times}.")
        L.append("")
    if "baseline" in fs:
        sim = fs["cached"]["simulate"]
        L += ["First start against the cached start: " + ", ".join(
            f"`{k}` {fs['first'][k] / fs['cached'][k]:.2f}x" for k in fs["commands"])
            + (" (old engine: " + ", ".join(
                f"{fs['old_first'][k] / fs['old_cached'][k]:.2f}x" for k in fs["commands"])
               + ")" if "old_first" in fs else "") + ". "
              f"`{fs['baseline_command']}` takes {fs['baseline']:.2f} s (every round: "
              + ", ".join(f"{x:.2f}" for x in fs["all_baseline"])
              + f" s): the cached `simulate` is {sim / fs['baseline']:.1f}x that.", ""]
    loads = f"Load {_load(fs['loads'])}, CPU" if fs.get("loads") else "CPU"
    return L + [f"{loads} steal {_pct(fs.get('steal'))}.", ""]


def _engine(en) -> list[str]:
    """The sweep and one simulate against the engine of another commit, round by round."""
    L = ["### 8. Against the engine of commit " + en["commit"][:7], "",
         f"Each engine in a fresh process with its own cache, compiled (`PROXSMC_ENGINE="
         f"compiled`), alternating, {len(en['rounds']['new'])} rounds: a sweep of "
         f"{en['runs']} runs of `pma-tracking` {en['duration']:g} s long (masses 8-12 kg; the "
         "best of 3 after a compile) and one `proxsmc.simulate(\"pma-tracking\")` of 10 s "
         "(the median of 20). Below 1: this tree is faster.", "",
         "| round | sweep: this tree | sweep: old | new / old | simulate: this tree | "
         "simulate: old | new / old |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for i, (a, b) in enumerate(zip(en["rounds"]["new"], en["rounds"]["old"], strict=True)):
        L.append(f"| {i + 1} | {a['sweep']:.2f} s | {b['sweep']:.2f} s | "
                 f"{a['sweep'] / b['sweep']:.2f} | {a['simulate'] * 1e3:.2f} ms | "
                 f"{b['simulate'] * 1e3:.2f} ms | {a['simulate'] / b['simulate']:.2f} |")
    return L + ["", f"Load {_load(en['loads'])}, CPU steal {_pct(en.get('steal'))}.", ""]


def render(res: dict) -> str:
    L = _header(res)
    for part, fn in (("accuracy", _accuracy), ("batch", lambda b: _batch(b, res)),
                     ("hotspots", _profile), ("simulate", _simulate), ("stiff", _stiff),
                     ("step", _step),
                     ("scaling", _scaling), ("engine", _engine), ("first_start", _first)):
        if part in res:
            L += fn(res[part])
    for part, why in res.get("failed", {}).items():
        L += [f"Part `{part}` failed in this run: `{why}`", ""]
    L.append(END)
    return "\n".join(L) + "\n"


def write_markdown(path: Path, block: str) -> None:
    text = path.read_text() if path.exists() else "# Benchmarks\n\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        text = head + block.rstrip("\n") + tail
    else:
        text = text.rstrip("\n") + "\n\n" + block
    path.write_text(text)


# -- README.md: the speed table and the first-start sentence, from the same result ------------
README_PARTS = ("batch", "simulate", "stiff", "scaling", "first_start")


def _marks(name: str) -> tuple[str, str]:
    return (f"<!-- BEGIN {name} (benchmarks/run.py) -->", f"<!-- END {name} -->")


def readme_blocks(res: dict) -> dict[str, str]:
    """The README's generated blocks (empty when a part they need did not run)."""
    if not all(p in res for p in README_PARTS):
        return {}
    b, s, st, sc, fs = (res[p] for p in README_PARTS)
    m = res["machine"]
    big = sc["by_runs"][-1]
    grow = max(big["rss1_kb"] - big["rss0_kb"], 0) / 1024
    rep = (f", `proxsmc reproduce` {fs['first']['reproduce']:.1f} s and "
           f"{fs['cached']['reproduce']:.1f} s" if "reproduce" in fs["first"] else "")
    first = ("A small job runs the laws interpreted, a large one compiles them with numba and "
             "caches the kernels on disk (`~/.cache/proxsmc/`, or `$PROXSMC_CACHE_DIR`; "
             "`proxsmc.engine.tier`): measured in `BENCHMARKS.md` "
             f"(\"First start\", {m['date'][:10]}), `proxsmc simulate pma-tracking` takes "
             f"{fs['first']['simulate']:.1f} s on an empty cache and "
             f"{fs['cached']['simulate']:.1f} s after, a 100-run `proxsmc sweep` "
             f"{fs['first']['sweep']:.1f} s and {fs['cached']['sweep']:.1f} s{rep}, on a shared "
             f"2-core {_cpu(m)}"
             + (f"; the engine of commit {fs['commit'][:7]} took "
                f"{fs['old_first']['simulate']:.1f} s and {fs['old_first']['sweep']:.1f} s "
                + (f"and {fs['old_first']['reproduce']:.1f} s " if rep else "")
                + "on an empty cache, measured beside it"
                + (f" (the faster of {fs['rounds']} rounds each)" if fs.get("rounds", 1) > 1
                   else "") if "old_first" in fs else "")
             + ".")
    pc = (f"{s['t_sim'] * 1e3:.1f} ms vs {s['t_pc']:.2f} s: **{s['pc_ratio']:.0f}x** "
          f"faster ({_verdict(s['pc_ratio'], PC_TARGET, '{:.0f}x')})" if "t_pc" in s
          else "python-control not installed")
    rows = [
        "| what | measured | target |", "|---|---|---|",
        f"| one `simulate` run against python-control {s.get('pc_version', '')} (same loop, "
        f"pure-Python RK4 plant) | {pc} | >= {PC_TARGET:.0f}x |",
        f"| `proxsmc.sweep`, {b['runs']:,} runs (mass 8-12 kg, sine disturbance 0-2 m/s^2), "
        f"against a hand-written RK4 numba kernel of the same loop at the same accuracy | "
        f"{b['runs'] / b['t']['sweep']:.0f} vs {b['runs'] / b['t']['yard']:.0f} runs/s: "
        f"**{b['ratio']:.2f}** ({_verdict(b['ratio'], BATCH_TARGET)}; the kernel alone "
        f"{b['kernel_ratio']:.2f}) | >= {BATCH_TARGET} (aim {BATCH_AIM}) |",
        f"| stiff 0.2 kg PMA sweep ({st['new_choice'][0]}), against the old engine | "
        f"{st['speedup']:.2f}x its throughput | no regression |",
        f"| {big['runs']:,} runs of {big['duration']:g} s, metrics only | "
        f"{big['seconds']:.1f} s, {grow:.0f} MiB peak growth | linear |",
    ]
    if "step" in res:
        rows.append(f"| `Controller.step` from Python, median | {res['step']['median_us']:.2f} us"
                    " | < 3 us |")
    table = [f"Measured by one run of `python benchmarks/run.py` ({m['date']}, commit "
             f"{m['commit']}, 2-core {_cpu(m)} shared with other work: load "
             f"{_load(res['load_start_end'])}, CPU steal {_pct(res.get('steal'))}; full "
             "tables, accuracy and conditions in `BENCHMARKS.md`), on the PMA under EPSMC, "
             "10 s at T = 1 ms:", ""] + rows
    return {"proxsmc first start": first, "proxsmc speed": "\n".join(table)}


def write_blocks(path: Path, blocks: dict[str, str]) -> list[str]:
    """Replace each named block between its markers in ``path``; returns the names done."""
    text = path.read_text()
    done = []
    for name, body in blocks.items():
        begin, end = _marks(name)
        if begin in text and end in text:
            head, rest = text.split(begin, 1)
            _, tail = rest.split(end, 1)
            text = f"{head}{begin}\n{body}\n{end}{tail}"
            done.append(name)
    path.write_text(text)
    return done
