"""Fault injection (table ``[faults]``): every fault against every controller on the PMA.

The fault matrix runs each fault kind (and all of them at once) against each law and each
invalid-measurement policy on PMA tracking, and asserts that the run completes, that every
guard holds at every sample (:func:`safety_cases.check_run`), that the ``faults`` column
logs exactly when each fault was active, that nothing changes before the fault starts, and
that the fault does what its name says (checked from the logged signals).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from reliability import FIGURES, reliability_session  # noqa: F401
from safety_cases import PMA_GAINS, check_run, record_and_assert
from scipy.integrate import solve_ivp

from proxsmc import PMA, Sensor, Sine, load_scenario, simulate
from proxsmc.faults import FAULT_BITS, FAULT_KINDS, Faults, fault_names

pytestmark = pytest.mark.filterwarnings("ignore::proxsmc.RangeWarning")

T = 1e-3
DURATION = 0.6
START, SPAN = 0.2, 0.2
WINDOW = {"start": START, "duration": SPAN}
FAULTS = {
    "noise_burst": dict(WINDOW, std_q=2e-4, std_qdot=0.02),
    "spikes": dict(WINDOW, magnitude=0.03, rate=50.0),  # some leave the 0..60 mm range
    "dropout": dict(WINDOW, probability=0.5),
    "stuck": dict(WINDOW),
    "delay": dict(WINDOW, samples=5),
    "quantization": dict(WINDOW, step=5e-4),
    "rate_limit": dict(WINDOW, rate=200.0),
    "valve": dict(WINDOW, tau=0.02),
    "load_change": dict(WINDOW, mass=14.0),
}
CASES = {name: {"seed": 7, name: spec} for name, spec in FAULTS.items()}
CASES["all"] = {"seed": 11, **{name: dict(spec, start=START + 0.01 * i)
                               for i, (name, spec) in enumerate(FAULTS.items())}}
assert set(FAULTS) == set(FAULT_KINDS)


def pma_loop(kind, policy):
    plant = PMA.from_preset("reynolds2003", mass=10.0)
    cls, gains = PMA_GAINS[kind]
    ctrl = cls(T=T, model=plant.replace(mass=8.0), on_invalid=policy, **gains)
    return plant, ctrl, Sine(amplitude=0.003, frequency=1.0, offset=0.034)


_CLEAN = {}


def run(kind, policy, table=None):
    plant, ctrl, ref = pma_loop(kind, policy)
    opts = dict(duration=DURATION, q0=0.034, sensor=Sensor())
    if table is None:
        key = (kind, policy)
        if key not in _CLEAN:
            _CLEAN[key] = simulate(plant, ctrl, ref, **opts)
        return plant, ctrl, _CLEAN[key]
    return plant, ctrl, simulate(plant, ctrl, ref, faults=Faults.from_table(table, plant),
                                 **opts)


def active(res, name):
    return (res["faults"].astype(np.int64) & FAULT_BITS[name]) != 0


# -- what each fault does, read from the logged signals (no sensor noise in these runs) --
def check_noise_burst(res, clean, spec, on):
    dev = res["q_meas"] - res["q"]
    assert np.all(dev[~on] == 0.0)
    assert 0.7 * spec["std_q"] < np.std(dev[on]) < 1.3 * spec["std_q"]
    dv = res["qdot_meas"] - res["qdot"]
    assert 0.7 * spec["std_qdot"] < np.std(dv[on]) < 1.3 * spec["std_qdot"]


def check_spikes(res, clean, spec, on):
    dev = np.abs(res["q_meas"] - res["q"])
    hit = dev > 0
    assert hit.any() and not np.any(hit & ~on)
    assert np.allclose(dev[hit], spec["magnitude"], rtol=1e-9)
    assert np.all(res["invalid"][hit & (res["q_meas"] > 0.06)] == 1.0)  # outside 0..60 mm


def check_dropout(res, clean, spec, on):
    lost = np.isnan(res["q_meas"])
    assert not np.any(lost & ~on)
    assert 0.3 < lost[on].mean() < 0.7  # probability 0.5 over ~200 samples
    assert np.all(res["invalid"][lost] == 1.0)
    assert res.metrics["invalid_samples"] >= lost.sum()


def check_stuck(res, clean, spec, on):
    k = np.flatnonzero(on)
    assert np.all(res["q_meas"][k] == res["q"][k[0]])
    assert np.all(res["qdot_meas"][k] == res["qdot"][k[0]])
    assert np.all(res["q_meas"][~on] == res["q"][~on])


def check_delay(res, clean, spec, on):
    n = spec["samples"]
    k = np.flatnonzero(on)
    assert np.all(res["q_meas"][k] == res["q"][k - n])
    assert np.all(res["qdot_meas"][k] == res["qdot"][k - n])
    assert np.all(res["q_meas"][~on] == res["q"][~on])


def check_quantization(res, clean, spec, on):
    step = spec["step"]
    qm = res["q_meas"][on]
    assert np.allclose(qm / step, np.round(qm / step), rtol=0, atol=1e-9)
    assert np.all(np.abs(qm - res["q"][on]) <= 0.5 * step * (1 + 1e-12))
    assert np.all(res["q_meas"][~on] == res["q"][~on])


def check_rate_limit(res, clean, spec, on):
    du = np.abs(np.diff(res["u"]))
    lim = spec["rate"] * T * (1 + 1e-12)
    assert np.all(du[on[1:]] <= lim)
    assert np.any(du[on[1:]] >= 0.999 * spec["rate"] * T)  # the limit did bind


def check_valve(res, clean, spec, on):
    u, up = res["u"], res["u_plant"]
    assert np.all(up[~on] == u[~on])
    k = np.flatnonzero(on)
    expected = u[k - 1] + (up[k - 1] - u[k - 1]) * math.exp(-T / spec["tau"])
    assert np.allclose(up[k], expected, rtol=1e-12, atol=1e-9)
    assert np.any(up[k] != u[k])


def check_load_change(res, clean, spec, on):
    # what the plant does during the window: test_load_change_replayed_by_scipy
    assert np.all(res["q"][:np.flatnonzero(on)[0] + 1] == clean["q"][:np.flatnonzero(on)[0] + 1])
    assert np.max(np.abs(res["q"] - clean["q"])) > 1e-6


SEMANTICS = {name: globals()[f"check_{name}"] for name in FAULTS}


@pytest.mark.parametrize("policy", ["hold", "safe"])
@pytest.mark.parametrize("kind", list(PMA_GAINS))
@pytest.mark.parametrize("fault", list(CASES))
def test_fault_matrix(fault, kind, policy):
    """Fault x controller x policy on PMA tracking: completes, keeps every guard, logs the
    fault's window, changes nothing before it, and the fault acts as named."""
    table = CASES[fault]
    plant, ctrl, clean = run(kind, policy)
    try:
        _, _, res = run(kind, policy, table)
    except Exception:
        FIGURES.add("fault_matrix", escaped_exceptions=1)
        raise
    counts = check_run(plant, ctrl, res.data, res.metrics, table)
    t = res["t"]
    first = min(spec["start"] for name, spec in table.items() if name != "seed")
    before = t < first - 1e-9
    counts["changed_before_start"] = int(sum(
        not np.array_equal(res[c][before], clean[c][before], equal_nan=True)
        for c in res.columns))
    counts["cases"] = 1
    counts["fault_active_samples"] = int(np.sum(res["faults"] != 0))
    record_and_assert(FIGURES, "fault_matrix", counts, f"{fault} x {kind} ({policy})")
    assert counts["changed_before_start"] == 0
    assert not res.metrics["diverged"]
    for name, spec in table.items():
        if name == "seed":
            continue
        on = active(res, name)
        assert on.any()
        if fault != "all":
            SEMANTICS[name](res, clean, spec, on)
    assert any(not np.array_equal(res[c], clean[c], equal_nan=True)
               for c in ("q", "u", "q_meas", "qdot_meas", "u_plant")), "the fault did nothing"


