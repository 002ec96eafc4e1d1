"""proxsmc rig / proxsmc run: the loop with a rig, on loopback only, each test bounded.

The oracle of the lockstep tests is :func:`proxsmc.simulate` of the same scenario: the
loop computes its inputs from the rig's measurements through the same functions, the rig
steps the plant through the same integrator, so the inputs must agree bit for bit."""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import proxsmc
from proxsmc.cli import main as cli_main
from proxsmc.rig import CallableRig, PlantEmulator, Rig, RigFaults, RigServer
from proxsmc.rig import loop as rigloop
from proxsmc.rig.protocol import IoSettings, pack, parse_address
from proxsmc.simulate import metrics_of

DURATION = 0.3  # s of samples (300 at 1 kHz): each lockstep run is a fraction of a second


def short(name="pma-tracking", duration=DURATION, **values):
    vals = {"simulation.duration": duration, **values}
    return proxsmc.load_scenario(name).with_values(vals)


@contextlib.contextmanager
def serving(sc, **kw):
    """A RigServer on a free loopback port in a thread, always stopped and joined.  Its idle
    limit (a guard against a test that never connects: the server is stopped at the end in
    any case) outlasts the controller's warm-up, which compiles the law on an empty cache
    before the first packet (11 s here: a 10 s limit lost the rig on a cold start)."""
    kw.setdefault("idle", 120.0)
    srv = RigServer(sc, "127.0.0.1", 0, **kw)
    th = threading.Thread(target=srv.serve, daemon=True)
    th.start()
    try:
        yield srv
    finally:
        srv.stop()
        th.join(timeout=10)
        assert not th.is_alive()


def run_against(sc, **kw):
    faults = kw.pop("faults", None)
    with serving(sc, faults=faults) as srv:
        res = proxsmc.run(sc, rig=srv.address, **kw)
    return res, srv


def assert_complete(res):
    """Every sample 0..N answered exactly once (nothing lost)."""
    seq = res["seq"]
    assert np.array_equal(seq, np.arange(len(seq)))
    assert res.stats["samples"] == len(seq)


# -- lockstep == simulate ---------------------------------------------------------------------
@pytest.mark.parametrize("name", ["pma-tracking", "pendulum-tracking", "msd-tracking",
                                  "reproduce-noisy-sensor-levant",
                                  "reproduce-noisy-sensor-difference",
                                  "reproduce-modelfree-heavy-error"])
def test_lockstep_reproduces_simulate_bit_for_bit(name, tmp_path):
    sc = short(name)
    sim = proxsmc.simulate(sc)
    res, srv = run_against(sc, out=tmp_path)
    assert isinstance(res, proxsmc.SimulationResult) and res.completed
    assert_complete(res)
    assert np.array_equal(res["u"], sim["u"])  # bit for bit
    assert np.array_equal(res["q"], sim["q_meas"])  # what the rig measured
    assert np.array_equal(res["qdot_meas"], sim["qdot_meas"])  # the loop's velocity estimate
    for key in ("timeouts", "dropped", "missing"):
        assert res.stats[key] == 0
    assert srv.stats.applied == len(sim["u"])
    # the loop's metrics are of the measured position (it knows no other): simulate's
    # trajectory with q_meas in place of q gives the same numbers
    data = {name: sim[name] for name in ("qd", "u", *proxsmc.SIGNALS)}
    expected = metrics_of(sc.run(), {**data, "q": sim["q_meas"]})
    assert res.metrics == pytest.approx(expected, rel=1e-12, abs=1e-300, nan_ok=True)
    if not sc.sensor.noise_q:
        assert res.metrics["rmse"] == sim.metrics["rmse"]
    doc = json.loads((tmp_path / "run.json").read_text())
    assert doc["samples"] == len(sim["u"]) and doc["status"] == "completed"
    pd = pytest.importorskip("pandas")
    log = pd.read_parquet(tmp_path / "log.parquet")
    assert list(log.columns) == list(rigloop.LOG_COLUMNS)
    assert np.array_equal(log["seq"].to_numpy(), np.arange(len(sim["u"])))
    assert np.array_equal(log["u"].to_numpy(), sim["u"])


