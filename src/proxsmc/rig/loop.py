"""``proxsmc.run``: the scenario's controller in a loop with a rig.

For each measurement the loop does what :func:`proxsmc.simulate`'s loop does at ``t_k``
on the controller's side, with the same functions: the velocity measurement
(:func:`proxsmc.engine.sensors.velocity_measure`, the scenario's ``[sensor] velocity``), the
controller (:meth:`proxsmc.Controller.step`, the compiled law of the simulator), the
actuator's saturation to the plant's ``[u_min, u_max]``; then it sends the input.  Against
``proxsmc rig`` in lockstep it therefore computes the inputs of ``simulate`` bit for bit.
An n-joint robot's loop (:class:`_JointLoop`) does the controller's side of the joint
loop's sample (:func:`proxsmc.engine.joints._sample`: each joint's velocity estimator and
law, the model term at the last valid measurement, the limits) on the n joints of each
packet, with the same drivers and watchdog; its safe output is 0 N m within each joint's
limits (a torque law's own ``u_safe``).

Watchdog: when no valid measurement arrives within ``[io] timeout`` the loop sends the
controller's safe output ``u_safe`` and counts a timeout; after ``max_timeouts``
consecutive ones it stops (the safe output sent).  A missing sample is, for the controller,
a refused one: its state is left as the law leaves it on a refused measurement (the law's
``on_invalid`` rule), and the next valid measurement goes on from there.  Stale, duplicated,
out-of-order and malformed packets (wrong length, a seq that is not a whole number,
non-finite t, infinite q or qdot) are dropped and counted, never used; so are packets from
any address but the rig's.  A measurement with a valid seq but a NaN position (a sensor
dropout) is counted too (``dropped_nonfinite``) and its values are never used: the sample
is answered as the controller answers a refused measurement (``on_invalid``: the last
output held, or ``u_safe``), the same as :func:`proxsmc.simulate` does, so that a rig in
lockstep goes on.

Real time (``realtime=True``): the loop wakes on absolute deadlines, one per period, just
before the measurement is due (a sleep to ``SPIN`` before, then a busy wait), takes the
newest measurement and answers it; it measures per sample the wake-up lateness, the
compute time and the wait for the packet; it asks for ``SCHED_FIFO`` and locked memory
(one line says what it got) and turns the garbage collector off inside the loop.  A sample
is a deadline miss when its command leaves after the next period's deadline; periods the
loop woke too late for altogether are counted as skipped (their measurements, superseded
by a newer one, as stale).
"""

from __future__ import annotations

import ctypes
import gc
import json
import math
import os
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..engine import record as E
from ..engine import sensors as S
from ..engine.controllers import C_USAFE as _C_USAFE
from ..engine.controllers import SIG_INVALID, SIGNALS
from ..engine.disturbance import NONE as D_NONE
from ..params import ParameterError
from ..robot import JointResult
from ..simulate import SimulationResult, atomic_write, metrics_of
from .protocol import OPEN_SEQ, IoSettings, measurement_size, pack, unpack, valid_seq
from .transport import CallableRig, Rig, UdpRig

__all__ = ["run", "RigResult", "LOG_COLUMNS", "FLAGS", "realtime_setup"]

# per-sample flags of log.parquet
FLAG_SAFE = 1  # the safe output was sent (timeouts) while this sample was awaited
FLAG_INVALID = 2  # the controller refused the measurement (its on_invalid output)
FLAG_MISS = 4  # the command left after the next period's deadline (realtime)
FLAG_GAP = 8  # samples before this one never arrived
FLAGS = {"safe": FLAG_SAFE, "invalid": FLAG_INVALID, "deadline_miss": FLAG_MISS,
         "gap": FLAG_GAP}
LOG_COLUMNS = ("seq", "t", "q", "qdot", "u", "qd", "q_meas", "qdot_meas", "lateness",
               "compute", "wait", "flags")
SPIN = 2e-4  # s of busy wait before a deadline (time.sleep wakes ~0.1 ms late on Linux)
CHUNK = 1000  # samples per chunk of log.parquet
EXIT_LOST = 3  # the CLI's exit status when the rig was lost (max_timeouts)


