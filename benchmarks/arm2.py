"""n-joint robots: the two-link arm's closed loop (``arm2-tracking``), timed.

Run from the repository root::

    .venv/bin/python benchmarks/arm2.py        # prints a Markdown section, writes it
                                               # into BENCHMARKS.md (between its markers)

1. First start and cached, as a user meets them: ``proxsmc simulate arm2-tracking`` as a
   subprocess, twice in a fresh empty ``PROXSMC_CACHE_DIR`` (the default engine, ``auto``)
   and twice in another with ``PROXSMC_ENGINE=compiled`` (the first compiles the joint
   kernel), beside ``python -c "import numpy, numba"`` (the floor of any start).
2. Throughput of the compiled n-joint loop :func:`proxsmc.engine.joints.joint_loop` against a
   yardstick written here: one fused numba kernel of the same closed loop written out
   directly (the arm's closed-form ``M``, ``C``, ``g``, friction, ``M^-1`` by the 2x2
   formula; per joint the extended PSMC box step with ``m_p = 0``; the computed-torque model
   term; the torque limits; RK4 with the scenario's substeps on the 4 states), over ``B``
   lanes whose plant ``m2`` differs.  proxsmc runs ``joint_loop`` once per lane (it is a
   single-run loop) on the arrays of the same scenario.  Both are compiled before timing,
   timed side by side in this process, best of 3 rounds.  The yardstick's ``q`` must agree
   with proxsmc's to 1e-9 rad at every sample of every lane (asserted).

The yardstick records ``q, q', u, p`` per joint and sample (proxsmc's loop records its 13
signals per joint); it does not compute the measurement guard and the output limits of
proxsmc's ``controller_step``, which never bind here (finite measurements, no position
range, the acceleration command unlimited: the torque limits act after the model term, as
in the yardstick).
"""

from __future__ import annotations

import datetime
import hashlib
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np
from userenv import fresh_bytecode, user_env

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = "arm2-tracking"
B = 64  # lanes (runs) of the throughput benchmark
B_LARGE = 1024  # runs of the larger Monte Carlo sweep (what a study runs: the call's fixed
# costs, validation and plan, spread over its runs)
M2 = np.linspace(0.7, 1.7, B)  # the plant's m2 per lane [kg] (the model keeps 1.2)
ROUNDS = 3
TOL = 1e-9  # rad
OUT = Path("/tmp/arm2_bench.md")
BEGIN = "<!-- BEGIN proxsmc n-joint robots (benchmarks/arm2.py) -->"
END = "<!-- END proxsmc n-joint robots -->"


def write_section(text: str, path: Path = ROOT / "BENCHMARKS.md") -> None:
    """Put ``text`` between this benchmark's markers in BENCHMARKS.md (other sections kept;
    appended at the end the first time)."""
    doc = path.read_text() if path.exists() else "# Benchmarks\n"
    block = f"{BEGIN}\n\n{text.strip()}\n\n{END}"
    if BEGIN in doc and END in doc:
        i, j = doc.index(BEGIN), doc.index(END) + len(END)
        doc = doc[:i] + block + doc[j:]
    else:
        doc = doc.rstrip() + "\n\n" + block + "\n"
    path.write_text(doc)
NJIT = dict(cache=False, fastmath=False, error_model="numpy")


def _bin(name: str) -> Path:
    venv = ROOT / ".venv" / "bin" / name
    return venv if venv.exists() else Path(sys.executable).with_name(name)


