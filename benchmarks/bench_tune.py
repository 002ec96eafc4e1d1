"""The tuning targets of ``proxsmc tune`` (BENCHMARKS.md, section "Tuning").

Run from the repository root::

    python benchmarks/bench_tune.py --out runs/bench-tune            # target 1
    python benchmarks/bench_tune.py --out runs/bench-noise --noise 3e-7 --trials 150 \
        --max-saturated 0.01

1. ``benchmarks/tune-pma-printed.toml`` (pma-tracking, model 8 kg, the paper's printed
   gains) tuned over true loads uniform 10-11 kg: the shipped tuned set of pma-tracking
   (K_P 4e4, K_D 400, H 5, Gamma 20) is evaluated on the same draws first; the study
   minimizes rmse:q95 and tv_u_per_s:mean subject to no sample at a pressure limit and mean
   tv_u_per_s at most 1.1x the shipped set's.  Prints the command, the wall time, the load
   and the comparison as markdown.
2. With ``--noise STD``: the same with position noise of that std [m] and a differenced
   velocity (``[sensor]``), without the tv bound: the front shows the noise trade-off.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SHIPPED = {"controller.KP": 4e4, "controller.KD": 400.0, "controller.H": 5.0,
           "controller.Gamma": 20.0}
VARY = "plant.mass=uniform:10:11"


def _scenario(noise: float, out: Path) -> Path:
    base = HERE / "tune-pma-printed.toml"
    if not noise:
        return base
    from proxsmc import load_scenario
    from proxsmc.scenario import to_toml

    sc = load_scenario(base)
    tables = dict(sc.tables)
    tables["sensor"] = {"noise_q": noise, "velocity": "difference", "seed": 1}
    p = out / "tune-pma-printed-noise.toml"
    p.write_text(to_toml(tables))
    return p


def _shipped(scenario: Path, samples: int, seed: int):
    from proxsmc import load_scenario
    from proxsmc.tuning.evaluate import Evaluator

    ev = Evaluator({"s": load_scenario(scenario)}, {"plant.mass": "uniform:10:11"},
                   samples=samples, seed=seed)
    return ev(SHIPPED)["s"]


def _sat(point) -> float:
    return next(v for k, v in point["constraints"].items() if k.startswith("saturated"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", type=float, default=0.0)
    ap.add_argument("--max-saturated", type=float, default=0.0,
                    help="bound on saturated_fraction:max (default 0: no sample at a limit)")
    args = ap.parse_args(argv)
    from proxsmc.cli import main as cli

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario = _scenario(args.noise, out)
    ref = _shipped(scenario, args.samples, args.seed)
    q95, tv = float(np.quantile(ref["rmse"], 0.95)), float(ref["tv_u_per_s"].mean())
    cmd = ["tune", str(scenario.relative_to(Path.cwd()) if scenario.is_relative_to(Path.cwd())
                       else scenario),
           "--vary", VARY, "--samples", str(args.samples), "--seed", str(args.seed),
           "--objective", "rmse:q95", "--objective", "tv_u_per_s:mean",
           "--constraint", f"saturated_fraction:max<={args.max_saturated:g}",
           "--trials", str(args.trials), "--out", str(out)]
    if not args.noise:
        cmd[-4:-4] = ["--constraint", f"tv_u_per_s:mean<={1.1 * tv:.6g}"]
    load0, t0 = os.getloadavg()[0], time.perf_counter()
    rc = cli(cmd)
    wall, load1 = time.perf_counter() - t0, os.getloadavg()[0]
    import json

    import pandas as pd

    s = json.loads((out / "summary.json").read_text())
    print(f"\ncommand: proxsmc {shlex.join(cmd)}")
    print(f"exit {rc}; wall {wall:.1f} s on {os.cpu_count()} cores, 1-min load {load0:.2f} -> "
          f"{load1:.2f}; {s['trials']} trials, {s['feasible_trials']} feasible")
    print(f"shipped set on the same {args.samples} loads: rmse q95 {q95:.4g} m, mean tv "
          f"{tv:.4g} kPa/s, saturated max {ref['saturated_fraction'].max():.3g}")
    if s["chosen"]:
        runs = pd.read_parquet(out / "chosen_runs.parquet")
        c = s["chosen"]
        print("chosen (trial {}): {}".format(c["trial"], ", ".join(
            f"{k} = {v:.5g}" for k, v in c["params"].items())))
        cq, ct = float(np.quantile(runs["rmse"], 0.95)), float(runs["tv_u_per_s"].mean())
        print("| | rmse q95 [m] | mean tv_u_per_s [kPa/s] | saturated_fraction max |")
        print("| --- | ---: | ---: | ---: |")
        o = s["original"]["objectives"]
        print(f"| printed gains (scenario's own) | {o['rmse:q95']:.4g} | "
              f"{o['tv_u_per_s:mean']:.4g} | "
              f"{_sat(s['original']):.3g} |")
        st = s["start"]["objectives"]
        print(f"| guideline start | {st['rmse:q95']:.4g} | {st['tv_u_per_s:mean']:.4g} | "
              f"{_sat(s['start']):.3g} |")
        print(f"| shipped tuned set | {q95:.4g} | {tv:.4g} | "
              f"{ref['saturated_fraction'].max():.3g} |")
        print(f"| proxsmc tune | {cq:.4g} | {ct:.4g} | {runs['saturated_fraction'].max():.3g} |")
        print(f"ratios to the shipped set: rmse q95 {cq / q95:.3f} (target <= 0.5), mean tv "
              f"{ct / tv:.3f} (target <= 1.1)")
    return rc


if __name__ == "__main__":
    sys.exit(main())
