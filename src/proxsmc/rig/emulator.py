"""``proxsmc rig``: a rig emulator speaking the protocol of :mod:`proxsmc.rig.protocol`.

:class:`PlantEmulator` is the plant side of :func:`proxsmc.simulate`'s loop, one sample at
a time: the measurement chain at ``t_k`` (sensor noise with the noise bursts, spikes and
dropouts of ``[faults]``, then quantization, stuck sensor and delay) and the actuator
chain (saturation to the plant's limits, rate limit, valve lag), the plant integrated over
the period by the simulator's own integrator (:func:`proxsmc.engine.integrate.hold`, with
the run's method and substeps; the load change's parameters during its window).  Nothing
here restates a law: it calls the functions the simulation loop calls.

An n-joint robot's plant is :class:`JointEmulator` (the joint loop's sensors' side and RK4,
the same functions).  :class:`RigServer` serves either over UDP:

- lockstep (default): the command of sample k advances the plant by one period and is
  answered by the measurement of sample k+1; no clock, deterministic;
- realtime: the plant advances on the server's own clock at the sample period T, a
  measurement is sent every T whether or not a command came, and the last command received
  is held (zero-order hold, from the instant it arrived).

Fault options (seeded): ``drop`` (each measurement sent is lost with that probability),
``delay`` (each measurement leaves that many seconds late, from a timer: the server keeps
reading commands meanwhile), ``reorder`` (with that probability a measurement arrives
after the next one: in lockstep, where the next one does not exist yet, the previous
measurement is sent again after the current one), ``duplicate`` (sent twice),
``silent_after`` (no answer at all from that sample time on).
"""

from __future__ import annotations

import array
import collections
import math
import select
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .._jit import pure
from ..engine import controllers as L
from ..engine import integrate as I
from ..engine import record as E
from ..engine.disturbance import DYNAMIC
from ..params import ParameterError
from .protocol import OPEN_SEQ, command_size, pack, unpack, valid_seq

__all__ = ["PlantEmulator", "RigServer", "RigFaults"]

MAX_RECORDED = 100_000  # commands kept in RigStats.commands (the newest)
SPIN = 3e-4  # s before a tick from which the realtime server polls instead of sleeping
DRAIN = 64  # lockstep: datagrams already queued that stop() still serves (a command sent just
# before the stop is applied, not lost to a race between the two threads)

_faulty_measurement = pure(E.faulty_measurement)  # interpreted: compiles nothing
_faulty_actuator = pure(E.faulty_actuator)
_fault_on = pure(E.fault_on)


def _finite(u) -> bool:
    return bool(np.all(np.isfinite(u)))