# -- 1. first start and cached ----------------------------------------------------------------
def fingerprint() -> str:
    """A hash of proxsmc's sources and shipped scenarios: a change between the two runs of a
    pair (someone editing the package meanwhile) changes numba's cache key (proxsmc._jit), so
    the "cached" run would compile again; such a pair is run again."""
    h = hashlib.sha256()
    src = ROOT / "src" / "proxsmc"
    for f in sorted(list(src.rglob("*.py")) + list(src.rglob("*.toml"))):
        h.update(str(f.relative_to(src)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def _timed(cmd: list, env: dict) -> tuple[float, str]:
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed ({p.returncode}):\n{p.stderr}")
    return wall, p.stderr


def _env(cache: str | None, engine: str | None) -> dict:
    env = {k: v for k, v in user_env(os.environ).items()
           if k not in ("PROXSMC_CACHE_DIR", "PROXSMC_ENGINE", "PROXSMC_DISABLE_JIT")}
    if cache is not None:
        env["PROXSMC_CACHE_DIR"] = cache
    if engine is not None:
        env["PROXSMC_ENGINE"] = engine
    return env


def _built(cache: str) -> bool:
    """Whether a process left the joint kernel's marker in the cache folder (it ran
    compiled: proxsmc.engine.tier)."""
    return any(Path(cache).glob("numba-*/built/joints-*"))


def _pair(cli: list, cache: str, engine: str | None) -> list[tuple]:
    """The empty-cache run and the cached run in ``cache``: ``(cache, engine, wall)`` each."""
    out = []
    fresh_bytecode(ROOT / "src")  # (a first start compiles proxsmc's sources: userenv)
    for label in ("empty", "cached"):
        wall, err = _timed(cli, _env(cache, engine))
        ran = "compiled" if _built(cache) else "interpreted"
        if "compiling" in err:
            ran += " (compiles the kernel)"
        out.append((label, ran, wall))
    return out


def first_start(auto_dir: str, compiled_dir: str) -> tuple[list[tuple], list[str]]:
    """Rows ``(command, cache, engine, wall s)``, and notes."""
    rows, notes = [], []
    floor = [str(_bin("python")), "-c", "import numpy, numba"]
    for label in ("first", "again"):
        rows.append(('`python -c "import numpy, numba"`', label, "-",
                     _timed(floor, _env(None, None))[0]))
    cli = [str(_bin("proxsmc")), "simulate", SCENARIO]
    for cache, engine in ((auto_dir, None), (compiled_dir, "compiled")):
        name = f"`proxsmc simulate {SCENARIO}`" + (f" (`PROXSMC_ENGINE={engine}`)"
                                                   if engine else " (default: auto)")
        for attempt in range(3):
            before = fingerprint()
            folder = Path(cache) / f"try{attempt}"  # a fresh empty folder for each try
            folder.mkdir()
            pair = _pair(cli, str(folder), engine)
            if fingerprint() == before and len(list(folder.glob("numba-*"))) == 1:
                break
            notes.append(f"{name}: proxsmc's sources changed during the pair (an edit "
                         "meanwhile); the pair was run again in a fresh folder")
        else:
            raise RuntimeError("proxsmc's sources keep changing: no clean pair after 3 tries")
        rows += [(name, label, ran, wall) for label, ran, wall in pair]
        if engine == "compiled":
            os.environ["PROXSMC_CACHE_DIR"] = str(folder)  # for this process: see main
    return rows, notes


# -- 2. the yardstick ---------------------------------------------------------------------------
@numba.njit(inline="always", **NJIT)
def _arm(q1, q2, v1, v2, m1, m2, l1, lc1, lc2, i1, i2, fv1, fv2, g):
    """The arm's M (m11, m12, m22) and bias C q' + g + F_v q' (n1, n2), Spong et al. 7.4."""
    c2 = math.cos(q2)
    m22 = m2 * lc2 * lc2 + i2
    m12 = m2 * (lc2 * lc2 + l1 * lc2 * c2) + i2
    m11 = m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2) + i1 + i2
    h = -m2 * l1 * lc2 * math.sin(q2)
    g2 = m2 * lc2 * g * math.cos(q1 + q2)
    g1 = (m1 * lc1 + m2 * l1) * g * math.cos(q1) + g2
    n1 = h * v2 * v1 + h * (v1 + v2) * v2 + g1 + fv1 * v1
    n2 = -h * v1 * v1 + g2 + fv2 * v2
    return m11, m12, m22, n1, n2


@numba.njit(inline="always", **NJIT)
def _accel(q1, q2, v1, v2, u1, u2, m1, m2, l1, lc1, lc2, i1, i2, fv1, fv2, g):
    """q'' = M^-1 (u - n), M inverted by the 2x2 formula."""
    m11, m12, m22, n1, n2 = _arm(q1, q2, v1, v2, m1, m2, l1, lc1, lc2, i1, i2, fv1, fv2, g)
    r1 = u1 - n1
    r2 = u2 - n2
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@numba.njit(inline="always", **NJIT)
def _box(q, v, P, qd, qd_d, qd_dd, T, kp, kd, hh, gam):
    """One joint's extended PSMC step, m_p = 0, box proxy: (p, a, f_c)."""
    alpha = kp + kd / T
    p0 = (kp * q + kd * P / T + kd * v) / alpha
    pstar = (qd_d + P / T + hh * qd) / (1.0 / T + hh)
    lim = gam / alpha
    p = p0 + min(max(pstar - p0, -lim), lim)
    fc = alpha * (p - p0)
    return p, fc - hh * v + hh * qd_d + qd_dd, fc


@numba.njit(**NJIT)
def yardstick(pp, mp, gains, R, x0, T, N, nsub, ulo, uhi, out):
    """The closed loop of ``B = pp.shape[0]`` lanes, one after the other: plant parameters
    ``pp[b]`` and model ``mp`` in proxsmc's layout (m1 m2 l1 l2 lc1 lc2 I1 I2 fv1 fv2 g),
    ``gains`` (KP, KD, H, Gamma), ``R`` (3, 2, N + 1) the reference, ``x0`` (q1 q2 v1 v2);
    ``out[b, k]``: q1 q2 v1 v2 u1 u2 p1 p2 fc1 fc2 at sample k.  No allocation."""
    kp, kd, hh, gam = gains[0], gains[1], gains[2], gains[3]
    hm1, hm2, hl1, hlc1, hlc2 = mp[0], mp[1], mp[2], mp[4], mp[5]
    hi1, hi2, hfv1, hfv2, hg = mp[6], mp[7], mp[8], mp[9], mp[10]
    h = T / nsub
    for b in range(pp.shape[0]):
        m1, m2, l1, lc1, lc2 = pp[b, 0], pp[b, 1], pp[b, 2], pp[b, 4], pp[b, 5]
        i1, i2, fv1, fv2, g = pp[b, 6], pp[b, 7], pp[b, 8], pp[b, 9], pp[b, 10]
        q1, q2, v1, v2 = x0[0], x0[1], x0[2], x0[3]
        P1, P2 = q1, q2
        for k in range(N + 1):
            P1, a1, c1 = _box(q1, v1, P1, R[0, 0, k], R[1, 0, k], R[2, 0, k], T, kp, kd, hh,
                              gam)
            P2, a2, c2 = _box(q2, v2, P2, R[0, 1, k], R[1, 1, k], R[2, 1, k], T, kp, kd, hh,
                              gam)
            m11, m12, m22, n1, n2 = _arm(q1, q2, v1, v2, hm1, hm2, hl1, hlc1, hlc2, hi1, hi2,
                                         hfv1, hfv2, hg)
            u1 = min(max(m11 * a1 + m12 * a2 + n1, ulo[0]), uhi[0])
            u2 = min(max(m12 * a1 + m22 * a2 + n2, ulo[1]), uhi[1])
            o = out[b, k]
            o[0], o[1], o[2], o[3] = q1, q2, v1, v2
            o[4], o[5], o[6], o[7] = u1, u2, P1, P2
            o[8], o[9] = c1, c2
            if k == N:
                break
            for _ in range(nsub):
                k1a, k1b = _accel(q1, q2, v1, v2, u1, u2, m1, m2, l1, lc1, lc2, i1, i2, fv1,
                                  fv2, g)
                q2a, q2b = v1 + 0.5 * h * k1a, v2 + 0.5 * h * k1b
                k2a, k2b = _accel(q1 + 0.5 * h * v1, q2 + 0.5 * h * v2, q2a, q2b, u1, u2, m1,
                                  m2, l1, lc1, lc2, i1, i2, fv1, fv2, g)
                q3a, q3b = v1 + 0.5 * h * k2a, v2 + 0.5 * h * k2b
                k3a, k3b = _accel(q1 + 0.5 * h * q2a, q2 + 0.5 * h * q2b, q3a, q3b, u1, u2,
                                  m1, m2, l1, lc1, lc2, i1, i2, fv1, fv2, g)
                q4a, q4b = v1 + h * k3a, v2 + h * k3b
                k4a, k4b = _accel(q1 + h * q3a, q2 + h * q3b, q4a, q4b, u1, u2, m1, m2, l1,
                                  lc1, lc2, i1, i2, fv1, fv2, g)
                q1 = q1 + h / 6.0 * (v1 + 2.0 * q2a + 2.0 * q3a + q4a)
                q2 = q2 + h / 6.0 * (v2 + 2.0 * q2b + 2.0 * q3b + q4b)
                v1 = v1 + h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
                v2 = v2 + h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)


