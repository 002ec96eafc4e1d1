"""The engine's two tiers (:mod:`proxsmc.engine.tier`): the laws interpreted and compiled.

The interpreted tier is only worth having if it is the same engine: every test here runs
one closed loop both ways and asks for the same bits (the trajectory's 26 columns and the
metrics), on every shipped scenario, on random closed loops of every plant, law, sensor
chain and fault schedule, and on a batch of lanes.  The compiled side is the generic
kernel (one compile serves every key; the specialized kernels equal it bit for bit,
``tests/test_kernel_specialize.py``).  Then the policy: what ``auto`` picks, the fall back
to the compiled law where Python's arithmetic refuses, and, from a fresh process on an
empty cache, that a first ``proxsmc simulate`` compiles nothing while a compiled one says
on stderr that it compiles, once.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from safety_cases import cases

import proxsmc
from proxsmc import example_names, load_scenario
from proxsmc._jit import bound_name
from proxsmc.engine import record as E
from proxsmc.engine import tier
from proxsmc.engine.pyloop import builtin_laws
from proxsmc.engine.specialize import kernel
from proxsmc.params import ParameterError

EPSMC_LAW = bound_name("law", proxsmc.EPSMC.ctype)  # what the laws' table calls for EPSMC

S = importlib.import_module("proxsmc.simulate")
pytestmark = pytest.mark.filterwarnings("ignore::proxsmc.RangeWarning")
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    CLOSED_LOOP = [n for n in example_names()  # (the robots': tests/test_joints.py)
                   if not getattr(load_scenario(n).run(), "open_loop", False)
                   and not load_scenario(n).joints]


def _arguments(runs):
    """The kernel arguments of prepared runs of one key, as lanes of one call."""
    arrays = [r.arrays() for r in runs]
    key = S.kernel_key(runs[0], arrays[0]["noise"])
    stack = {k: np.stack([a[k] for a in arrays]) for k in arrays[0]}
    r = runs[0]
    x0 = np.array([[x.q0, x.qdot0] for x in runs])
    ulim = np.array([[x.plant.u_min, x.plant.u_max] for x in runs])
    return key, (key.kind(), stack["pp"], stack["mp"], stack["cp"], stack["dp"], stack["sp"],
                 stack["ref"], x0, r.T, r.N, r.substeps, stack["noise"], ulim,
                 stack["met_par"], stack["fp"], stack["pp_load"])


def _both(runs):
    """(trajectories, metrics) of the runs interpreted, then compiled; None interpreted
    where Python refused the arithmetic (the tier then runs the compiled law)."""
    key, args = _arguments(runs)
    out = []
    for fn in (builtin_laws()["run_lanes"], kernel(key, mode="generic")):
        traj = np.full((len(runs), E.N_COL, runs[0].N + 1), 7.0)
        met = np.full((len(runs), E.N_MET), 7.0)
        try:
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore")
                fn(*args, traj, met)
        except (ArithmeticError, ValueError):
            out.append(None)
            continue
        out.append((traj, met))
    return out


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal as bit patterns, but for NaN's payload (any NaN equals any NaN)."""
    nan = np.isnan(a)
    return bool(np.array_equal(nan, np.isnan(b))
                and np.array_equal(a[~nan].view(np.uint64), b[~nan].view(np.uint64)))


@pytest.mark.parametrize("name", CLOSED_LOOP)
def test_every_shipped_scenario_gives_the_same_bits_both_ways(name):
    interpreted, compiled = _both([load_scenario(name).run()])
    assert interpreted is not None, "a shipped scenario fell back to the compiled law"
    assert _same_bits(interpreted[0], compiled[0])
    assert _same_bits(interpreted[1], compiled[1])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=cases())
def test_random_closed_loops_give_the_same_bits_both_ways(case):
    """Every plant type, law, gain, model error, reference, sensor chain and fault schedule
    (the safety suite's strategy): interpreted and compiled, the same bits."""
    try:
        run = S.prepare(case.plant, case.controller, case.reference, **case.options())
    except ParameterError:  # refused before it starts: nothing to compare
        return
    interpreted, compiled = _both([run])
    if interpreted is None:  # Python refused: the tier runs the compiled law instead
        return
    assert _same_bits(interpreted[0], compiled[0]), repr(case)
    assert _same_bits(interpreted[1], compiled[1]), repr(case)


def test_a_batch_of_lanes_gives_the_same_bits_both_ways():
    """Four lanes of one key with other masses, gains and sensor seeds: the lane loops."""
    sc = load_scenario("reproduce-noisy-sensor-filtered")
    runs = []
    for i, (m, kp) in enumerate([(10.0, 4e4), (8.0, 3e4), (12.0, 5e4), (9.0, 2e4)]):
        r = sc.with_values({"plant.mass": m, "controller.KP": kp, "sensor.seed": i,
                            "simulation.duration": 2.0}).run()
        runs.append(r)
    interpreted, compiled = _both(runs)
    assert _same_bits(interpreted[0], compiled[0])
    assert _same_bits(interpreted[1], compiled[1])


