"""The C bench under fire on vcan (vcan suite; inside tests/uml/run_in_uml.sh in CI):
foreign frames at several kHz during a take and experiments, and a host process killed
(SIGKILL) or stopped (SIGSTOP) mid-experiment. Both leave ``mptsc-bench-c`` alive, heartbeating and - after the
kill - in the safe state (IDLE, WATCHDOG) within the lease.

Timing: waits are on states seen on the bus (with generous deadlines), never fixed sleeps;
the one time bound (watchdog within lease + margin) is measured between the kernel receive
timestamps of two frames on one socket, so a slow test process does not move it; margins
scale with SLACK on the one-CPU user-mode-Linux guest.
"""

from __future__ import annotations

import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from hil.config.emulator import load_emulator_config
from hil.config.ident import ident_config_hash
from hil.host.client import BenchClient
from hil.host.experiment import run_experiment
from hil.host.runner import BenchRunner, RetryPolicy, ScenarioJob
from hil.protocol.bus import window_filters
from hil.protocol.codec import BenchState, Codec, ErrorCode, Offset, Outcome
from tests.hil.firmware_lib import DEFAULT_CONFIG, REPO, make
from tests.hil.hil_helpers import GOOD, params_of
from tuning.sim.sim_model import SimModel

pytestmark = pytest.mark.vcan

SLACK = 3.0 if os.environ.get("MPTSC_IN_UML") == "1" else 1.0
BASE = 0x100
#: foreign frames per second (nominal; the test prints the rate reached). The one-CPU UML guest
#: shares its CPU between the blaster, the C bench, the Python host (which receives the in-window
#: garbage) and the listeners; at 3 kHz there the host starved and the bench's lease ran out
#: (the bench did what PROTOCOL.md says), so the guest blasts 1 kHz, about 11 % of a 1 Mbit/s bus
BLAST_RATE = 1000.0 if SLACK > 1.0 else 5000.0