@numba.njit(inline="always", **NJIT)
def _tip_distance(q1, q2, r1, r2, l1, l2, floor):
    """The end effector's distance between (q1, q2) and the reference (r1, r2), or -1 where
    the bound l1 |e1| + l2 |e1 + e2| shows it is below ``floor`` (the bound proxsmc's arm
    uses, with its margin: the fastest way a hand-written kernel has to the same number)."""
    e1 = q1 - r1
    e12 = (q1 + q2) - (r1 + r2)
    if (l1 * abs(e1) + l2 * abs(e12)) * (1.0 + 1e-9) + 1e-13 * (l1 + l2) < floor:
        return -1.0
    dx = (l1 * math.cos(q1) + l2 * math.cos(q1 + q2)) - (l1 * math.cos(r1)
                                                        + l2 * math.cos(r1 + r2))
    dy = (l1 * math.sin(q1) + l2 * math.sin(q1 + q2)) - (l1 * math.sin(r1)
                                                        + l2 * math.sin(r1 + r2))
    return math.sqrt(dx * dx + dy * dy)


# the yardstick sweep's metrics of each run (``met[b, YM_*]``): the 32 numbers proxsmc's sweep
# gives a robot's run (per joint j at YM_J + 8 j; overshoot and settling time, NaN for the
# moving reference, and "diverged" are not computed)
YM_J = ("rmse", "max_abs_error", "iae", "u_rms", "u_peak", "tv_u", "peak_coupling",
        "saturated_fraction")