@dataclass
class RigResult(SimulationResult):
    """A run against a rig: :class:`proxsmc.SimulationResult` (``q``, ``qdot``: what the rig
    measured; ``q_meas``, ``qdot_meas``: what the controller read, after the velocity
    estimator) plus ``stats`` (what ``run.json`` holds) and ``status``: ``"completed"``,
    ``"rig lost"`` (``max_timeouts`` consecutive timeouts) or ``"interrupted"``."""

    stats: dict[str, Any] = field(default_factory=dict)
    status: str = "completed"

    @property
    def completed(self) -> bool:
        return self.status == "completed"


def realtime_setup(priority: int = 10, ask: bool = True) -> str:
    """Ask for SCHED_FIFO and locked memory; returns one line saying what was granted
    (``ask=False``: ask for nothing, and say so)."""
    if not ask:
        return "real-time: not asked for SCHED_FIFO or locked memory (normal scheduling)"
    parts = []
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        parts.append(f"SCHED_FIFO priority {priority}")
    except (OSError, AttributeError) as exc:
        parts.append(f"no SCHED_FIFO ({getattr(exc, 'strerror', None) or exc})")
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(3) == 0:  # MCL_CURRENT | MCL_FUTURE
            parts.append("memory locked")
        else:
            parts.append(f"memory not locked ({os.strerror(ctypes.get_errno())})")
    except (OSError, AttributeError) as exc:
        parts.append(f"memory not locked ({exc})")
    return "real-time: " + ", ".join(parts)


def _undo_realtime() -> None:
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    try:
        ctypes.CDLL(None).munlockall()
    except (OSError, AttributeError):
        pass


