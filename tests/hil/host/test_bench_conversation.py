"""The host <-> bench conversation over a real python-can bus (emulator in a thread).

``TestConversationVirtual`` runs on python-can's ``virtual`` bus; ``TestConversationVcan``
re-runs every test on SocketCAN vcan0 (inside ``tests/uml/run_in_uml.sh`` in CI), like the
upload back-to-back tests.
"""

from __future__ import annotations

import os
import threading
import time
import uuid

import can
import numpy as np
import pytest

from hil.config.ident import BenchSettings, ident_config_hash
from hil.errors import BenchBusy, BenchUnreachable, HashMismatch
from hil.host.client import BenchClient
from hil.host.experiment import run_experiment
from hil.host.runner import BenchRunner, RetryPolicy, ScenarioJob
from hil.protocol.codec import BenchState, ErrorCode, Limit, Offset, Outcome
from hil.protocol.record import decode_record, encode_record
from tests.hil.hil_helpers import (
    BAD,
    GOOD,
    STRICT,
    emulated_bench,
    params_of,
    short_config,
)
from tuning.errors import InfrastructureError
from tuning.sim.sim_model import SimModel

SETTINGS = BenchSettings(sensor_noise=False)
IN_UML = os.environ.get("MPTSC_IN_UML") == "1"
#: one-CPU UML guest: give the threads more slack
SLACK = 3.0 if IN_UML else 1.0
#: pause between bursts of 8 garbage frames: ~4,000 frames/s here, ~800 frames/s on the
#: one-CPU user-mode-Linux guest, where a faster spam starves the emulator and host threads
GARBAGE_PERIOD_S = 0.01 if IN_UML else 0.002