YM_RUN = ("rmse", "max_abs_error", "max_error_norm", "iae", "u_peak", "tv_u",
          "peak_coupling_norm", "saturated_fraction", "tip_max_error")
N_YM = 2 * len(YM_J) + len(YM_RUN)


@numba.njit(parallel=True, **NJIT)
def yardstick_sweep(pp, mp, gains, R, x0, T, N, nsub, ulo, uhi, met):
    """The yardstick as a sweep: the lanes side by side on every core (``prange``), each
    recorded into its own buffer and reduced to the metrics proxsmc's sweep computes
    (:data:`YM_J` per joint, :data:`YM_RUN` of the run, in ``met[b]``)."""
    B = pp.shape[0]
    nj = len(YM_J)
    for b in numba.prange(B):
        out = np.empty((1, N + 1, 10))
        yardstick(pp[b:b + 1], mp, gains, R, x0, T, N, nsub, ulo, uhi, out)
        o = out[0]
        K = N + 1
        l1, l2 = pp[b, 2], pp[b, 3]
        se_all = 0.0
        maxnorm = 0.0
        peakc = 0.0
        anysat = 0.0
        tip = -1.0
        for k in range(K):
            e1 = R[0, 0, k] - o[k, 0]
            e2 = R[0, 1, k] - o[k, 1]
            n2 = e1 * e1 + e2 * e2
            se_all += n2
            maxnorm = max(maxnorm, math.sqrt(n2))
            peakc = max(peakc, math.sqrt(o[k, 8] * o[k, 8] + o[k, 9] * o[k, 9]))
            if (o[k, 4] >= uhi[0] or o[k, 4] <= ulo[0] or o[k, 5] >= uhi[1]
                    or o[k, 5] <= ulo[1]):
                anysat += 1.0
            tip = max(tip, _tip_distance(o[k, 0], o[k, 1], R[0, 0, k], R[0, 1, k], l1, l2,
                                         tip))
        for j in range(2):
            se = 0.0
            me = 0.0
            ie = 0.0
            su = 0.0
            mu = 0.0
            tv = 0.0
            mc = 0.0
            sat = 0.0
            for k in range(K):
                e = R[0, j, k] - o[k, j]
                u = o[k, 4 + j]
                se += e * e
                me = max(me, abs(e))
                ie += abs(e)
                su += u * u
                mu = max(mu, abs(u))
                mc = max(mc, abs(o[k, 8 + j]))
                if u >= uhi[j] or u <= ulo[j]:
                    sat += 1.0
                if k > 0:
                    tv += abs(u - o[k - 1, 4 + j])
            m = met[b, nj * j:nj * (j + 1)]
            m[0] = math.sqrt(se / K)
            m[1] = me
            m[2] = ie * T
            m[3] = math.sqrt(su / K)
            m[4] = mu
            m[5] = tv / ((K - 1) * T)
            m[6] = mc
            m[7] = sat / K
        r = met[b, 2 * nj:]
        r[0] = math.sqrt(se_all / (K * 2))
        r[1] = max(met[b, 1], met[b, nj + 1])
        r[2] = maxnorm
        r[3] = met[b, 2] + met[b, nj + 2]
        r[4] = max(met[b, 4], met[b, nj + 4])
        r[5] = met[b, 5] + met[b, nj + 5]
        r[6] = peakc
        r[7] = anysat / K
        r[8] = tip


def _yard_columns() -> list[str]:
    return ([f"{m}_{j + 1}" for j in range(2) for m in YM_J] + list(YM_RUN))


