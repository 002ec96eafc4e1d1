"""proxsmc benchmarks: the yardstick's accuracy, batch sweeps, one simulation, the stiff
sweep, the controller step, scaling and the first start.

Run from the repository root::

    python benchmarks/run.py            # the full profile (about 5-10 min on 2 idle cores)
    python benchmarks/run.py --quick    # about a minute: short runs, few of them
    python benchmarks/run.py --only batch simulate --json out.json
    python benchmarks/run.py --render out.json     # measure nothing, write the tables

Measured side by side in one run on the PMA with ``epsmc`` (``pma-tracking``, 10 s at
T = 1 ms) and written into ``BENCHMARKS.md`` between its markers (other sections kept):

``accuracy``  the yardstick (``benchmarks/yardstick.py``: RK4, batch innermost) against a
              scipy Radau replay, for a growing number of substeps: the fewest that keep q
              and q' within 1e-8 of their range is the yardstick's setting below;
``batch``     ``proxsmc.sweep`` of 20 000 runs (mass 8-12 kg, sine disturbance amplitude
              0-2 m/s^2) against the yardstick on the same runs, in interleaved rounds, and
              the kernel alone against the yardstick on a quarter of them;
``hotspots``  cProfile of one sweep of a tenth of those runs (where the wall time goes);
``simulate``  one ``proxsmc.simulate`` against python-control 0.10 and a plain Python loop,
              both with a pure-Python RK4 plant (``benchmarks/python_loops.py``);
``stiff``     a sweep of the stiff 0.2 kg PMA with the engine of this tree against the old
              engine (``git archive`` of ``--old-commit``, default the merge base with main);
``step``      ``controller.step`` called from Python;
``scaling``   time and peak memory against the number of runs (1 .. 10^6) and the duration,
              each point in a fresh process;
``first_start``  ``proxsmc simulate pma-tracking``, ``proxsmc sweep`` and ``proxsmc
              reproduce`` from the command line with an empty compile cache, then again,
              in the engine's default tier; and ``python -c "import numpy, numba"``.

The machine may be shared: the 1-minute load average before -> after each part and the CPU
steal (from /proc/stat) are recorded with every table.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# the throughput parts measure the compiled kernels (proxsmc.engine.tier would interpret a small
# call); the first start runs the commands as a user meets them (see bench_first_start)
os.environ.setdefault("PROXSMC_ENGINE", "compiled")
HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from render import readme_blocks, render, write_blocks, write_markdown  # noqa: E402
from userenv import fresh_bytecode, user_env  # noqa: E402

PROFILES = {
    "full": dict(acc_duration=2.0, acc_ns=[4, 5, 6, 8, 9, 10, 12, 16], batch_runs=20000,
                 rounds=10, sim_reps=9, pc_reps=2, loop_reps=3, step_reps=3, stiff_runs=64,
                 stiff_duration=1.0, stiff_rounds=2,
                 runs_grid=[1, 10, 100, 1000, 10**4, 10**5, 10**6], runs_duration=0.1,
                 dur_grid=[0.5, 1.0, 2.0, 5.0, 10.0, 20.0], dur_runs=256, first_start=True,
                 first_rounds=2, engine_runs=2048, engine_duration=1.0),
    "quick": dict(acc_duration=0.3, acc_ns=[4, 6, 9, 12], batch_runs=1000, rounds=2,
                  sim_reps=3, pc_reps=1, loop_reps=1, step_reps=1, stiff_runs=8,
                  stiff_duration=0.2, stiff_rounds=1, runs_grid=[1, 10, 100, 1000, 10**4],
                  runs_duration=0.1, dur_grid=[0.5, 1.0, 2.0], dur_runs=128,
                  first_start=False, first_rounds=1, engine_runs=256, engine_duration=0.2),
}
PARTS = ("accuracy", "batch", "hotspots", "simulate", "stiff", "step", "scaling", "engine",
         "first_start")
DIST_FREQUENCY = 2.0  # Hz, the sine disturbance of the batch sweep
BATCH_VARY = {"plant.mass": ("uniform", 8.0, 12.0),
              "disturbance.amplitude": ("uniform", 0.0, 2.0)}
ACC_CASES = [(8.0, 0.0), (8.0, 2.0), (12.0, 2.0)]  # (mass kg, amplitude m/s^2)
CONTRACT = 1e-8  # every signal within this fraction of its range of the Radau reference
STIFF = {"plant.mass": 0.2, "model.mass": 0.2, "reference.offset": 0.0402,
         "reference.amplitude": 0.0012, "simulation.q0": 0.0402}
STIFF_VARY = {"disturbance.amplitude": ("uniform", 0.0, 2.0),
              "controller.KP": ("uniform", 3e4, 5e4)}
METRICS = ("rmse", "max_abs_error", "iae", "tv_u_per_s", "peak_coupling", "max_abs_u")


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


def _median_time(fn, reps):
    ts = []
    out = None
    for _ in range(reps):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), out


def _rel(a, b) -> float:
    """max |a - b| / (max b - min b): the contract's measure, over a whole signal."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(np.ptp(b), 1e-300))