class PlantEmulator:
    """The plant of a prepared run (:class:`proxsmc.simulate.Run`), stepped sample by sample
    exactly as the simulation loop steps it.

    ``measure()`` returns the measurement ``(q_m, qdot_m)`` of the current sample k (the
    sensor's velocity channel, as :func:`proxsmc.simulate` gives it to the velocity
    estimator); ``step(u)`` applies the input of sample k over ``[t_k, t_k+1]`` and moves
    to k+1.  ``advance(dt, u)`` integrates a part of a period (the realtime server's
    zero-order hold, no actuator faults)."""

    def __init__(self, run):
        if not run.compiled:
            raise ParameterError("the rig emulator needs a built-in plant and disturbance")
        a = run.arrays()
        self.run = run
        self.T = run.T
        self.N = run.N
        self.noise = a["noise"]
        self.fp = a["fp"]
        self.pp = a["pp"]
        self.pp_load = a["pp_load"]
        self.dp = a["dp"]
        self.faults = E.any_fault(self.fp)
        self.method = I.METHODS[run.integrator]
        self.nsub = run.substeps
        self.ptype = run.plant.ptype
        self.u_min, self.u_max = float(run.plant.u_min), float(run.plant.u_max)
        self.q, self.v = float(run.q0), float(run.qdot0)
        self.k = 0
        self.t = 0.0
        self.fs = np.full(E.N_FSTATE, math.nan)
        self.fs[E.FS_UPREV] = 0.0
        nbuf = 1
        if self.faults:
            nbuf = int(np.clip(self.fp[E.FP_DELAY_N], 0, E.MAX_DELAY)) + 1
        self.bq = np.zeros(nbuf)
        self.bv = np.zeros(nbuf)
        self.failures = 0  # integrator substeps that did not converge
        self._measured = -1

    n = 1  # one joint

    def u_safe(self) -> float:
        """The input held until the first command: the controller's safe output."""
        return float(self.run.controller.to_array()[L.C_USAFE])

    def warm(self) -> None:
        """Compile the integrator before the first packet (the first call of a numba law
        compiles it: seconds, which a waiting controller would count as timeouts)."""
        I.hold(self.method, self.ptype, DYNAMIC, self.pp, self.q, self.v, 0.0, self.T,
               self.nsub, self.u_min, self.u_min, 0.0, self.dp)

    @property
    def actuator_faults(self) -> bool:
        return bool(np.isfinite(self.fp[[2 * E.F_RATE, 2 * E.F_VALVE]]).any())

    def measure(self) -> tuple[float, float]:
        """The measurement of sample k: state + noise -> quantization -> stuck -> delay."""
        k = self.k
        qm, vm = self.q, self.v
        if self.noise.shape[1]:
            qm += self.noise[0, k]
            vm += self.noise[1, k]
        if self.faults:
            t = k * self.T
            mask = 0
            for kind in range(E.N_FKIND):
                if _fault_on(self.fp, kind, t, self.T):
                    mask |= 1 << kind
            self.fs[E.FS_MASK] = mask
            qm, vm = _faulty_measurement(self.fp, self.T, k, qm, vm, self.fs, self.bq, self.bv)
        self._measured = k
        return float(qm), float(vm)

    def _params(self):
        pp, tau, u_start = self.pp, 0.0, None
        if self.faults:
            mask = int(self.fs[E.FS_MASK])
            if mask & (1 << E.F_LOAD):
                pp = self.pp_load
            if mask & (1 << E.F_VALVE):
                tau = float(self.fp[E.FP_VALVE_TAU])
                u_start = float(self.fs[E.FS_UVALVE])
        return pp, tau, u_start

    def step(self, u: float) -> None:
        """Sample k's input (saturated, then through the actuator faults) over one period."""
        if self._measured != self.k:
            self.measure()  # the fault mask of sample k
        u = min(max(float(u), self.u_min), self.u_max)
        if self.faults:
            u = float(_faulty_actuator(self.fp, self.T, self.k, u, self.fs))
        pp, tau, u_start = self._params()
        t = self.k * self.T
        self.q, self.v, ok = I.hold(self.method, self.ptype, DYNAMIC, pp, self.q, self.v, t,
                                    self.T, self.nsub, u, u if u_start is None else u_start,
                                    tau, self.dp)
        if self.faults and tau > 0.0:
            self.fs[E.FS_UVALVE] = u + (self.fs[E.FS_UVALVE] - u) * math.exp(-self.T / tau)
        if not ok:
            self.failures += 1
        self.k += 1
        self.t = self.k * self.T

    def advance(self, t_from: float, dt: float, u: float) -> None:
        """Integrate ``dt`` [s] from ``t_from`` under the held input ``u`` (saturated), with
        substeps in proportion to the part of the period (at least one)."""
        if dt <= 0.0:
            return
        u = min(max(float(u), self.u_min), self.u_max)
        pp, _, _ = self._params()
        nsub = max(1, int(math.ceil(self.nsub * dt / self.T - 1e-9)))
        self.q, self.v, ok = I.hold(self.method, self.ptype, DYNAMIC, pp, self.q, self.v, t_from,
                                    dt, nsub, u, u, 0.0, self.dp)
        if not ok:
            self.failures += 1

    def next_sample(self) -> None:
        self.k += 1
        self.t = self.k * self.T