def _sweep_pair(sc, vary: dict, samples: int, size: int = B) -> dict:
    """``proxsmc.sweep`` of ``sc`` over ``vary`` (one chunk of its ``size`` runs) against
    :func:`yardstick_sweep` on the same masses, best of 3 rounds side by side; every metric
    the yardstick computes must agree with proxsmc's."""
    import proxsmc

    def run_sweep():
        return proxsmc.sweep(sc, vary, samples=samples, seed=0, chunk_size=size)

    df = run_sweep()  # warm: compiles (or loads) the kernel, starts the threads
    masses = df["plant.m2"].to_numpy()
    a0 = lane_args(masses[0])
    c = sc.run().controllers[0]
    pp = np.stack([sc.with_values({"plant.m2": float(m)}).run().plant.to_array()
                   for m in masses])  # (each lane's plant vector, built by its scenario)
    mp, R, x0, T, N, nsub, ulo, uhi = a0[4], a0[7], a0[8], a0[9], a0[10], a0[11], a0[12], a0[13]
    gains = np.array([c.KP, c.KD, c.H, c.Gamma])
    met = np.zeros((len(masses), N_YM))
    yardstick_sweep(pp, mp, gains, R, x0, T, N, nsub, ulo, uhi, met)  # compiles
    ours = df[_yard_columns()].to_numpy()
    dev = float(np.max(np.abs(ours - met) / np.maximum(np.abs(ours), 1e-300)))
    assert dev < 1e-9, f"the sweeps' metrics differ by {dev:.3e} (relative)"
    rounds = []
    for _ in range(ROUNDS):
        t0 = time.perf_counter()
        run_sweep()
        tp = time.perf_counter() - t0
        t0 = time.perf_counter()
        yardstick_sweep(pp, mp, gains, R, x0, T, N, nsub, ulo, uhi, met)
        ty = time.perf_counter() - t0
        rounds.append((tp, ty))
    return dict(rounds=rounds, dev=dev, size=len(masses),
                metrics=len([k for k in df.columns if k not in ("run", "plant.m2")]))


def sweep_throughput() -> dict:
    """``proxsmc.sweep`` of B runs (the plant's m2; every core: the runs as lanes of the
    compiled sweep kernel on threads; every metric of the robot) against
    :func:`yardstick_sweep` (every core, the same metrics), on two workloads: a grid of B
    masses (each validated by building its scenario) and a Monte Carlo draw of B masses from
    a uniform distribution (its bounds validated)."""
    from proxsmc.scenario import load_scenario

    sc = load_scenario(SCENARIO)
    drawn = {"plant.m2": ("uniform", float(M2[0]), float(M2[-1]))}
    out = {"grid": _sweep_pair(sc, {"plant.m2": ("grid", [float(m) for m in M2])}, 1),
           "uniform": _sweep_pair(sc, drawn, B),
           f"uniform-{B_LARGE}": _sweep_pair(sc, drawn, B_LARGE, B_LARGE)}
    out["threads"] = numba.config.NUMBA_NUM_THREADS
    return out


def sweep_report(sw: dict) -> str:
    lines = [
        "### Sweep throughput: `proxsmc.sweep` against the yardstick as a sweep",
        "",
        f"B = {B} runs as one sweep, one chunk: proxsmc builds the runs by its plan (the "
        f"varied mass written into the base run's arrays) and runs them as lanes of its "
        f"compiled sweep kernel (`proxsmc.engine.joints.joint_lanes`, specialized for the "
        f"run's key: the loop and the metrics in one call, no record kept) on "
        f"{os.cpu_count()} threads, {sw['grid']['metrics']} metrics per run; the yardstick "
        f"runs its lanes with `prange` on {sw['threads']} threads and reduces each to the "
        f"same metrics but overshoot and settling time (NaN for this moving reference), the "
        f"end effector's error with proxsmc's bound.  Two workloads: `grid` (B explicit "
        f"masses {M2[0]:g}-{M2[-1]:g} kg: proxsmc validates each by building its scenario) "
        f"and `uniform` (B masses drawn from U({M2[0]:g}, {M2[-1]:g}) kg, seed 0: the "
        f"bounds validated); `uniform-{B_LARGE}`, the same draw of {B_LARGE} runs in one "
        f"chunk (a study's size: what a call costs besides its loops, its validation and "
        f"plan, spread over more runs).  Best of {ROUNDS} rounds, side by side.",
        "",
        "| Workload | Round | proxsmc.sweep [s] | yardstick sweep [s] | proxsmc [runs/s] | "
        "yardstick [runs/s] |",
        "|---|---|---:|---:|---:|---:|",
    ]
    summary = []
    for name in ("grid", "uniform", f"uniform-{B_LARGE}"):
        w = sw[name]
        n = w["size"]
        for i, (a, b) in enumerate(w["rounds"]):
            lines.append(f"| {name} | {i + 1} | {a:.3f} | {b:.3f} | {n / a:.1f} | "
                         f"{n / b:.1f} |")
        bp = min(r[0] for r in w["rounds"])
        by = min(r[1] for r in w["rounds"])
        lines.append(f"| {name} | best of {ROUNDS} | {bp:.3f} | {by:.3f} | **{n / bp:.1f}** | "
                     f"**{n / by:.1f}** |")
        summary.append(f"`{name}` **{by / bp:.2f}** (metrics agree to {w['dev']:.1e})")
    lines += ["", "proxsmc.sweep / yardstick sweep: " + ", ".join(summary) + " (target 0.8).",
              ""]
    return "\n".join(lines)