def test_load_change_replayed_by_scipy():
    """During a load change the plant integrates with the changed mass, and with its own
    mass again afterwards: scipy's Radau replays the logged held inputs one interval at a
    time with the mass chosen per interval and lands on the simulated positions."""
    plant, ctrl, ref = pma_loop("epsmc", "hold")
    table = {"load_change": dict(WINDOW, mass=14.0)}
    res = simulate(plant, ctrl, ref, duration=DURATION, q0=0.034,
                   faults=Faults.from_table(table, plant))
    on = active(res, "load_change")
    loaded = plant.replace(mass=14.0)
    t, u = res["t"], res["u"]
    x = np.array([res["q"][0], res["qdot"][0]])
    err = 0.0
    for k in range(len(t) - 1):
        def rhs(s, y, uk=u[k], p=loaded if on[k] else plant):
            f, b = p.fb(y[0], y[1], s)
            return [y[1], f + b * uk]

        x = solve_ivp(rhs, (t[k], t[k + 1]), x, method="Radau", rtol=1e-10, atol=1e-13).y[:, -1]
        err = max(err, abs(x[0] - res["q"][k + 1]))
    FIGURES.peak("fault_matrix", load_change_replay_error_m=err)
    assert err < 1e-8, err  # m; the motion is ~3 mm


