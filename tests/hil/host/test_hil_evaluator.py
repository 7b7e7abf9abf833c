"""HilEvaluator on an emulated bench (virtual bus): statuses, screening, journal, and HIL
objectives against tuning's own SimulationEvaluator."""

from __future__ import annotations

import time
import uuid

import numpy as np
import pytest

from hil.config.ident import BenchSettings, ident_config_hash
from hil.errors import BenchUnreachable
from hil.host.evaluator import HilEvaluator, float32_params
from hil.host.journal import Journal
from hil.host.pool import ThreadBenchPool
from hil.host.runner import BenchRunner, RetryPolicy
from tests.hil.hil_helpers import (
    BAD,
    GOOD,
    STRICT,
    emulated_bench,
    noise_free_valve,
    short_config,
)
from tuning.search.evaluator import Candidate, SimulationEvaluator, Status
from tuning.sim.sim_model import SimModel


def _evaluator(cfg, settings, host_bus, run_dir=None, screen=True, **policy):
    runner = BenchRunner("b0", base_id=0x100, config_hash=ident_config_hash(cfg, settings), bus=host_bus,
                         run_dir=run_dir, policy=RetryPolicy(**policy))
    return HilEvaluator(SimModel(cfg, sensor_noise=settings.sensor_noise, run_seed=cfg.algorithm.seed),
                        ThreadBenchPool([runner]), settings=settings, screen=screen,
                        journal=Journal(run_dir) if run_dir else None)


@pytest.fixture
def buses(bus_factory):
    ch = f"ev-{uuid.uuid4().hex[:8]}"
    b, h = bus_factory(interface="virtual", channel=ch), bus_factory(interface="virtual", channel=ch)
    yield b, h
    b.shutdown()
    h.shutdown()


def test_objectives_agree_with_simulation_evaluator(buses, tmp_path) -> None:
    cfg = short_config(**{"plant.valve_config": str(noise_free_valve(tmp_path))})
    settings = BenchSettings(sensor_noise=False)
    rng = np.random.default_rng(3)
    cands = [Candidate("g0-i0", dict(GOOD))] + [
        Candidate(f"g0-i{i}", dict(GOOD, q11=float(rng.uniform(0.5, 20)), zeta=float(rng.uniform(2, 200)),
                                   t_p=float(rng.uniform(0.001, 0.004))))
        for i in range(1, 4)
    ]
    bench_bus, host_bus = buses
    with emulated_bench(bench_bus, cfg, settings):
        ev = _evaluator(cfg, settings, host_bus, tmp_path / "run")
        res = ev.evaluate(cands)
        ev.close()
    f32 = [Candidate(c.id, float32_params(c.params)) for c in cands]
    ref = SimulationEvaluator(cfg).evaluate(f32, list(cfg.scenarios.train))
    assert [s for s in res.statuses] == [Status.COMPLETE] * 4
    assert ref.statuses == [Status.COMPLETE] * 4
    # rise/settling within 2 samples, overshoot within the wire resolution (0.005 % of stroke)
    assert np.allclose(res.F[:, :2], ref.F[:, :2], atol=2e-4, rtol=0)
    assert np.allclose(res.F[:, 2], ref.F[:, 2], atol=0.1, rtol=0)
    assert np.allclose(res.G, ref.G, atol=0.1)
    assert res.worker == ["b0"] * 4