# -- 2. proxsmc, and the comparison ---------------------------------------------------------
def lane_args(m2: float) -> list:
    """``joint_loop``'s arguments for the scenario with the plant's ``m2``
    (:meth:`proxsmc.robot.JointRun.loop_args`)."""
    from proxsmc.scenario import load_scenario

    run = load_scenario(SCENARIO).with_values({"plant.m2": float(m2)}).run()
    assert run.plant.m2 == m2 and run.model.m2 == 1.2 and run.proxy == "box"
    assert run.law.type_name == "epsmc" and run.through_model and run.substeps == 1
    return list(run.loop_args())


def throughput() -> dict:
    from proxsmc import _jit
    from proxsmc.engine import joints as LJ
    from proxsmc.scenario import load_scenario

    run = load_scenario(SCENARIO).run()
    c = run.controllers[0]
    assert c.m_p == 0.0
    cached = any((Path(_jit.CACHE_DIR) / "built").glob("joints-*"))
    facts = dict(T=run.T, duration=run.duration, q0=run.q0.tolist(), qdot0=run.qdot0.tolist(),
                 m2=run.plant.m2, m2_model=run.model.m2, KP=c.KP, KD=c.KD, H=c.H,
                 Gamma=c.Gamma, ulo=run.plant.limits[0].tolist(),
                 uhi=run.plant.limits[1].tolist())
    lanes = [lane_args(m) for m in M2]
    a0 = lanes[0]
    pp = np.stack([la[3] for la in lanes])
    mp, R, x0, T, N, nsub, ulo, uhi = a0[4], a0[7], a0[8], a0[9], a0[10], a0[11], a0[12], a0[13]
    gains = np.array([c.KP, c.KD, c.H, c.Gamma])
    out = np.full((B, N + 1, 10), math.nan)
    from proxsmc.engine.specialize import module_for

    special = module_for(run.kernel_key()).joint_loop  # what simulate runs (its key's kernel)
    generic = [lane_args(m) for m in M2]  # (the generic kernel's own records)

    def run_proxsmc():
        for la in lanes:
            assert special(*la) == 0

    def run_generic():
        for la in generic:
            assert LJ.joint_loop(*la) == 0

    def run_yardstick():
        yardstick(pp, mp, gains, R, x0, T, N, nsub, ulo, uhi, out)

    t0 = time.perf_counter()
    run_proxsmc()  # compiles joint_loop, or loads it from the cache folder
    warm_proxsmc = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_generic()
    warm_generic = time.perf_counter() - t0
    assert all(np.array_equal(a[-1], b[-1], equal_nan=True) for a, b in zip(lanes, generic,
                                                                          strict=True))
    t0 = time.perf_counter()
    run_yardstick()
    warm_yard = time.perf_counter() - t0

    # the yardstick against proxsmc's law (the reference), every lane, every sample
    dev = np.array([np.max(np.abs(out[b, :, 0:2] - lanes[b][-1][:, LJ.J_Q, :]))
                    for b in range(B)])
    devp = np.array([np.max(np.abs(out[b, :, 6:8] - lanes[b][-1][:, LJ.J_P, :]))
                     for b in range(B)])
    devu = np.array([np.max(np.abs(out[b, :, 4:6] - lanes[b][-1][:, LJ.J_U, :]))
                     for b in range(B)])
    assert np.all(dev <= TOL), f"yardstick q differs from proxsmc's by {dev.max():.3e} rad"
    same = sum(np.array_equal(out[b, :, 0:2], lanes[b][-1][:, LJ.J_Q, :]) for b in range(B))
    sat = np.mean([np.mean(la[-1][:, LJ.J_SAT, :] > 0) for la in lanes])
    gam = np.mean([np.mean(np.abs(la[-1][:, LJ.J_COUPLING, :]) >= c.Gamma * (1 - 1e-12))
                   for la in lanes])

    rounds = []
    load = [os.getloadavg()[0]]
    for _ in range(ROUNDS):  # side by side: one round of each, in turn
        t0 = time.perf_counter()
        run_proxsmc()
        tp = time.perf_counter() - t0
        t0 = time.perf_counter()
        run_yardstick()
        ty = time.perf_counter() - t0
        t0 = time.perf_counter()
        run_generic()
        tg = time.perf_counter() - t0
        rounds.append((tp, ty, tg))
    load.append(os.getloadavg()[0])
    return dict(rounds=rounds, N=N, nsub=nsub, dev=float(dev.max()), devp=float(devp.max()),
                devu=float(devu.max()), same=int(same), warm_proxsmc=warm_proxsmc,
                warm_generic=warm_generic,
                warm_yard=warm_yard, sat=float(sat), gam=float(gam), cached=cached,
                facts=facts, load=load)