# -- scenarios ----------------------------------------------------------------------------
def batch_scenario(duration=None, extra=None):
    """pma-tracking with a sine disturbance of amplitude 0 (the amplitude is varied)."""
    import proxsmc
    from proxsmc.batch.plan import scenario_with

    values = {"disturbance.type": "sine", "disturbance.amplitude": 0.0,
              "disturbance.frequency": DIST_FREQUENCY}
    values.update(extra or {})
    if duration is not None:
        values["simulation.duration"] = duration
    return scenario_with(proxsmc.load_scenario("pma-tracking"), values)


def stiff_scenario(duration):
    return batch_scenario(duration, STIFF)


def engine_choice(run) -> tuple[str, int]:
    """(integrator, substeps) a prepared run uses (older engines: Radau, always)."""
    return str(getattr(run, "integrator", "radau")), int(run.substeps)


# -- accuracy of the yardstick -------------------------------------------------------------
def yard_gains(run):
    g = run.controller
    return (g.KP, g.KD, g.H, g.Gamma, g.b_min if g.b_min is not None
            else run.model.b_min_default)


def yard_run(run, masses, amps, ns, record=0):
    import yardstick as Y

    return Y.run(run.plant, run.model.mass, yard_gains(run), masses, amps, run.ref_array(),
                 run.q0, run.T, run.N, ns, frequency=DIST_FREQUENCY, v0=run.qdot0,
                 record=record)


def bench_accuracy(p) -> dict:
    """Yardstick trajectories against a scipy Radau replay of their held inputs, for more
    and more substeps, until q and q' both meet the contract in every case."""
    import yardstick as Y

    run = batch_scenario(p["acc_duration"]).run()
    rows, chosen, positions = [], None, None
    for ns in p["acc_ns"]:
        row = dict(ns=ns, cases=[])
        for mass, amp in ACC_CASES:
            _, tr = yard_run(run, [mass], [amp], ns, record=1)
            ref = Y.radau_replay(run.plant.replace(mass=mass), tr[0, 2], run.q0, run.T,
                                 amplitude=amp, frequency=DIST_FREQUENCY, v0=run.qdot0)
            row["cases"].append(dict(mass=mass, amplitude=amp, q=_rel(tr[0, 0], ref[0]),
                                     qdot=_rel(tr[0, 1], ref[1]),
                                     q_abs=float(np.max(np.abs(tr[0, 0] - ref[0])))))
        row["q"] = max(c["q"] for c in row["cases"])
        row["qdot"] = max(c["qdot"] for c in row["cases"])
        rows.append(row)
        log(f"  accuracy ns={ns}: q {row['q']:.2e}, qdot {row['qdot']:.2e}")
        if positions is None and row["q"] <= CONTRACT:
            positions = ns
        if max(row["q"], row["qdot"]) <= CONTRACT:
            chosen = ns
            break
    if chosen is None:
        chosen = rows[-1]["ns"]
    # the whole loop once more, independently: proxsmc's Controller.step + scipy Radau
    mass, amp = ACC_CASES[1]
    _, tr = yard_run(run, [mass], [amp], chosen, record=1)
    cl = Y.radau_closed_loop(run.plant.replace(mass=mass), run.controller, run.ref_array(),
                             run.q0, run.T, run.N, amplitude=amp, frequency=DIST_FREQUENCY,
                             v0=run.qdot0)
    rhos = {m: run.plant.replace(mass=m).spectral_radius(run.q0, 0.0) for m in (8.0, 12.0)}
    return dict(rows=rows, chosen=chosen, positions=positions or chosen,
                duration=p["acc_duration"], met=max(rows[-1]["q"], rows[-1]["qdot"]) <= CONTRACT,
                closed_loop=dict(mass=mass, amplitude=amp, q=_rel(tr[0, 0], cl[0]),
                                 qdot=_rel(tr[0, 1], cl[1]), u=_rel(tr[0, 2], cl[2])),
                h_rho={str(m): run.T / chosen * r for m, r in rhos.items()},
                fine=Y.FINE)


