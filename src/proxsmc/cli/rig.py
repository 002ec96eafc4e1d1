"""``proxsmc rig``: the scenario's plant as a rig emulator over UDP."""

from __future__ import annotations

import argparse
import json
import math

from . import UserError
from .simulate import closed_loop_scenario, output_dir

HELP = "emulate a rig: the scenario's plant behind a UDP socket (for proxsmc run)"
DESCRIPTION = """\
Emulate the rig of a scenario: its plant (with its [faults] and sensor noise), stepped by
the simulator's own integrator, speaking the protocol of 'proxsmc run' (little-endian
float64: measurement [seq, t, q, qdot], command [seq, u]; see the README).

  --lockstep (default)  each command of sample k advances the plant one period and is
                        answered by the measurement of sample k+1: no clock, deterministic
  --realtime            the plant advances on this computer's clock at the sample period;
                        a measurement goes out every period, the last command received is
                        held (zero-order hold from its arrival)

It answers only the address that opened the exchange, listens on 127.0.0.1 unless told
otherwise, and ends after the last sample of the duration (or --idle seconds without a
packet). Fault options (seeded by --seed) test a controller's watchdog."""
EPILOG = """\
examples:
  proxsmc rig pma-tracking --listen 127.0.0.1:9000
  proxsmc rig pma-tracking --realtime --duration 60 --out runs/rig
  proxsmc rig pma-tracking --drop 0.01 --reorder 0.01 --silent-after 2.0"""


def _prob(text):
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= x <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a probability in [0, 1], got {text}")
    return x


def _seconds(text):
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(x) and x >= 0.0):
        raise argparse.ArgumentTypeError(f"must be a time >= 0 s, got {text}")
    return x


def _positive(text):
    x = _seconds(text)
    if x <= 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0 s, got {text}")
    return x


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("rig", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario TOML file, or the name of a shipped example")
    p.add_argument("--listen", metavar="HOST:PORT",
                   help="address to listen on (default the scenario's [io] rig_host:rig_port, "
                        "127.0.0.1:9000)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="no clock (the default)")
    mode.add_argument("--realtime", action="store_true", help="run on this computer's clock")
    p.add_argument("--duration", type=_positive, metavar="S",
                   help="seconds of samples (default the scenario's simulation.duration)")
    p.add_argument("--idle", type=_positive, metavar="S",
                   help="end after S seconds without a packet (default: never)")
    p.add_argument("--drop", type=_prob, default=0.0, metavar="P",
                   help="lose each measurement with probability P")
    p.add_argument("--delay", type=_seconds, default=0.0, metavar="S",
                   help="send each measurement S seconds late")
    p.add_argument("--reorder", type=_prob, default=0.0, metavar="P",
                   help="with probability P a measurement arrives after the next one")
    p.add_argument("--duplicate", type=_prob, default=0.0, metavar="P",
                   help="send a measurement twice with probability P")
    p.add_argument("--silent-after", type=_seconds, metavar="S",
                   help="stop answering from sample time S on")
    p.add_argument("--seed", type=int, default=0, help="seed of the fault options")
    p.add_argument("--no-rt-privileges", action="store_true",
                   help="with --realtime: do not ask for SCHED_FIFO and locked memory")
    p.add_argument("--out", metavar="DIR", help="write DIR/rig.json (counts, round trip)")
    return p


def run(args) -> int:
    from ..rig.emulator import RigFaults, RigServer
    from ..rig.protocol import parse_address

    sc = closed_loop_scenario(args.scenario, "rig")
    if args.listen is not None:
        host, port = parse_address(args.listen, "--listen")
    else:
        host, port = sc.io.rig_host, sc.io.rig_port
    out = output_dir(args.out)
    if args.seed < 0:
        raise UserError(f"--seed must be >= 0, got {args.seed}")
    faults = RigFaults(drop=args.drop, delay=args.delay, reorder=args.reorder,
                       duplicate=args.duplicate, silent_after=args.silent_after, seed=args.seed)
    server = RigServer(sc, host, port, realtime=args.realtime, faults=faults,
                       duration=args.duration, idle=args.idle,
                       privileges=not args.no_rt_privileges,
                       say=lambda line: print(f"proxsmc rig: {line}", flush=True))
    h, p = server.address
    print(f"proxsmc rig: {'realtime' if args.realtime else 'lockstep'} on {h}:{p}, "
          f"{server.emu.N + 1} samples of T = {server.emu.T:g} s", flush=True)
    try:
        stats = server.serve()
    except KeyboardInterrupt:
        stats = server.stats
        _write(out, stats)
        raise
    _write(out, stats)
    s = stats.summary()
    print("proxsmc rig: " + ", ".join(f"{k} {s[k]}" for k in ("received", "applied", "sent",
                                                                "resent", "dropped")))
    return 0


def _write(out, stats) -> None:
    if out is None:
        return
    from ..simulate import atomic_write

    text = json.dumps(stats.summary(), indent=2)
    atomic_write(out / "rig.json", lambda fh: fh.write(text + "\n"))