def test_whole_run_load_change_is_the_heavier_plant():
    """A load change from t = 0 to the end is exactly a run of the plant with that mass."""
    plant, ctrl, ref = pma_loop("epsmc", "hold")
    faults = Faults.from_table({"load_change": {"start": 0.0, "mass": 14.0}}, plant)
    opts = dict(duration=DURATION, q0=0.034, substeps=3)
    a = simulate(plant, ctrl, ref, faults=faults, **opts)
    b = simulate(plant.replace(mass=14.0), ctrl, ref, **opts)
    for c in a.columns:
        if c != "faults":
            assert np.array_equal(a[c], b[c], equal_nan=True), c
    assert np.all(a["faults"] == FAULT_BITS["load_change"])


def test_fault_log_names():
    """The ``faults`` column is a bit mask; ``fault_names`` decodes it."""
    assert fault_names(0) == []
    assert fault_names(FAULT_BITS["stuck"] | FAULT_BITS["valve"]) == ["stuck", "valve"]
    assert fault_names(sum(FAULT_BITS.values())) == list(FAULT_KINDS)


def test_faults_table_in_a_scenario_file(tmp_path):
    """``[faults]`` in a TOML scenario: loads, simulates with the faults, and the resolved
    scenario (``scenario.toml`` of the CLI) loads back to the same run, bit for bit."""
    text = (load_scenario("pma-tracking").with_values({"simulation.duration": 0.5})
            .to_toml())
    text += """
[faults]
seed = 3
noise_burst = { start = 0.05, duration = 0.05, std_q = 1e-4, std_qdot = 0.01 }
spikes = { start = 0.1, duration = 0.1, magnitude = 0.005, rate = 50.0 }
dropout = { start = 0.15, duration = 0.02, probability = 1.0 }
stuck = { start = 0.2, duration = 0.03 }
delay = { start = 0.25, duration = 0.05, samples = 3 }
quantization = { start = 0.0, step = 1e-5 }
rate_limit = { start = 0.3, rate = 2000.0 }
valve = { start = 0.35, tau = 0.02 }
load_change = { start = 0.4, duration = 0.05, mass = 12.0 }
"""
    path = tmp_path / "faulty.toml"
    path.write_text(text)
    sc = load_scenario(path)
    res = simulate(sc)
    mask = res["faults"].astype(np.int64)
    for name in FAULT_KINDS:
        assert np.any(mask & FAULT_BITS[name]), name
    assert res.metrics["invalid_samples"] >= 20  # the 20 ms dropout at 1 kHz
    again = tmp_path / "resolved.toml"
    again.write_text(sc.to_toml())
    res2 = simulate(load_scenario(again))
    for c in res.columns:
        assert np.array_equal(res[c], res2[c], equal_nan=True), c
    FIGURES.add("fault_matrix", scenario_file_cases=1)


def test_window_covers_duration_over_T_samples():
    """A 50 ms dropout at 1 kHz refuses 50 samples (k = 800..849), not 51."""
    plant, ctrl, ref = pma_loop("epsmc", "hold")
    faults = Faults.from_table({"dropout": {"start": 0.8, "duration": 0.05}}, plant)
    res = simulate(plant, ctrl, ref, duration=1.0, q0=0.034, faults=faults)
    assert np.sum(active(res, "dropout")) == 50
    assert res.metrics["invalid_samples"] == 50