def _spawn_c(cmd: list[str], log: Path) -> subprocess.Popen:
    """Start a C bench; returns once it printed its start line (warnings go to *log*)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log.open("w"), text=True, cwd=REPO)
    line = proc.stdout.readline()
    assert "bench serving" in line, line + log.read_text()
    return proc


def _stop(proc: subprocess.Popen) -> str:
    assert proc.poll() is None, f"the bench exited with {proc.returncode}"
    proc.terminate()
    out, _ = proc.communicate(timeout=10 * SLACK)
    return out


def _counter(summary: str, name: str) -> int:
    m = re.search(rf"(\d+) {name}|{name} (\d+)", summary)
    assert m, summary
    return int(m.group(1) or m.group(2))


class Listener:
    """A socket on the bench's window (kernel filter): every frame kept, decoded, with its
    kernel receive timestamp."""

    def __init__(self, channel: str, *, heartbeats_only: bool = False) -> None:
        filters = ([{"can_id": BASE + Offset.BENCH_HEARTBEAT, "can_mask": 0x7FF, "extended": False}]
                   if heartbeats_only else window_filters([BASE]))
        self.bus = can.Bus(interface="socketcan", channel=channel, can_filters=filters)
        self.codec = Codec(BASE)
        self.frames: list[tuple[float, object]] = []

    def drain(self, timeout: float = 0.0) -> None:
        msg = self.bus.recv(timeout=timeout)
        while msg is not None:
            try:
                self.frames.append((msg.timestamp, self.codec.decode(msg)))
            except Exception:  # noqa: BLE001 - garbage in the window is not ours to decode
                pass
            msg = self.bus.recv(timeout=0.0)

    def wait_for(self, pred, timeout_s: float, what: str, *, start: int = 0):
        """The first kept frame (timestamp, frame) from index *start* on satisfying *pred*,
        waiting up to *timeout_s*."""
        deadline = time.monotonic() + timeout_s
        seen = start
        while True:
            for item in self.frames[seen:]:
                if pred(item[1]):
                    return item
            seen = max(len(self.frames), start)
            if time.monotonic() > deadline:
                raise AssertionError(f"no {what} within {timeout_s:.1f} s; last frames: "
                                     f"{[(f.offset.name, dict(f.signals)) for _, f in self.frames[-8:]]}")
            self.drain(0.05)

    def heartbeats(self) -> list[tuple[float, object]]:
        return [(t, f) for t, f in self.frames if f.offset is Offset.BENCH_HEARTBEAT]

    def shutdown(self) -> None:
        self.bus.shutdown()


def _default_bench():
    ecfg, tcfg = load_emulator_config(DEFAULT_CONFIG)
    return ident_config_hash(tcfg, ecfg.settings), SimModel(tcfg, sensor_noise=False, run_seed=tcfg.algorithm.seed)


def test_foreign_frames_at_a_high_rate(vcan_channel, tmp_path) -> None:
    """A separate process blasts random ids inside and outside the bench's window (~5 kHz) while a
    host takes the C bench (default build) and runs experiments: every experiment completes
    (retried at most), heartbeats go on throughout, the bench counted the garbage and has not
    exited."""
    exe = make("pytest-vcan", "all", step="float") / "mptsc-bench-c"
    chash, sim = _default_bench()
    bench = _spawn_c([str(exe), "--channel", vcan_channel], tmp_path / "bench.log")
    hb = Listener(vcan_channel, heartbeats_only=True)
    host_bus = can.Bus(interface="socketcan", channel=vcan_channel, can_filters=window_filters([BASE]))
    blaster = subprocess.Popen([sys.executable, "-m", "tests.hil.can_blaster", vcan_channel, "--base-id", hex(BASE),
                                "--rate", str(BLAST_RATE)], stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert blaster.stdout.readline().strip() == "blasting"
        hb.drain()
        t_blast = time.time()
        runner = BenchRunner("c0", base_id=BASE, config_hash=chash, bus=host_bus,
                             policy=RetryPolicy(reply_timeout_s=0.25 * SLACK, lease_s=1.0 * SLACK,
                                                result_margin_s=2.0 * SLACK, upload_request_timeout_s=0.2 * SLACK,
                                                preflight_timeout_s=5.0 * SLACK, max_attempts=4))
        statuses = []
        for k, sid in enumerate((0, 3)):
            sc = sim.scenario_table()[sid]
            run = runner.run_scenario(f"g0-i{k}", GOOD, ScenarioJob(sid, sid, sim.n_steps(sc), sc.duration_s))
            statuses.append((run.status, run.attempts))
        runner.close()
        assert blaster.poll() is None, "the blaster stopped early"
        blaster.terminate()
        rate_line = blaster.communicate(timeout=10 * SLACK)[0].strip()
        t_end = time.time()
        print(f"\nforeign frames: {rate_line}")
        assert all(s in ("COMPLETE", "RETRIED") for s, _ in statuses), statuses
        # heartbeats went on during the blast and go on after it, the bench free and IDLE again
        hb.drain()
        n = len(hb.frames)
        hb.wait_for(lambda f: f["state"] == BenchState.IDLE and f["session_owner"] == 0, 5.0 * SLACK,
                    "IDLE heartbeat after the blast", start=n)
        hb.wait_for(lambda f: True, 5.0 * SLACK, "a further heartbeat", start=len(hb.frames))
        during = [t for t, _ in hb.heartbeats() if t_blast <= t <= t_end]
        gaps = [b - a for a, b in zip(during, during[1:], strict=False)]
        print(f"heartbeats during the blast: {len(during)}, largest gap {max(gaps, default=0.0) * 1000:.0f} ms")
        assert len(during) >= 2 and max(gaps) < 1.0 * SLACK, (len(during), max(gaps, default=None))
    finally:
        if blaster.poll() is None:
            blaster.kill()
            blaster.wait()
        hb.shutdown()
        host_bus.shutdown()
        summary = _stop(bench)
    assert _counter(summary, "foreign") > 0 and _counter(summary, "malformed") > 0, summary
    assert _counter(summary, "refused") > 0 and _counter(summary, "experiments") >= 2, summary


#: the host process of the kill test: takes the bench, starts the long realtime scenario, prints
#: RUNNING and keeps its session alive (heartbeats) until it is killed
HOST = """
import sys
import can
from hil.host.client import BenchClient
from hil.protocol.bus import window_filters
from hil.protocol.params import BenchParams
channel, chash, lease_s, reply_s, scenario = (sys.argv[1], int(sys.argv[2], 0), float(sys.argv[3]), float(sys.argv[4]),
                                              int(sys.argv[5]))
bus = can.Bus(interface="socketcan", channel=channel, can_filters=window_filters([0x100]))
cl = BenchClient(bus, config_hash=chash, lease_s=lease_s, reply_timeout_s=reply_s)
cl.preflight(timeout_s=10.0)
cl.take()
cl.start(cl.write_params(BenchParams(3.0, 1e-5, 20.0, 0.8, 0.002, scenario)))
print(f"RUNNING {cl.session_id}", flush=True)
while True:
    cl.pump(0.05)