# -- batch throughput ----------------------------------------------------------------------
def _metric_gap(out, df) -> dict:
    """Worst relative difference of each compared metric, yardstick vs the sweep."""
    import yardstick as Y

    gaps = {}
    for j, name in enumerate(Y.OUT_NAMES):
        if name not in df.columns:
            continue
        a, b = out[:, j], df[name].to_numpy()
        gaps[name] = float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)))
    return gaps


def warm_sweep():
    """A short sweep large enough for the kernels the timed sweeps use (the specialized
    ones: chunks of at least SPECIALIZE_LANES runs), so that no round includes a compile."""
    import proxsmc
    from proxsmc.engine.specialize import SPECIALIZE_LANES

    return proxsmc.sweep(batch_scenario(0.05), BATCH_VARY, samples=SPECIALIZE_LANES, seed=99)


def bench_batch(p, acc) -> dict:
    """Rounds of: the sweep and the yardstick on its runs (at the contract's substeps and
    at the positions-only substeps); the kernel alone on one sweep chunk of them (grouped
    as the sweep groups a chunk: same kernels) and the yardstick on those.  Every kind is
    timed in every round: all see the same load."""
    import proxsmc
    from proxsmc.batch import make_spec
    from proxsmc.batch.kernel import run_group
    from proxsmc.batch.plan import scenario_with

    ns, ns_pos = acc["chosen"], acc["positions"]
    sc = batch_scenario()
    run = sc.run()
    per = p["batch_runs"] // p["rounds"]
    # the kernel alone on one sweep chunk's worth of runs: grouped as the sweep groups them
    sub = max(min(per, make_spec(sc, BATCH_VARY, samples=per).chunk_size), 1)
    small = warm_sweep()
    for n in {ns, ns_pos}:
        yard_run(batch_scenario(0.05).run(), small["plant.mass"], small["disturbance.amplitude"],
                 n)
    t = dict(sweep=0.0, yard=0.0, yard_pos=0.0, kernel=0.0, ykernel=0.0)
    gaps: dict[str, float] = {}
    loads = [load()]
    out_of_range = 0

    def timed(key, fn):
        a = time.perf_counter()
        res = fn()
        t[key] += time.perf_counter() - a
        return res

    for r in range(p["rounds"]):
        df = timed("sweep", lambda r=r: proxsmc.sweep(sc, BATCH_VARY, samples=per, seed=r))
        m, a = df["plant.mass"].to_numpy(), df["disturbance.amplitude"].to_numpy()
        out = timed("yard", lambda m=m, a=a: yard_run(run, m, a, ns))
        out_of_range += int(out[:, -1].sum())
        for k, v in _metric_gap(out, df).items():
            gaps[k] = max(gaps.get(k, 0.0), v)
        timed("yard_pos", lambda m=m, a=a: yard_run(run, m, a, ns_pos))
        spec = make_spec(sc, BATCH_VARY, samples=per, seed=r)
        groups = spec.get_plan().groups(spec.values(0, sub), sub)
        timed("kernel", lambda groups=groups: [run_group(g) for g in groups])
        timed("ykernel", lambda m=m, a=a: yard_run(run, m[:sub], a[:sub], ns))
        loads.append(load())
        log(f"  batch round {r}: " + ", ".join(f"{k} {v:.1f} s" for k, v in t.items()))
    # what the engine chose for these runs (integrator, substeps), from a sample of them
    choice: dict[str, int] = {}
    for mass, amp in zip(df["plant.mass"][:40], df["disturbance.amplitude"][:40],
                         strict=True):
        rr = scenario_with(sc, {"plant.mass": float(mass),
                                "disturbance.amplitude": float(amp)}).run()
        key = "{} x {}".format(*engine_choice(rr))
        choice[key] = choice.get(key, 0) + 1
    runs, steps = per * p["rounds"], run.N
    plan = make_spec(sc, BATCH_VARY, samples=2).get_plan()
    return dict(runs=runs, N=steps, t=t, ns=ns, ns_pos=ns_pos, kernel_runs=sub * p["rounds"],
                ratio=t["yard"] / t["sweep"], kernel_ratio=t["ykernel"] / t["kernel"],
                ratio_pos=t["yard_pos"] / t["sweep"], gaps=gaps, out_of_range=out_of_range,
                loads=loads, engine_choice=choice, column_path=plan.fast,
                path_reason=plan.reason)


