"""proxsmc benchmarks: batch sweeps, one simulation, the controller step, scaling.

Run from the repository root::

    python benchmarks/run.py            # the full profile (about 15-30 min on 2 cores)
    python benchmarks/run.py --quick    # a few minutes: fewer runs, scaling to 10^4 runs

It measures, side by side in one run, on the PMA with ``epsmc`` (``pma-tracking``: 10 s at
T = 1 ms) and writes its sections of ``BENCHMARKS.md`` (other sections are kept):

1. batch throughput of ``proxsmc.sweep`` (metrics only, varying mass and a constant
   disturbance) against the hand-written kernel of ``benchmarks/yardstick.py`` on the same
   runs, interleaved in rounds so that both see the same machine load;
2. one ``proxsmc.simulate`` against python-control (the same closed loop as discrete
   ``nlsys`` systems with dt = T) and a plain Python loop over the same laws, with the
   trajectories compared;
3. ``controller.step`` called from Python (per-call times);
4. time and memory against the number of runs (1 .. 10^6) and the duration, each point in
   a fresh process (peak RSS);
5. the first start (empty compile cache) against the second.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

BEGIN = "<!-- BEGIN proxsmc benchmarks (benchmarks/run.py) -->"
END = "<!-- END proxsmc benchmarks -->"

PROFILES = {
    "full": dict(batch_runs=20000, rounds=10, sim_reps=9, pc_reps=2,
                 loop_reps=3, step_reps=3, runs_grid=[1, 10, 100, 1000, 10**4, 10**5, 10**6],
                 runs_duration=0.1, dur_grid=[0.5, 1.0, 2.0, 5.0, 10.0, 20.0], dur_runs=256,
                 first_start=True),
    "quick": dict(batch_runs=1000, rounds=2, sim_reps=3, pc_reps=1,
                  loop_reps=1, step_reps=1, runs_grid=[1, 10, 100, 1000, 10**4],
                  runs_duration=0.1, dur_grid=[0.5, 1.0, 2.0, 5.0], dur_runs=128,
                  first_start=False),
}
BATCH_VARY = {"plant.mass": ("uniform", 8.0, 12.0), "disturbance.value": ("uniform", -2.0, 2.0)}


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def cpu_times() -> list[int]:
    """The machine's CPU time counters (user, nice, system, idle, iowait, irq, softirq,
    steal) from /proc/stat, or [] where there is none."""
    try:
        with open("/proc/stat") as fh:
            return [int(x) for x in fh.readline().split()[1:9]]
    except (OSError, ValueError):
        return []


def steal_share(a: list[int], b: list[int]) -> float:
    """Share of the CPU time between two cpu_times() readings taken by the hypervisor for
    other machines (steal): the cores this benchmark did not get."""
    if not a or not b:
        return float("nan")
    d = [y - x for x, y in zip(a, b, strict=True)]
    return d[7] / sum(d) if sum(d) else float("nan")


# -- scenarios ----------------------------------------------------------------------------
def batch_scenario(duration=None):
    """pma-tracking with a constant disturbance table (its value is what we vary)."""
    import proxsmc
    from proxsmc.batch.plan import scenario_with

    values = {"disturbance.type": "constant", "disturbance.value": 0.0}
    if duration is not None:
        values["simulation.duration"] = duration
    return scenario_with(proxsmc.load_scenario("pma-tracking"), values)


# -- 1. batch throughput ------------------------------------------------------------------
def yard_inputs(sc, df):
    run = sc.run()
    g = run.controller
    b_min = g.b_min if g.b_min is not None else run.model.b_min_default
    masses = df["plant.mass"].to_numpy()
    nsub = np.array([run.plant.replace(mass=float(m)).suggest_substeps(run.T, run.q0, run.qdot0)
                     for m in masses])
    return dict(plant=run.plant, model_mass=run.model.mass,
                ctrl_gains=(g.KP, g.KD, g.H, g.Gamma, b_min), masses=masses,
                dists=df["disturbance.value"].to_numpy(), nsub=nsub, ref=run.ref_array(),
                q0=run.q0, T=run.T, N=run.N)


FIXED_SUBSTEPS = 4


def _worst(out, df, names) -> float:
    worst = 0.0
    for j, name in enumerate(names):
        a, b = out[:, j], df[name].to_numpy()
        d = np.abs(a - b)[a != b] / np.maximum(np.abs(b)[a != b], 1e-300)
        worst = max(worst, float(d.max()) if d.size else 0.0)
    return worst


def bench_batch(p) -> dict:
    """Rounds of: the sweep, the yardstick on its runs; the kernel alone on a quarter of
    them and the yardstick on those; a sweep with fixed substeps and the yardstick on it.
    Every kind is timed in every round, so all see the same machine load."""
    import yardstick as Y

    import proxsmc
    from proxsmc.batch import make_spec
    from proxsmc.batch.kernel import run_group
    from proxsmc.batch.plan import scenario_with

    sc = batch_scenario()
    fixed = scenario_with(sc, {"simulation.substeps": FIXED_SUBSTEPS})
    run = sc.run()
    per = p["batch_runs"] // p["rounds"]
    sub = max(per // 4, 1)
    # warm up both (compile or load the caches)
    small = proxsmc.sweep(batch_scenario(0.05), BATCH_VARY, samples=4, seed=99)
    Y.run(**yard_inputs(batch_scenario(0.05), small))
    t = dict(sweep=0.0, yard=0.0, kernel=0.0, ykernel=0.0, fixed=0.0, yfixed=0.0)
    worst = 0.0
    loads = [load()]
    nsub_all = []

    def timed(key, fn):
        a = time.perf_counter()
        out = fn()
        t[key] += time.perf_counter() - a
        return out

    for r in range(p["rounds"]):
        df = timed("sweep", lambda r=r: proxsmc.sweep(sc, BATCH_VARY, samples=per, seed=r))
        yi = yard_inputs(sc, df)
        nsub_all.append(yi["nsub"])
        out = timed("yard", lambda yi=yi: Y.run(**yi))
        worst = max(worst, _worst(out, df, Y.OUT_NAMES))
        # the kernel alone, arrays prepared beforehand, on the first `sub` runs
        spec = make_spec(sc, BATCH_VARY, samples=per, seed=r)
        groups = spec.get_plan().groups(spec.values(0, sub), sub)
        timed("kernel", lambda groups=groups: [run_group(g) for g in groups])
        ys = {k: (v[:sub] if k in ("masses", "dists", "nsub") else v) for k, v in yi.items()}
        timed("ykernel", lambda ys=ys: Y.run(**ys))
        # substeps fixed: the column path
        dff = timed("fixed", lambda r=r: proxsmc.sweep(fixed, BATCH_VARY, samples=sub,
                                                       seed=100 + r))
        yf = dict(yi, masses=dff["plant.mass"].to_numpy(),
                  dists=dff["disturbance.value"].to_numpy(),
                  nsub=np.full(len(dff), FIXED_SUBSTEPS))
        out = timed("yfixed", lambda yf=yf: Y.run(**yf))
        worst = max(worst, _worst(out, dff, Y.OUT_NAMES))
        loads.append(load())
        log(f"  batch round {r}: " + ", ".join(f"{k} {v:.1f} s" for k, v in t.items()))
    plan = make_spec(sc, BATCH_VARY, samples=2).get_plan()
    runs = per * p["rounds"]
    nsub = np.concatenate(nsub_all)
    counts = dict(zip(*np.unique(nsub, return_counts=True), strict=True))
    return dict(runs=runs, steps=runs * run.N, t_sweep=t["sweep"], t_yard=t["yard"],
                ratio=t["yard"] / t["sweep"], sweep_runs_s=runs / t["sweep"],
                yard_runs_s=runs / t["yard"], sweep_steps_s=runs * run.N / t["sweep"],
                yard_steps_s=runs * run.N / t["yard"], worst_rel=worst, loads=loads,
                kernel_runs=sub * p["rounds"], t_kernel=t["kernel"], t_ykernel=t["ykernel"],
                kernel_ratio=t["ykernel"] / t["kernel"],
                nsub_counts={int(k): int(v) for k, v in counts.items()},
                column_path=plan.fast, path_reason=plan.reason,
                fixed_runs=sub * p["rounds"], t_fixed=t["fixed"], t_fixed_yard=t["yfixed"],
                fixed_ratio=t["yfixed"] / t["fixed"],
                fixed_column_path=make_spec(fixed, BATCH_VARY, samples=2).get_plan().fast)


# -- 2. one simulation ----------------------------------------------------------------------
def _median_time(fn, reps):
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), out


def python_loop(run):
    """A plain Python loop over the same laws: controller.step and the plant integrator."""
    from proxsmc.laws.integrate import hold_interval

    c = run.controller
    ref = run.ref_array()
    pp = run.plant.to_array()
    dp = run.disturbance.to_array()
    q, v = run.q0, run.qdot0
    T, N, ns = run.T, run.N, run.substeps
    u_min, u_max = run.plant.u_min, run.plant.u_max
    qs = np.empty(N + 1)
    us = np.empty(N + 1)
    c.reset(q, v)
    for k in range(N + 1):
        t = k * T
        u = c.step(t, q, v, ref[0, k], ref[1, k], ref[2, k])
        u = min(max(u, u_min), u_max)
        qs[k] = q
        us[k] = u
        if k < N:
            q, v, _ = hold_interval(run.plant.ptype, pp, q, v, t, T, ns, u, dp)
    return qs, us


def python_control(run, reps):
    try:
        import control as ct
    except ImportError:
        return None
    from proxsmc.interop.control import initial_state, plant_to_nlsys, to_nlsys

    def build():
        ctrl = to_nlsys(run.controller, name="ctrl")
        plant = plant_to_nlsys(run.plant, run.T, substeps=run.substeps,
                               disturbance=run.disturbance, name="plant")
        return ct.interconnect(
            [ctrl, plant], inplist=["ctrl.qd", "ctrl.qd_dot", "ctrl.qd_ddot"],
            inputs=["qd", "qd_dot", "qd_ddot"], outlist=["plant.q", "plant.qdot", "ctrl.u"],
            outputs=["q", "qdot", "u"],
            connections=[["ctrl.q", "plant.q"], ["ctrl.qdot", "plant.qdot"],
                         ["plant.u", "ctrl.u"]])

    x0 = [*initial_state(run.controller, run.q0, run.qdot0), run.q0, run.qdot0]
    times, ref = run.times(), run.ref_array()

    def once():
        return ct.input_output_response(build(), times, ref, x0)

    t, resp = _median_time(once, reps)
    return t, np.asarray(resp.outputs[0]), np.asarray(resp.outputs[2]), ct.__version__


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


def bench_simulate(p) -> dict:
    import proxsmc
    from proxsmc.simulate import execute

    sc = proxsmc.load_scenario("pma-tracking")
    run = sc.run()
    proxsmc.simulate(sc)
    l0 = load()
    t_sim, res = _median_time(lambda: proxsmc.simulate(sc), p["sim_reps"])
    t_exec, _ = _median_time(lambda: execute(run, record=True), p["sim_reps"])
    out = dict(t_sim=t_sim, t_exec=t_exec, N=run.N, substeps=run.substeps)
    pc = python_control(run, p["pc_reps"])
    if pc is not None:
        t_pc, q_pc, u_pc, ver = pc
        out.update(t_pc=t_pc, pc_version=ver, pc_ratio=t_pc / t_sim,
                   pc_q_rel=_rel(q_pc, res["q"]), pc_u_rel=_rel(u_pc, res["u"]))
    t_loop, (q_l, u_l) = _median_time(lambda: python_loop(run), p["loop_reps"])
    out.update(t_loop=t_loop, loop_ratio=t_loop / t_sim, loop_q_rel=_rel(q_l, res["q"]),
               loop_u_rel=_rel(u_l, res["u"]), loads=[l0, load()])
    return out


# -- 3. controller.step -------------------------------------------------------------------
def bench_step(p) -> dict:
    import proxsmc

    sc = proxsmc.load_scenario("pma-tracking")
    res = proxsmc.simulate(sc)
    ctrl = sc.run().controller
    t_, q, v = res["t"].tolist(), res["q"].tolist(), res["qdot"].tolist()
    qd, qdd, qddd = res["qd"].tolist(), res["qd_dot"].tolist(), res["qd_ddot"].tolist()
    step = ctrl.step
    clock = time.perf_counter_ns
    per_call = []
    loop_means = []
    l0 = load()
    for _ in range(p["step_reps"]):
        ctrl.reset(q[0], v[0])
        for k in range(len(t_)):
            a = clock()
            step(t_[k], q[k], v[k], qd[k], qdd[k], qddd[k])
            per_call.append(clock() - a)
        ctrl.reset(q[0], v[0])
        a = time.perf_counter()
        for k in range(len(t_)):
            step(t_[k], q[k], v[k], qd[k], qdd[k], qddd[k])
        loop_means.append((time.perf_counter() - a) / len(t_))
    a = clock()
    for _ in range(1000):
        clock()
    timer = (clock() - a) / 1000
    x = np.array(per_call, dtype=float) / 1000.0
    return dict(calls=len(x), median_us=float(np.median(x)), p90_us=float(np.quantile(x, 0.9)),
                p99_us=float(np.quantile(x, 0.99)), loop_mean_us=min(loop_means) * 1e6,
                timer_ns=timer, loads=[l0, load()])


# -- 4. scaling (each point in a fresh process) --------------------------------------------
CHILD = r"""
import json, resource, sys, time, warnings
warnings.simplefilter("ignore")
sys.path.insert(0, {here!r})
import run as B
import proxsmc
runs, duration = {runs}, {duration}
sc = B.batch_scenario(duration)
vary = {{"disturbance.value": ("uniform", -2.0, 2.0), "controller.KP": ("uniform", 3e4, 5e4)}}
proxsmc.sweep(B.batch_scenario(0.01), vary, samples=2)   # load the compiled kernel
import gc; gc.collect()
rss0 = B.rss_kb("VmRSS")
hwm = B.reset_peak()
t = time.perf_counter()
df = proxsmc.sweep(sc, vary, samples=runs, seed=0)
dt = time.perf_counter() - t
rss1 = B.rss_kb("VmHWM") if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps(dict(runs=runs, duration=duration, seconds=dt, rss0_kb=rss0, rss1_kb=rss1,
                      peak_reset=hwm,
                      rows=len(df), column_path=df.attrs["sweep"]["column_path"],
                      chunk_size=df.attrs["sweep"]["chunk_size"])))