"""


def _long_bench_config(tmp_path: Path) -> Path:
    """The default bench config with one more validation scenario of 4 s: an experiment in
    realtime that outlasts the lease and the time it takes to kill the host."""
    cfg = tmp_path / "bench_long.toml"
    cfg.write_text(
        f'extends = "{DEFAULT_CONFIG}"\n\n[bench.settings]\nsensor_noise = false\n\n'
        '[[scenarios.validation]]\nname = "long-hold"\nstart = 0.0\ntarget = 10.0\nduration_s = 4.0\n'
        'pressure_bar = 100.0\nseed = 3\n', encoding="utf-8")
    return cfg


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["killed", "stopped"])
def test_host_killed_mid_experiment(vcan_channel, tmp_path, sig: signal.Signals) -> None:
    """A host process takes the C bench, starts a 4 s realtime experiment and is SIGKILLed - or
    SIGSTOPped, which stops its keep-alive thread with it: the bench aborts to the safe state
    within the lease (+ margin) after the host's last frame - RESULT(WATCHDOG_ABORT) to the dead
    session, then heartbeats IDLE, no owner, last_error WATCHDOG - and serves the next host."""
    cfg = _long_bench_config(tmp_path)
    ecfg, tcfg = load_emulator_config(cfg)
    chash = ident_config_hash(tcfg, ecfg.settings)
    sim = SimModel(tcfg, sensor_noise=False, run_seed=tcfg.algorithm.seed)
    long_id = len(sim.scenario_table()) - 1
    assert sim.scenario_table()[long_id].duration_s == 4.0
    exe = make("pytest-vcan-long", "all", step="float", config=cfg) / "mptsc-bench-c"
    lease_s = 0.3 * SLACK
    margin_s = 0.2 * SLACK
    bench = _spawn_c([str(exe), "--channel", vcan_channel, "--realtime"], tmp_path / "bench.log")
    listener = Listener(vcan_channel)
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    host = subprocess.Popen([sys.executable, "-c", HOST, vcan_channel, hex(chash), str(lease_s), str(0.25 * SLACK),
                             str(long_id)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            env=env)
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(ln) for ln in host.stdout], daemon=True).start()
    try:
        deadline = time.monotonic() + 60.0 * SLACK
        sid = None
        while sid is None:
            listener.drain(0.02)
            try:
                line = lines.get_nowait()
            except queue.Empty:
                assert host.poll() is None, f"host exited with {host.returncode}: {host.stderr.read()}"
                assert time.monotonic() < deadline, "the host never started its experiment"
                continue
            if line.startswith("RUNNING"):
                sid = int(line.split()[1])
        os.kill(host.pid, sig)  # mid-experiment: the 4 s run has just begun
        if sig is signal.SIGKILL:
            assert host.wait(timeout=10 * SLACK) == -signal.SIGKILL
        t_res, res = listener.wait_for(lambda f: f.offset is Offset.RESULT and f["session_id"] == sid,
                                       4.0 + 10.0 * SLACK, "RESULT for the killed host")
        assert res["outcome"] == Outcome.WATCHDOG_ABORT, dict(res.signals)
        i_res = next(i for i, (_, f) in enumerate(listener.frames) if f is res)
        listener.wait_for(lambda f: f.offset is Offset.BENCH_HEARTBEAT and f["state"] == BenchState.IDLE
                          and f["session_owner"] == 0 and f["last_error"] == ErrorCode.WATCHDOG,
                          5.0 * SLACK, "IDLE/WATCHDOG heartbeat after the RESULT", start=i_res + 1)
        host_frames = [t for t, f in listener.frames if f.offset < Offset.BENCH_HEARTBEAT
                       and f.signals.get("session_id") == sid]
        t_last = max(t for t in host_frames if t < t_res)
        print(f"\nwatchdog RESULT {(t_res - t_last) * 1000:.0f} ms after the {sig.name} host's last frame "
              f"(lease {lease_s * 1000:.0f} ms)")
        # the watchdog fired one lease after the host's last frame - not before, and not later
        # than the margin
        assert lease_s - 0.01 <= t_res - t_last <= lease_s + margin_s, (t_res - t_last, lease_s, margin_s)
        assert bench.poll() is None
        # alive: the next host finds the bench free and IDLE and runs an experiment on it
        bus = can.Bus(interface="socketcan", channel=vcan_channel, can_filters=window_filters([BASE]))
        try:
            cl = BenchClient(bus, config_hash=chash, reply_timeout_s=0.25 * SLACK)
            info = cl.preflight(timeout_s=10.0 * SLACK)
            assert info.state is BenchState.IDLE and info.session_owner == 0
            cl.take()
            sc = sim.scenario_table()[0]
            m = run_experiment(cl, params_of(GOOD, 0), sim.n_steps(sc), result_timeout_s=5.0 * SLACK)
            assert m.outcome is Outcome.COMPLETE and m.n_samples == sim.n_steps(sc)
            cl.release()
        finally:
            bus.shutdown()
    finally:
        if host.poll() is None:
            host.kill()
            host.wait()
        listener.shutdown()
        summary = _stop(bench)
    assert _counter(summary, "watchdog aborts") == 1, summary