def bench_profile(p) -> dict:
    """cProfile of one sweep of a tenth of the batch runs: where its wall time goes (the
    compiled kernel is one entry, the Python around it the rest)."""
    import cProfile
    import pstats

    import proxsmc

    sc = batch_scenario()
    warm_sweep()
    runs = max(p["batch_runs"] // 10, 10)
    prof = cProfile.Profile()
    t = time.perf_counter()
    prof.enable()
    proxsmc.sweep(sc, BATCH_VARY, samples=runs, seed=5)
    prof.disable()
    wall = time.perf_counter() - t
    st = pstats.Stats(prof)
    rows = []
    for (file, line, name), (_, calls, tt, ct, _) in st.stats.items():
        where = file.split("/proxsmc/")[-1] if "/proxsmc/" in file else Path(file).name
        rows.append(dict(where=f"{where}:{line} {name}", calls=calls, tottime=tt,
                         cumtime=ct))
    rows.sort(key=lambda r: -r["tottime"])
    return dict(runs=runs, wall=wall, top=rows[:12], loads=[load()])


# -- one simulation -------------------------------------------------------------------------
def bench_simulate(p, acc) -> dict:
    import python_loops as PL

    import proxsmc
    from proxsmc.simulate import execute

    sc = proxsmc.load_scenario("pma-tracking")
    run = sc.run()
    method, ns = engine_choice(run)
    if method != "rk4":  # the Python loops step RK4: at the yardstick's setting then
        ns = acc["chosen"] if acc else ns
    proxsmc.simulate(sc)
    l0 = load()
    t_sim, res = _median_time(lambda: proxsmc.simulate(sc), p["sim_reps"])
    t_exec, _ = _median_time(lambda: execute(run, record=True), p["sim_reps"])
    out = dict(t_sim=t_sim, t_exec=t_exec, N=run.N, engine=list(engine_choice(run)), ns=ns)
    try:
        once, ver = PL.python_control_loop(run, ns)
    except ImportError:
        once = None
    if once is not None:
        t_pc, (q_pc, u_pc) = _median_time(once, p["pc_reps"])
        out.update(t_pc=t_pc, pc_version=ver, pc_ratio=t_pc / t_sim,
                   pc_q_rel=_rel(q_pc, res["q"]), pc_u_rel=_rel(u_pc, res["u"]))
    t_loop, (q_l, u_l) = _median_time(lambda: PL.plain_loop(run, ns), p["loop_reps"])
    out.update(t_loop=t_loop, loop_ratio=t_loop / t_sim, loop_q_rel=_rel(q_l, res["q"]),
               loop_u_rel=_rel(u_l, res["u"]), loads=[l0, load()])
    return out


# -- the stiff sweep, this engine against the old one -----------------------------------------
STIFF_CHILD = r"""
import json, sys, time, warnings
warnings.simplefilter("ignore")
sys.path.insert(0, {here!r})
import run as B
import proxsmc
sc = B.stiff_scenario({duration})
proxsmc.sweep(B.stiff_scenario(0.01), B.STIFF_VARY, samples=2)  # compile or load the cache
t = time.perf_counter()
df = proxsmc.sweep(sc, B.STIFF_VARY, samples={runs}, seed=7)
dt = time.perf_counter() - t
print(json.dumps(dict(seconds=dt, choice=list(B.engine_choice(sc.run())),
                      proxsmc=proxsmc.__file__,
                      metrics=df[list(B.METRICS)].to_numpy().tolist())))
"""


def old_commit() -> str:
    out = subprocess.run(["git", "merge-base", "HEAD", "main"], cwd=ROOT, capture_output=True,
                         text=True)
    return out.stdout.strip() or "HEAD"


def snapshot(commit: str) -> Path:
    """``src/`` of ``commit`` (git archive) under ``build/old-engine/<commit>``, kept: the
    compile cache finds its kernels again next time (numba keys them by file path)."""
    full = subprocess.run(["git", "rev-parse", commit], cwd=ROOT, capture_output=True,
                          text=True, check=True).stdout.strip()
    dest = ROOT / "build" / "old-engine" / full[:12]
    if not (dest / "src" / "proxsmc" / "__init__.py").is_file():
        dest.mkdir(parents=True, exist_ok=True)
        arc = subprocess.run(["git", "archive", full, "src"], cwd=ROOT, capture_output=True,
                             check=True)
        subprocess.run(["tar", "-x", "-C", str(dest)], input=arc.stdout, check=True)
    return dest / "src"


def _stiff_child(p, src: Path | None) -> dict:
    code = STIFF_CHILD.format(here=str(HERE), duration=float(p["stiff_duration"]),
                              runs=int(p["stiff_runs"]))
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, env=env, timeout=1800)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_stiff(p, commit) -> dict:
    l0 = load()
    new_t, old_t = [], []
    src = snapshot(commit)
    for _ in range(p["stiff_rounds"]):
        new = _stiff_child(p, None)
        old = _stiff_child(p, src)
        new_t.append(new["seconds"])
        old_t.append(old["seconds"])
    a, b = np.array(new["metrics"]), np.array(old["metrics"])
    gap = np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300), axis=0)
    return dict(runs=p["stiff_runs"], duration=p["stiff_duration"], commit=commit,
                t_new=sum(new_t), t_old=sum(old_t), rounds=p["stiff_rounds"],
                speedup=sum(old_t) / sum(new_t), new_choice=new["choice"],
                old_choice=old["choice"], gaps=dict(zip(METRICS, gap.tolist(), strict=True)),
                loads=[l0, load()])