class _LogWriter:
    """log.parquet as a folder of chunk files (``part-000000.parquet``...), each written
    whole and atomically by a background thread as the run goes: a crash or Ctrl-C loses at
    most the chunk being filled.  ``pandas.read_parquet(DIR / "log.parquet")`` or
    ``pyarrow.parquet.read_table`` reads the folder as one table."""

    def __init__(self, folder: Path):
        import io

        import pyarrow as pa
        import pyarrow.parquet as pq

        # import and run the writer once here, before the loop (and before mlockall: mapping
        # pyarrow's libraries afterwards, locked, stalled a real-time run for 1.6 s)
        pq.write_table(pa.table({"x": np.zeros(2)}), io.BytesIO())

        self.folder = folder
        if folder.exists() and not folder.is_dir():
            raise ParameterError(f"'{folder}' exists and is not a folder (log.parquet is a "
                                 f"folder of chunk files)")
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.glob("part-*.parquet"):
            old.unlink()
        self.part = 0
        self.q: queue.Queue = queue.Queue()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._work, name="proxsmc-log", daemon=True)
        self.thread.start()

    def put(self, columns: dict[str, np.ndarray]) -> None:
        self.q.put((self.part, columns))
        self.part += 1

    def _work(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        while True:
            item = self.q.get()
            if item is None:
                return
            part, cols = item
            try:
                table = pa.table(cols)
                atomic_write(self.folder / f"part-{part:06d}.parquet",
                             lambda fh, t=table: pq.write_table(t, fh), binary=True)
            except BaseException as exc:  # noqa: BLE001  (reported by close)
                self.error = exc

    def close(self) -> None:
        self.q.put(None)
        self.thread.join()
        if self.error is not None:
            raise OSError(f"cannot write {self.folder}: {self.error}")


def _percentiles(x: np.ndarray, prefix: str) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    if not len(x):
        return {f"{prefix}_p50_s": None, f"{prefix}_p99_s": None, f"{prefix}_p999_s": None,
                f"{prefix}_max_s": None}
    return {f"{prefix}_p50_s": float(np.percentile(x, 50)),
            f"{prefix}_p99_s": float(np.percentile(x, 99)),
            f"{prefix}_p999_s": float(np.percentile(x, 99.9)),
            f"{prefix}_max_s": float(x.max())}


class _Loop:
    """The loop's state: the controller, the velocity estimator, the log and the counts."""

    def __init__(self, run_, io: IoSettings, rig: Rig, out: Path | None, realtime: bool,
                 say):
        self.run = run_
        self.io = io
        self.rig = rig
        self.realtime = realtime
        self.say = say
        self.T = run_.T
        self.N = run_.N
        self.setup(run_)
        self.msize = measurement_size(self.n)
        n1 = self.N + 1
        self.extra = {name: np.full(n1, np.nan) for name in ("lateness", "compute", "wait")}
        self.flags = np.zeros(n1, dtype=np.int64)
        self.got = np.zeros(n1, dtype=bool)
        self.last = -1  # seq of the last sample answered
        self.counts = dict(samples=0, timeouts=0, max_consecutive_timeouts=0, safe_sent=0,
                           dropped_malformed=0, dropped_nonfinite=0, dropped_duplicate=0,
                           dropped_out_of_order=0, dropped_stale=0, missing=0,
                           deadline_misses=0, skipped_periods=0, invalid=0)
        self.consecutive = 0
        self.pending_flags = 0
        self.log = _LogWriter(out / "log.parquet") if out is not None else None
        self.logged = 0  # samples handed to the log
        self.order: list[int] = []  # seqs in the order answered
        self.rtline = ""

    def setup(self, run_) -> None:
        """The controller's side: a fresh copy of the controller, the velocity estimator,
        the limits, the safe output, the record."""
        self.n = 1
        ctrl = run_.controller.replace()  # a fresh copy: its own state
        self.ctrl = ctrl
        self.u_safe = float(ctrl.to_array()[_C_USAFE])
        self.u_lo, self.u_hi = float(run_.plant.u_min), float(run_.plant.u_max)
        self.ref = run_.ref_array()
        self.vel = run_.sensor.mode
        self.sp = run_.sensor.to_array(self.T)
        self.ss = np.zeros(S.N_SSTATE)
        self.traj = np.full((self.N + 1, E.N_COL), np.nan)

    def warm(self) -> None:
        """Compile the controller and the velocity estimator before the first packet (on
        copies: the loop's state is untouched)."""
        ctrl = self.ctrl.replace()
        q = float(self.ref[0, 0])
        ss = np.zeros(S.N_SSTATE)
        vm = float(S.velocity_measure(0, self.vel, q, 0.0, self.T, self.sp, ss))
        S.velocity_measure(1, self.vel, q, 0.0, self.T, self.sp, ss)
        S.velocity_update(self.vel, math.nan, math.nan, self.T, self.sp, ss)
        ctrl.reset(q, vm)
        ctrl.step(0.0, q, vm, q, 0.0, 0.0)

    # -- packets -------------------------------------------------------------------------
    def classify(self, data: bytes):
        """The measurement in ``data`` if it is valid and new, else None (counted)."""
        c = self.counts
        vals = unpack(data, self.msize)
        if vals is None or not valid_seq(vals[0]) or vals[0] < 0:
            c["dropped_malformed"] += 1
            return None
        if not math.isfinite(vals[1]) or any(math.isinf(x) for x in vals[2:]):
            c["dropped_malformed"] += 1
            return None
        seq = int(vals[0])
        if seq == self.last:
            c["dropped_duplicate"] += 1
            return None
        if seq < self.last:
            c["dropped_out_of_order"] += 1
            return None
        return vals

    def send(self, seq: float, u: float) -> None:
        self.rig.send(pack((float(seq), float(u))))

    def send_safe(self) -> None:
        self.send(max(self.last, OPEN_SEQ), self.u_safe)
        self.counts["safe_sent"] += 1

    def on_timeout(self) -> bool:
        """One timeout: the safe output; False once max_timeouts in a row have passed."""
        self.counts["timeouts"] += 1
        self.consecutive += 1
        self.counts["max_consecutive_timeouts"] = max(self.counts["max_consecutive_timeouts"],
                                                      self.consecutive)
        self.send_safe()
        self.pending_flags |= FLAG_SAFE
        return self.consecutive < self.io.max_timeouts

    # -- one sample ----------------------------------------------------------------------
    def answer(self, vals, lateness: float = math.nan, wait: float = math.nan,
               due: float = math.inf) -> int:
        """Compute and send the input of the measurement ``vals``; returns its seq.  A
        command sent after ``due`` (perf_counter time) is a deadline miss."""
        t0 = time.perf_counter()
        seq = int(vals[0])
        q = vals[2]  # one joint (n = 1): the controllers are scalar today
        qdot = vals[3]
        if not math.isfinite(q):  # a sensor dropout: nothing of it is used (see run)
            self.counts["dropped_nonfinite"] += 1
            q = qdot = math.nan
        T = self.T
        first = self.last < 0
        flags = self.pending_flags
        self.pending_flags = 0
        if not first and seq > self.last + 1:  # samples that never came: refused ones
            gap = seq - self.last - 1
            self.counts["missing"] += gap
            flags |= FLAG_GAP
            if self.vel != S.VEL_TRUE:
                for _ in range(min(gap, 100000)):
                    S.velocity_update(self.vel, math.nan, math.nan, T, self.sp, self.ss)
        if first:
            vm_in = qdot if (math.isfinite(qdot) or self.vel == S.VEL_TRUE) else 0.0
            vm = S.velocity_measure(0, self.vel, q, vm_in, T, self.sp, self.ss)
            self.ctrl.reset(q, float(vm))
        else:
            vm = S.velocity_measure(seq, self.vel, q, qdot, T, self.sp, self.ss)
        vm = float(vm)
        k = min(seq, self.N)
        r = self.ref
        t = seq * T
        uc = self.ctrl.step(t, q, vm, float(r[0, k]), float(r[1, k]), float(r[2, k]))
        u = min(max(uc, self.u_lo), self.u_hi)
        self.send(seq, u)
        t1 = time.perf_counter()
        sig = self.ctrl._sig
        if seq <= self.N:
            row = self.traj[seq]
            row[0:13] = (t, q, qdot, u, r[0, k], r[1, k], r[2, k], r[0, k] - q, math.nan, q, vm,
                         u, 0.0)
            row[E.N_BASE:] = sig
        return self.answered(seq, flags, sig[SIG_INVALID] != 0.0, t1 - t0, t1 > due, lateness,
                             wait)

    def answered(self, seq: int, flags: int, invalid: bool, compute: float, late: bool,
                 lateness: float, wait: float) -> int:
        """The bookkeeping of an answered sample (its command sent): the counts, its flags
        and timings, the log; returns ``seq``."""
        self.consecutive = 0
        self.last = seq
        self.counts["samples"] += 1
        if late:
            self.counts["deadline_misses"] += 1
            flags |= FLAG_MISS
        if seq > self.N:
            return seq
        if invalid:
            flags |= FLAG_INVALID
            self.counts["invalid"] += 1
        self.extra["lateness"][seq] = lateness
        self.extra["compute"][seq] = compute
        self.extra["wait"][seq] = wait
        self.flags[seq] = flags
        self.got[seq] = True
        self.order.append(seq)
        if self.log is not None and len(self.order) - self.logged >= CHUNK:
            self.flush()
        return seq

    def flush(self) -> None:
        """Hand the samples answered since the last flush to the log."""
        if self.log is None or self.logged == len(self.order):
            return
        idx = np.array(self.order[self.logged:], dtype=np.int64)
        self.logged = len(self.order)
        cols = {"seq": idx, **self.log_signals(idx),
                "lateness": self.extra["lateness"][idx], "compute": self.extra["compute"][idx],
                "wait": self.extra["wait"][idx], "flags": self.flags[idx]}
        self.log.put(cols)

    def log_signals(self, idx: np.ndarray) -> dict:
        """The signal columns of the log at the samples ``idx`` (LOG_COLUMNS)."""
        tr = self.traj[idx]
        return {"t": tr[:, 0], "q": tr[:, 1], "qdot": tr[:, 2], "u": tr[:, 3], "qd": tr[:, 4],
                "q_meas": tr[:, 9], "qdot_meas": tr[:, 10]}

    # -- the two drivers -----------------------------------------------------------------
    def wait_valid(self, timeout: float):
        """The next valid new measurement within ``timeout`` [s], or None."""
        end = time.perf_counter() + timeout
        while True:
            left = end - time.perf_counter()
            data = self.rig.receive(max(left, 0.0))
            if data is None:
                return None
            vals = self.classify(data)
            if vals is not None:
                return vals
            if left <= 0.0:
                return None

    def lockstep(self) -> str:
        """Answer measurement k with command k until sample N; returns the status."""
        self.send(OPEN_SEQ, math.nan)
        while True:
            t_sent = time.perf_counter()
            vals = self.wait_valid(self.io.timeout)
            if vals is None:
                if not self.on_timeout():
                    return "rig lost"
                continue
            if vals[0] > self.N:  # the rig is past the run's last sample
                return "completed"
            seq = self.answer(vals, wait=time.perf_counter() - t_sent)
            if seq >= self.N:
                return "completed"

    def realtime_loop(self) -> str:
        """Wake once per period just before the measurement is due; returns the status."""
        T = self.T
        self.send(OPEN_SEQ, math.nan)
        vals = None
        while vals is None:  # the first measurement: no clock to keep yet
            vals = self.wait_valid(self.io.timeout)
            if vals is None:
                if not self.on_timeout():
                    return "rig lost"
                self.send(OPEN_SEQ, math.nan)
        # the schedule: the measurement of seq s is due at anchor + (s - s0) T (the rig's
        # clock seen from here: the same clock on one machine; across machines their drift
        # slides the phase, see the README); slot j is woken once, just before it is due
        anchor = time.perf_counter() - SPIN
        s0 = int(vals[0])
        if s0 > self.N:
            return "completed"
        seq = self.answer(vals, lateness=0.0, wait=0.0)
        last_valid = time.perf_counter()
        perf, sleep = time.perf_counter, time.sleep
        j = 0
        while seq < self.N:
            j = max(j + 1, self.last + 1 - s0)  # the next slot, and never one answered
            deadline = anchor + j * T
            now = perf()
            if now > deadline + T:  # woke too late for whole periods: skip them
                skipped = int((now - deadline) // T)
                self.counts["skipped_periods"] += skipped
                j += skipped
                deadline += skipped * T
            if deadline - now > SPIN:
                sleep(deadline - now - SPIN)
            while perf() < deadline:
                pass
            woke = perf()
            lateness = woke - deadline
            # the newest valid measurement until the next deadline (older queued ones: stale)
            vals = self.wait_valid(max(deadline + T - perf(), 0.0))
            if vals is not None:
                while True:
                    data = self.rig.receive(0.0)
                    if data is None:
                        break
                    other = self.classify(data)
                    if other is None:
                        continue
                    if other[0] > vals[0]:  # a newer one: the one in hand is stale
                        self.counts["dropped_stale"] += 1
                        vals = other
                    elif other[0] == vals[0]:
                        self.counts["dropped_duplicate"] += 1
                    else:  # an older one arriving after it
                        self.counts["dropped_out_of_order"] += 1
            if vals is None:
                if perf() - last_valid > self.io.timeout * (self.consecutive + 1):
                    if not self.on_timeout():
                        return "rig lost"
                continue
            if vals[0] > self.N:  # the rig is past the run's last sample: the run is over
                return "completed"
            seq = self.answer(vals, lateness=lateness, wait=perf() - woke, due=deadline + T)
            last_valid = perf()
        return "completed"

    # -- the end -------------------------------------------------------------------------
    def stats(self, status: str) -> dict[str, Any]:
        got = self.got
        lat = self.extra["lateness"][got]
        comp = self.extra["compute"][got]
        wait = self.extra["wait"][got]
        out: dict[str, Any] = {"status": status, "mode": "realtime" if self.realtime else
                               "lockstep", "rig": self.rig.describe(), "T_s": self.T,
                               "samples_expected": self.N + 1, **self.counts,
                               "dropped_foreign": int(getattr(self.rig, "foreign", 0))}
        out["dropped"] = (out["dropped_malformed"] + out["dropped_nonfinite"]
                          + out["dropped_duplicate"]
                          + out["dropped_out_of_order"] + out["dropped_stale"]
                          + out["dropped_foreign"])
        out["deadline_miss_fraction"] = (out["deadline_misses"] / max(out["samples"], 1)
                                         if self.realtime else None)
        if self.realtime:
            out.update(_percentiles(lat, "lateness"))
        out["compute_p50_s"] = float(np.median(comp)) if len(comp) else None
        out["compute_max_s"] = float(comp.max()) if len(comp) else None
        out.update(_percentiles(wait, "wait"))
        out["realtime_privileges"] = self.rtline or None
        out["io"] = self.io.to_dict()
        return out

    def result(self, status: str) -> RigResult:
        data = {name: np.ascontiguousarray(self.traj[:, i]) for i, name in enumerate(E.COLUMNS)}
        data["seq"] = np.arange(self.N + 1, dtype=float)
        data["seq"][~self.got] = np.nan
        for name, col in self.extra.items():
            data[name] = col.copy()
        data["flags"] = self.flags.astype(float)
        metrics = metrics_of(self.run, {k: data[k] for k in ("q", "qd", "u", *SIGNALS)})
        units = {"t": "s", "q": self.run.plant.units["q"], "u": self.run.plant.units["u"]}
        scenario = self.run.to_dict()
        scenario["io"] = self.io.to_dict()
        return RigResult(data=data, metrics=metrics, scenario=scenario, units=units,
                         stats=self.stats(status), status=status)


class _JointLoop(_Loop):
    """The loop of an n-joint robot (:class:`proxsmc.robot.JointRun`): each measurement
    goes through the controller's side of :func:`proxsmc.engine.joints.joint_loop`'s sample
    (:func:`proxsmc.engine.joints._sample` with no noise or fault of its own: each joint's
    velocity estimator, law, the model term at the last valid measurement, the limits), the
    very function ``simulate`` runs; the same drivers, counts and watchdog as one joint's.
    The safe output is 0 N m within each joint's limits (or the law's ``u_safe`` for a torque
    law)."""

    def setup(self, run_) -> None:
        from ..engine import joints as LJ
        from ..engine import record as LE

        self.n = n = run_.n
        a = self.a = run_.arrays()
        self.C = a["C"].copy()
        self.S = a["S"].copy()
        self.m = LJ.joint_measure(a["vel"], a["SP"], np.zeros((n, 2, 0)),
                                  np.tile(LE.no_faults(), (n, 1)))  # (the rig's are the rig's)
        self.work = [np.zeros(n) for _ in range(5)]  # a, u, G, qm, vm
        self.sig = np.full((n, len(SIGNALS)), np.nan)
        lo, hi = self.u_lo, self.u_hi = a["ulo"], a["uhi"]
        torque_law = not run_.through_model
        self.u_safe = np.array([self.C[i, _C_USAFE] if torque_law
                                else min(max(0.0, lo[i]), hi[i]) for i in range(n)])
        self._fn = run_.laws()["_sample"]
        self.mtype = run_.model.jtype if run_.model.compiled else LJ.ROBOT_MODEL
        self.traj = np.full((self.N + 1, LJ.N_JSIG, n), np.nan)
        self.k0 = None

    def _call(self, k, k0, q, qdot, C, S, m, sig, work, traj):
        run, a = self.run, self.a
        self._fn(k, k0, k * self.T, self.mtype, run.law.ctype, a["mp"], C, S, a["R"], q, qdot,
                 work[0], work[1], work[2], sig, self.u_lo, self.u_hi, D_NONE, a["DP"],
                 run.through_model, run.proxy == "ball", a["bound_at"], m, work[3], work[4],
                 traj[k])

    def warm(self) -> None:
        """Compile the controller's side on copies before the first packet."""
        from ..engine import joints as LJ

        q = self.a["R"][0, :, 0].copy()
        m = LJ.joint_measure(self.m.vel, self.m.SP, self.m.NZ, self.m.FP)
        self._call(0, 0, q, np.zeros(self.n), self.C.copy(), self.S.copy(), m,
                   self.sig.copy(), [w.copy() for w in self.work], self.traj.copy())

    def send(self, seq: float, u) -> None:
        u = np.broadcast_to(np.asarray(u, dtype=float), (self.n,))
        self.rig.send(pack((float(seq), *u.tolist())))

    def answer(self, vals, lateness: float = math.nan, wait: float = math.nan,
               due: float = math.inf) -> int:
        from ..engine import joints as LJ

        t0 = time.perf_counter()
        n = self.n
        seq = int(vals[0])
        q = np.array(vals[2:2 + n], dtype=float)
        qdot = np.array(vals[2 + n:2 + 2 * n], dtype=float)
        if not np.isfinite(q).all():  # a dropout: the law refuses those joints' samples
            self.counts["dropped_nonfinite"] += 1
        flags = self.pending_flags
        self.pending_flags = 0
        first = self.last < 0
        if not first and seq > self.last + 1:  # samples that never came: refused ones
            gap = seq - self.last - 1
            self.counts["missing"] += gap
            flags |= FLAG_GAP
            for i in range(n):
                if self.m.vel[i] != S.VEL_TRUE:
                    for _ in range(min(gap, 100000)):
                        S.velocity_update(self.m.vel[i], math.nan, math.nan, self.T,
                                          self.m.SP[i], self.m.SS[i])
        if first:
            self.k0 = seq
        self._call(seq, self.k0, q, qdot, self.C, self.S, self.m, self.sig, self.work,
                   self.traj)
        self.send(seq, self.work[1])
        t1 = time.perf_counter()
        return self.answered(seq, flags, bool((self.traj[seq, LJ.J_INVALID] != 0.0).any()),
                             t1 - t0, t1 > due, lateness, wait)

    def log_signals(self, idx: np.ndarray) -> dict:
        """Per joint ``q_i, qdot_i, u_i, qd_i, q_meas_i, qdot_meas_i`` at the samples ``idx``."""
        from ..engine import joints as LJ

        tr = self.traj[idx]
        cols = {"t": idx * self.T}
        for name, j in (("q", LJ.J_Q), ("qdot", LJ.J_V), ("u", LJ.J_U), ("qd", LJ.J_QD),
                        ("q_meas", LJ.J_QM), ("qdot_meas", LJ.J_VM)):
            for i in range(self.n):
                cols[f"{name}_{i + 1}"] = tr[:, j, i]
        return cols

    def result(self, status: str) -> RigResult:
        from ..robot import result_of

        res = result_of(self.run, self.traj, 0)
        data = dict(res.data)
        data["seq"] = np.arange(self.N + 1, dtype=float)
        data["seq"][~self.got] = np.nan
        for name, col in self.extra.items():
            data[name] = col.copy()
        data["flags"] = self.flags.astype(float)
        scenario = self.run.to_dict()
        scenario["io"] = self.io.to_dict()
        return JointRigResult(data=data, metrics=res.metrics, scenario=scenario,
                              units=res.units, stats=self.stats(status), status=status,
                              n=self.n)


@dataclass
class JointRigResult(RigResult):
    """A robot's run against a rig: :class:`RigResult` with the joints' flat columns
    (``q_1 .. q_n``; ``result["q"]`` is (N + 1, n), as :class:`proxsmc.robot.JointResult`)."""

    n: int = 1

    __getitem__ = JointResult.__getitem__


def _rig_of(rig, io: IoSettings, listen, n: int = 1) -> Rig:
    if isinstance(rig, Rig):
        return rig
    if callable(rig):
        return CallableRig(rig, n=n)
    if rig is None:
        host, port = io.rig_host, io.rig_port
    elif isinstance(rig, tuple | list) and len(rig) == 2:
        host, port = rig
    else:
        raise ParameterError(f"rig must be (host, port), a Rig or a callable, got {rig!r}")
    if not isinstance(host, str) or isinstance(port, bool) or not isinstance(port, int):
        raise ParameterError(f"rig must be (host: str, port: int), got {rig!r}")
    if listen is None:
        listen = (io.listen_host, io.listen_port)
    return UdpRig(host, port, listen=listen)


def run(scenario, rig=None, *, duration: float | None = None, realtime: bool = False,
        out=None, listen: tuple[str, int] | None = None, timeout: float | None = None,
        max_timeouts: int | None = None, privileges: bool = True, say=None) -> RigResult:
    """Run the scenario's controller against a rig; returns a :class:`RigResult` (a
    :class:`proxsmc.SimulationResult` with ``stats`` and ``status``).

    ``rig``: ``(host, port)`` of a UDP rig (default the scenario's ``[io]``), a :class:`Rig`
    or a callable ``fn(seq, u) -> measurement`` (:class:`CallableRig`).  ``duration`` [s]
    replaces ``simulation.duration``; ``realtime`` keeps the sample period on this
    computer's clock (else lockstep: each measurement answered at once, no clock).
    ``out``: a folder for ``run.json`` and ``log.parquet``.  ``listen``, ``timeout``,
    ``max_timeouts`` replace the ``[io]`` values.  ``privileges=False``: in real time,
    do not ask for SCHED_FIFO and locked memory.  ``say``: a function given the lines a
    user should see (the real-time privileges line).  On Ctrl-C the safe output is sent,
    ``run.json`` and the log are written, and KeyboardInterrupt is raised again."""
    from ..scenario import load_scenario

    sc = load_scenario(scenario)
    if duration is not None:
        sc = sc.with_values({"simulation.duration": duration})
    run_ = sc.run()
    if getattr(run_, "open_loop", False):
        raise ParameterError("proxsmc run needs a closed-loop scenario (it has [input])")
    io = sc.io
    changes = {}
    if timeout is not None:
        changes["timeout"] = timeout
    if max_timeouts is not None:
        changes["max_timeouts"] = max_timeouts
    if changes:
        io = IoSettings(**{**io.to_dict(), **changes})
    joints = getattr(run_, "joints", False)
    link = _rig_of(rig, io, listen, n=run_.n if joints else 1)
    if isinstance(link, UdpRig):  # what run.json records: the addresses used
        io = IoSettings(**{**io.to_dict(), "rig_host": link.rig[0], "rig_port": link.rig[1],
                           "listen_host": link.listen[0], "listen_port": link.listen[1]})
    outdir = Path(out) if out is not None else None
    if outdir is not None:
        outdir.mkdir(parents=True, exist_ok=True)
    say = say or (lambda line: None)
    link.open()
    loop = None
    status = "interrupted"
    try:
        loop = (_JointLoop if joints else _Loop)(run_, io, link, outdir, realtime, say)
        loop.warm()
        if realtime:
            loop.rtline = realtime_setup(ask=privileges)
            say(loop.rtline)
        gc_was = gc.isenabled()
        gc.collect()
        gc.disable()
        try:
            status = loop.realtime_loop() if realtime else loop.lockstep()
        finally:
            if gc_was:
                gc.enable()
            if realtime and privileges:
                _undo_realtime()
    except KeyboardInterrupt:
        if loop is not None:
            loop.send_safe()
            _finish(loop, outdir, "interrupted")
        link.close()
        raise
    except BaseException:
        if loop is not None:
            loop.send_safe()
            if loop.log is not None:
                loop.flush()
                loop.log.close()
        link.close()
        raise
    loop.send_safe()  # the actuator is not left driven when the loop ends
    result = _finish(loop, outdir, status)
    link.close()
    return result


def _finish(loop: _Loop, outdir: Path | None, status: str) -> RigResult:
    result = loop.result(status)
    if loop.log is not None:
        loop.flush()
        loop.log.close()
    if outdir is not None:
        doc = {**result.stats, "metrics": result.metrics}
        text = json.dumps(_clean(doc), indent=2, allow_nan=False)
        atomic_write(outdir / "run.json", lambda fh: fh.write(text + "\n"))
    return result


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, np.floating | np.integer):
        return _clean(obj.item())
    return obj