def test_a_deliberately_different_law_is_caught():
    """The comparison can fail: the interpreted namespace with EPSMC's coupling off by one
    ulp gives other bits (so equal bits above mean the same engine)."""
    run = load_scenario("pma-tracking").with_values({"simulation.duration": 0.5}).run()
    key, args = _arguments([run])
    ns = dict(builtin_laws())
    import proxsmc.engine.pyloop as P

    law = ns[EPSMC_LAW]

    def off_by_an_ulp(*a):
        return np.nextafter(law(*a), np.inf)

    ns2 = P.python_laws()
    ns2[EPSMC_LAW] = off_by_an_ulp
    traj = np.empty((1, E.N_COL, run.N + 1))
    met = np.empty((1, E.N_MET))
    ns2["run_lanes"](*args, traj, met)
    ref = np.empty_like(traj)
    kernel(key, mode="generic")(*args, ref, np.empty_like(met))
    assert not _same_bits(traj, ref)


# -- the policy ------------------------------------------------------------------------------
@pytest.fixture
def auto(monkeypatch, tmp_path):
    """``auto`` with an empty state and a cache folder of its own."""
    monkeypatch.setattr(tier, "MODE", "auto")
    monkeypatch.setattr(tier, "_state", dict(tier._state, spent=0.0, compiled_runs=0,
                                             interpreted_runs=0, fallbacks=0))
    monkeypatch.setattr(tier._jit, "CACHE_DIR", str(tmp_path))
    return tmp_path


def test_auto_interprets_small_calls_and_compiles_big_ones(auto):
    assert not tier.choose("k", "exact", lanes=1, N=10_000, nsub=1)  # ~3 s interpreted
    assert tier.choose("k", "exact", lanes=100, N=10_000, nsub=1)  # ~300 s: compile
    assert tier.choose("k", "radau", lanes=1, N=10_000, nsub=4)  # Radau interpreted is slow
    # ~12 s interpreted: beyond a specialized kernel's compile, within the generic one's
    assert tier.choose("k", "exact", lanes=4, N=10_000, nsub=1)
    assert not tier.choose("k", "exact", lanes=4, N=10_000, nsub=1, many=True)


def test_auto_compiles_once_the_interpreted_budget_is_spent(auto):
    tier._state["spent"] = tier.BUDGET_S - 0.1
    assert tier.choose("k", "exact", lanes=1, N=10_000, nsub=1)
    tier._state["spent"] = 0.0
    assert not tier.choose("k", "exact", lanes=1, N=10_000, nsub=1)


def test_auto_takes_a_built_kernel_and_a_heavy_job_compiles(auto):
    assert not tier.choose("k", "exact", lanes=1, N=100, nsub=1)
    tier._mark_built("k")
    assert (auto / "built" / "k").exists()
    assert tier.choose("k", "exact", lanes=1, N=100, nsub=1)
    with tier.heavy():
        assert tier.choose("other", "exact", lanes=1, N=100, nsub=1)
    assert not tier.choose("other", "exact", lanes=1, N=100, nsub=1)


def test_python_refusing_the_arithmetic_falls_back_to_the_compiled_law(auto, monkeypatch):
    run = load_scenario("msd-tracking").with_values({"simulation.duration": 0.2}).run()
    key, args = _arguments([run])
    ns = builtin_laws()

    def refuses(*a):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setitem(ns, "run_lanes", refuses)
    built = []

    def compiled(announce):
        built.append(True)
        return kernel(key, mode="generic"), "generic"

    fn = tier.runner("generic-test", "exact", 1, run.N, run.substeps, compiled)
    traj = np.empty((1, E.N_COL, run.N + 1))
    met = np.empty((1, E.N_MET))
    fn(*args, traj, met)
    ref = np.empty_like(traj)
    kernel(key, mode="generic")(*args, ref, np.empty_like(met))
    assert built and tier.state()["fallbacks"] == 1 and _same_bits(traj, ref)


# -- what a new user meets ----------------------------------------------------------------------
def _cli(cache: Path, *argv, engine="auto"):
    env = dict(os.environ, PROXSMC_CACHE_DIR=str(cache), PROXSMC_ENGINE=engine,
               PROXSMC_KERNELS="auto", MPLBACKEND="Agg")  # as a user meets it
    code = "from proxsmc.cli import main; raise SystemExit(main())"
    return subprocess.run([sys.executable, "-c", code, *argv], env=env, capture_output=True,
                          text=True, timeout=600)


def test_a_first_simulate_compiles_nothing_and_a_compile_says_so_once(tmp_path):
    cache = tmp_path / "cache"
    argv = ("simulate", "msd-tracking", "--json")
    first = _cli(cache, *argv)
    assert first.returncode == 0, first.stderr
    assert "compiling" not in first.stderr
    assert not list(cache.rglob("*.nbi")), "the interpreted first start compiled something"
    compiled = _cli(cache, *argv, engine="compiled")
    assert compiled.returncode == 0, compiled.stderr
    assert "compiling the msd/epsmc kernel (first start only)..." in compiled.stderr
    # the integrator choice's compiled helper (seconds on an empty cache) says so too
    assert "compiling the msd integrator choice's Jacobians (first start only)..." in \
        compiled.stderr
    again = _cli(cache, *argv, engine="compiled")
    assert again.returncode == 0 and "compiling" not in again.stderr
    assert json.loads(first.stdout) == json.loads(compiled.stdout) == json.loads(again.stdout)
    # the cache now holds the built kernel: auto takes it
    auto = _cli(cache, *argv)
    assert auto.returncode == 0 and "compiling" not in auto.stderr
    assert json.loads(auto.stdout) == json.loads(first.stdout)
