"""The client on a host that is slow to read (a receive backlog of foreign traffic, a slow
dispatch) keeps its heartbeat period and its bench; back-to-back experiments on one session
send no stale upload requests, and a lost RESULT is still asked for again."""

from __future__ import annotations

import threading
import time
import uuid

import can
import pytest

from hil.config.ident import BenchSettings, ident_config_hash
from hil.host.client import BenchClient
from hil.host.experiment import run_experiment
from hil.host.runner import BenchRunner, RetryPolicy, ScenarioJob
from hil.protocol.codec import HEARTBEAT_S, BenchState, Codec, ErrorCode, Offset, Outcome
from tests.hil.hil_helpers import GOOD, emulated_bench, params_of, short_config
from tuning.sim.sim_model import SimModel

SETTINGS = BenchSettings(sensor_noise=False)


class ProxyBus:
    """Wraps a bus; subclasses change what ``recv`` hands out."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.inner.recv(timeout)

    def shutdown(self) -> None:
        self.inner.shutdown()


class SlowReader(ProxyBus):
    """Every received frame costs *per_frame_s* of the host (a loaded CPU)."""

    def __init__(self, inner: can.BusABC, per_frame_s: float) -> None:
        super().__init__(inner)
        self.per_frame_s = per_frame_s

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self.inner.recv(timeout)
        if msg is not None:
            time.sleep(self.per_frame_s)
        return msg


class DropResults(ProxyBus):
    """Drops the RESULT frames whose ordinal (1-based) is in *drop*."""

    def __init__(self, inner: can.BusABC, base_id: int, drop: set[int]) -> None:
        super().__init__(inner)
        self.result_id = base_id + Offset.RESULT
        self.drop = drop
        self.seen = 0
        self.dropped = 0

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self.inner.recv(timeout)
        if msg is not None and msg.arbitration_id == self.result_id:
            self.seen += 1
            if self.seen in self.drop:
                self.dropped += 1
                return self.inner.recv(0.0)
        return msg


@pytest.fixture(scope="module")
def cfg():
    return short_config()


@pytest.fixture(scope="module")
def sim(cfg) -> SimModel:
    return SimModel(cfg, sensor_noise=False, run_seed=cfg.algorithm.seed)


@pytest.fixture(scope="module")
def n_steps(sim) -> dict[int, int]:
    return {sid: sim.n_steps(sc) for sid, sc in enumerate(sim.scenario_table())}


def _channel() -> str:
    return f"load-{uuid.uuid4().hex[:8]}"


def test_back_to_back_experiments_no_stale_upload_request_and_lost_result_recovered(
        bus_factory, cfg, n_steps) -> None:
    channel = _channel()
    bench_bus = bus_factory(interface="virtual", channel=channel)
    raw = bus_factory(interface="virtual", channel=channel)
    try:
        with emulated_bench(bench_bus, cfg, SETTINGS, realtime=True) as ep:  # RUNNING for the run's time
            bus = DropResults(raw, Codec(0x100).base_id, drop={2})
            cl = BenchClient(bus, config_hash=ident_config_hash(cfg, SETTINGS), reply_timeout_s=0.25)
            cl.preflight()
            cl.take()
            outcomes = []
            # scenario 2 runs 3 s and uploads long enough for heartbeats to confirm UPLOADING;
            # each START follows the previous UPLOAD_DONE at once
            for sid in (2, 2, 0):
                m = run_experiment(cl, params_of(GOOD, sid), n_steps[sid], result_timeout_s=10.0)
                outcomes.append(m.outcome)
            cl.release()
            assert outcomes == [Outcome.COMPLETE] * 3
            assert bus.dropped == 1  # the second RESULT was lost, and asked for again
            assert ep.counters.errors.get("NO_RECORD", 0) == 0, ep.counters.errors
            assert cl.counters.errors.get("NO_RECORD", 0) == 0, cl.counters.errors
            assert ep.counters.experiments == 3
    finally:
        bench_bus.shutdown()
        raw.shutdown()


def test_heartbeats_on_time_through_a_receive_backlog(bus_factory, cfg, n_steps) -> None:
    """Bursts of foreign frames (300 every 0.8 s) that a slow host (2 ms a frame) needs 0.6 s
    to read: heartbeats keep their period, the bench keeps the session (lease 0.5 s), every
    experiment completes. Heartbeats sent only between receive drains would miss the lease."""
    channel = _channel()
    bench_bus = bus_factory(interface="virtual", channel=channel)
    raw = bus_factory(interface="virtual", channel=channel)
    noise = bus_factory(interface="virtual", channel=channel)
    stop = threading.Event()

    def bursts() -> None:
        foreign = can.Message(arbitration_id=0x7A0, data=bytes(8), is_extended_id=False)
        while not stop.is_set():
            for _ in range(300):
                noise.send(foreign)
            stop.wait(0.8)

    try:
        with emulated_bench(bench_bus, cfg, SETTINGS) as ep:
            cl = BenchClient(SlowReader(raw, 0.002), config_hash=ident_config_hash(cfg, SETTINGS),
                             lease_s=0.5, reply_timeout_s=0.25)
            cl.preflight()
            cl.take()
            th = threading.Thread(target=bursts, daemon=True)
            th.start()
            try:
                outcomes = []
                t_end = time.monotonic() + 4.0
                while time.monotonic() < t_end:
                    m = run_experiment(cl, params_of(GOOD, 0), n_steps[0], result_timeout_s=10.0)
                    outcomes.append(m.outcome)
                stats = cl.keepalive_stats
                refused_while_held = dict(ep.counters.errors)
                cl.release()
            finally:
                stop.set()
                th.join(5.0)
            assert outcomes and set(outcomes) == {Outcome.COMPLETE}
            assert cl.counters.rx_full_slices > 0  # there was a backlog
            assert cl.counters.foreign >= 300
            assert stats.stalls == 0 and stats.sent >= 0.5 * 4.0 / HEARTBEAT_S
            assert stats.max_gap_s < 0.4  # the lease is 0.5 s
            assert ep.counters.watchdog_aborts == 0
            assert refused_while_held == {}, refused_while_held  # never lost the session
    finally:
        stop.set()
        for b in (bench_bus, raw, noise):
            b.shutdown()


def test_campaign_thread_blocked_in_the_journal_loses_the_bench(bus_factory, cfg, sim, tmp_path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """The journal write hangs (an injected block: the thread waits, no CPU, no client call):
    the heartbeats stop after stall_s and the bench drops the session one lease later; once
    the write returns, nothing recorded is lost and the next scenario takes the bench again."""
    channel = _channel()
    bench_bus = bus_factory(interface="virtual", channel=channel)
    host_bus = bus_factory(interface="virtual", channel=channel)
    try:
        with emulated_bench(bench_bus, cfg, SETTINGS) as ep:
            lease = 0.6
            runner = BenchRunner("b0", base_id=0x100, config_hash=ident_config_hash(cfg, SETTINGS), bus=host_bus,
                                 run_dir=tmp_path, policy=RetryPolicy(lease_s=lease))
            journal = runner.journal
            real_finish = journal.finish
            blocked, gate = threading.Event(), threading.Event()
            lost_after: list[float] = []

            def hanging_finish(*args: object, **kwargs: object) -> None:
                blocked.set()
                t0 = time.monotonic()
                gate.wait(10.0)
                lost_after.append(time.monotonic() - t0)
                real_finish(*args, **kwargs)

            monkeypatch.setattr(journal, "finish", hanging_finish)
            sc = sim.scenario_table()[0]
            job = ScenarioJob(0, 0, sim.n_steps(sc), sc.duration_s)
            out: list = []
            th = threading.Thread(target=lambda: out.append(runner.run_scenario("g0-i0", GOOD, job)), daemon=True)
            th.start()
            assert blocked.wait(20.0)
            assert ep.session_owner == runner.client.session_id
            t0 = time.monotonic()
            while ep.session_owner != 0 and time.monotonic() - t0 < 5.0:
                time.sleep(0.01)
            dt = time.monotonic() - t0
            assert ep.session_owner == 0 and ep.last_error is ErrorCode.LEASE_EXPIRED
            assert ep.state is BenchState.IDLE
            assert dt < runner.client.stall_s + lease + 0.3
            assert runner.client.keepalive_stats.stalls == 1
            gate.set()
            th.join(10.0)
            assert out and out[0].status == "COMPLETE"
            monkeypatch.setattr(journal, "finish", real_finish)
            assert journal.reusable("g0-i0", 0, params_of(GOOD, 0).as_float32().values()) is not None
            again = runner.run_scenario("g0-i1", GOOD, job)
            assert again.status in ("COMPLETE", "RETRIED")
            runner.close()
    finally:
        bench_bus.shutdown()
        host_bus.shutdown()
