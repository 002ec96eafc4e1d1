"""The real-time rig loop: ``proxsmc run --realtime`` against ``proxsmc rig --realtime``.

Run from the repository root::

    python benchmarks/rig_loop.py                     # 60 s at 1 kHz, with and without
                                                      # real-time privileges
    python benchmarks/rig_loop.py --duration 5 --variants plain
    python benchmarks/rig_loop.py --write             # also write the section of BENCHMARKS.md

Each variant starts ``proxsmc rig SCENARIO --realtime`` and ``proxsmc run SCENARIO
--realtime`` as two processes on this machine (loopback UDP), reads ``run.json``,
``rig.json`` and ``log.parquet``, and reports: wake-up lateness p50/p99/p99.9/max,
deadline misses (a command sent after the next period's deadline), periods skipped (the
loop woke too late for them altogether),
samples that never arrived, the wait from the wake-up to the measurement, the round trip
seen by the rig (measurement sent -> its command received), and the loop's compute time
per sample against ``Controller.step`` alone (the same measurements, called from Python,
best of 3 passes).  ``fifo``: both processes ask for SCHED_FIFO and locked memory (the line
each printed says what they got); ``plain``: neither asks.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BEGIN = "<!-- BEGIN proxsmc rig loop (benchmarks/rig_loop.py) -->"
END = "<!-- END proxsmc rig loop -->"
BEFORE = "<!-- BEGIN proxsmc benchmarks"


def _cli(*args):
    return [sys.executable, "-c", "import sys; from proxsmc.cli import main; sys.exit(main())",
            *args]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_times():
    with open("/proc/stat") as fh:
        vals = [int(x) for x in fh.readline().split()[1:]]
    return sum(vals), vals[7] if len(vals) > 7 else 0


def _machine() -> dict:
    model = platform.processor() or "?"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                                capture_output=True, text=True).stdout.strip()
    except OSError:
        commit = "?"
    import numba

    return {"cpu": model, "cpus": os.cpu_count(), "python": platform.python_version(),
            "numba": numba.__version__, "kernel": platform.release(), "commit": commit,
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")}


def step_alone(scenario: str, log) -> float:
    """Seconds per ``Controller.step`` over the logged measurements (best of 3 passes)."""
    import proxsmc

    sc = proxsmc.load_scenario(scenario)
    run = sc.run()
    ctrl = run.controller.replace()
    seq = log["seq"].to_numpy().astype(int)
    ref = sc.with_values({"simulation.duration": float(seq.max() + 1) * run.T}).run().ref_array()
    rows = [(float(k * run.T), float(q), float(v), float(ref[0, k]), float(ref[1, k]),
             float(ref[2, k])) for k, q, v in zip(seq, log["q_meas"], log["qdot_meas"],
                                                  strict=True)]
    best = float("inf")
    for _ in range(3):
        ctrl.reset(rows[0][1], rows[0][2])
        step = ctrl.step
        t0 = time.perf_counter()
        for r in rows:
            step(*r)
        best = min(best, (time.perf_counter() - t0) / len(rows))
    return best


def loop_without_io(scenario: str, log) -> tuple[float, float]:
    """The loop's own compute per sample (p50, p99 [s]) with the I/O taken out: the logged
    measurements replayed through a :class:`proxsmc.Rig` that sends nothing (lockstep)."""
    import proxsmc
    from proxsmc.rig import Rig
    from proxsmc.rig.protocol import pack

    packets = [pack((float(k), float(t), float(q), float(v))) for k, t, q, v in
               zip(log["seq"], log["t"], log["q"], log["qdot"], strict=True)]
    T = proxsmc.load_scenario(scenario).controller.T
    seqs = np.asarray(log["seq"])

    class Replay(Rig):
        def __init__(self):
            self.i = 0

        def send(self, data):
            pass

        def receive(self, timeout):
            if self.i < len(packets):
                self.i += 1
                return packets[self.i - 1]
            return None

    res = proxsmc.run(scenario, rig=Replay(), duration=float(seqs.max()) * T,
                      max_timeouts=1, timeout=1e-3)
    comp = res["compute"][np.isfinite(res["compute"])]
    return float(np.median(comp)), float(np.percentile(comp, 99))


def one_variant(scenario: str, duration: float, variant: str, work: Path) -> dict:
    import pandas as pd

    port = _free_port()
    extra = ["--no-rt-privileges"] if variant == "plain" else []
    rig_dir, run_dir = work / f"rig-{variant}", work / f"run-{variant}"
    load0 = os.getloadavg()[0]
    total0, steal0 = _cpu_times()
    rig = subprocess.Popen(_cli("rig", scenario, "--realtime", "--listen", f"127.0.0.1:{port}",
                                "--duration", str(duration + 2.0), "--idle", "5", "--out",
                                str(rig_dir), *extra),
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = [rig.stdout.readline().strip(), rig.stdout.readline().strip()]
        run = subprocess.run(_cli("run", scenario, "--rig", f"127.0.0.1:{port}", "--realtime",
                                  "--duration", str(duration), "--out", str(run_dir), *extra),
                             capture_output=True, text=True, timeout=duration + 120)
        rig.wait(timeout=60)
        lines += rig.stdout.read().strip().splitlines()
    finally:
        if rig.poll() is None:
            rig.kill()
            rig.wait()
    total1, steal1 = _cpu_times()
    load1 = os.getloadavg()[0]
    if run.returncode != 0:
        raise RuntimeError(f"proxsmc run failed ({run.returncode}): {run.stderr}")
    doc = json.loads((run_dir / "run.json").read_text())
    rig_doc = json.loads((rig_dir / "rig.json").read_text())
    log = pd.read_parquet(run_dir / "log.parquet")
    comp = log["compute"].to_numpy()
    return {
        "variant": variant, "duration_s": duration, "run": doc, "rig": rig_doc,
        "rig_lines": lines, "run_lines": (run.stdout + run.stderr).strip().splitlines(),
        "compute_p99_s": float(np.percentile(comp, 99)),
        "step_alone_s": step_alone(scenario, log),
        "compute_no_io_s": loop_without_io(scenario, log),
        "load": [load0, load1],
        "steal": (steal1 - steal0) / max(total1 - total0, 1),
    }


def _us(x):
    return "-" if x is None else f"{x * 1e6:.0f}"


def _us1(x):
    return "-" if x is None else f"{x * 1e6:.1f}"


def markdown(results: list[dict], machine: dict, scenario: str) -> str:
    r0 = results[0]
    dur = r0["duration_s"]
    out = [BEGIN, "", "## Rig loop: `proxsmc run --realtime` against `proxsmc rig --realtime`",
           "",
           f"Machine: {machine['cpu']}, {machine['cpus']} CPUs, shared with other work while "
           f"measuring (the 1-minute load average before -> after each variant is in the "
           f"table; it counts the benchmark's own two processes); Linux "
           f"{machine['kernel']}, Python {machine['python']}, numba {machine['numba']}; "
           f"commit {machine['commit']}; "
           f"{machine['date']}. One run of `python benchmarks/rig_loop.py --duration "
           f"{dur:g}`: `{scenario}` at T = {r0['run']['T_s'] * 1e3:g} ms for {dur:g} s, the "
           f"rig emulator and the loop as two processes talking UDP over loopback. `fifo`: "
           f"both ask for SCHED_FIFO and locked memory; `plain`: neither does.", ""]
    out += ["| variant | load | samples | missing | deadline misses | skipped | lateness p50 / "
            "p99 / p99.9 / max [us] | wait p50 / p99 [us] | round trip p50 / p99 / p99.9 / max "
            "[us] | loop compute p50 / p99 / max [us] | loop without I/O p50 / p99 [us] | "
            "Controller.step alone [us] |",
            "| --- | --- | ---: | ---: | ---: | ---: | --- | --- | --- | --- | --- | ---: |"]
    for r in results:
        d, g = r["run"], r["rig"]
        miss = d["deadline_misses"]
        frac = 100.0 * miss / max(d["samples"], 1)
        out.append(
            f"| {r['variant']} | {r['load'][0]:.1f} -> {r['load'][1]:.1f} | {d['samples']} | "
            f"{d['missing']} | {miss} ({frac:.2f} %) | {d['skipped_periods']} | "
            f"{_us(d['lateness_p50_s'])} / "
            f"{_us(d['lateness_p99_s'])} / {_us(d['lateness_p999_s'])} / "
            f"{_us(d['lateness_max_s'])} | {_us(d['wait_p50_s'])} / {_us(d['wait_p99_s'])} | "
            f"{_us(g.get('rtt_p50_s'))} / {_us(g.get('rtt_p99_s'))} / "
            f"{_us(g.get('rtt_p999_s'))} / {_us(g.get('rtt_max_s'))} | "
            f"{_us1(d['compute_p50_s'])} / {_us1(r['compute_p99_s'])} / "
            f"{_us1(d['compute_max_s'])} | {_us1(r['compute_no_io_s'][0])} / "
            f"{_us1(r['compute_no_io_s'][1])} | {_us1(r['step_alone_s'])} |")
    out.append("")
    for r in results:
        lines = [ln for ln in r["run_lines"] + r["rig_lines"] if "real-time:" in ln]
        out.append(f"- `{r['variant']}`: " + "; ".join(f"`{ln}`" for ln in lines)
                   + f"; CPU steal {100 * r['steal']:.1f} %.")
    out += ["",
            "Lateness: the loop's wake-up after its absolute deadline (sleep to 0.2 ms before, "
            "then a busy wait), once per period, just before the measurement is due. A "
            "deadline miss: the command left after the next period's deadline (share of the "
            "samples answered). Skipped: periods the loop woke too late for altogether. "
            "Missing: periods whose measurement never came in time "
            "(superseded ones are dropped as stale). Wait: from the wake-up to the "
            "measurement's arrival (includes the rig's own lateness). Round trip: seen by the "
            "rig, from sending measurement k to receiving command k. Loop compute: from the "
            "measurement read to the command sent (velocity estimate, `Controller.step`, "
            "saturation, packing, `sendto`, the log's bookkeeping); without I/O: the same "
            "measurements replayed through the loop by a `proxsmc.Rig` that sends nothing; "
            "`Controller.step` alone: the same measurements through `Controller.step` from "
            "Python, best of 3 passes.",
            "", END]
    return "\n".join(out)


def write_section(text: str, path: Path) -> None:
    doc = path.read_text()
    if BEGIN in doc and END in doc:
        i, j = doc.index(BEGIN), doc.index(END) + len(END)
        doc = doc[:i] + text + doc[j:]
    elif BEFORE in doc:
        i = doc.index(BEFORE)
        doc = doc[:i] + text + "\n\n" + doc[i:]
    else:
        doc = doc.rstrip("\n") + "\n\n" + text + "\n"
    path.write_text(doc)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="pma-tracking")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of samples")
    ap.add_argument("--variants", nargs="+", default=["plain", "fifo"],
                    choices=["plain", "fifo"])
    ap.add_argument("--json", metavar="PATH", help="write the raw results as JSON")
    ap.add_argument("--write", action="store_true", help="write the section of BENCHMARKS.md")
    args = ap.parse_args(argv)
    machine = _machine()
    results = []
    with tempfile.TemporaryDirectory(prefix="proxsmc-rig-bench-") as tmp:
        for v in args.variants:
            print(f"rig_loop: {v}, {args.duration:g} s ...", file=sys.stderr, flush=True)
            results.append(one_variant(args.scenario, args.duration, v, Path(tmp)))
    text = markdown(results, machine, args.scenario)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine, "results": results},
                                              indent=2))
    if args.write:
        write_section(text, ROOT / "BENCHMARKS.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
