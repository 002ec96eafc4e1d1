"""Time per call of the exported C controller step (``proxsmc export-c``), -O2.

For each controller type on the PMA tracking scenario (and the EPSMC on the pendulum, whose
model calls sin): export, compile with ``cc -std=c99 -O2 -Wall -Wextra -Werror -pedantic``,
feed the measurement sequence of a logged run and time 1e7 calls of the step cycling over it
(best of 3 runs, CPU time).  The Python ``Controller.step`` (compiled law behind numba's
dispatcher) is timed on the same sequence for comparison.  Usage::

    python benchmarks/bench_c_step.py [--calls 1e7] [--markdown]
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

import proxsmc
from proxsmc.codegen import CFLAGS, compile_harness, export_c

INPUTS = ("t", "q_meas", "qdot_meas", "qd", "qd_dot", "qd_ddot")
GAINS = {  # as in tests/test_codegen.py
    "psmc": dict(T=0.001, KP=40000.0, KI=1e5, KD=400.0, H=0.05, F=20.0),
    "smc": dict(T=0.001, H=5.0, Gamma=2.0),
    "smc-bl": dict(T=0.001, H=5.0, Gamma=20.0, phi=0.01),
    "pid": dict(T=0.001, KP=2e5, KI=1e6, KD=2000.0, u0=400.0),
}


def cases():
    yield "pma-tracking", "epsmc", proxsmc.load_scenario("pma-tracking")
    for ctype, gains in GAINS.items():
        yield "pma-tracking", ctype, proxsmc.load_scenario("pma-tracking").with_controller(
            ctype, **gains)
    yield "pendulum-tracking", "epsmc", proxsmc.load_scenario("pendulum-tracking")


def c_time(sc, rows, calls, repeats=3):
    with tempfile.TemporaryDirectory() as d:
        export_c(sc, d)
        exe = compile_harness(d)
        text = "\n".join(",".join(repr(float(x)) for x in r) for r in rows) + "\n"
        best = np.inf
        for _ in range(repeats):
            out = subprocess.run([str(exe), "--bench", str(int(calls))], input=text,
                                 capture_output=True, text=True, check=True).stdout
            best = min(best, float(out.split()[1]))
    return best


def py_time(sc, rows, repeats=3):
    ctrl = sc.controller
    best = np.inf
    for _ in range(repeats):
        ctrl.reset(rows[0, 1], rows[0, 2])
        t0 = time.process_time()
        for r in rows:
            ctrl.step(*r)
        best = min(best, (time.process_time() - t0) / len(rows) * 1e9)
    return best


def cpu_model():
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        info = dict(line.split(":", 1) for line in out.splitlines() if ":" in line)
        return info.get("Model name", "?").strip(), info.get("CPU(s)", "?").strip()
    except OSError:
        return platform.processor() or "?", "?"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=float, default=1e7)
    ap.add_argument("--markdown", action="store_true", help="print a Markdown table")
    args = ap.parse_args(argv)
    cc = subprocess.run(["cc", "--version"], capture_output=True, text=True).stdout
    results = []
    for name, ctype, sc in cases():
        res = proxsmc.simulate(sc)
        rows = np.column_stack([res[c] for c in INPUTS])
        results.append((name, ctype, c_time(sc, rows, args.calls), py_time(sc, rows),
                        len(rows)))
    model, ncpu = cpu_model()
    print(f"# CPU: {model}, {ncpu} CPUs; compiler: {cc.splitlines()[0]}; "
          f"flags: {' '.join(CFLAGS)}; {int(args.calls):.0e} calls", file=sys.stderr)
    if args.markdown:
        print("| scenario | controller | C step [ns/call] | Python Controller.step [ns/call] |")
        print("| --- | --- | ---: | ---: |")
    for name, ctype, c_ns, py_ns, n in results:
        if args.markdown:
            print(f"| {name} | {ctype} | {c_ns:.1f} | {py_ns:.0f} |")
        else:
            print(f"{name:18s} {ctype:7s} C {c_ns:7.1f} ns/call   Python {py_ns:7.0f} ns/call "
                  f"({n} samples cycled)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