"""


def rss_kb(field: str) -> int:
    """VmRSS (now) or VmHWM (peak) of this process from /proc, in KiB."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise KeyError(field)


def reset_peak() -> bool:
    """Reset the kernel's peak-RSS mark (Linux clear_refs 5); False if not possible."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def child(runs, duration) -> dict:
    code = CHILD.format(here=str(HERE), runs=int(runs), duration=float(duration))
    l0 = load()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    d = json.loads(out.stdout.strip().splitlines()[-1])
    d["loads"] = [l0, load()]
    return d


def bench_scaling(p) -> dict:
    by_runs = []
    for n in p["runs_grid"]:
        d = child(n, p["runs_duration"])
        by_runs.append(d)
        log(f"  scaling runs={n}: {d['seconds']:.2f} s, "
            f"+{(d['rss1_kb'] - d['rss0_kb']) / 1024:.1f} MiB")
    by_dur = []
    for dur in p["dur_grid"]:
        d = child(p["dur_runs"], dur)
        by_dur.append(d)
        log(f"  scaling duration={dur}: {d['seconds']:.2f} s")
    return dict(by_runs=by_runs, by_duration=by_dur)


# -- 5. first start -------------------------------------------------------------------------
FIRST = r"""
import time, warnings
warnings.simplefilter("ignore")
t = time.perf_counter()
import proxsmc
t_import = time.perf_counter() - t
sc = proxsmc.load_scenario("pma-tracking").with_values({"simulation.duration": 0.01})
proxsmc.simulate(sc)
t_sim = time.perf_counter() - t
proxsmc.sweep(sc, {"controller.KP": ("grid", [3e4, 4e4])})
print(t_import, t_sim, time.perf_counter() - t)
"""


def bench_first_start() -> dict:
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, PROXSMC_CACHE_DIR=d)
        out = []
        for _ in range(2):
            r = subprocess.run([sys.executable, "-c", FIRST], capture_output=True, text=True,
                               env=env, cwd=ROOT, timeout=3600)
            if r.returncode != 0:
                raise RuntimeError(r.stderr[-2000:])
            out.append([float(x) for x in r.stdout.split()])
    return dict(first=out[0], second=out[1])


# -- report ---------------------------------------------------------------------------------
def machine() -> dict:
    import numba

    model = platform.processor() or "?"
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        m = re.search(r"Model name:\s*(.+)", text)
        if m:
            model = m.group(1).strip()
    except OSError:
        pass
    try:
        import control

        pc = control.__version__
    except ImportError:
        pc = "not installed"
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel kernel has run yet
        layer = numba.config.THREADING_LAYER
    return dict(cpu=model, cores=os.cpu_count(), numba_threads=numba.config.NUMBA_NUM_THREADS,
                threading=layer, python=platform.python_version(),
                numba=numba.__version__, numpy=np.__version__, control=pc,
                date=datetime.datetime.now().strftime("%Y-%m-%d %H:%M"),
                memory_gib=round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
                                 / 2**30, 1))


def _fmt_load(loads) -> str:
    return " -> ".join(f"{x[0]:.2f}" for x in loads)


def _pct(part: dict) -> str:
    x = part.get("steal", float("nan"))
    return "-" if x != x else f"{100 * x:.0f} %"


def _si(x: float) -> str:
    for unit, f in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if abs(x) >= f:
            return f"{x / f:.3g} {unit}"
    return f"{x:.3g}"


def render(res: dict, profile: str) -> str:
    m = res["machine"]
    L = [BEGIN, "", "## Batch sweeps, one simulation, the controller step, scaling", "",
         f"Machine: {m['cpu']}, {m['cores']} cores ({m['numba_threads']} numba threads, "
         f"{m['threading']} layer), {m['memory_gib']} GiB; Python {m['python']}, numba "
         f"{m['numba']}, numpy {m['numpy']}, python-control {m['control']}; {m['date']}; "
         f"profile `{profile}` of `python benchmarks/run.py`. The machine is shared: the "
         "1-minute load average is given before -> after each measurement (2 cores: a load "
         "above 2 means the runs were sharing the cores with other work), and the CPU "
         "steal of each part: the share of the cores' time that the hypervisor gave to other "
         "machines of the host (from /proc/stat).", "",
         "Closed loop: `pma-tracking` (PMA, Reynolds preset, 10 kg load, nominal model 8 kg, "
         "`epsmc`, sine reference), 10 s at T = 1 ms (10 000 control steps), Radau IIA with "
         "the substeps the plant asks for.", ""]
    b = res.get("batch")
    if b:
        prep = b["t_sweep"] / b["runs"] - b["t_kernel"] / b["kernel_runs"]
        ns = ", ".join(f"{v} runs at {k}" for k, v in sorted(b["nsub_counts"].items()))
        L += ["### 1. Batch throughput (metrics only)", "",
              f"{b['runs']} runs varying `plant.mass` uniform 8..12 kg and a constant "
              f"disturbance `disturbance.value` uniform -2..2 m/s^2, in {res['profile']['rounds']}"
              " interleaved rounds (in each: the sweep, the yardstick on its runs, the kernel "
              "alone and the yardstick on a quarter of them, a sweep with fixed substeps and the "
              "yardstick on it; times are summed over the rounds). "
              f"Substeps per run: {ns}. The yardstick (`benchmarks/yardstick.py`) is a "
              "hand-written numba kernel for exactly this plant, controller and integrator, "
              "batch loop innermost, structure of arrays; it reproduces proxsmc's metrics "
              f"to {b['worst_rel']:.1e} relative.", "",
              "| what | time | runs/s | control steps/s | vs yardstick |",
              "| --- | --- | --- | --- | --- |",
              f"| `proxsmc.sweep` (end to end: spec, arrays, kernel, table) | {b['t_sweep']:.1f} s"
              f" | {b['sweep_runs_s']:.0f} | {_si(b['sweep_steps_s'])} | "
              f"**{b['ratio']:.2f}** |",
              f"| yardstick kernel | {b['t_yard']:.1f} s | {b['yard_runs_s']:.0f} | "
              f"{_si(b['yard_steps_s'])} | 1 |",
              f"| proxsmc kernel alone (`run_batch`, arrays ready), {b['kernel_runs']} runs | "
              f"{b['t_kernel']:.2f} s | {b['kernel_runs'] / b['t_kernel']:.0f} | "
              f"{_si(b['kernel_runs'] * 10000 / b['t_kernel'])} | {b['kernel_ratio']:.2f} |",
              f"| yardstick, same {b['kernel_runs']} runs | {b['t_ykernel']:.2f} s | "
              f"{b['kernel_runs'] / b['t_ykernel']:.0f} | "
              f"{_si(b['kernel_runs'] * 10000 / b['t_ykernel'])} | 1 |",
              f"| `proxsmc.sweep`, `[simulation] substeps = {FIXED_SUBSTEPS}` "
              f"({'column' if b['fixed_column_path'] else 'scenario'} path), "
              f"{b['fixed_runs']} runs | {b['t_fixed']:.2f} s | "
              f"{b['fixed_runs'] / b['t_fixed']:.0f} | "
              f"{_si(b['fixed_runs'] * 10000 / b['t_fixed'])} | {b['fixed_ratio']:.2f} |",
              f"| yardstick, same {b['fixed_runs']} runs | {b['t_fixed_yard']:.2f} s | "
              f"{b['fixed_runs'] / b['t_fixed_yard']:.0f} | "
              f"{_si(b['fixed_runs'] * 10000 / b['t_fixed_yard'])} | 1 |", "",
              f"Target: at least 0.5 of the yardstick's throughput. Measured "
              f"**{b['ratio']:.2f}** ({'met' if b['ratio'] >= 0.5 else 'missed'}). "
              f"Arrays built through the "
              f"{'column' if b['column_path'] else 'scenario'} path"
              + (f" ({b['path_reason']})" if b["path_reason"] else "") + f". Load: "
              f"{_fmt_load(b['loads'])}; CPU steal {_pct(b)}.", "",
              f"Where the time goes: the kernel alone runs at {b['kernel_ratio']:.2f} of the "
              "yardstick; "
              + ("computing every run's default substeps from its plant (its spectral radius) "
                 "and writing the parameter columns adds " if b["column_path"] else
                 "building every run through its scenario (validation, default substeps from "
                 "the plant's spectral radius, the reference's range check) adds ")
              + f"{prep * 1e3:.1f} ms of wall time a run here, "
              f"{100 * prep * b['runs'] / b['t_sweep']:.0f} % of the sweep. The kernel is "
              "the generic one of every plant, model, controller and fault (type dispatch in "
              "each right-hand side evaluation, parameters read "
              "from vectors, the measurement and fault chain, every metric and signal); the "
              "yardstick has the constants in registers and nothing else to do.", ""]
    s = res.get("simulate")
    if s:
        L += ["### 2. One simulation", "",
              "| what | time for one 10 s run | vs `simulate` | trajectories vs `simulate` |",
              "| --- | --- | --- | --- |",
              f"| `proxsmc.simulate` (scenario to result) | {s['t_sim'] * 1e3:.1f} ms | 1 | - |",
              f"| its kernel alone (`execute`, trajectory recorded) | {s['t_exec'] * 1e3:.1f} ms"
              f" | {s['t_exec'] / s['t_sim']:.2f} | - |"]
        if "t_pc" in s:
            L.append(f"| python-control {s['pc_version']} `input_output_response`, controller "
                     f"and plant as discrete `nlsys` (dt = T) | {s['t_pc']:.2f} s | "
                     f"**{s['pc_ratio']:.0f}x slower** | q {s['pc_q_rel']:.1e}, "
                     f"u {s['pc_u_rel']:.1e} |")
        L += [f"| plain Python loop (`controller.step` + `hold_interval`) | "
              f"{s['t_loop'] * 1e3:.0f} ms | {s['loop_ratio']:.0f}x slower | "
              f"q {s['loop_q_rel']:.1e}, u {s['loop_u_rel']:.1e} |", "",
              "Trajectory differences are max |a - b| / max |b| over the run. python-control's "
              "loop calls proxsmc's own compiled law and integrator per step "
              "(`proxsmc.interop.control`), so the time is its simulation machinery; "
              f"`simulate`'s own time is {100 * s['t_exec'] / s['t_sim']:.0f} % its kernel. "
              "Target: "
              "`simulate` at least 100 times faster than python-control: "
              + (f"**{s['pc_ratio']:.0f}x** ({'met' if s['pc_ratio'] >= 100 else 'missed'})"
                 if "t_pc" in s else "python-control not installed")
              + f". Load: {_fmt_load(s['loads'])}; CPU steal {_pct(s)}.", ""]
    st = res.get("step")
    if st:
        L += ["### 3. `controller.step` from Python", "",
              f"EPSMC of `pma-tracking`, fed the 10 001 samples of a simulated run, "
              f"{st['calls']} calls timed one by one (`perf_counter_ns`, which itself costs "
              f"{st['timer_ns']:.0f} ns).", "",
              "| median | 90 % | 99 % | mean in a plain loop |", "| --- | --- | --- | --- |",
              f"| **{st['median_us']:.2f} us** | {st['p90_us']:.2f} us | {st['p99_us']:.2f} us |"
              f" {st['loop_mean_us']:.2f} us |", "",
              f"Target: median under 3 us: {'met' if st['median_us'] < 3 else 'missed'}. "
              f"Load: {_fmt_load(st['loads'])}; CPU steal {_pct(st)}.", ""]
    sc = res.get("scaling")
    if sc:
        L += ["### 4. Scaling", "",
              "`proxsmc.sweep` of `pma-tracking` (+ constant disturbance) varying "
              "`disturbance.value` and `controller.KP` (column path), metrics only, each "
              "point in a fresh process after loading the compiled kernel; memory is the "
              "growth of the peak resident set during the sweep over the resident set before "
              "it (Linux `VmHWM` after `clear_refs`), which includes the returned DataFrame "
              "(16 columns of 8 bytes a run).", "",
              f"Number of runs ({sc['by_runs'][0]['duration']} s each):", "",
              "| runs | time | per run | peak RSS growth | per run | load |",
              "| --- | --- | --- | --- | --- | --- |"]
        for d in sc["by_runs"]:
            dm = max(d["rss1_kb"] - d["rss0_kb"], 0) / 1024
            L.append(f"| {d['runs']:,} | {d['seconds']:.3g} s | "
                     f"{d['seconds'] / d['runs'] * 1e3:.3g} ms | {dm:.1f} MiB | "
                     f"{dm * 2**20 / d['runs']:.0f} B | {_fmt_load(d['loads'])} |")
        L += ["", f"Duration ({sc['by_duration'][0]['runs']} runs):", "",
              "| duration | time | per run and simulated second | peak RSS growth | load |",
              "| --- | --- | --- | --- | --- |"]
        for d in sc["by_duration"]:
            dm = max(d["rss1_kb"] - d["rss0_kb"], 0) / 1024
            L.append(f"| {d['duration']:g} s | {d['seconds']:.3g} s | "
                     f"{d['seconds'] / d['runs'] / d['duration'] * 1e3:.3g} ms | {dm:.1f} MiB |"
                     f" {_fmt_load(d['loads'])} |")
        L += ["", f"CPU steal during the scaling runs: {_pct(sc)}.", ""]
    fs = res.get("first_start")
    if fs:
        f, s2 = fs["first"], fs["second"]
        L += ["### 5. First start", "",
              "A fresh process with an empty compile cache (`PROXSMC_CACHE_DIR`), then the "
              "same again: import, one short `simulate`, one two-run `sweep`.", "",
              "| | import | + simulate | + sweep |", "| --- | --- | --- | --- |",
              f"| first start (compiles) | {f[0]:.1f} s | {f[1]:.1f} s | {f[2]:.1f} s |",
              f"| second start (cache) | {s2[0]:.1f} s | {s2[1]:.1f} s | {s2[2]:.1f} s |", ""]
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the quick profile")
    ap.add_argument("--only", nargs="*", choices=("batch", "simulate", "step", "scaling",
                                                  "first_start"),
                    help="run only these parts")
    ap.add_argument("--markdown", default=str(ROOT / "BENCHMARKS.md"),
                    help="file to write the tables into (default BENCHMARKS.md)")
    ap.add_argument("--json", help="also write the raw results here")
    ap.add_argument("--render", metavar="JSON",
                    help="measure nothing: write the tables of a saved --json file")
    args = ap.parse_args(argv)
    if args.render:
        res = json.loads(Path(args.render).read_text())
        profile = "quick" if res["profile"]["batch_runs"] < PROFILES["full"]["batch_runs"] \
            else "full"
        write_markdown(Path(args.markdown), render(res, profile))
        return 0
    import warnings

    warnings.simplefilter("ignore")
    profile = "quick" if args.quick else "full"
    p = PROFILES[profile]
    parts = args.only or ["batch", "simulate", "step", "scaling", "first_start"]
    if not p["first_start"] and not args.only:
        parts.remove("first_start")
    res = {"profile": p}
    t0 = time.perf_counter()
    for part in ("step", "simulate", "batch", "scaling", "first_start"):
        if part in parts:
            log(f"{part} ...")
            fn = {"batch": bench_batch, "simulate": bench_simulate, "step": bench_step,
                  "scaling": bench_scaling}.get(part)
            c0 = cpu_times()
            try:
                res[part] = fn(p) if fn else bench_first_start()
                res[part]["steal"] = steal_share(c0, cpu_times())
            except Exception as exc:  # noqa: BLE001 - report the other parts anyway
                log(f"{part} failed: {exc!r}")
                res.setdefault("failed", {})[part] = repr(exc)
            if args.json:
                Path(args.json).write_text(json.dumps(res, indent=2, default=str))
    res["seconds"] = time.perf_counter() - t0
    res["machine"] = machine()
    res["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    block = render(res, profile)
    write_markdown(Path(args.markdown), block)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2, default=str))
    print(block)
    log(f"done in {res['seconds']:.0f} s; wrote {args.markdown}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