class Conversation:
    """Conversation tests; subclasses choose the bus."""

    INTERFACE = "virtual"

    @pytest.fixture
    def channel(self) -> str:
        return f"conv-{uuid.uuid4().hex[:8]}"

    @pytest.fixture
    def make_bus(self, bus_factory, channel):
        def make() -> can.BusABC:
            return bus_factory(interface=self.INTERFACE, channel=channel)
        return make

    @pytest.fixture(scope="class")
    def cfg(self):
        return short_config()

    @pytest.fixture(scope="class")
    def sim(self, cfg) -> SimModel:
        return SimModel(cfg, sensor_noise=False, run_seed=cfg.algorithm.seed)

    def client(self, bus, cfg, settings=SETTINGS, **kw) -> BenchClient:
        kw.setdefault("reply_timeout_s", 0.25 * SLACK)
        return BenchClient(bus, config_hash=ident_config_hash(cfg, settings), **kw)

    # ------------------------------------------------------------------ tests
    def test_full_conversation_equals_simulation(self, make_bus, cfg, sim) -> None:
        # The in-process simulations come first: the host renews its lease only while it talks
        # to the bench, and a first simulation may spend seconds compiling (cold numba cache).
        expected = {}
        for sid in (0, 1):
            sc = sim.scenario_table()[sid]
            p32 = params_of(GOOD, sid).as_float32()
            expected[sid] = sim.simulate({"q11": p32.q11, "q22": p32.q22, "zeta": p32.zeta,
                                          "lambda": p32.lam, "t_p": p32.t_p}, sc)
        bench_bus, host_bus = make_bus(), make_bus()
        try:
            with emulated_bench(bench_bus, cfg, SETTINGS) as ep:
                cl = self.client(host_bus, cfg)
                info = cl.preflight()
                assert info.state is BenchState.IDLE and info.session_owner == 0
                cl.take()
                assert ep.session_owner == cl.session_id
                measured = {}
                for sid in (0, 1):
                    sc = sim.scenario_table()[sid]
                    measured[sid] = run_experiment(cl, params_of(GOOD, sid), sim.n_steps(sc),
                                                   result_timeout_s=5.0 * SLACK)
                assert ep.state is BenchState.IDLE
                cl.release()
                time.sleep(0.05 * SLACK)
                assert ep.session_owner == 0
                assert ep.counters.malformed == 0 and ep.counters.experiments == 2
        finally:
            bench_bus.shutdown()
            host_bus.shutdown()
        for sid, m in measured.items():
            sc = sim.scenario_table()[sid]
            assert m.outcome is Outcome.COMPLETE and m.n_samples == sim.n_steps(sc)
            tr = expected[sid]
            want = encode_record({k: tr[k] for k in ("x_ref", "x1", "u", "i_coil")})
            assert m.record == want  # exactly the simulation, to the wire resolution
            # so the objectives agree: same metric code on the same (quantised) numbers
            mh, _ = sim.scenario_metrics(m.channels, sc)
            ms, _ = sim.scenario_metrics(decode_record(want, m.n_samples), sc)
            assert np.array_equal(mh, ms)
            mf, _ = sim.scenario_metrics(tr, sc)  # unquantised: within a sample / LSB
            assert abs(mh[0] - mf[0]) <= 2e-4 and abs(mh[2] - mf[2]) < 0.1

    def test_limit_abort_is_candidate_fault(self, make_bus, cfg, sim) -> None:
        bench_bus, host_bus = make_bus(), make_bus()
        try:
            with emulated_bench(bench_bus, cfg, STRICT) as ep:
                runner = BenchRunner("b0", base_id=0x100, config_hash=ident_config_hash(cfg, STRICT), bus=host_bus,
                                     policy=RetryPolicy(reply_timeout_s=0.25 * SLACK))
                sc = sim.scenario_table()[0]
                run = runner.run_scenario("g0-i0", BAD, ScenarioJob(0, 0, sim.n_steps(sc), sc.duration_s))
                assert run.status == "CANDIDATE_FAULT"
                assert len(run.attempts) == 1  # never retried
                assert abs(run.channels["i_coil"][-1]) > STRICT.current_limit_A
                assert ep.last_limit is Limit.CURRENT and ep.counters.limit_aborts == 1
                assert runner.client.counters.limit_notifications == 1  # the bench's ERROR(LIMIT)
                fs = ep.engine.safe_trace
                assert abs(fs["i_coil"][-1]) < 0.01 and fs["x1"][-1] < -110.0  # safe state
                runner.close()
        finally:
            bench_bus.shutdown()
            host_bus.shutdown()

    def test_foreign_garbage_frames(self, make_bus, cfg, sim) -> None:
        bench_bus, host_bus, noise = make_bus(), make_bus(), make_bus()
        stop = threading.Event()

        def spam() -> None:
            rng = np.random.default_rng(1)
            while not stop.is_set():
                for m in (
                    can.Message(arbitration_id=0x7FF, data=b"\xff" * 8, is_extended_id=False),
                    can.Message(arbitration_id=0x120 + 0x10, data=bytes(8), is_extended_id=False),
                    can.Message(arbitration_id=0x18DAF110, data=bytes(8), is_extended_id=True),
                    can.Message(arbitration_id=0x100 + 0x08, data=b"\x00\x00", is_extended_id=False),
                    can.Message(arbitration_id=0x100 + 0x1E, data=bytes(8), is_extended_id=False),
                    # random payloads in our window: unassigned offsets, or a wrong length
                    # (a well-formed random TAKE would be another host, not garbage)
                    can.Message(arbitration_id=0x100 + int(rng.choice([0x0E, 0x0F, 0x17, 0x1A, 0x1F])),
                                data=bytes(rng.integers(0, 256, 8).astype(np.uint8)), is_extended_id=False),
                    can.Message(arbitration_id=0x100 + int(rng.integers(0x20)),
                                data=bytes(rng.integers(0, 256, int(rng.integers(0, 8))).astype(np.uint8)),
                                is_extended_id=False),
                    can.Message(arbitration_id=0x100 + 0x01, is_remote_frame=True, is_extended_id=False),
                ):
                    try:
                        noise.send(m)
                    except can.CanError:
                        pass
                time.sleep(GARBAGE_PERIOD_S)

        try:
            with emulated_bench(bench_bus, cfg, SETTINGS) as ep:
                t = threading.Thread(target=spam, daemon=True)
                t.start()
                runner = BenchRunner("b0", base_id=0x100, config_hash=ident_config_hash(cfg, SETTINGS), bus=host_bus,
                                     policy=RetryPolicy(reply_timeout_s=0.25 * SLACK))
                sc = sim.scenario_table()[0]
                for k in range(3):
                    run = runner.run_scenario(f"g0-i{k}", GOOD, ScenarioJob(0, 0, sim.n_steps(sc), sc.duration_s))
                    assert run.status in ("COMPLETE", "RETRIED")
                stop.set()
                t.join()
                runner.close()
                assert ep.counters.foreign > 0 and ep.counters.malformed > 0
                assert runner.client.counters.foreign > 0
                assert ep.exception is None
        finally:
            stop.set()
            for b in (bench_bus, host_bus, noise):
                b.shutdown()

    def test_bus_off_error_frame(self, make_bus, cfg, sim) -> None:
        """An error frame (bus off) is counted by both sides and the experiment still verifies."""
        bench_bus, host_bus, noise = make_bus(), make_bus(), make_bus()
        try:
            with emulated_bench(bench_bus, cfg, SETTINGS) as ep:
                cl = self.client(host_bus, cfg)
                cl.preflight()
                cl.take()
                sc = sim.scenario_table()[0]
                cl.write_params(params_of(GOOD, 0))
                err = can.Message(arbitration_id=0x40, is_error_frame=True, data=bytes(8), is_extended_id=False)
                if self.INTERFACE == "virtual":
                    noise.send(err)
                else:  # a socket cannot send error frames on vcan: hand it to both as if received
                    cl._dispatch(err)
                    ep.handle(err)
                m = run_experiment(cl, params_of(GOOD, 0), sim.n_steps(sc), result_timeout_s=5.0 * SLACK)
                assert m.outcome is Outcome.COMPLETE
                assert cl.counters.bus_off == 1 and cl.counters.error_frames == 1
                assert ep.counters.foreign >= 1
                cl.release()
        finally:
            for b in (bench_bus, host_bus, noise):
                b.shutdown()

    def test_bench_reset_mid_experiment_is_interrupted(self, make_bus, cfg, sim) -> None:
        bench_bus, host_bus = make_bus(), make_bus()
        try:
            with emulated_bench(bench_bus, cfg, SETTINGS, realtime=True) as ep:
                runner = BenchRunner("b0", base_id=0x100, config_hash=ident_config_hash(cfg, SETTINGS), bus=host_bus,
                                     policy=RetryPolicy(reply_timeout_s=0.25 * SLACK, lease_s=1.0 * SLACK,
                                                        result_margin_s=2.0 * SLACK, max_attempts=3))
                sc = sim.scenario_table()[2]  # 3 s, realtime
                job = ScenarioJob(2, 2, sim.n_steps(sc), sc.duration_s)
                boot0 = ep.boot_counter

                def reset_once_running() -> None:
                    # reset mid-run, not at a fixed time: a slow machine (UML) may still be uploading
                    # after 0.5 s, and a reset then is a different case (a failed upload)
                    t0 = time.monotonic()
                    while ep.state is not BenchState.RUNNING and time.monotonic() - t0 < 20.0 * SLACK:
                        time.sleep(0.005)
                    time.sleep(0.3)
                    ep.reset()

                resetter = threading.Thread(target=reset_once_running, daemon=True)
                resetter.start()
                run = runner.run_scenario("g0-i0", GOOD, job)
                resetter.join()
                assert ep.boot_counter == boot0 + 1
                # the reset attempt is INTERRUPTED (boot counter), the retry completes; a slow machine
                # may need a further attempt in between (a TIMEOUT), never a COMPLETE one
                statuses = [a[1] for a in run.attempts]
                assert statuses[0] == "INTERRUPTED" and statuses[-1] == "RETRIED", run.attempts
                assert "COMPLETE" not in statuses and len(statuses) <= 3
                assert "boot counter" in run.attempts[0][2]
                assert run.status == "RETRIED"
                runner.close()
        finally:
            bench_bus.shutdown()
            host_bus.shutdown()

    def test_host_frozen_watchdog_safe_state(self, make_bus, cfg, sim) -> None:
        """The campaign thread hangs (blocked, no CPU, no client call) while it holds a running
        bench: the keep-alive stops after stall_s and the bench's watchdog takes the valve to the
        safe state one lease later."""
        bench_bus, host_bus = make_bus(), make_bus()
        try:
            with emulated_bench(bench_bus, cfg, SETTINGS, realtime=True) as ep:
                cl = self.client(host_bus, cfg, lease_s=0.3 * SLACK)
                cl.preflight()
                started, hang = threading.Event(), threading.Event()

                def campaign() -> None:
                    cl.take()
                    cl.start(cl.write_params(params_of(GOOD, 2)))  # 3 s realtime
                    started.set()
                    hang.wait(10.0)  # stuck: blocked on something that never comes

                worker = threading.Thread(target=campaign, daemon=True)
                worker.start()
                assert started.wait(10.0 * SLACK)
                assert ep.state is BenchState.RUNNING
                t0 = time.monotonic()
                while ep.state is BenchState.RUNNING and time.monotonic() - t0 < 5.0 * SLACK:
                    time.sleep(0.01)
                dt = time.monotonic() - t0
                assert ep.state is BenchState.IDLE and ep.session_owner == 0
                assert ep.last_outcome is Outcome.WATCHDOG_ABORT and ep.last_error is ErrorCode.WATCHDOG
                assert dt < cl.stall_s + 0.3 * SLACK + 0.5
                assert cl.keepalive_stats.stalls == 1
                safe = ep.engine.safe_trace
                assert abs(safe["i_coil"][-1]) < 0.01 and safe["x1"][-1] < -110.0
                assert ep.counters.watchdog_aborts == 1
                hang.set()
                worker.join(5.0)
        finally:
            bench_bus.shutdown()
            host_bus.shutdown()

    def test_second_host_refused(self, make_bus, cfg, sim) -> None:
        bench_bus, host_a, host_b = make_bus(), make_bus(), make_bus()
        try:
            with emulated_bench(bench_bus, cfg, SETTINGS) as ep:
                a = self.client(host_a, cfg)
                b = self.client(host_b, cfg)
                assert a.session_id != b.session_id
                a.preflight()
                a.take()
                stop = threading.Event()

                def keep_alive() -> None:  # host a stays alive (heartbeats) meanwhile
                    while not stop.is_set():
                        a.pump(0.02)

                t = threading.Thread(target=keep_alive, daemon=True)
                t.start()
                try:
                    t0 = time.monotonic()
                    with pytest.raises(BenchBusy, match="in use by session"):
                        b.preflight(timeout_s=2.0)
                    assert time.monotonic() - t0 < 2.0 + 0.5 * SLACK
                    with pytest.raises(BenchBusy):
                        b.take()
                    assert ep.session_owner == a.session_id
                    assert ep.counters.errors.get("WRONG_SESSION", 0) >= 1
                finally:
                    stop.set()
                    t.join()
                a.release()
        finally:
            for bus in (bench_bus, host_a, host_b):
                bus.shutdown()

    def test_new_host_waits_out_a_dead_hosts_lease(self, make_bus, cfg) -> None:
        """A tuner that died holding the bench: its lease runs out, the next one gets the bench
        within its pre-flight (no manual wait before --resume)."""
        bench_bus, host_a, host_b = make_bus(), make_bus(), make_bus()
        try:
            with emulated_bench(bench_bus, cfg, SETTINGS) as ep:
                a = self.client(host_a, cfg, lease_s=1.0)
                tuner_a = threading.Thread(target=a.take, daemon=True)  # a takes the bench ...
                tuner_a.start()
                tuner_a.join(5.0)  # ... and its campaign thread ends holding it: heartbeats stop
                b = self.client(host_b, cfg)
                t0 = time.monotonic()
                info = b.preflight(timeout_s=5.0)
                assert info.session_owner == 0 and 0.5 < time.monotonic() - t0 < 5.0
                b.take()
                assert ep.session_owner == b.session_id
                b.release()
        finally:
            for bus in (bench_bus, host_a, host_b):
                bus.shutdown()

    def test_bench_unreachable_clear_error_within_5s(self, make_bus, cfg) -> None:
        host_bus = make_bus()
        try:
            runner = BenchRunner("nobody", base_id=0x140, config_hash=ident_config_hash(cfg, SETTINGS), bus=host_bus)
            t0 = time.monotonic()
            with pytest.raises(BenchUnreachable, match="0x140 not reachable within 5 s"):
                runner.preflight()
            assert time.monotonic() - t0 <= 5.0 + 0.3 * SLACK
            runner.close()
        finally:
            host_bus.shutdown()

    @pytest.mark.parametrize("which", ["config", "dbc"])
    def test_hash_mismatch_rejected_before_any_experiment(self, make_bus, cfg, which: str) -> None:
        bench_bus, host_bus = make_bus(), make_bus()
        try:
            with emulated_bench(bench_bus, cfg, SETTINGS) as ep:
                cl = self.client(host_bus, cfg)
                if which == "config":
                    cl.config_hash = ident_config_hash(cfg, BenchSettings(sensor_noise=False, current_limit_A=2.5))
                else:
                    cl.dbc_hash ^= 0x1
                runner = BenchRunner("b0", base_id=0x100, config_hash=cl.config_hash, bus=host_bus)
                runner.client = cl
                with pytest.raises(HashMismatch, match=f"{which.upper() if which == 'dbc' else which} hash"):
                    runner.preflight()
                with pytest.raises(InfrastructureError, match="hash"):
                    runner.run_scenario("g0-i0", GOOD, ScenarioJob(0, 0, 200, 0.02))
                assert ep.counters.experiments == 0
        finally:
            bench_bus.shutdown()
            host_bus.shutdown()

    def test_protocol_refusals(self, make_bus, cfg) -> None:
        """START without parameters, bad values, a wrong digest, commands without a session."""
        bench_bus, host_bus = make_bus(), make_bus()
        try:
            with emulated_bench(bench_bus, cfg, SETTINGS) as ep:
                cl = self.client(host_bus, cfg)
                from hil.errors import BenchRefused

                with pytest.raises(BenchRefused) as e:
                    cl._command(Offset.START, param_digest=0)
                assert e.value.code is ErrorCode.NOT_TAKEN
                cl.take()
                with pytest.raises(BenchRefused) as e:
                    cl.start(params_of(GOOD, 0))
                assert e.value.code is ErrorCode.PARAMS_INCOMPLETE
                with pytest.raises(BenchRefused) as e:
                    cl.write_params(params_of(GOOD, 99))
                assert e.value.code is ErrorCode.BAD_VALUE
                p32 = cl.write_params(params_of(GOOD, 0))
                with pytest.raises(BenchRefused) as e:
                    cl._command(Offset.START, param_digest=p32.digest() ^ 1)
                assert e.value.code is ErrorCode.DIGEST_MISMATCH
                assert ep.counters.experiments == 0
                cl.release()
        finally:
            bench_bus.shutdown()
            host_bus.shutdown()


class TestConversationVirtual(Conversation):
    INTERFACE = "virtual"


@pytest.mark.vcan
class TestConversationVcan(Conversation):
    INTERFACE = "socketcan"

    @pytest.fixture
    def channel(self, vcan_channel: str) -> str:
        return vcan_channel