# -- controller.step ------------------------------------------------------------------------
def bench_step(p) -> dict:
    import proxsmc

    sc = proxsmc.load_scenario("pma-tracking")
    res = proxsmc.simulate(sc)
    ctrl = sc.run().controller
    t_, q, v = res["t"].tolist(), res["q"].tolist(), res["qdot"].tolist()
    qd, qdd, qddd = res["qd"].tolist(), res["qd_dot"].tolist(), res["qd_ddot"].tolist()
    step = ctrl.step
    clock = time.perf_counter_ns
    per_call, loop_means = [], []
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


# -- scaling (each point in a fresh process) --------------------------------------------------
CHILD = r"""
import json, resource, sys, time, warnings
warnings.simplefilter("ignore")
sys.path.insert(0, {here!r})
import run as B
import proxsmc
runs, duration = {runs}, {duration}
sc = B.batch_scenario(duration)
vary = {{"disturbance.amplitude": ("uniform", 0.0, 2.0), "controller.KP": ("uniform", 3e4, 5e4)}}
proxsmc.sweep(B.batch_scenario(0.01), vary, samples=2)   # load the compiled kernel
import gc; gc.collect()
rss0 = B.rss_kb("VmRSS")
hwm = B.reset_peak()
t = time.perf_counter()
df = proxsmc.sweep(sc, vary, samples=runs, seed=0)
dt = time.perf_counter() - t
rss1 = B.rss_kb("VmHWM") if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps(dict(runs=runs, duration=duration, seconds=dt, rss0_kb=rss0, rss1_kb=rss1,
                      peak_reset=hwm, rows=len(df), columns=len(df.columns),
                      column_path=df.attrs["sweep"]["column_path"],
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


# -- the engine of another commit, side by side -------------------------------------------------
ENGINE_CHILD = """
import json, os, statistics, sys, time, warnings
warnings.simplefilter("ignore")
os.environ["PROXSMC_ENGINE"] = "compiled"
import proxsmc
sc = proxsmc.load_scenario("pma-tracking")
vary = {{"plant.mass": "uniform:8:12"}}
proxsmc.sweep(sc.with_values({{"simulation.duration": 0.05}}), vary, samples=300, seed=1)
long = sc.with_values({{"simulation.duration": {duration}}})
sweeps = []
for _ in range(3):
    t = time.perf_counter()
    proxsmc.sweep(long, vary, samples={runs}, seed=1)
    sweeps.append(time.perf_counter() - t)
