"""``proxsmc run``: the scenario's controller in a loop with a rig over UDP."""

from __future__ import annotations

import argparse
import math
import sys

from .simulate import closed_loop_scenario, output_dir

HELP = "run the scenario's controller against a rig over UDP (watchdog, safe output)"
DESCRIPTION = """\
Run the controller of a scenario against a rig (proxsmc rig, or a real one speaking the
same protocol: little-endian float64, measurement [seq, t, q, qdot], command [seq, u]; see
the README). The same law, state and velocity estimator as 'proxsmc simulate'.

The loop opens with the command seq = -1, answers each measurement with its input, and
sends the safe output u_safe when no valid measurement arrives within [io] timeout; after
[io] max_timeouts in a row it stops (exit 3). It binds 127.0.0.1 unless [io] listen_host
says otherwise and takes packets from the rig's address only.
  --lockstep (default)  no clock: measurement k is answered with command k at once
  --realtime            wake on absolute deadlines each period (sleep, then busy wait);
                        SCHED_FIFO and locked memory asked for, one line says what was got
With --out DIR it writes DIR/run.json (counts, lateness and compute percentiles, metrics)
and DIR/log.parquet (a folder of chunk files, one table: pandas.read_parquet reads it),
written as the run goes. Ctrl-C sends the safe output and exits 130."""
EPILOG = """\
examples:
  proxsmc rig pma-tracking &
  proxsmc run pma-tracking --rig 127.0.0.1:9000 --duration 2 --out runs/rig
  proxsmc run pma-tracking --rig 127.0.0.1:9000 --realtime --duration 60 --out runs/rt"""


def _positive(text):
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(x) and x > 0.0):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return x


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("run", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario TOML file, or the name of a shipped example")
    p.add_argument("--rig", metavar="HOST:PORT",
                   help="the rig's address (default the scenario's [io], 127.0.0.1:9000)")
    p.add_argument("--listen", metavar="HOST:PORT",
                   help="address the loop binds (default [io] listen_host:listen_port, "
                        "127.0.0.1 on any free port)")
    p.add_argument("--duration", type=_positive, metavar="S",
                   help="seconds of samples (default the scenario's simulation.duration)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="no clock (the default)")
    mode.add_argument("--realtime", action="store_true", help="keep the sample period")
    p.add_argument("--timeout", type=_positive, metavar="S", help="replace [io] timeout")
    p.add_argument("--max-timeouts", type=int, metavar="N", help="replace [io] max_timeouts")
    p.add_argument("--no-rt-privileges", action="store_true",
                   help="with --realtime: do not ask for SCHED_FIFO and locked memory")
    p.add_argument("--out", metavar="DIR", help="folder for run.json and log.parquet")
    p.add_argument("--json", action="store_true", help="print run.json's counts on stdout")
    return p


def run(args) -> int:
    import json
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        # Ctrl-C / SIGINT always stops the loop with the safe output sent, also where the
        # command inherited SIGINT ignored (a background job of a non-interactive shell: Python
        # then installs no KeyboardInterrupt handler and the loop would go on driving the rig)
        signal.signal(signal.SIGINT, signal.default_int_handler)

    from ..rig.loop import EXIT_LOST, _clean
    from ..rig.loop import run as run_loop
    from ..rig.protocol import parse_address

    closed_loop_scenario(args.scenario, "run")
    rig = parse_address(args.rig, "--rig") if args.rig is not None else None
    listen = parse_address(args.listen, "--listen") if args.listen is not None else None
    out = output_dir(args.out)
    result = run_loop(args.scenario, rig=rig, duration=args.duration, realtime=args.realtime,
                      out=out, listen=listen, timeout=args.timeout,
                      max_timeouts=args.max_timeouts,
                       privileges=not args.no_rt_privileges,
                      say=lambda line: print(f"proxsmc run: {line}", file=sys.stderr))
    s = result.stats
    if args.json:
        print(json.dumps(_clean(s), indent=2))
    else:
        keys = ["samples", "timeouts", "dropped", "missing", "deadline_misses"]
        print("proxsmc run: " + s["status"] + "; " + ", ".join(f"{k} {s[k]}" for k in keys))
        if s.get("lateness_p99_s") is not None:
            print(f"proxsmc run: lateness p50 {s['lateness_p50_s'] * 1e6:.0f} us, p99 "
                  f"{s['lateness_p99_s'] * 1e6:.0f} us, p99.9 {s['lateness_p999_s'] * 1e6:.0f}"
                  f" us, max {s['lateness_max_s'] * 1e6:.0f} us")
    if result.status == "rig lost":
        print(f"proxsmc run: error: no valid measurement in {s['timeouts']} timeouts "
              f"({s['max_consecutive_timeouts']} in a row, [io] max_timeouts); the safe "
              f"output was sent", file=sys.stderr)
        return EXIT_LOST
    return 0