def test_statuses_screening_and_journal(buses, tmp_path) -> None:
    cfg = short_config()
    bench_bus, host_bus = buses
    run_dir = tmp_path / "run"
    cands = [Candidate("g0-i0", dict(GOOD)), Candidate("g0-i1", dict(BAD)),
             Candidate("g0-i2", dict(GOOD, q11=float("nan")))]
    with emulated_bench(bench_bus, cfg, STRICT) as ep:
        ev = _evaluator(cfg, STRICT, host_bus, run_dir, screen=True)
        res = ev.evaluate(cands)
        assert res.statuses == [Status.COMPLETE, Status.SCREENED_OUT, Status.CANDIDATE_FAULT]
        assert ep.counters.experiments == 2  # BAD never reached the bench (2 scenarios of GOOD)
        assert np.all(res.G[1:] >= 1e3) and np.all(np.isfinite(res.F))
        ev.close()
        ev2 = _evaluator(cfg, STRICT, host_bus, run_dir, screen=False)
        res2 = ev2.evaluate([Candidate("g1-i0", dict(BAD))])
        assert res2.statuses == [Status.CANDIDATE_FAULT] and np.all(res2.G >= 1e3)
        ev2.close()
    j = Journal(run_dir)
    rows = {(a.candidate_id, a.scenario_index): a for a in j.attempts()}
    assert rows["g0-i0", 0].status == "COMPLETE" and rows["g0-i0", 0].npz
    assert rows["g0-i1", -1].status == "SCREENED_OUT" and "i_coil" in rows["g0-i1", -1].detail
    assert rows["g1-i0", 0].status == "CANDIDATE_FAULT"  # the bench's limit abort, once
    assert ("g1-i0", 1) in rows  # each scenario is one experiment
    assert all(a.exp_id.endswith("/a1") for a in j.attempts())  # nothing ran twice
    data = j.load(rows["g0-i0", 0])
    assert len(data["x1"]) == 200
    j.close()


def test_unreachable_bench_stops_before_tuning(buses) -> None:
    cfg = short_config()
    _, host_bus = buses
    ev = _evaluator(cfg, BenchSettings(sensor_noise=False), host_bus, preflight_timeout_s=5.0)
    t0 = time.monotonic()
    with pytest.raises(BenchUnreachable, match="not reachable within 5 s"):
        ev.evaluate([Candidate("g0-i0", dict(GOOD))])
    assert time.monotonic() - t0 <= 5.5
    ev.close()


def test_perturbed_robustness_refused(buses) -> None:
    cfg = short_config()
    _, host_bus = buses
    ev = _evaluator(cfg, BenchSettings(sensor_noise=False), host_bus)
    with pytest.raises(ValueError, match="robustness"):
        ev.run([Candidate("g0-i0", dict(GOOD))], "train", object(), None)
    ev.close()


def test_retried_status_and_exhausted_retries(bus_factory, tmp_path) -> None:
    from tests.hil.host.test_hil_faults import BusOffBus
    from tuning.errors import InfrastructureError

    cfg = short_config()
    settings = BenchSettings(sensor_noise=False)
    ch = f"ev-{uuid.uuid4().hex[:8]}"
    bench_bus = bus_factory(interface="virtual", channel=ch)
    try:
        with emulated_bench(bench_bus, cfg, settings):
            # bus off for 1 s once: the first attempt is recorded TIMEOUT, the candidate RETRIED
            host = BusOffBus(bus_factory(interface="virtual", channel=ch), 10, 1.0)
            ev = _evaluator(cfg, settings, host, tmp_path / "r1", reply_timeout_s=0.05, lease_s=0.3)
            res = ev.evaluate([Candidate("g0-i0", dict(GOOD))])
            assert res.statuses == [Status.RETRIED]
            ev.close()
            host.shutdown()
            j = Journal(tmp_path / "r1")
            assert [a.status for a in j.attempts() if a.scenario_index == 0] == ["TIMEOUT", "RETRIED"]
            j.close()
            # bus off for good: bounded, recorded retries, then InfrastructureError (tuner stops)
            host = BusOffBus(bus_factory(interface="virtual", channel=ch), 10, 1e9)
            ev = _evaluator(cfg, settings, host, tmp_path / "r2", reply_timeout_s=0.05, lease_s=0.3,
                            max_attempts=2)
            with pytest.raises(InfrastructureError, match="failed 2 attempts"):
                ev.evaluate([Candidate("g0-i0", dict(GOOD))])
            ev.close()
            host.shutdown()
            j = Journal(tmp_path / "r2")
            assert [a.status for a in j.attempts()] == ["TIMEOUT"]  # 2nd attempt failed at TAKE
            j.close()
    finally:
        bench_bus.shutdown()