def faulty_tables(actuator=False):
    tables = short(duration=0.4).tables
    tables["faults"] = {
        "seed": 4, "delay": {"start": 0.05, "duration": 0.1, "samples": 3},
        "quantization": {"start": 0.0, "step": 1e-5},
        "dropout": {"start": 0.2, "duration": 0.05, "probability": 0.5},
        "stuck": {"start": 0.3, "duration": 0.02},
        "spikes": {"start": 0.1, "magnitude": 1e-4, "rate": 50.0},
        "noise_burst": {"start": 0.25, "duration": 0.05, "std_q": 1e-5},
        "load_change": {"start": 0.15, "mass": 12.0}}
    if actuator:
        tables["faults"]["rate_limit"] = {"start": 0.1, "rate": 2000.0}
        tables["faults"]["valve"] = {"start": 0.2, "tau": 0.01}
    return proxsmc.Scenario(tables)


def test_scenario_faults_reproduce_simulate():
    """The rig's measurement chain (noise, bursts, spikes, dropouts, quantization, stuck,
    delay) and load change are the simulator's: same measurements, same inputs; a dropout
    (NaN position) is counted and answered as a refused measurement."""
    sc = faulty_tables()
    sim = proxsmc.simulate(sc)
    res, _ = run_against(sc)
    assert_complete(res)
    assert np.array_equal(res["u"], sim["u"])
    assert np.array_equal(res["q"], sim["q_meas"], equal_nan=True)
    n_nan = int(np.isnan(sim["q_meas"]).sum())
    assert n_nan > 0
    assert res.stats["dropped_nonfinite"] == n_nan
    assert res.stats["invalid"] >= n_nan
    assert res.stats["timeouts"] == 0


def test_actuator_faults_reproduce_simulate_measurements():
    """Rate limit and valve lag act on the rig: the loop's commands are the controller's
    (before the rate limit), the measurements are the simulator's bit for bit."""
    sc = faulty_tables(actuator=True)
    sim = proxsmc.simulate(sc)
    res, _ = run_against(sc)
    assert_complete(res)
    assert np.array_equal(res["q"], sim["q_meas"], equal_nan=True)
    assert np.array_equal(res["qdot"], sim["qdot_meas"], equal_nan=True)
    ok = np.isfinite(sim["u_cmd"])
    sat = np.clip(sim["u_cmd"][ok], sc.plant.u_min, sc.plant.u_max)
    assert np.array_equal(res["u"][ok], sat)  # the controller's own output


def test_callable_rig_reproduces_simulate():
    """A Rig that is a Python callable (no sockets): the emulator wrapped by hand."""
    sc = short()
    sim = proxsmc.simulate(sc)
    emu = PlantEmulator(sc.run())
    seen = []

    def rig(seq, u):
        seen.append((seq, float(u[0])))
        if seq == emu.k:
            emu.step(float(u[0]))
        if emu.k > emu.N:
            return None
        q, v = emu.measure()
        return (emu.k, emu.k * emu.T, q, v)

    res = proxsmc.run(sc, rig=CallableRig(rig))
    assert_complete(res)
    assert np.array_equal(res["u"], sim["u"])
    assert seen[0][0] == -1 and math.isnan(seen[0][1])  # the opening
    u_safe = float(sc.controller.to_array()[proxsmc.engine.controllers.C_USAFE])
    assert seen[-1] == (emu.N, u_safe)  # the safe output at the end


# -- the rig's fault options ------------------------------------------------------------------
def test_drop_gives_one_timeout_per_lost_measurement():
    sc = short()
    sim = proxsmc.simulate(sc)
    res, srv = run_against(sc, faults=RigFaults(drop=0.05, seed=3), timeout=0.05)
    assert srv.stats.dropped > 3
    assert res.stats["timeouts"] == srv.stats.dropped
    assert res.stats["safe_sent"] == srv.stats.dropped + 1  # + the one at the end
    assert_complete(res)
    assert np.array_equal(res["u"], sim["u"])  # lockstep: a lost packet changes nothing
    flagged = (res["flags"].astype(int) & rigloop.FLAG_SAFE) != 0
    assert int(flagged.sum()) >= 1


def test_duplicates_are_dropped_and_counted():
    sc = short()
    sim = proxsmc.simulate(sc)
    res, srv = run_against(sc, faults=RigFaults(duplicate=0.1, seed=5))
    assert srv.stats.duplicated > 5
    assert res.stats["dropped_duplicate"] == srv.stats.duplicated
    assert_complete(res)
    assert np.array_equal(res["u"], sim["u"])