class JointEmulator:
    """An n-joint robot's plant (a :class:`proxsmc.robot.JointRun`), stepped sample by
    sample as :func:`proxsmc.engine.joints.joint_loop` steps it: the same interface as
    :class:`PlantEmulator` with arrays of n.  ``measure()``: each joint's sensor side
    (:func:`proxsmc.engine.joints.sense_joints`: noise, bursts, spikes, dropouts,
    quantization, stuck, delay); ``step(u)``: the torques limited, through the rate limit,
    held over the period by the loop's RK4 (:func:`proxsmc.engine.joints.advance_joints`)."""

    def __init__(self, run):
        from ..engine import joints as LJ

        a = run.arrays()
        self.run = run
        self.n = run.n
        self.T = run.T
        self.N = run.N
        self.nsub = run.substeps
        self.m = LJ.joint_measure(a["vel"], a["SP"], a["NZ"], a["FP"])
        self.pp, self.DP, self.dk = a["pp"], a["DP"], run.disturbance_kind
        self.u_min, self.u_max = a["ulo"], a["uhi"]
        ns = run.laws()  # (compiled, or interpreted for a Python robot or disturbance)
        self._sense, self._advance = ns["sense_joints"], ns["advance_joints"]
        self.jtype = run.plant.jtype if run.plant.compiled else LJ.ROBOT
        self.q, self.v = run.q0.copy(), run.qdot0.copy()
        self.W = np.zeros((10, self.n))
        self.k = 0
        self.t = 0.0
        self.failures = 0  # (RK4 has none: the interface's)
        self._measured = -1

    def warm(self) -> None:
        """Compile the sensors' side and the RK4 step on copies before the first packet."""
        from ..engine import joints as LJ

        m = LJ.joint_measure(self.m.vel, self.m.SP, self.m.NZ, self.m.FP)
        qm, vm = np.empty(self.n), np.empty(self.n)
        self._sense(0, self.T, self.q.copy(), self.v.copy(), m, qm, vm)
        self._advance(self.jtype, self.dk, self.pp, self.DP, self.q.copy(), self.v.copy(),
                      np.zeros(self.n), 0.0, self.T / self.nsub, 1, np.zeros((10, self.n)))

    @property
    def actuator_faults(self) -> bool:
        return bool(np.isfinite(self.m.FP[:, 2 * E.F_RATE]).any())

    def u_safe(self) -> np.ndarray:
        """The torques held until the first command: 0 within each joint's limits."""
        return np.minimum(np.maximum(0.0, self.u_min), self.u_max)

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        qm, vm = np.empty(self.n), np.empty(self.n)
        self._sense(self.k, self.T, self.q, self.v, self.m, qm, vm)
        self._measured = self.k
        return qm, vm

    def step(self, u) -> None:
        """Sample k's torques (limited, then through the rate limit) over one period."""
        if self._measured != self.k:
            self.measure()  # the fault mask of sample k
        u = np.minimum(np.maximum(np.asarray(u, dtype=float), self.u_min), self.u_max)
        if self.m.faults:
            for i in range(self.n):
                u[i] = _faulty_actuator(self.m.FP[i], self.T, self.k, u[i], self.m.FS[i])
        self._advance(self.jtype, self.dk, self.pp, self.DP, self.q, self.v, u, self.k * self.T,
                      self.T / self.nsub, self.nsub, self.W)
        self.k += 1
        self.t = self.k * self.T

    def advance(self, t_from: float, dt: float, u) -> None:
        """Integrate ``dt`` [s] from ``t_from`` under the held torques ``u`` (limited)."""
        if dt <= 0.0:
            return
        u = np.minimum(np.maximum(np.asarray(u, dtype=float), self.u_min), self.u_max)
        nsub = max(1, int(math.ceil(self.nsub * dt / self.T - 1e-9)))
        self._advance(self.jtype, self.dk, self.pp, self.DP, self.q, self.v, u, t_from,
                      dt / nsub, nsub, self.W)

    def next_sample(self) -> None:
        self.k += 1
        self.t = self.k * self.T


