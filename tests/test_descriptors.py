"""The estimators, velocity estimators and fault kinds are each declared once, on a
descriptor class; the registries, the scenario keys and the compiled tables are built from
the descriptors, and a wrong descriptor is refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

import proxsmc
from proxsmc import faults as F
from proxsmc.controllers import ModelBased
from proxsmc.controllers.base import check_estimators
from proxsmc.engine import controllers as L
from proxsmc.engine import record as E
from proxsmc.estimators import ESTIMATOR_CLASSES, ESTIMATOR_KEYS, ESTIMATORS, Estimator
from proxsmc.params import ParameterError, field_specs
from proxsmc.sensors import VELOCITY_ESTIMATORS, Sensor


# -- estimators ----------------------------------------------------------------------------
def test_the_estimator_registries_are_the_descriptors():
    assert ESTIMATORS == {n: c.code for n, c in ESTIMATOR_CLASSES.items()}
    assert ESTIMATORS == {"model": L.EST_MODEL, "tde": L.EST_TDE, "rbf": L.EST_RBF}
    assert ESTIMATOR_KEYS == {n: c.keys for n, c in ESTIMATOR_CLASSES.items() if c.keys}
    assert field_specs(ModelBased)["estimator"]["choices"] == tuple(ESTIMATORS)
    # the compiled table: one case per estimator with a law, calling that law
    cases = L._estimator.cases
    assert set(cases) == {c.code for c in ESTIMATOR_CLASSES.values() if c.law is not None}
    for c in ESTIMATOR_CLASSES.values():
        if c.law is not None:
            assert vars(L)[cases[c.code].split("(")[0]] is c.law  # the name it calls
    for c in ESTIMATOR_CLASSES.values():  # every key with its unit
        for k in c.keys:
            assert field_specs(ModelBased)[k]["unit"], k


def test_an_estimator_s_keys_are_refused_with_another_and_its_descriptor_fills_the_vector():
    base = dict(T=1e-3, KP=4e4, KD=400.0, H=5.0, Gamma=20.0)
    with pytest.raises(ParameterError, match="rbf_gain is a parameter of estimator = 'rbf'"):
        proxsmc.EPSMC(**base, estimator="tde", rbf_gain=1.0)
    with pytest.raises(ParameterError, match="estimator = 'rbf' needs rbf_v_max"):
        proxsmc.EPSMC(**base, estimator="rbf", rbf_gain=1.0, rbf_w_max=10.0)
    with pytest.raises(ParameterError, match="tde_cutoff .* Nyquist"):
        proxsmc.EPSMC(**base, estimator="tde", tde_cutoff=600.0)
    plant = proxsmc.PMA.from_preset("reynolds2003", mass=10.0)
    c = proxsmc.EPSMC(**base, estimator="tde", tde_cutoff=100.0, model=plant).to_array()
    assert c[L.X_EST] == L.EST_TDE and c[L.X_CUT] == 100.0 and math.isnan(c[L.X_BBAR])
    r = proxsmc.EPSMC(**base, estimator="rbf", rbf_v_max=0.05, rbf_gain=1e3, rbf_w_max=50.0,
                      model=plant)
    c = r.to_array()
    lo, hi = plant.operating_range()
    assert (c[L.X_NQ], c[L.X_NV], c[L.X_WIDTH], c[L.X_PRIOR]) == (7, 7, 1.0, 1.0)
    assert (c[L.X_QLO], c[L.X_QHI], c[L.X_VMAX]) == (lo, hi, 0.05)
    assert r.to_dict()["rbf_nq"] == 7  # the defaults as the vector has them


def test_a_wrong_estimator_descriptor_is_refused():
    class Typo(Estimator):
        name, code, keys = "typo", 7, ("rbf_gian",)

    with pytest.raises(TypeError, match="rbf_gian"):
        check_estimators({**ESTIMATOR_CLASSES, "typo": Typo})

    class Clash(Estimator):
        name, code = "clash", L.EST_TDE

    with pytest.raises(TypeError, match="collide"):
        check_estimators({**ESTIMATOR_CLASSES, "clash": Clash})

    class NotOwn(Estimator):
        name, code, keys, required = "not-own", 8, ("b_bar",), ("rbf_gain",)

    with pytest.raises(TypeError, match="its own"):
        check_estimators({"not-own": NotOwn})
    check_estimators(ESTIMATOR_CLASSES)  # proxsmc's own pass


# -- velocity estimators -------------------------------------------------------------------
def test_the_velocity_choices_and_keys_are_the_descriptors():
    assert field_specs(Sensor)["velocity"]["choices"] == tuple(VELOCITY_ESTIMATORS)
    assert [c.code for c in VELOCITY_ESTIMATORS.values()] == [0, 1, 2, 3]
    for c in VELOCITY_ESTIMATORS.values():
        assert set(c.required) | set(c.defaults) <= set(c.keys)
        for k in c.keys:
            assert field_specs(Sensor)[k]["unit"], k
    with pytest.raises(ParameterError, match="L is a parameter of velocity = 'levant'"):
        Sensor(velocity="filtered", cutoff=50.0, L=3.0)
    with pytest.raises(ParameterError, match="velocity = 'filtered' needs cutoff"):
        Sensor(velocity="filtered")
    assert Sensor(velocity="filtered", cutoff=50.0).order == 2  # the descriptor's default
    with pytest.raises(ParameterError, match="Nyquist"):
        Sensor(velocity="filtered", cutoff=600.0).to_array(1e-3)


@pytest.mark.parametrize("order", [1, 2])
def test_the_filtered_estimator_s_vector_and_lag_against_scipy(order):
    """The descriptor's vector is scipy's Butterworth through the bilinear rule (prewarped)
    and its lag is half a sample (the difference) plus the filter's DC group delay."""
    T, fc = 1e-3, 40.0
    s = Sensor(velocity="filtered", cutoff=fc, order=order)
    sp = s.to_array(T)
    warped = 2.0 / T * math.tan(math.pi * fc * T)
    b, a = signal.bilinear(*signal.butter(order, warped, analog=True), fs=1.0 / T)
    b, a = np.pad(b, (0, 3 - len(b))), np.pad(a, (0, 3 - len(a)))
    assert np.allclose(sp[:3], b / a[0], rtol=1e-12, atol=1e-15)
    assert np.allclose(sp[3:5], a[1:3] / a[0], rtol=1e-12, atol=1e-15)
    w, gd = signal.group_delay((b, a), w=[1e-6], fs=1.0 / T)
    assert s.lag(T) == pytest.approx(T * 0.5 + gd[0] * T, rel=1e-6)
    assert Sensor(velocity="difference").lag(T) == 0.5 * T
    assert Sensor(velocity="true").lag(T) == 0.0