def test_reordered_packets_are_dropped_and_counted():
    sc = short()
    sim = proxsmc.simulate(sc)
    res, srv = run_against(sc, faults=RigFaults(reorder=0.1, seed=6))
    assert srv.stats.reordered > 5
    # each reordered measurement k brings k - 1 after it, read while k + 1 is awaited (the
    # last sample's is never read: the loop is over)
    late = [k for k in srv.stats.reordered_at if k < len(sim["u"]) - 1]
    assert res.stats["dropped_out_of_order"] == len(late)
    assert_complete(res)
    assert np.array_equal(res["u"], sim["u"])


def test_delay_below_timeout_changes_nothing():
    sc = short(duration=0.05)
    sim = proxsmc.simulate(sc)
    res, srv = run_against(sc, faults=RigFaults(delay=0.004), timeout=0.05)
    assert res.stats["timeouts"] == 0 and srv.stats.delayed >= len(sim["u"])
    assert res.stats["wait_p50_s"] >= 0.004
    assert np.array_equal(res["u"], sim["u"])


def test_delay_above_timeout_sends_safe_output_and_loses_nothing():
    sc = short(duration=0.02)
    sim = proxsmc.simulate(sc)
    res, srv = run_against(sc, faults=RigFaults(delay=0.012), timeout=0.005)
    assert res.completed
    assert res.stats["timeouts"] >= len(sim["u"]) // 2
    assert res.stats["dropped_duplicate"] >= 1  # the answers to the safe output's resend
    assert_complete(res)
    assert np.array_equal(res["u"], sim["u"])


def test_silent_rig_gets_the_safe_output_within_timeout(tmp_path):
    sc = short()
    timeout, max_timeouts = 0.02, 5
    u_safe = float(sc.controller.to_array()[proxsmc.engine.controllers.C_USAFE])
    with serving(sc, faults=RigFaults(silent_after=0.1)) as srv:
        res = proxsmc.run(sc, rig=srv.address, timeout=timeout, max_timeouts=max_timeouts,
                          out=tmp_path)
        time.sleep(0.05)  # let the server read the last safe output
    assert res.status == "rig lost" and not res.completed
    assert res.stats["samples"] == 100  # samples 0..99 (t < 0.1 s)
    assert res.stats["max_consecutive_timeouts"] == max_timeouts
    assert res.stats["timeouts"] >= max_timeouts  # (a loaded machine may add a late one)
    cmds = srv.stats.commands
    last_valid = [c for c in cmds if c[0] == 99 and c[1] != u_safe]
    safe = [c for c in cmds if c[0] == 99 and c[1] == u_safe]
    assert len(last_valid) == 1 and len(safe) == max_timeouts + 1
    first_safe = safe[0][2] - last_valid[0][2]
    assert timeout * 0.9 <= first_safe <= timeout + 0.1  # within the timeout (+ scheduling)
    assert json.loads((tmp_path / "run.json").read_text())["status"] == "rig lost"


def test_cli_exit_status_when_the_rig_is_lost(tmp_path, capsys):
    sc_path = tmp_path / "s.toml"
    sc = short(duration=0.05)
    sc_path.write_text(sc.to_toml())
    with serving(sc, faults=RigFaults(silent_after=0.0)) as srv:
        h, p = srv.address
        rc = cli_main(["run", str(sc_path), "--rig", f"{h}:{p}", "--timeout", "0.01",
                       "--max-timeouts", "3", "--out", str(tmp_path / "o")])
    assert rc == rigloop.EXIT_LOST
    err = capsys.readouterr().err
    assert "safe output" in err and "Traceback" not in err