@dataclass
class RigFaults:
    """Fault options of the emulator (each probability in [0, 1], times in s)."""

    drop: float = 0.0
    delay: float = 0.0
    reorder: float = 0.0
    duplicate: float = 0.0
    silent_after: float | None = None
    seed: int = 0

    def __post_init__(self):
        for name in ("drop", "reorder", "duplicate"):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, int | float) or not 0.0 <= x <= 1.0:
                raise ParameterError(f"rig {name} must be a probability in [0, 1], got {x!r}")
        if not (isinstance(self.delay, int | float) and math.isfinite(self.delay)
                and self.delay >= 0.0):
            raise ParameterError(f"rig delay must be a time >= 0 s, got {self.delay!r}")
        if self.silent_after is not None and not (
                isinstance(self.silent_after, int | float) and math.isfinite(self.silent_after)
                and self.silent_after >= 0.0):
            raise ParameterError(f"rig silent_after must be a time >= 0 s, got "
                                 f"{self.silent_after!r}")


@dataclass
class RigStats:
    """What the server did (counts), and per command its seq, u and round trip [s]."""

    received: int = 0
    sent: int = 0
    applied: int = 0
    resent: int = 0
    dropped: int = 0
    delayed: int = 0
    reordered: int = 0
    duplicated: int = 0
    silenced: int = 0
    malformed: int = 0
    foreign: int = 0
    ignored: int = 0
    lateness_max: float = 0.0
    # (seq, u, arrival time [perf_counter s]) of the last MAX_RECORDED commands
    commands: collections.deque = field(
        default_factory=lambda: collections.deque(maxlen=MAX_RECORDED))
    reordered_at: list = field(default_factory=list)  # seqs of the measurements reordered
    rtt: array.array = field(default_factory=lambda: array.array("d"))  # s, per command

    def summary(self) -> dict:
        lists = ("commands", "rtt", "reordered_at")
        out = {k: v for k, v in self.__dict__.items() if k not in lists}
        if self.rtt:
            r = np.asarray(self.rtt)
            out["rtt_p50_s"] = float(np.percentile(r, 50))
            out["rtt_p99_s"] = float(np.percentile(r, 99))
            out["rtt_p999_s"] = float(np.percentile(r, 99.9))
            out["rtt_max_s"] = float(r.max())
        return out


