"""The specialized lockstep kernels: which kernel a run gets, what it compiles in, and that
one kernel gives the same bits for a run alone and among others."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import proxsmc
from proxsmc.batch.kernel import simulate_runs
from proxsmc.batch.plan import scenario_with
from proxsmc.engine import integrate, lockstep
from proxsmc.engine.specialize import KernelKey, module_for
from proxsmc.simulate import execute, kernel_key


def _run(name, **values):
    return scenario_with(proxsmc.load_scenario(name), {"simulation.duration": 0.05,
                                                       **values}).run()


def test_key_follows_the_run():
    plain = _run("pma-tracking")
    k = kernel_key(plain, plain.arrays()["noise"])
    assert (k.ptype, k.mtype, k.method, k.noise, k.faults) == (0, 0, integrate.EXACT, False,
                                                                False)
    noisy = _run("pma-tracking", **{"sensor.noise_q": 1e-5})
    assert kernel_key(noisy, noisy.arrays()["noise"]).noise
    faulty = _run("pma-tracking", **{"faults.delay.start": 0.01, "faults.delay.samples": 2})
    assert kernel_key(faulty, faulty.arrays()["noise"]).faults
    stiff = _run("pma-tracking", **{"plant.mass": 0.2, "reference.offset": 0.040,
                                    "reference.amplitude": 0.001})
    assert kernel_key(stiff, stiff.arrays()["noise"]).method == integrate.EXACT
    assert k.est == 0  # the model's f_hat: no estimator compiled in
    tde = _run("pma-tracking", **{"controller.estimator": "tde"})
    assert kernel_key(tde, tde.arrays()["noise"]).est == 1
    valve = _run("pma-tracking", **{"plant.mass": 0.2, "reference.offset": 0.040,
                                    "reference.amplitude": 0.001, "faults.valve.start": 0.0,
                                    "faults.valve.duration": 0.5, "faults.valve.tau": 0.005})
    assert kernel_key(valve, valve.arrays()["noise"]).method == integrate.EXACT
    for name in ("radau", "rk4"):
        forced = _run("pma-tracking", **{"simulation.integrator": name})
        assert forced.integrator == name


def test_a_specialized_module_is_the_template_with_its_key_as_constants():
    """No text is generated: the kernel module is lockstep.py copied byte for byte; its
    constants come from the key recorded under its module name."""
    key = KernelKey(ptype=1, mtype=1, ctype=2, dtype=0, method=integrate.RK4, vel=1,
                    noise=False, faults=False, est=1)
    mod = module_for(key)
    assert Path(mod.__file__).read_bytes() == Path(lockstep.__file__).read_bytes()
    assert (mod.GENERIC, mod.PTYPE, mod.MTYPE, mod.CTYPE, mod.DTYPE, mod.METHOD, mod.VEL,
            mod.NOISE, mod.FAULTS, mod.EST) == (False, 1, 1, 2, 0, integrate.RK4, 1, False,
                                                False, 1)
    assert lockstep.GENERIC and lockstep.EST == -1  # the template itself: the generic kernel
    assert module_for(key) is mod  # imported once per process


@pytest.mark.filterwarnings("ignore::proxsmc.RangeWarning")
def test_runs_together_equal_runs_alone_bit_for_bit():
    """Mixed kernels and substep counts in one call: each run's trajectory and metrics are
    those of the same run simulated alone, exactly."""
    runs = [_run("pma-tracking", **{"plant.mass": m}) for m in (8.0, 9.5, 12.0)]
    runs += [_run("pma-tracking", **{"plant.mass": 10.0, "disturbance.type": "sine",
                                     "disturbance.amplitude": a, "disturbance.frequency": 2.0})
             for a in (0.5, 1.5)]
    runs += [_run("pendulum-tracking"), _run("msd-tracking"),
             _run("msd-tracking", **{"faults.delay.start": 0.01, "faults.delay.samples": 3})]
    met, trajs = simulate_runs(runs, record=True)
    for r, m, tr in zip(runs, met, trajs, strict=True):
        alone, alone_m = execute(r)
        assert np.array_equal(alone, tr, equal_nan=True)
        assert np.array_equal(alone_m, m, equal_nan=True)


@pytest.mark.filterwarnings("ignore::proxsmc.RangeWarning")
@pytest.mark.parametrize("name,values", [
    # each case a kernel key of its own (a specialized compile, about 10 s): the features
    # are grouped, each at least once: a sine disturbance with the time-delay estimator; the
    # stiff PMA (0.2 kg, many exact substeps) with the RBF network; the pendulum's RK4 with
    # its own law; sensor noise with a delay fault
    ("pma-tracking", {"disturbance.type": "sine", "disturbance.amplitude": 1.0,
                      "disturbance.frequency": 2.0, "controller.estimator": "tde",
                      "controller.tde_cutoff": 50.0}),
    ("pma-tracking", {"plant.mass": 0.2, "reference.offset": 0.040,
                      "reference.amplitude": 0.001, "controller.estimator": "rbf",
                      "controller.rbf_v_max": 0.01, "controller.rbf_gain": 1e4,
                      "controller.rbf_w_max": 50.0}),
    ("pendulum-tracking", {"controller": None}),
    ("msd-tracking", {"sensor.noise_q": 1e-5, "faults.delay.start": 0.01,
                      "faults.delay.samples": 2}),
])
def test_specialized_kernel_equals_the_generic_one_bitwise(name, values):
    """The generic kernel (run-time dispatch, lane-by-lane integrator) and a specialized
    one (constants, the vectorized RK4 loop) are one source: the same bits, several lanes
    with different parameters."""
    from proxsmc.batch.kernel import group_rows, row_of
    from proxsmc.engine import record as E
    from proxsmc.engine.specialize import kernel

    values = {k: v for k, v in values.items() if v is not None}
    runs = [_run(name, **values, **{"controller.Gamma": g}) for g in (5.0, 20.0, 80.0)]
    (g,) = group_rows([row_of(r) for r in runs])
    key, T, N, nsub = g.shape
    out = {}
    for mode in ("generic", "specialized"):
        v = g.vectors
        traj = np.empty((g.size, E.N_COL, N + 1))
        met = np.empty((g.size, E.N_MET))
        kernel(key, mode=mode)(key.kind(), v["pp"], v["mp"], v["cp"], v["dp"], v["sp"], g.ref,
                               v["x0"], T, N, int(nsub), g.noise, v["ulim"], v["met_par"],
                               g.fp, g.pp_load, traj, met)
        out[mode] = (traj, met)
    assert np.array_equal(out["generic"][0], out["specialized"][0], equal_nan=True)
    assert np.array_equal(out["generic"][1], out["specialized"][1], equal_nan=True)


def test_parallel_kernels_are_cached_on_disk(monkeypatch):
    """The kernels a sweep calls must be cacheable: a function numba cannot cache (e.g. one
    calling ``numba.get_num_threads()``, a dynamic global) compiles again in every process
    (a regression that cost ~7 s at each fresh sweep). After a sweep, each kernel it used
    (_run_lanes, which the sweep's threads call block by block) has an index file in the
    cache folder (written only for cacheable functions)."""
    import os
    import warnings

    from proxsmc._jit import DISABLED
    from proxsmc.engine import lockstep, specialize

    if DISABLED:
        pytest.skip("PROXSMC_DISABLE_JIT: nothing is compiled")
    sc = proxsmc.load_scenario("pma-tracking")
    sc = scenario_with(sc, {"simulation.duration": 0.01})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        proxsmc.sweep(sc, vary={"controller.KP": ("uniform", 3e4, 5e4)}, samples=70, seed=0)
        monkeypatch.setattr(specialize, "KERNELS", "specialized")
        proxsmc.sweep(sc, vary={"controller.KP": ("uniform", 3e4, 5e4)}, samples=70, seed=0)
    used = [lockstep._run_lanes] + [  # (and the n-joint kernels' loop, where a test ran one)
        m._run_lanes if isinstance(k, specialize.KernelKey) else m._run
        for k, m in specialize._MODULES.items()]
    for fn in used:
        if not fn.signatures:
            continue
        index = fn._cache._cache_file._index_path
        assert os.path.exists(index), f"{fn.py_func.__module__}.{fn.__name__} is not cached"


def test_auto_specializes_except_small_calls_of_a_job_of_many_kinds(monkeypatch, tmp_path):
    """``auto``: a call gets its key's own kernel (it compiles only what it uses), except a
    call of fewer than SPECIALIZE_LANES runs inside many_kinds() (reproduce, compare, the
    test suite), which gets the generic one; a large call is always specialized.  The choice
    is the same whatever the cache folder holds.  (Which one is a question of compile time
    only: they give the same bits.)"""
    from proxsmc import _jit
    from proxsmc.engine import lockstep, specialize

    monkeypatch.setattr(specialize, "KERNELS", "auto")
    monkeypatch.setattr(specialize, "_MODULES", {})
    keys = [KernelKey(0, 0, c, 0, integrate.EXACT, 0, False, False) for c in range(3)]
    choices = []
    for cache in (tmp_path / "empty", tmp_path / "full"):
        monkeypatch.setattr(_jit, "CACHE_DIR", str(cache))
        monkeypatch.setattr(specialize, "_MANY_KINDS", [0])
        alone = [specialize.kernel(k) for k in keys]
        assert all(fn is not lockstep.run_lanes for fn in alone)
        assert len({id(fn) for fn in alone}) == len(keys)
        with specialize.many_kinds():
            small = [specialize.kernel(k) for k in keys]
            big = specialize.kernel(keys[0], lanes=specialize.SPECIALIZE_LANES)
            assert specialize.kernel(keys[0], parallel=True) is lockstep.run_blocks
        assert small == [lockstep.run_lanes] * len(keys)
        assert big is alone[0]
        choices.append([fn.__module__ for fn in alone + small + [big]])
        monkeypatch.setattr(specialize, "_MODULES", {})
    assert choices[0] == choices[1]  # the second cache held every kernel: the same choice
    monkeypatch.setattr(specialize, "KERNELS", "generic")
    assert specialize.kernel(keys[0]) is lockstep.run_lanes


@pytest.mark.filterwarnings("ignore::proxsmc.RangeWarning")
@pytest.mark.parametrize("mode", ["generic", "specialized"])
def test_blocks_over_threads_equal_one_call_bit_for_bit(mode, monkeypatch):
    """run_blocks (blocks of lanes on a thread pool) gives each run the bits run_lanes gives
    it in one call of all runs, for blocks of several sizes."""
    from proxsmc.batch.kernel import group_rows, row_of
    from proxsmc.engine import lockstep
    from proxsmc.engine import record as E
    from proxsmc.engine.specialize import kernel

    rng = np.random.default_rng(3)
    runs = [_run("pma-tracking", **{"plant.mass": float(m), "controller.KP": float(kp),
                                    "disturbance.type": "sine", "disturbance.amplitude": 1.0,
                                    "disturbance.frequency": 2.0})
            for m, kp in zip(rng.uniform(8.0, 12.0, 37), rng.uniform(1e3, 8e4, 37),
                             strict=True)]
    (g,) = group_rows([row_of(r) for r in runs])
    key, T, N, nsub = g.shape
    v = g.vectors
    args = (key.kind(), v["pp"], v["mp"], v["cp"], v["dp"], v["sp"], g.ref, v["x0"], T, N,
            int(nsub), g.noise, v["ulim"], v["met_par"], g.fp, g.pp_load,
            np.empty((0, N + 1, E.N_COL)))
    one = np.empty((g.size, E.N_MET))
    kernel(key, lanes=g.size, mode=mode)(*args, one)
    fn = kernel(key, parallel=True, lanes=g.size, mode=mode)
    mod = lockstep if mode == "generic" else module_for(key)
    assert fn is mod.run_blocks
    for lanes, blocks in ((lockstep.LANES, lockstep.MIN_BLOCKS), (5, 4), (64, 1)):
        monkeypatch.setattr(mod, "LANES", lanes)
        monkeypatch.setattr(mod, "MIN_BLOCKS", blocks)
        met = np.full((g.size, E.N_MET), -1.0)
        fn(*args, met)
        assert np.array_equal(one, met, equal_nan=True)