# -- who may talk to the loop -----------------------------------------------------------------
class FakeRig:
    """A hand-driven rig socket (and a foreign one on another port) for the refusal tests."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(5.0)
        self.other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.other.bind(("127.0.0.1", 0))
        self.address = self.sock.getsockname()
        self.got = []

    def recv(self):
        data, addr = self.sock.recvfrom(100)
        self.got.append(struct.unpack(f"<{len(data) // 8}d", data))
        return addr

    def close(self):
        self.sock.close()
        self.other.close()


def test_malformed_and_foreign_packets_are_refused():
    sc = short(duration=0.001)  # samples 0 and 1
    fake = FakeRig()
    bad = [b"\x00" * 24, pack((0.0, 0.0, 0.03)), pack((0.0, 0.0, 0.03, 0.0, 1.0)),
           pack((0.5, 0.0, 0.03, 0.0)), pack((0.0, math.inf, 0.03, 0.0)),
           pack((0.0, 0.0, math.inf, 0.0)), pack((0.0, 0.0, 0.03, -math.inf)),
           pack((-3.0, 0.0, 0.03, 0.0)), pack((math.nan, 0.0, 0.03, 0.0))]
    q0 = float(sc.run().q0)

    def drive():
        addr = fake.recv()  # the opening
        fake.other.sendto(pack((0.0, 0.0, 0.02, 5.0)), addr)  # foreign: never used
        time.sleep(0.02)
        for b in bad:
            fake.sock.sendto(b, addr)
        fake.sock.sendto(pack((0.0, 0.0, q0, 0.0)), addr)
        fake.recv()
        fake.sock.sendto(pack((1.0, 0.001, q0, 0.0)), addr)
        fake.recv()

    th = threading.Thread(target=drive, daemon=True)
    th.start()
    try:
        res = proxsmc.run(sc, rig=fake.address, timeout=1.0, max_timeouts=2)
    finally:
        th.join(timeout=10)
        fake.close()
    assert res.completed
    assert res.stats["dropped_malformed"] == len(bad)
    assert res.stats["dropped_foreign"] == 1
    assert res.stats["timeouts"] == 0
    assert np.array_equal(res["q"], [q0, q0])  # the foreign q = 0.02 never reached the law
    assert [g[0] for g in fake.got[:3]] == [-1.0, 0.0, 1.0]


def test_loop_and_rig_bind_loopback_by_default():
    io = IoSettings()
    assert io.rig_host == "127.0.0.1" and io.listen_host == "127.0.0.1"
    sc = short(duration=0.001)
    srv = RigServer(sc, port=0)
    try:
        assert srv.address[0] == "127.0.0.1"
    finally:
        srv.close()


# -- Ctrl-C ------------------------------------------------------------------------------------
def test_ctrl_c_sends_the_safe_output_and_keeps_the_log(tmp_path, monkeypatch):
    monkeypatch.setattr(rigloop, "CHUNK", 20)
    sc = short()
    emu = PlantEmulator(sc.run())
    u_safe = float(sc.controller.to_array()[proxsmc.engine.controllers.C_USAFE])
    seen = []

    def rig(seq, u):
        seen.append((seq, float(u[0])))
        if seq == 50:
            raise KeyboardInterrupt
        if seq == emu.k:
            emu.step(float(u[0]))
        q, v = emu.measure()
        return (emu.k, emu.k * emu.T, q, v)

    with pytest.raises(KeyboardInterrupt):
        proxsmc.run(sc, rig=CallableRig(rig), out=tmp_path)
    # the interrupt came while command 50 was going out: sample 49 was the last answered,
    # and the safe output went out after the interrupt
    assert seen[-1] == (49, u_safe)
    doc = json.loads((tmp_path / "run.json").read_text())
    assert doc["status"] == "interrupted" and doc["samples"] == 50
    pd = pytest.importorskip("pandas")
    log = pd.read_parquet(tmp_path / "log.parquet")
    assert np.array_equal(log["seq"].to_numpy(), np.arange(50))
    assert len(list((tmp_path / "log.parquet").glob("part-*.parquet"))) == 3  # 20 + 20 + 10


def test_log_is_written_in_chunks_as_the_run_goes(tmp_path, monkeypatch):
    monkeypatch.setattr(rigloop, "CHUNK", 100)
    sc = short()
    parts_seen = []
    emu = PlantEmulator(sc.run())

    def rig(seq, u):
        if seq == 250:  # mid-run: the first two chunks are on disk already
            time.sleep(0.2)
            parts_seen.append(len(list((tmp_path / "log.parquet").glob("part-*.parquet"))))
        if seq == emu.k:
            emu.step(float(u[0]))
        if emu.k > emu.N:
            return None
        q, v = emu.measure()
        return (emu.k, emu.k * emu.T, q, v)

    res = proxsmc.run(sc, rig=CallableRig(rig), out=tmp_path)
    assert res.completed and parts_seen == [2]
    assert len(list((tmp_path / "log.parquet").glob("part-*.parquet"))) == 4


# -- real time ---------------------------------------------------------------------------------
def test_realtime_loop_against_realtime_rig(tmp_path):
    """A short real-time run on this (shared, loaded) machine: it completes and reports its
    timing; no timing figure is asserted."""
    sc = short(duration=0.3)
    with serving(sc, realtime=True, duration=0.5) as srv:
        res = proxsmc.run(sc, rig=srv.address, realtime=True, out=tmp_path, timeout=0.1)
    assert res.status == "completed"
    s = res.stats
    assert s["mode"] == "realtime" and s["samples"] >= 50  # of 301 (a loaded machine)
    assert s["samples"] + s["missing"] <= len(res["t"])
    assert s["lateness_p99_s"] is not None and s["lateness_max_s"] >= s["lateness_p50_s"]
    assert s["realtime_privileges"].startswith("real-time: ")
    assert srv.stats.applied >= 50
    assert s["samples"] + s["skipped_periods"] >= 50


def test_realtime_reorder_and_drop_are_counted():
    """On the realtime rig a reordered measurement comes right after the next one: the loop
    answers the newer and counts the older out of order; a dropped one is missing."""
    sc = short(duration=0.3)
    faults = RigFaults(reorder=0.05, drop=0.05, seed=2)
    with serving(sc, realtime=True, duration=0.5, faults=faults) as srv:
        res = proxsmc.run(sc, rig=srv.address, realtime=True, timeout=0.1)
    s = res.stats
    assert res.status == "completed"
    assert srv.stats.reordered >= 3 and srv.stats.dropped >= 3
    assert 1 <= s["dropped_out_of_order"] <= srv.stats.reordered
    assert s["missing"] >= 1
    seq = res["seq"][np.isfinite(res["seq"])]
    assert np.all(np.diff(seq) > 0)  # never an old measurement used after a newer one


# -- [io] table and CLI errors -------------------------------------------------------------
def test_io_table_is_validated():
    base = short().tables
    ok = proxsmc.Scenario({**base, "io": {"rig_port": 9100, "timeout": 0.03}})
    assert ok.io.rig_port == 9100 and ok.io.timeout == 0.03
    assert ok.resolved()["io"]["max_timeouts"] == 20
    for bad, msg in [({"rig_prot": 1}, "unknown key 'rig_prot'"),
                     ({"rig_port": 0}, "rig_port"), ({"rig_port": 70000}, "rig_port"),
                     ({"timeout": 0.0}, "timeout"), ({"timeout": "1"}, "timeout"),
                     ({"max_timeouts": 0}, "max_timeouts"), ({"max_timeouts": 1.5}, "integer"),
                     ({"rig_host": ""}, "rig_host"), ({"listen_host": "a b"}, "listen_host")]:
        with pytest.raises(proxsmc.ScenarioError, match=msg):
            proxsmc.Scenario({**base, "io": bad})


def test_parse_address():
    assert parse_address("127.0.0.1:9000") == ("127.0.0.1", 9000)
    assert parse_address("[::1]:9") == ("::1", 9)
    for bad in ("9000", "host:", "h:99999", ":9000", "h:x"):
        with pytest.raises(proxsmc.ParameterError):
            parse_address(bad)


@pytest.mark.parametrize("argv", [
    ["run", "pma-tracking", "--rig", "nonsense"],
    ["run", "pma-tracking", "--rig", "127.0.0.1:99999"],
    ["run", "pma-tracking", "--duration", "-1"],
    ["run", "no-such-scenario"],
    ["rig", "pma-tracking", "--listen", "127.0.0.1:port"],
    ["rig", "pma-tracking", "--drop", "1.5"],
    ["rig", "pma-tracking", "--listen", "192.0.2.1:9000"],  # not an address of this host
])
def test_cli_user_errors_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(cli_main(argv))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "error" in err and "Traceback" not in err


def test_rig_base_class_needs_send_and_receive():
    with pytest.raises(NotImplementedError):
        Rig().send(b"")
    with pytest.raises(proxsmc.ParameterError, match="rig must be"):
        proxsmc.run(short(), rig="127.0.0.1:9000")


def test_stop_still_serves_the_commands_already_queued():
    """A command sent just before stop() is applied: the race a C client that exits at once
    (and the test that then stops the server) once lost a sample to."""
    from proxsmc.rig.protocol import OPEN_SEQ, command_size

    sc = short(duration=0.05)
    srv = RigServer(sc, "127.0.0.1", 0, idle=10.0)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as cli:
        cli.sendto(pack([OPEN_SEQ] + [0.0] * (command_size(srv.n) - 1)), srv.address)
        srv.stop()  # before the server reads anything: the opening waits in the socket
        stats = srv.serve()
    assert stats.received == 1 and stats.resent == 1  # the opening answered, then the stop


# -- a C controller against proxsmc rig ---------------------------------------------------------
CC = shutil.which(os.environ.get("CC") or "cc")


@pytest.mark.skipif(CC is None, reason="no C compiler on PATH")
def test_exported_c_controller_runs_against_the_rig(tmp_path):
    from proxsmc.codegen import CFLAGS

    sc = short(duration=0.2)
    sim = proxsmc.simulate(sc)
    sc_path = tmp_path / "s.toml"
    sc_path.write_text(sc.to_toml())
    assert cli_main(["export-c", str(sc_path), "--out", str(tmp_path), "--prefix", "ctl",
                     "--udp"]) == 0
    exe = tmp_path / "ctl_udp"
    subprocess.run([CC, *CFLAGS, str(tmp_path / "ctl.c"), str(tmp_path / "ctl_udp.c"), "-lm",
                    "-o", str(exe)], check=True, capture_output=True, text=True)
    ref = sc.run().ref_array().T
    text = "\n".join(",".join(repr(float(x)) for x in row) for row in ref) + "\n"
    with serving(sc) as srv:
        h, p = srv.address
        out = subprocess.run([str(exe), h, str(p), "0.5", "5"], input=text,
                             capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    rows = np.array([[float(x) for x in line.split(",")] for line in out.stdout.split()[1:]])
    assert np.array_equal(rows[:, 0], np.arange(len(sim["u"])))
    # the C law agrees with the compiled one to rounding (tests/test_codegen.py: 1e-12
    # relative per step); in closed loop the rounding differences feed back through the
    # plant, so the inputs are compared to 1e-9 of the input range (gcc 12 on x86-64 gave
    # the very same bits)
    span = sc.plant.u_max - sc.plant.u_min
    assert np.max(np.abs(rows[:, 1] - sim["u"])) <= 1e-9 * span
    assert srv.stats.applied == len(sim["u"])


# -- the two commands in their own processes -----------------------------------------------------
def _cli(*args):
    return [sys.executable, "-c", "import sys; from proxsmc.cli import main; sys.exit(main())",
            *args]


def test_cli_rig_and_run_in_processes(tmp_path):
    """proxsmc rig in a subprocess, proxsmc run in another: the run completes and its log
    holds simulate's inputs."""
    sc_path = tmp_path / "s.toml"
    sc = short(duration=0.1)
    sc_path.write_text(sc.to_toml())
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rig = subprocess.Popen(_cli("rig", str(sc_path), "--listen", f"127.0.0.1:{port}",
                                "--idle", "30", "--out", str(tmp_path / "rig")),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = rig.stdout.readline()  # the rig listens once it has said so
        assert "lockstep on 127.0.0.1" in line, rig.stderr.read()
        out = subprocess.run(_cli("run", str(sc_path), "--rig", f"127.0.0.1:{port}",
                                  "--out", str(tmp_path / "run")),
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        assert rig.wait(timeout=30) == 0
    finally:
        if rig.poll() is None:
            rig.kill()
            rig.wait()
    pd = pytest.importorskip("pandas")
    log = pd.read_parquet(tmp_path / "run" / "log.parquet")
    assert np.array_equal(log["u"].to_numpy(), proxsmc.simulate(sc)["u"])
    rig_doc = json.loads((tmp_path / "rig" / "rig.json").read_text())
    assert rig_doc["applied"] == len(log)


def test_sigint_sends_the_safe_output_and_exits_130(tmp_path):
    sc_path = tmp_path / "s.toml"
    # long enough (2 ms a sample: 2 min) that a loaded machine cannot finish the run before the
    # signal is sent; the signal stops it after the first samples anyway
    sc = short(duration=60.0)
    sc_path.write_text(sc.to_toml())
    u_safe = float(sc.controller.to_array()[proxsmc.engine.controllers.C_USAFE])
    with serving(sc, faults=RigFaults(delay=0.002)) as srv:
        h, p = srv.address
        # started with SIGINT ignored, as a background job of a script inherits it (and as this
        # suite's process had it after an earlier test): the loop must still stop on it
        proc = subprocess.Popen(_cli("run", str(sc_path), "--rig", f"{h}:{p}", "--out",
                                     str(tmp_path / "o")),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
        try:
            end = time.monotonic() + 60
            while srv.stats.applied < 20 and time.monotonic() < end:  # the loop is running
                time.sleep(0.01)
            proc.send_signal(signal.SIGINT)
            rc = proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        time.sleep(0.05)
    assert rc == 130
    assert srv.stats.commands[-1][1] == u_safe
    assert 20 <= srv.stats.applied < len(sc.run().times())
    doc = json.loads((tmp_path / "o" / "run.json").read_text())
    assert doc["status"] == "interrupted" and doc["samples"] >= 20