class RigServer:
    """The emulator of a scenario's plant behind a UDP socket (see the module docstring).

    ``RigServer(scenario, host, port)``; ``serve()`` runs until the last sample's command is
    applied (lockstep) or the run's duration is over (realtime), ``stop()`` (from another
    thread), or ``idle`` seconds pass without a packet; ``address`` is the bound address
    (port 0 picks a free one).  The controller's address is the sender of the first opening
    command; packets from any other address are counted and ignored."""

    def __init__(self, scenario, host: str = "127.0.0.1", port: int = 9000, *,
                 realtime: bool = False, faults: RigFaults | None = None,
                 duration: float | None = None, idle: float | None = None,
                 privileges: bool = True, say=None):
        from ..scenario import load_scenario

        self.say = say
        self.privileges = bool(privileges)
        self.rtline = ""
        sc = load_scenario(scenario)
        if duration is not None:
            sc = sc.with_values({"simulation.duration": duration})
        self.scenario = sc
        self.run = sc.run()
        if getattr(self.run, "open_loop", False):
            raise ParameterError("proxsmc rig needs a closed-loop scenario (it has [input])")
        joints = getattr(self.run, "joints", False)
        self.emu = JointEmulator(self.run) if joints else PlantEmulator(self.run)
        self.emu.warm()
        self.realtime = bool(realtime)
        if self.realtime and self.emu.actuator_faults:
            raise ParameterError("[faults] rate_limit and valve are emulated in lockstep only "
                                 "(the realtime rig holds each command as it arrives)")
        self.faults = faults if faults is not None else RigFaults()
        self.idle = idle
        self.n = self.emu.n
        self.stats = RigStats()
        self._rng = np.random.default_rng([self.faults.seed, 0x816])
        self._stop = threading.Event()
        from .protocol import resolve

        ip, port = resolve(host, port, "rig --listen")
        fam = socket.AF_INET6 if ":" in ip else socket.AF_INET
        self.sock = socket.socket(fam, socket.SOCK_DGRAM)
        try:
            self.sock.bind((ip, port))
        except OSError as exc:
            self.sock.close()
            raise ParameterError(f"rig: cannot listen on {ip}:{port} "
                                 f"({exc.strerror or exc})") from None
        self.address = self.sock.getsockname()[:2]
        self.peer = None
        self._last_meas = None  # the previous measurement's bytes (reorder in lockstep)
        self._held_back = None  # a measurement held back (reorder in realtime)
        self._sent_at: dict[int, float] = {}

    # -- sending with faults -------------------------------------------------------------
    def _measurement(self) -> bytes:
        qm, vm = self.emu.measure()
        return pack((float(self.emu.k), self.emu.k * self.emu.T,
                     *np.atleast_1d(qm).tolist(), *np.atleast_1d(vm).tolist()))

    def _silent(self) -> bool:
        s = self.faults.silent_after
        return s is not None and self.emu.k * self.emu.T >= s - 1e-9 * self.emu.T

    def _send(self, data: bytes, seq: int, lockstep: bool) -> None:
        st = self.stats
        if self._silent():
            st.silenced += 1
            return
        f = self.faults
        if f.drop and self._rng.random() < f.drop:
            st.dropped += 1
            return
        if f.delay > 0.0:  # a timer: the server goes on reading commands meanwhile
            st.delayed += 1
            timer = threading.Timer(f.delay, self._raw_send, (data, seq))
            timer.daemon = True
            timer.start()
            return
        if f.reorder and self._rng.random() < f.reorder:
            if lockstep:
                self._raw_send(data, seq)
                if self._last_meas is not None and self._last_meas[1] < seq:
                    st.reordered += 1  # an older measurement arrives after this one
                    st.reordered_at.append(seq)
                    self._raw_send(*self._last_meas)
                self._last_meas = (data, seq)
                return
            st.reordered += 1
            st.reordered_at.append(seq)
            self._held_back = (data, seq)  # sent after the next one
            return
        self._raw_send(data, seq)
        if f.duplicate and self._rng.random() < f.duplicate:
            st.duplicated += 1
            self._raw_send(data, seq)
        if not lockstep and self._held_back is not None:
            self._raw_send(*self._held_back)
            self._held_back = None
        self._last_meas = (data, seq)

    def _raw_send(self, data: bytes, seq: int) -> None:
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            return
        self.stats.sent += 1
        self._sent_at.setdefault(seq, time.perf_counter())

    # -- receiving ----------------------------------------------------------------------
    def _command(self, data: bytes, addr):
        """(seq, u) of a command from the controller, None for anything else (counted)."""
        st = self.stats
        vals = unpack(data, command_size(self.n))
        if vals is None or not valid_seq(vals[0]):
            st.malformed += 1
            return None
        if self.peer is None:
            if vals[0] != OPEN_SEQ:
                st.ignored += 1
                return None
            self.peer = addr
        elif addr[:2] != self.peer[:2]:
            st.foreign += 1
            return None
        st.received += 1
        return int(vals[0]), (vals[1] if self.n == 1 else np.array(vals[1:]))

    def stop(self) -> None:
        """Ask ``serve()`` to return (from another thread). In lockstep it first serves the
        datagrams already queued (at most ``DRAIN``), so a command sent before the stop counts."""
        self._stop.set()

    def close(self) -> None:
        self.sock.close()

    def serve(self) -> RigStats:
        """Serve until done (see the class docstring); returns the statistics."""
        import gc

        gc_was = gc.isenabled()
        try:
            if self.realtime:
                from .loop import _undo_realtime, realtime_setup

                self.rtline = realtime_setup(ask=self.privileges)
                if self.say is not None:
                    self.say(self.rtline)
                gc.collect()
                gc.disable()
                try:
                    self._serve_realtime()
                finally:
                    if self.privileges:
                        _undo_realtime()
            else:
                self._serve_lockstep()
        finally:
            if gc_was:
                gc.enable()
            self.close()
        return self.stats

    def _recv(self, wait: float):
        r, _, _ = select.select([self.sock], [], [], max(wait, 0.0))
        if not r:
            return None
        try:
            return self.sock.recvfrom(4096)
        except OSError:
            return None

    def _serve_lockstep(self) -> None:
        emu, st = self.emu, self.stats
        current = None  # the measurement of sample k (bytes)
        last_packet = time.monotonic()
        drain = DRAIN  # after stop(): the datagrams already queued, then return
        while drain > 0:
            stopping = self._stop.is_set()
            got = self._recv(0.0 if stopping else 0.05)
            now = time.monotonic()
            if stopping:
                if got is None:
                    return
                drain -= 1
            if got is None:
                if self.idle is not None and now - last_packet > self.idle:
                    return
                continue
            last_packet = now
            cmd = self._command(*got)
            if cmd is None:
                continue
            seq, u = cmd
            st.commands.append((seq, u, time.perf_counter()))
            if current is None:
                current = self._measurement()
            if seq == emu.k and _finite(u):
                sent = self._sent_at.pop(seq, None)
                if sent is not None:
                    st.rtt.append(time.perf_counter() - sent)
                emu.step(u)
                st.applied += 1
                if emu.k > emu.N:
                    return  # the last sample's command: the run is over
                current = self._measurement()
                self._send(current, emu.k, True)
            elif seq < emu.k:
                st.resent += 1  # the opening, or a timeout's safe output: send sample k again
                self._send(current, emu.k, True)
            else:
                st.ignored += 1

    def _serve_realtime(self) -> None:
        emu, st, T = self.emu, self.stats, self.emu.T
        last_packet = time.monotonic()
        while self.peer is None:  # wait for the opening
            if self._stop.is_set():
                return
            got = self._recv(0.05)
            if got is None:
                if self.idle is not None and time.monotonic() - last_packet > self.idle:
                    return
                continue
            self._command(*got)
        u_held = self.emu.u_safe()  # until the first command
        seq_held = -1
        t0 = time.perf_counter()
        seg_start = 0.0  # time within the period since which u_held applies
        self._send(self._measurement(), 0, False)
        while not self._stop.is_set() and emu.k < emu.N:
            deadline = t0 + (emu.k + 1) * T
            while True:  # commands until the next tick, each held from its arrival on
                now = time.perf_counter()
                left = deadline - now
                if left <= 0.0:
                    break
                # a blocking wait until shortly before the tick, then polling (busy wait)
                got = self._recv(left - SPIN if left > SPIN + 1e-4 else 0.0)
                if got is None:
                    continue
                last_packet = time.monotonic()
                cmd = self._command(*got)
                if cmd is None:
                    continue
                seq, u = cmd
                arrival = time.perf_counter()
                st.commands.append((seq, u, arrival))
                if seq >= seq_held and _finite(u):
                    sent = self._sent_at.pop(seq, None)
                    if sent is not None:
                        st.rtt.append(arrival - sent)
                    t_in = min(max(arrival - t0 - emu.k * T, 0.0), T)
                    emu.advance(emu.k * T + seg_start, t_in - seg_start, u_held)
                    seg_start = t_in
                    u_held, seq_held = u, seq
                    st.applied += 1
            late = time.perf_counter() - deadline
            st.lateness_max = max(st.lateness_max, late)
            emu.advance(emu.k * T + seg_start, T - seg_start, u_held)
            seg_start = 0.0
            emu.next_sample()
            self._send(self._measurement(), emu.k, False)
            if self.idle is not None and time.monotonic() - last_packet > self.idle:
                return