# -- 3. the report --------------------------------------------------------------------------------
def machine() -> str:
    model, cores = "unknown CPU", 0
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name") and model == "unknown CPU":
                    model = line.split(":", 1)[1].strip()
                elif line.startswith("processor"):
                    cores += 1
    except OSError:
        pass
    return f"{model}, {cores or os.cpu_count()} cores"


def _vec(x) -> str:
    return "[" + ", ".join(f"{v:g}" for v in x) + "]"


def report(rows: list, tp: dict, notes: list) -> str:
    from proxsmc.engine.joints import N_JSIG

    best_p = min(r[0] for r in tp["rounds"])
    best_y = min(r[1] for r in tp["rounds"])
    best_g = min(r[2] for r in tp["rounds"])
    rp, ry = B / best_p, B / best_y
    samples = B * (tp["N"] + 1)
    f = tp["facts"]
    warm = ("loaded from the cache folder the compiled CLI runs left" if tp["cached"]
            else "compiled: the sources changed since the CLI runs")
    lines = [
        f"## n-joint robots: the two-link arm ({SCENARIO})",
        "",
        f"Machine: {machine()}; {datetime.date.today().isoformat()}; Python "
        f"{platform.python_version()}, numba {numba.__version__}, numpy {np.__version__}; "
        f"proxsmc sources {fingerprint()}.  `benchmarks/arm2.py`.",
        "",
        f"`{SCENARIO}`: EPSMC (KP = {f['KP']:g}, KD = {f['KD']:g}, H = {f['H']:g}, Gamma = "
        f"{f['Gamma']:g}, m_p = 0) on each joint through the arm's model (computed torque, "
        f"model m2 = {f['m2_model']:g} kg against the plant's {f['m2']:g}), box proxy, torque "
        f"limits {_vec(f['ulo'])} .. {_vec(f['uhi'])} N m, T = {1e3 * f['T']:g} ms, "
        f"{f['duration']:g} s ({tp['N'] + 1} samples), RK4 with {tp['nsub']} substeps, from "
        f"q0 = {_vec(f['q0'])} rad, q'0 = {_vec(f['qdot0'])} rad/s.",
        "",
        "### First start and cached",
        "",
        "Each command a fresh process, wall clock (`time.perf_counter` around the "
        "subprocess); proxsmc's sources without bytecode before the first of each pair, as a "
        "fresh clone has them (`benchmarks/userenv.py`); `PROXSMC_CACHE_DIR` a fresh empty "
        "folder for the first of each pair "
        "(one for the default engine, another for `PROXSMC_ENGINE=compiled`), the same folder "
        "again for the second.  Engine: what the process ran (the joint kernel's marker in "
        "the cache folder; \"compiles the kernel\": the CLI said so).",
        "",
        "| Command | Cache | Engine | Wall [s] |",
        "|---|---|---|---:|",
    ]
    lines += [f"| {c} | {cache} | {eng} | {w:.2f} |" for c, cache, eng, w in rows]
    lines += [""] + [f"Note: {n}." for n in notes] + ([""] if notes else [])
    lines += [
        "### Throughput: `joint_loop` against a hand-written fused kernel",
        "",
        f"B = {B} runs of `{SCENARIO}`, the plant's m2 from {M2[0]:g} to {M2[-1]:g} kg "
        f"(the model's {f['m2_model']:g}).  proxsmc: the scenario's specialized joint kernel "
        "(`joint_loop` of `proxsmc.engine.specialize.module_for(run.kernel_key())`, what "
        "`simulate` runs), called once per run (a single-run loop; arrays prepared before "
        f"timing, {N_JSIG} signals per joint and sample recorded); beside it the generic "
        "kernel (`proxsmc.engine.joints.joint_loop`, every plant and law, the codes read at run "
        "time: what a job of many kinds gets), the same bits (asserted).  Yardstick: one "
        "`@njit` kernel (no fastmath, `error_model=\"numpy\"`) of the same closed loop written "
        "out, the runs one after the other, no allocation, q q' u p f_c per joint and sample "
        "recorded.  All take one RK4 "
        "step per sample period, the fewest that meets proxsmc's contract (position and "
        "velocity within 1e-8 of their range against 64 substeps: 2e-12 and 1.7e-11 here; a "
        "lower-order step would not: the explicit midpoint rule in this closed loop misses "
        "it at 1, 2, 4 and 8 substeps, 1.8e-8 and 1.4e-7 at 8, checked 2026-12-23); the "
        "yardstick keeps each lane's state in scalars, it "
        "does not lay lanes side by side in arrays (not tried).  Both called once "
        f"before timing (proxsmc {tp['warm_proxsmc']:.2f} s, {warm}; the generic kernel "
        f"{tp['warm_generic']:.2f} s; yardstick "
        f"{tp['warm_yard']:.2f} s, compiled), then {ROUNDS} rounds side by side in one "
        f"process, one thread (1-minute load average {tp['load'][0]:.2f} before the rounds, "
        f"{tp['load'][1]:.2f} after; this process counts about 1).",
        "",
        "| Round | proxsmc [s] | yardstick [s] | generic kernel [s] | proxsmc [runs/s] | "
        "yardstick [runs/s] |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for i, (a, b, g) in enumerate(tp["rounds"]):
        lines.append(f"| {i + 1} | {a:.3f} | {b:.3f} | {g:.3f} | {B / a:.1f} | {B / b:.1f} |")
    lines += [
        f"| best of {ROUNDS} | {best_p:.3f} | {best_y:.3f} | {best_g:.3f} | **{rp:.1f}** | "
        f"**{ry:.1f}** |",
        "",
        f"proxsmc / yardstick: **{rp / ry:.2f}** (runs/s; per sample and run: proxsmc "
        f"{best_p / samples * 1e9:.0f} ns, yardstick {best_y / samples * 1e9:.0f} ns; the "
        f"generic kernel {best_g / samples * 1e9:.0f} ns, {best_y / best_g:.2f}).",
        "",
        f"Agreement, every run and sample: max |q - q_proxsmc| = {tp['dev']:.1e} rad "
        f"(asserted <= {TOL:.0e}; {tp['same']} of {B} runs bit for bit), proxy p "
        f"{tp['devp']:.1e} rad, torque u {tp['devu']:.1e} N m.  Of the joint samples, "
        f"{100 * tp['gam']:.2f} % have the coupling at its bound Gamma and "
        f"{100 * tp['sat']:.2f} % the torque at its limit.",
        "",
    ]
    return "\n".join(lines)


URDF_SCENARIO = "urdf-planar3-tracking"


def urdf_speed() -> str:
    """A URDF robot (Pinocchio, interpreted): seconds of one ``simulate`` of the shipped
    three-link arm, best of 3 in this process, and the Pinocchio calls per sample."""
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        return "The URDF robot was not timed: Pinocchio (proxsmc[robots]) is not installed.\n"
    import proxsmc

    sc = proxsmc.load_scenario(URDF_SCENARIO)
    run = sc.run()
    proxsmc.simulate(sc)
    best = min(_seconds(lambda: proxsmc.simulate(sc)) for _ in range(3))
    per = best / (run.N + 1)
    return (f"### A URDF robot through Pinocchio (`{URDF_SCENARIO}`)\n\n"
            f"The shipped three-link arm (`planar3.urdf`), EPSMC with the ball proxy, "
            f"T = {run.T:g} s, {run.duration:g} s ({run.N + 1} samples), RK4 with "
            f"{run.substeps} substeps: one `proxsmc.simulate` in this process (best of 3) "
            f"takes **{best:.2f} s**, {per * 1e6:.0f} us a sample: per sample "
            f"{4 * run.substeps} ABA calls (the forward dynamics, four per RK4 substep) and one "
            f"RNEA call (the model term), with each joint's law interpreted (the loop runs "
            f"in Python: Pinocchio is called from it).\n")


def _seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="arm2-auto-") as auto_dir, \
            tempfile.TemporaryDirectory(prefix="arm2-compiled-") as compiled_dir:
        rows, notes = first_start(auto_dir, compiled_dir)
        # this process then loads the joint kernel the compiled CLI runs cached: first_start
        # set PROXSMC_CACHE_DIR to their folder (proxsmc reads it when first imported, below)
        tp = throughput()
        sw = sweep_throughput()
        urdf = urdf_speed()
    text = report(rows, tp, notes) + "\n" + sweep_report(sw) + "\n" + urdf
    print(text)
    OUT.write_text(text + "\n")
    write_section(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
