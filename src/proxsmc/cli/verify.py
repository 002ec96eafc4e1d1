"""``proxsmc verify``: check the paper's Theorems 1 and 2 on a scenario's trajectories."""

from __future__ import annotations

import argparse
import sys

from .simulate import closed_loop_scenario

HELP = "check Theorems 1 and 2 (Lyapunov rate, passivity) on a scenario's trajectories"
DESCRIPTION = """\
Simulate a scenario at its sample period T and at T/2, T/4, ... and check, with numbers:
  Theorem 1 (d = 0): V of eq. (12)-(15) does not increase between samples, and its rate
             matches eq. (20); the defect and how it shrinks with T (fitted order);
  Theorem 2: V(t) - V(0) <= integral of y d, y = -sigma_q, at every sample (the margin);
  and that the discrete controller converges to the continuous law (11) (scipy Radau),
  along which eq. (23) holds pointwise.
Where the run breaks an assumption of a theorem (a law other than epsmc, e.g. stsmc; an
estimator of f + d instead of the model (estimator = "tde" or "rbf"); input saturation,
model error, b_hat clamped near zero, d != 0 for Theorem 1, noisy measurement, a velocity
estimated from the position (sensor velocity = "difference", "filtered", "levant"), faults)
the check is 'not applicable', with the assumption and the reason.
Exit status: 0 when every applicable check holds, 1 when one fails, 2 on a usage error."""
EPILOG = """\
examples:
  proxsmc verify                       # the shipped scenario verify-default
  proxsmc verify verify-disturbance    # Theorem 2 with d != 0
  proxsmc verify verify-saturated      # input saturation: the certificate does not apply
  proxsmc verify my-scenario.toml --json"""

DEFAULT = "verify-default"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("verify", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", metavar="SCENARIO", nargs="?", default=DEFAULT,
                   help=f"scenario TOML file or shipped example name (default {DEFAULT})")
    p.add_argument("--json", action="store_true",
                   help="print the figures and a pass/fail per check as JSON")
    p.add_argument("--levels", type=int, default=4, metavar="N",
                   help="number of sample periods T, T/2, ... T/2^(N-1) (default 4, at least 2)")
    p.add_argument("--no-continuous", action="store_true",
                   help="skip the continuous-time reference run (Radau) and its checks")
    return p


def run(args) -> int:
    from ..analysis import verify
    from . import UserError

    if args.levels < 2:
        raise UserError(f"--levels must be at least 2, got {args.levels}")
    closed_loop_scenario(args.scenario, "verify")
    report = verify(args.scenario, levels=args.levels, continuous=not args.no_continuous)
    if args.json:
        sys.stdout.write(report.to_json() + "\n")
    else:
        sys.stdout.write(report.format() + "\n")
    return 0 if report.passed else 1
