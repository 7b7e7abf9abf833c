"""A few hundred short experiments through a fault-injecting bus, in both directions.

Faults per frame (``tests/hil/faulty_bus.py``): 1 % dropped, 0.5 % duplicated, 0.5 % swapped
with the next, 0.1 % with a flipped data bit (which a real bus's CRC would catch; much harsher).
Every accepted measurement must be byte-identical to what the bench recorded (= the in-process
simulation, noise off); an experiment that cannot be verified must show up as a recorded
retry. Zero silent corruptions.
"""

from __future__ import annotations

import uuid

import can
import numpy as np
import pytest

from hil.config.ident import BenchSettings, ident_config_hash
from hil.host.runner import BenchRunner, RetryPolicy, ScenarioJob
from hil.protocol.record import encode_record
from tests.hil.faulty_bus import FaultInjector, FaultyBus
from tests.hil.hil_helpers import GOOD, emulated_bench, params_of, short_config
from tuning.sim.sim_model import SimModel

SETTINGS = BenchSettings(sensor_noise=False)
N_EXPERIMENTS = 300


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1])
def test_hundreds_of_experiments_through_faulty_bus(bus_factory, seed: int) -> None:
    cfg = short_config()
    sim = SimModel(cfg, sensor_noise=False, run_seed=cfg.algorithm.seed)
    channel = f"faults-{uuid.uuid4().hex[:8]}"
    inj_bench = FaultInjector(seed)  # bench -> host
    inj_host = FaultInjector(seed + 1000)  # host -> bench
    bench_bus = FaultyBus(bus_factory(interface="virtual", channel=channel), inj_bench)
    host_bus = FaultyBus(bus_factory(interface="virtual", channel=channel), inj_host)
    rng = np.random.default_rng(seed)
    # a handful of distinct candidates x both short scenarios; expected records from the simulation
    cands = [dict(GOOD, q11=float(q), zeta=float(z))
             for q, z in zip(rng.uniform(1, 10, 4), rng.uniform(5, 50, 4), strict=True)]
    table = sim.scenario_table()
    expected = {}
    for ci, c in enumerate(cands):
        for sid in (0, 1):
            p32 = params_of(c, sid).as_float32()
            tr = sim.simulate({"q11": p32.q11, "q22": p32.q22, "zeta": p32.zeta, "lambda": p32.lam,
                               "t_p": p32.t_p}, table[sid])
            expected[ci, sid] = encode_record({k: tr[k] for k in ("x_ref", "x1", "u", "i_coil")})
    statuses: dict[str, int] = {}
    retried = 0
    retry_reasons: list[str] = []
    try:
        with emulated_bench(bench_bus, cfg, SETTINGS) as ep:
            runner = BenchRunner(
                "faulty", base_id=0x100, config_hash=ident_config_hash(cfg, SETTINGS), bus=host_bus,
                policy=RetryPolicy(reply_timeout_s=0.05, upload_request_timeout_s=0.05, max_attempts=5,
                                   lease_s=2.0),
            )
            for k in range(N_EXPERIMENTS):
                ci, sid = k % len(cands), (k // len(cands)) % 2
                sc = table[sid]
                run = runner.run_scenario(f"e{k}", cands[ci], ScenarioJob(sid, sid, sim.n_steps(sc), sc.duration_s))
                statuses[run.status] = statuses.get(run.status, 0) + 1
                assert run.status in ("COMPLETE", "RETRIED"), run.attempts
                if run.status == "RETRIED":
                    retried += 1
                    retry_reasons += [a[2][:90] for a in run.attempts[:-1]]
                    assert [a[1] for a in run.attempts][-1] == "RETRIED"
                    assert all(a[1] in ("TIMEOUT", "INTERRUPTED") for a in run.attempts[:-1])
                got = encode_record(run.channels)
                assert got == expected[ci, sid], f"silent corruption in experiment {k}: {run.attempts}"
            runner.close()
            print(f"\n{N_EXPERIMENTS} experiments: {statuses}; bench->host faults {inj_bench.counts}, "
                  f"host->bench faults {inj_host.counts}; client {runner.client.counters}; "
                  f"bench duplicates answered from cache {ep.counters.duplicates}, "
                  f"malformed {ep.counters.malformed}, refused {ep.counters.refused}; "
                  f"retry reasons {retry_reasons}")
            # the faults really happened, in both directions, and were survived
            for inj in (inj_bench, inj_host):
                assert inj.counts.dropped > 0 and inj.counts.duplicated > 0 and inj.counts.swapped > 0
            assert inj_bench.counts.flipped > 0
            assert ep.exception is None
    finally:
        host_bus.shutdown()
        bench_bus.shutdown()


class BusOffBus(can.BusABC):
    """Wrapper whose send raises CanOperationError ("bus off") for *off_s* seconds from the
    *k0*-th send on (longer than send_all's 0.5 s back-pressure retry)."""

    def __init__(self, inner: can.BusABC, k0: int, off_s: float) -> None:
        self.inner, self.k0, self.off_s, self.k = inner, k0, off_s, 0
        self.t_off: float | None = None
        self.channel_info = f"busoff({inner.channel_info})"
        super().__init__(channel=None)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        import time

        self.k += 1
        if self.k == self.k0:
            self.t_off = time.monotonic()
        if self.t_off is not None and time.monotonic() - self.t_off < self.off_s:
            raise can.CanOperationError("Transmit failed: bus off")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None):
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def test_host_bus_off_is_a_recorded_retry(bus_factory) -> None:
    """The host controller goes bus-off mid-experiment (sends fail for a while): the attempt
    is recorded TIMEOUT and repeated; the final measurement is verified."""
    cfg = short_config()
    sim = SimModel(cfg, sensor_noise=False, run_seed=cfg.algorithm.seed)
    ch = f"busoff-{uuid.uuid4().hex[:8]}"
    bench_bus = bus_factory(interface="virtual", channel=ch)
    host_bus = BusOffBus(bus_factory(interface="virtual", channel=ch), 10, 1.0)
    try:
        with emulated_bench(bench_bus, cfg, SETTINGS):
            runner = BenchRunner("b", base_id=0x100, config_hash=ident_config_hash(cfg, SETTINGS), bus=host_bus,
                                 policy=RetryPolicy(reply_timeout_s=0.05, lease_s=0.3))
            sc = sim.scenario_table()[0]
            run = runner.run_scenario("g0-i0", GOOD, ScenarioJob(0, 0, sim.n_steps(sc), sc.duration_s))
            assert run.status == "RETRIED"
            assert run.attempts[0][1] == "TIMEOUT" and "bus off" in run.attempts[0][2]
            assert run.attempts[-1][1] == "RETRIED"
            p32 = params_of(GOOD, 0).as_float32()
            tr = sim.simulate({"q11": p32.q11, "q22": p32.q22, "zeta": p32.zeta, "lambda": p32.lam,
                               "t_p": p32.t_p}, sc)
            assert encode_record(run.channels) == encode_record({k: tr[k] for k in ("x_ref", "x1", "u", "i_coil")})
            runner.close()
    finally:
        bench_bus.shutdown()
        host_bus.shutdown()