proxsmc.simulate(sc)
sims = []
for _ in range({reps}):
    t = time.perf_counter()
    proxsmc.simulate(sc)
    sims.append(time.perf_counter() - t)
print(json.dumps(dict(sweep=min(sweeps), sweeps=sweeps, simulate=statistics.median(sims),
                      proxsmc=proxsmc.__file__)))
"""


def bench_engine(p, commit: str) -> dict:
    """A sweep (``engine_runs`` runs of ``engine_duration`` s, masses 8-12 kg; the best of 3
    after a compile) and one ``proxsmc.simulate`` of ``pma-tracking`` (the median of 20),
    compiled, with this tree's engine and ``commit``'s, each in a fresh process with its own
    cache, alternating over ``first_rounds`` rounds."""
    code = ENGINE_CHILD.format(duration=float(p["engine_duration"]), runs=int(p["engine_runs"]),
                               reps=20)
    engines = {"new": None, "old": snapshot(commit)}
    out = {e: [] for e in engines}
    l0 = load()
    with tempfile.TemporaryDirectory() as d:
        for rnd in range(p["first_rounds"]):
            for eng, src in engines.items():
                env = dict(os.environ, PROXSMC_CACHE_DIR=str(Path(d) / f"cache-{eng}"),
                           MPLBACKEND="Agg")
                if src is not None:
                    env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
                r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                   env=env, cwd=d, timeout=1800)
                if r.returncode != 0:
                    raise RuntimeError(f"{eng}: {r.stderr[-2000:]}")
                out[eng].append(json.loads(r.stdout.strip().splitlines()[-1]))
                log(f"  engine {eng} round {rnd + 1}: sweep {out[eng][-1]['sweep']:.2f} s, "
                    f"simulate {out[eng][-1]['simulate'] * 1e3:.2f} ms")
    return dict(commit=commit, runs=int(p["engine_runs"]), duration=float(p["engine_duration"]),
                rounds=out, loads=[l0, load()])


# -- first start -------------------------------------------------------------------------------
FIRST_COMMANDS = {
    "simulate": ["simulate", "pma-tracking"],
    "sweep": ["sweep", "pma-tracking", "--vary", "plant.mass=uniform:8:12", "--samples", "100",
              "--no-figures", "--quiet", "--out"],
    "reproduce": ["reproduce", "--out"],
}
BASELINE = [sys.executable, "-c", "import numpy, numba"]  # what any numba tool pays to start


def _cli() -> list[str]:
    exe = Path(sys.executable).with_name("proxsmc")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "proxsmc"]


def bench_first_start(p, commit: str) -> dict:
    """Wall time of each CLI command in a fresh process with its own empty compile cache,
    then the same command again (cache loaded); the same for the old engine (``commit``'s
    ``src/``), side by side: in each of ``first_rounds`` rounds, for each command, this
    engine then the old one.  Every time is kept (compile times move with the machine's
    load by a few seconds); the tables give the faster round of each."""
    engines = {"new": None, "old": snapshot(commit)}
    first = {e: {k: [] for k in FIRST_COMMANDS} for e in engines}
    cached = {e: {k: [] for k in FIRST_COMMANDS} for e in engines}
    l0 = load()
    baseline = []
    with tempfile.TemporaryDirectory() as d:
        for rnd in range(p["first_rounds"]):
            for name, base in FIRST_COMMANDS.items():
                for eng, src in engines.items():
                    cache = Path(d) / f"cache-{name}-{eng}-{rnd}"
                    # as a user meets it: the engine's default tier (PROXSMC_ENGINE unset),
                    # proxsmc's sources without bytecode before the first start (userenv)
                    env = {k: v for k, v in user_env(os.environ).items()
                           if k != "PROXSMC_ENGINE"}
                    env.update(PROXSMC_CACHE_DIR=str(cache), MPLBACKEND="Agg")
                    if src is not None:
                        env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
                    fresh_bytecode(src if src is not None else ROOT / "src")
                    for out in (first, cached):
                        args = list(base)
                        if args[-1] == "--out":
                            args.append(str(Path(d) / f"sweep-{eng}-{rnd}-{len(out[eng][name])}"))
                        t = time.perf_counter()
                        r = subprocess.run(_cli() + args, capture_output=True, text=True,
                                           env=env, cwd=d, timeout=1800)
                        out[eng][name].append(time.perf_counter() - t)
                        if r.returncode != 0:
                            raise RuntimeError(f"{eng} {args}: {r.stderr[-2000:]}")
                    log(f"  first start {name} {eng}: {first[eng][name][-1]:.1f} s, cached "
                        f"{cached[eng][name][-1]:.1f} s")
                    shutil.rmtree(cache, ignore_errors=True)
            t = time.perf_counter()
            subprocess.run(BASELINE, check=True, capture_output=True, cwd=d)
            baseline.append(time.perf_counter() - t)
    return dict(baseline=min(baseline), all_baseline=baseline,
                baseline_command=" ".join(["python", "-c", '"import numpy, numba"']),
                commands={k: " ".join(["proxsmc", *v]) for k, v in FIRST_COMMANDS.items()},
                first={k: min(v) for k, v in first["new"].items()},
                cached={k: min(v) for k, v in cached["new"].items()},
                old_first={k: min(v) for k, v in first["old"].items()},
                old_cached={k: min(v) for k, v in cached["old"].items()},
                all_first=first, all_cached=cached, rounds=p["first_rounds"], commit=commit,
                loads=[l0, load()])


# -- report -------------------------------------------------------------------------------------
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
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                           capture_output=True, text=True).stdout.strip()
    return dict(cpu=model, cores=os.cpu_count(), numba_threads=numba.config.NUMBA_NUM_THREADS,
                threading=layer, python=platform.python_version(),
                numba=numba.__version__, numpy=np.__version__, control=pc,
                date=datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
                commit=commit + (" + uncommitted changes" if dirty else ""),
                memory_gib=round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
                                 / 2**30, 1))


def _part(part, p, args, acc):
    """The function measuring ``part`` (``acc``: the yardstick's substeps)."""
    if part == "accuracy":
        return lambda: bench_accuracy(p)
    if part == "batch":
        return lambda: bench_batch(p, acc)
    if part == "hotspots":
        return lambda: bench_profile(p)
    if part == "simulate":
        return lambda: bench_simulate(p, acc)
    if part == "stiff":
        return lambda: bench_stiff(p, args.old_commit or old_commit())
    if part == "engine":
        return lambda: bench_engine(p, args.old_commit or old_commit())
    if part == "step":
        return lambda: bench_step(p)
    if part == "scaling":
        return lambda: bench_scaling(p)
    return lambda: bench_first_start(p, args.old_commit or old_commit())


def measure(parts, p, args) -> dict:
    res: dict = {"profile": p, "profile_name": "quick" if args.quick else "full",
                 "command": "python benchmarks/run.py " + " ".join(sys.argv[1:])}
    if args.yard_substeps:
        res["accuracy_given"] = dict(chosen=args.yard_substeps[0],
                                     positions=args.yard_substeps[1])
    t0 = time.perf_counter()
    c_all, l_all = cpu_times(), load()
    res["machine"] = machine()  # again at the end (the threading layer is known then)
    res["load_start_end"] = [l_all, l_all]
    res["seconds"] = 0.0
    for part in PARTS:
        if part not in parts:
            continue
        log(f"{part} ...")
        fn = _part(part, p, args, res.get("accuracy") or res.get("accuracy_given"))
        c0, w0 = cpu_times(), time.perf_counter()
        try:
            res[part] = fn()
            res[part]["steal"] = steal_share(c0, cpu_times())
            res[part]["wall_s"] = time.perf_counter() - w0
        except Exception as exc:  # noqa: BLE001 - report the other parts anyway
            log(f"{part} failed: {exc!r}")
            res.setdefault("failed", {})[part] = repr(exc)[:500]
        if args.json:
            Path(args.json).write_text(json.dumps(res, indent=1, default=str))
    res["seconds"] = time.perf_counter() - t0
    res["steal"] = steal_share(c_all, cpu_times())
    res["load_start_end"] = [l_all, load()]
    res["machine"] = machine()
    res["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the quick profile")
    ap.add_argument("--only", nargs="*", choices=PARTS, help="run only these parts")
    ap.add_argument("--markdown", default=str(ROOT / "BENCHMARKS.md"),
                    help="file to write the tables into (default BENCHMARKS.md)")
    ap.add_argument("--readme", default=str(ROOT / "README.md"),
                    help="file whose generated speed blocks are rewritten (default "
                    "README.md; only when every part they need ran)")
    ap.add_argument("--json", help="also write the raw results here")
    ap.add_argument("--render", metavar="JSON",
                    help="measure nothing: write the tables of a saved --json file")
    ap.add_argument("--old-commit", help="the old engine of the stiff and first-start "
                    "comparisons (default: git merge-base HEAD main)")
    ap.add_argument("--yard-substeps", nargs=2, type=int, metavar=("QV", "Q"),
                    help="the yardstick's substeps (meeting 1e-8 in q and q', in q alone) "
                    "when the accuracy part is not run (default: run it)")
    args = ap.parse_args(argv)
    if args.render:
        res = json.loads(Path(args.render).read_text())
        write_markdown(Path(args.markdown), render(res))
        write_blocks(Path(args.readme), readme_blocks(res))
        return 0
    import warnings

    warnings.simplefilter("ignore")
    p = PROFILES["quick" if args.quick else "full"]
    parts = list(args.only or PARTS)
    if not p["first_start"] and not args.only:
        parts.remove("first_start")
    if {"batch", "simulate"} & set(parts) and "accuracy" not in parts \
            and not args.yard_substeps:
        parts.insert(0, "accuracy")  # the yardstick's setting comes from it
    res = measure(parts, p, args)
    block = render(res)
    write_markdown(Path(args.markdown), block)
    done = write_blocks(Path(args.readme), readme_blocks(res))
    if done:
        log(f"rewrote {', '.join(done)} in {args.readme}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1, default=str))
    print(block)
    log(f"done in {res['seconds']:.0f} s; wrote {args.markdown}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
