"""Measure the targets of ``proxsmc identify`` (issue 12) on simulated PMA data.

    python benchmarks/identify.py --seeds 40 --json identify.json

1. A PMA whose eight coefficients differ from the reynolds2003 preset by up to 20 %
   (drawn, seeded), 30 s of the designed excitation at 1 kHz, mass known, initial state
   unknown, position noise 2 um: the fit is repeated over ``--seeds`` noise seeds; it
   reports the largest relative errors of the spring/force and damping coefficients, the
   coverage of the 95 % intervals, the validation fit (10 s of another excitation), the
   share of white residuals and the wall time of each fit.
2. The same data from a plant with a 5 ms valve lag (the model lacks it): whiteness and
   warnings.
3. The fitted model as the ``[model]`` of the ``pma-tracking`` EPSMC scenario (the truth as
   the plant) against the true model and the preset: RMS tracking errors.

The data are simulated by proxsmc's open-loop kernel with 16 substeps per period (the fit
uses its own choice, 8), so the fit does not reuse the data's discretization.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from proxsmc import PMA, load_scenario, simulate
from proxsmc.identification import design_excitation, experiment_from_arrays, identify
from proxsmc.identification.model import Model

NAMES = ("K0", "K1", "F0", "F1", "B0i", "B1i", "B0d", "B1d")
SPRING_FORCE = ("K0", "K1", "F0", "F1")
DAMPING = ("B0i", "B1i", "B0d", "B1d")


def truth(seed: int) -> PMA:
    base = PMA.from_preset(mass=10.0)
    rng = np.random.default_rng(seed)
    return base.replace(**{n: getattr(base, n) * (1 + rng.uniform(-0.2, 0.2)) for n in NAMES})


def data(plant, duration, design_seed, noise, noise_seed, tau=0.0):
    t, u = design_excitation("pma", duration, 1e-3, seed=design_seed)
    m = Model(plant)
    dummy = experiment_from_arrays(t, np.linspace(0, 1, len(t)), u)
    q, _, fails = m.simulate(m.theta0, dummy, (plant.static_contraction(u[0]), 0.0), 16, tau)
    assert fails == 0
    q = q + np.random.default_rng(noise_seed).normal(0.0, noise, len(q))
    return experiment_from_arrays(t, q, u, source=f"sim(design {design_seed}, noise "
                                                  f"{noise_seed}, tau {tau})")


def one_fit(plant, seed, noise):
    est = data(plant, 30.0, 0, noise, 1000 + seed)
    val = data(plant, 10.0, 1, noise, 2000 + seed)
    t0 = time.perf_counter()
    res = identify(est, "pma", fix={"mass": 10.0}, validate=[val])
    wall = time.perf_counter() - t0
    rel = {n: float(v / getattr(plant, n) - 1) for n, v in zip(res.free, res.values,
                                                                strict=True)}
    cover = {n: bool(lo <= getattr(plant, n) <= hi) for n, (lo, hi) in res.interval.items()}
    return {"seed": seed, "wall_s": wall, "converged": res.converged, "rel_err": rel,
            "covered": cover, "fit_est": res.records[0].fit_percent,
            "fit_val": res.validation[0].fit_percent,
            "white": res.records[0].whiteness["white"], "warnings": res.warnings}, res


def tracking(plant, fitted):
    """pma-tracking's EPSMC gains and sine, the sine moved inside the truth's reachable
    band (the drawn coefficients move the band: F0, F1 down 18 % put it at 24-32 mm)."""
    sc = load_scenario("pma-tracking")
    tables = {k: dict(v) for k, v in sc.tables.items()}
    tables["plant"] = plant.to_dict()
    lo, hi = plant.reachable_band()
    tables["reference"].update(offset=0.5 * (lo + hi), amplitude=0.3 * (hi - lo))
    tables["simulation"]["q0"] = 0.5 * (lo + hi)
    out = {}
    for label, model in (("true model", plant), ("fitted model", fitted),
                         ("preset (unfitted)", PMA.from_preset(mass=10.0))):
        tables["model"] = model.to_dict()
        out[label] = simulate(load_scenario(tables)).metrics["rmse"]
    out["reference"] = dict(tables["reference"])
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--truth-seed", type=int, default=0)
    ap.add_argument("--noise", type=float, default=2e-6)
    ap.add_argument("--json", help="write the raw results here")
    args = ap.parse_args(argv)
    plant = truth(args.truth_seed)
    base = PMA.from_preset(mass=10.0)
    print(f"truth (seed {args.truth_seed}): " + ", ".join(
        f"{n}={getattr(plant, n):.6g} ({getattr(plant, n) / getattr(base, n) - 1:+.1%})"
        for n in NAMES))
    runs, first = [], None
    for s in range(args.seeds):
        r, res = one_fit(plant, s, args.noise)
        first = first or res
        runs.append(r)
        print(f"seed {s}: {r['wall_s']:.1f} s, max |err| spring/force "
              f"{max(abs(r['rel_err'][n]) for n in SPRING_FORCE):.2e}, damping "
              f"{max(abs(r['rel_err'][n]) for n in DAMPING):.2e}, covered "
              f"{sum(r['covered'].values())}/8, val fit {r['fit_val']:.3f} %", flush=True)
    cov = {n: float(np.mean([r["covered"][n] for r in runs])) for n in NAMES}
    summary = {
        "machine": f"{platform.node()} ({os.cpu_count()} cores, shared)",
        "seeds": args.seeds, "all_converged": all(r["converged"] for r in runs),
        "max_rel_err_spring_force": max(abs(r["rel_err"][n]) for r in runs for n in SPRING_FORCE),
        "max_rel_err_damping": max(abs(r["rel_err"][n]) for r in runs for n in DAMPING),
        "coverage_per_parameter": cov,
        "coverage_all": float(np.mean([v for r in runs for v in r["covered"].values()])),
        "min_fit_validation": min(r["fit_val"] for r in runs),
        "white_share": float(np.mean([r["white"] is True for r in runs])),
        "wall_s": {"median": float(np.median([r["wall_s"] for r in runs])),
                   "max": float(np.max([r["wall_s"] for r in runs]))},
    }
    est = data(plant, 30.0, 0, args.noise, 999, tau=0.005)
    val = data(plant, 10.0, 1, args.noise, 998, tau=0.005)
    lres = identify(est, "pma", fix={"mass": 10.0}, validate=[val])
    lag = {"white": lres.records[0].whiteness["white"],
           "p_value": lres.records[0].whiteness["p_value"],
           "fit_est": lres.records[0].fit_percent, "fit_val": lres.validation[0].fit_percent,
           "max_rel_err": max(abs(v / getattr(plant, n) - 1) for n, v in
                              zip(lres.free, lres.values, strict=True)),
           "warnings": lres.warnings}
    summary["valve_lag_5ms"] = lag
    summary["tracking_rmse"] = tracking(plant, first.plant)
    tr = summary["tracking_rmse"]
    summary["tracking_ratio_fitted_over_true"] = tr["fitted model"] / tr["true model"]
    print(json.dumps(summary, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"summary": summary, "runs": runs}, fh, indent=1)


if __name__ == "__main__":
    main()
