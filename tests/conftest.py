"""Shared fixtures: one tuned closed loop per built-in plant, with its references; the
suite's runs on the generic kernel (see below).

``loop`` (parametrized over every built-in plant) gives the plant, nominal and
aggressive (saturating) gains for EPSMC and PSMC, and references inside the plant's
operating range; ``ref_name`` parametrizes over the reference kinds.
"""

from __future__ import annotations

import os
from types import SimpleNamespace

# The suite runs every plant, law, estimator and feature: its runs, here and in the
# commands it starts, share the generic kernel (compiled once), as proxsmc reproduce's do.
# The tests of the specialized kernels and of a user's first start ask for them (and a
# component registered at run time always gets its own).
os.environ.setdefault("PROXSMC_KERNELS", "generic")

import pytest

from proxsmc import (
    PMA,
    Constant,
    MagLev,
    MassSpringDamper,
    MinJerk,
    Multisine,
    Pendulum,
    Sine,
    Step,
)

PLANT_NAMES = ("pma", "pendulum", "maglev", "msd")
REF_NAMES = ("sine", "step", "step_rise", "constant_far", "min_jerk", "multisine")


def _refs(lo, hi, f=1.0):
    """References between positions lo and hi (the constant starts from ``q0_far``)."""
    mid, amp = 0.5 * (lo + hi), 0.5 * (hi - lo)
    return {
        "sine": Sine(amplitude=amp, frequency=f, offset=mid),
        "step": Step(initial=mid - 0.5 * amp, final=mid + 0.5 * amp, time=0.05),
        "step_rise": Step(initial=mid - 0.5 * amp, final=mid + 0.5 * amp, time=0.05,
                          rise_time=0.1),
        "constant_far": Constant(value=hi),
        "min_jerk": MinJerk(start=lo, end=hi, t_start=0.02, duration=0.2),
        "multisine": Multisine(amplitudes=[0.5 * amp, 0.3 * amp, 0.2 * amp],
                               frequencies=[0.5, 2.0, 5.0], phases=[0.0, 1.0, 2.0],
                               offset=mid),
    }


def make_loop(name):
    if name == "pma":
        plant = PMA.from_preset("reynolds2003", mass=10.0)
        e = dict(KP=4e4, KD=400.0, H=5.0, Gamma=20.0)
        p = dict(KP=4e4, KI=2e5, KD=400.0, H=0.05, F=20.0)
        e_sat, p_sat = dict(e, Gamma=2000.0), dict(p, F=2000.0)
        refs, q0_far = _refs(0.032, 0.037), 0.031
    elif name == "pendulum":
        plant = Pendulum()
        e = dict(KP=400.0, KD=40.0, H=5.0, Gamma=30.0)
        p = dict(KP=400.0, KI=1000.0, KD=40.0, H=0.05, F=30.0)
        e_sat, p_sat = dict(e, Gamma=3000.0), dict(p, F=3000.0)
        refs, q0_far = _refs(-0.3, 1.0), -1.0
    elif name == "maglev":
        plant = MagLev()
        e = dict(KP=1e4, KD=200.0, H=10.0, Gamma=20.0)
        p = dict(KP=1e4, KI=5e4, KD=200.0, H=0.05, F=20.0)
        e_sat = dict(KP=1e5, KD=600.0, H=10.0, Gamma=2000.0)
        p_sat = dict(KP=1e5, KI=5e4, KD=600.0, H=0.05, F=2000.0)
        refs, q0_far = _refs(0.009, 0.014), 0.006
    elif name == "msd":
        plant = MassSpringDamper()
        e = dict(KP=400.0, KD=40.0, H=5.0, Gamma=20.0)
        p = dict(KP=400.0, KI=1000.0, KD=40.0, H=0.05, F=20.0)
        e_sat, p_sat = dict(e, Gamma=2000.0), dict(p, F=2000.0)
        refs, q0_far = _refs(-0.2, 0.3), -0.5
    else:
        raise KeyError(name)
    return SimpleNamespace(name=name, plant=plant, epsmc=e, psmc=p, epsmc_sat=e_sat,
                           psmc_sat=p_sat, refs=refs, q0_far=q0_far)


@pytest.fixture(params=PLANT_NAMES)
def loop(request):
    return make_loop(request.param)


@pytest.fixture(params=REF_NAMES)
def ref_name(request):
    return request.param
