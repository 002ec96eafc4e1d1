"""``proxsmc export-c``: write a scenario's controller as dependency-free C99."""

from __future__ import annotations

import argparse

from . import UserError
from .simulate import closed_loop_scenario

HELP = "write the scenario's controller and nominal model as dependency-free C99"
DESCRIPTION = """\
Export the controller of a scenario (epsmc, psmc, smc, smc-bl, pid) with its nominal
model as C99 without dynamic allocation. It writes
  DIR/PREFIX.h          the PREFIX_controller struct (par, model, state, sig) and
                        PREFIX_init, PREFIX_reset(q0, qdot0),
                        PREFIX_step(t, q, qdot, qd, qd_dot, qd_ddot) -> u
  DIR/PREFIX.c          the implementation (needs only <math.h>)
  DIR/PREFIX_harness.c  a main() reading "t,q,qdot,qd,qd_dot,qd_ddot" lines on stdin and
                        printing u and the signals; --bench N times the step
Build: cc -std=c99 -O2 DIR/PREFIX.c DIR/PREFIX_harness.c -lm -o PREFIX_harness
When the scenario estimates the velocity ([sensor] velocity = "filtered" or "levant"),
the estimator comes too: DIR/PREFIX_velocity.h, .c (PREFIX_velocity_init, _reset(q0, v0),
_update(q, v) -> velocity) and DIR/PREFIX_velocity_harness.c ("q,v" lines on stdin).
With --udp it also writes DIR/PREFIX_udp.c, a main() running the controller against a rig
over UDP with the protocol and watchdog of 'proxsmc run' (POSIX sockets):
  cc -std=c99 -O2 DIR/PREFIX.c DIR/PREFIX_udp.c -lm -o PREFIX_udp"""
EPILOG = """\
examples:
  proxsmc export-c pma-tracking --out build/c
  proxsmc export-c my-scenario.toml --out firmware/ctrl --prefix joint"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("export-c", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario TOML file, or the name of a shipped example")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="folder to write the files into (created if missing)")
    p.add_argument("--prefix", default="psmc",
                   help="C prefix of the types and functions: a lower-case identifier "
                        "(default psmc)")
    p.add_argument("--udp", action="store_true",
                   help="also write PREFIX_udp.c: the controller against a rig over UDP "
                        "(the protocol of proxsmc run)")
    return p


def run(args) -> int:
    from ..codegen import export_c

    try:
        closed_loop_scenario(args.scenario, "export-c")
        paths = export_c(args.scenario, args.out, prefix=args.prefix)
        if args.udp:
            from ..codegen import write_udp_loop

            paths.append(write_udp_loop(args.out, prefix=args.prefix))
    except OSError as exc:
        raise UserError(f"cannot write into '{args.out}': {exc.strerror or exc}") from None
    for path in paths:
        print(path)
    return 0