# -- faults ----------------------------------------------------------------------------------
def test_the_fault_keys_and_vector_are_the_descriptors():
    assert list(F._KINDS) == [k for k in E.FAULT_KINDS if k != "load_change"]
    plant = proxsmc.PMA.from_preset("reynolds2003", mass=10.0)
    table = {"delay": {"start": 0.1, "samples": 3}, "valve": {"start": 0.2, "tau": 0.02},
             "quantization": {"start": 0.0, "step": 1e-5}, "rate_limit": {"start": 0.3,
                                                                       "rate": 2000.0}}
    fp = F.Faults.from_table(table, plant).vector()
    for name, item in table.items():
        cls = F._KINDS[name]
        assert fp[2 * cls.index] == item["start"] and fp[2 * cls.index + 1] == math.inf
        field, at = cls.slot
        assert fp[at] == item[field]
    assert fp[E.FP_DELAY_N] == 3 and fp[E.FP_VALVE_TAU] == 0.02
    with pytest.raises(proxsmc.ScenarioError, match="unknown key 'dropuot'.*dropout"):
        F.Faults.from_table({"dropuot": {"start": 0.0}}, plant)


def test_a_wrong_fault_descriptor_is_refused():
    class Misplaced(F.Stuck):
        index = E.F_DELAY

    with pytest.raises(TypeError, match="index"):
        F.check_kinds({**F._KINDS, "stuck": Misplaced})

    class OutOfVector(F.Valve):
        slot = ("tau", 0)

    with pytest.raises(TypeError, match="slot"):
        F.check_kinds({**F._KINDS, "valve": OutOfVector})
