"""Experiment 5 of ``proxsmc reproduce``: beyond the paper (model-free PSMC, super-twisting,
velocity from position), every variant on equal terms.

Cases (shipped scenario files): the model load -20 % and +20 % of experiment 3
(``reproduce-robustness-light-model`` / ``-heavy-model``), -30 % with a 1 m/s^2 sine
disturbance (``reproduce-modelfree-heavy-error``), and a noisy position sensor with the
velocity estimated from it (``reproduce-noisy-sensor-filtered`` / ``-levant``).

Gains policy: every law keeps the gains of experiment 2 (``reproduce-safety-<law>``), as in
experiment 3; the estimator variants of EPSMC keep EPSMC's gains and add only their
estimator's keys (:data:`ESTIMATOR_KEYS`); super-twisting has no safety scenario and takes
the issue's gains ``H = 20, k1 = 20, k2 = 400`` (:data:`STSMC_GAINS`) in both
discretizations, the implicit one also with its perturbation estimate low-passed
(``p_cutoff``, :data:`STSMC_P_CUTOFF`, for the noisy cases).  The sensor of a case applies to
every controller.

A second table measures the velocity estimators alone: the paper's EPSMC with the shipped
gains of ``pma-tracking`` and 2 um position noise, velocity by difference, filter or Levant
(``reproduce-noisy-sensor-*``, their own controllers).
"""

from __future__ import annotations

from ..scenario import load_scenario
from .records import Experiment, _controller_tables, _record, _shorten

__all__ = ["VARIANTS", "MODELFREE_CASES", "VELOCITY_CASES", "ESTIMATOR_KEYS", "STSMC_GAINS",
           "STSMC_P_CUTOFF", "run_modelfree", "VARIANT_LABELS"]

MODELFREE_CASES = {
    "light-model": ("reproduce-robustness-light-model", "model load -20 % (8 kg)"),
    "heavy-model": ("reproduce-robustness-heavy-model", "model load +20 % (12 kg)"),
    "heavy-error": ("reproduce-modelfree-heavy-error", "model load -30 % (7 kg), d = 1 m/s^2 "
                                                       "sine at 1.7 Hz"),
    "noisy-filtered": ("reproduce-noisy-sensor-filtered", "2 um position noise, filtered "
                                                          "velocity (10 Hz, order 1)"),
    "noisy-levant": ("reproduce-noisy-sensor-levant", "2 um position noise, Levant velocity "
                                                      "(L = 0.03 m/s^2)"),
}
VELOCITY_CASES = {"difference": "backward difference", "filtered": "filtered (10 Hz, order 1)",
                  "levant": "Levant (L = 0.03 m/s^2)"}
ESTIMATOR_KEYS = {"tde": {"estimator": "tde", "tde_cutoff": 100.0},
                  "rbf": {"estimator": "rbf", "rbf_v_max": 0.02, "rbf_gain": 1e4,
                          "rbf_w_max": 50.0}}
STSMC_GAINS = {"H": 20.0, "k1": 20.0, "k2": 400.0}
STSMC_P_CUTOFF = 3.0  # Hz, the implicit stsmc's estimate low-pass of docs/model-free.md
# variant -> (law of experiment 2 whose gains it takes, extra keys)
VARIANTS = {
    "epsmc": ("epsmc", {}),
    "epsmc-tde": ("epsmc", ESTIMATOR_KEYS["tde"]),
    "epsmc-rbf": ("epsmc", ESTIMATOR_KEYS["rbf"]),
    "psmc": ("psmc", {}),
    "smc": ("smc", {}),
    "smc-bl": ("smc-bl", {}),
    "stsmc-implicit": (None, {"type": "stsmc", **STSMC_GAINS, "discretization": "implicit"}),
    "stsmc-implicit-lp": (None, {"type": "stsmc", **STSMC_GAINS, "discretization": "implicit",
                                 "p_cutoff": STSMC_P_CUTOFF}),
    "stsmc-explicit": (None, {"type": "stsmc", **STSMC_GAINS, "discretization": "explicit"}),
}
VARIANT_LABELS = {"epsmc": "EPSMC, model", "epsmc-tde": "EPSMC, TDE", "epsmc-rbf": "EPSMC, RBF",
                  "psmc": "PSMC (Kikuuwe)", "smc": "SMC", "smc-bl": "SMC, boundary layer",
                  "stsmc-implicit": "STSMC, implicit",
                  "stsmc-implicit-lp": f"STSMC, implicit, p_cutoff {STSMC_P_CUTOFF:g} Hz",
                  "stsmc-explicit": "STSMC, explicit"}


def _controller_table(variant: str, tables: dict, T: float) -> dict:
    law, extra = VARIANTS[variant]
    if law is None:
        return {"T": T, **extra}
    return {**tables[law], **extra}


def run_modelfree(quick: bool, say) -> Experiment:
    ex = Experiment("modelfree", "Beyond the paper: model-free PSMC, super-twisting, velocity "
                                 "from position")
    tables = _controller_tables()
    for case, (name, label) in MODELFREE_CASES.items():
        base = _shorten(load_scenario(name), "robustness", quick)
        for v in VARIANTS:
            say(f"modelfree: {case}, {v}")
            t = _controller_table(v, tables, base.run().T)
            kind = t.pop("type")
            sc = base.with_controller(kind, **t)
            ex.records.append(_record("modelfree", case, sc, f"{name} ({VARIANT_LABELS[v]})",
                                      label=v))
        ex.info[case] = label
    for vel in VELOCITY_CASES:
        name = f"reproduce-noisy-sensor-{vel}"
        say(f"modelfree: velocity from position, {vel}")
        sc = _shorten(load_scenario(name), "robustness", quick)
        rec = _record("modelfree", f"velocity-{vel}", sc, name, label="epsmc")
        rec.extra["velocity_lag_s"] = sc.run().sensor.lag(sc.run().T)
        ex.records.append(rec)
    return ex
