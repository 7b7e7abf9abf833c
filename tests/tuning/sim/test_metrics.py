"""Step metrics: cross-checked with python-control's step_info for steps from zero."""

from __future__ import annotations

import numpy as np
import pytest

from tuning.sim.metrics import MetricSettings, aggregate, penalty_metrics, step_metrics, step_metrics_rows

control = pytest.importorskip("control")


@pytest.mark.parametrize("zeta, wn", [(0.3, 5.0), (0.7, 3.0), (1.2, 2.0)])
def test_matches_control_step_info(zeta, wn):
    sys = control.tf([wn**2], [1.0, 2 * zeta * wn, wn**2])
    dt = 1e-3
    t = np.arange(0, 20.0, dt)
    _, y = control.step_response(sys, T=t)
    info = control.step_info(y, t, SettlingTimeThreshold=0.02, RiseTimeLimits=(0.1, 0.9))
    settings = MetricSettings(band_step_pct=2.0, band_stroke_pct=0.0, stroke=1.0, tail_fraction=0.1)
    m, ok = step_metrics(y, np.zeros_like(y), dt, 0.0, 1.0, settings)
    assert ok
    assert m[0] == pytest.approx(info["RiseTime"], abs=2 * dt)
    assert m[1] == pytest.approx(info["SettlingTime"], abs=2 * dt)
    assert max(m[2], 0.0) == pytest.approx(info["Overshoot"], abs=1e-6)


def test_signed_overshoot_and_downward_steps():
    dt = 0.01
    t = np.arange(0, 5, dt)
    up = 1 - np.exp(-3 * t) * np.cos(4 * t)
    s = MetricSettings(2.0, 0.0, 1.0, 0.1)
    m_up, _ = step_metrics(up, np.zeros_like(t), dt, 0.0, 1.0, s)
    m_dn, _ = step_metrics(2.0 - 2.0 * up, np.zeros_like(t), dt, 2.0, 0.0, s)
    assert m_up[2] > 0 and m_dn[2] == pytest.approx(m_up[2])
    assert m_dn[0] == pytest.approx(m_up[0]) and m_dn[1] == pytest.approx(m_up[1])
    never = 0.5 * (1 - np.exp(-t))  # reaches only half of the step
    m, _ = step_metrics(never, np.zeros_like(t), dt, 0.0, 1.0, s)
    assert m[2] < 0 and m[0] == pytest.approx(t.size * dt) and m[1] == pytest.approx(t.size * dt)


def test_band_uses_stroke_floor_and_tail_metrics():
    dt = 0.01
    n = 1000
    x = np.ones(n)
    x[-100:] += 0.003 * np.sin(np.arange(100))  # small ripple
    u = np.zeros(n)
    u[-100:] = np.arange(100) % 2
    s = MetricSettings(band_step_pct=0.1, band_stroke_pct=0.5, stroke=1.0, tail_fraction=0.1)
    m, ok = step_metrics(x, u, dt, 0.0, 1.0, s)
    assert ok and m[1] == 0.0  # ripple inside 0.5 % of stroke
    assert m[4] == pytest.approx(0.5 * (x[-100:].max() - x[-100:].min()))
    assert m[5] == pytest.approx(99.0)


def test_nan_and_divergence_get_finite_penalties():
    s = MetricSettings()
    x = np.full(100, np.nan)
    m, ok = step_metrics(x, np.zeros(100), 1e-4, 0.0, 5.0, s)
    assert not ok and np.all(np.isfinite(m))
    assert np.array_equal(m, penalty_metrics(0.01, 5.0, s))
    per = np.array([[1.0, 2.0, 3.0, 0, 0, 0], [2.0, 1.0, 5.0, 0, 0, 0]])
    assert aggregate(per, "worst").tolist()[:3] == [2.0, 2.0, 5.0]
    assert aggregate(per, "mean").tolist()[:3] == [1.5, 1.5, 4.0]


def _one_trace_reference(x, u, dt, start, target, s):
    """The metrics of one trace as the evaluator computed them before rows (1-D numpy)."""
    n = x.size
    step = target - start
    e = (x - start) / step
    a10, a90 = np.flatnonzero(e >= 0.1), np.flatnonzero(e >= 0.9)
    rise = n * dt if a90.size == 0 or a10.size == 0 else (a90[0] - a10[0]) * dt
    band = max(s.band_step_pct / 100.0 * abs(step), s.band_stroke_pct / 100.0 * s.stroke)
    out = np.flatnonzero(np.abs(x - target) >= band)
    settling = 0.0 if out.size == 0 else min((out[-1] + 1) * dt, n * dt)
    overshoot = 100.0 * float(np.max(np.sign(step) * (x - target))) / abs(step)
    k = max(2, int(round(s.tail_fraction * n)))
    tail = x[-k:]
    return np.array([rise, settling, overshoot, abs(float(np.mean(tail)) - target),
                     0.5 * float(np.max(tail) - np.min(tail)), float(np.sum(np.abs(np.diff(u[-k:]))))])


@pytest.mark.parametrize("n", [37, 1000, 2001])
def test_rows_give_each_trace_its_own_bits(n):
    """A batch of traces (the evaluator's candidates of one scenario) gets, row by row, the
    very bits of the one-trace formula: the tail mean and chatter sum reduce pairwise per row
    as numpy does a 1-D trace (sums of 1000+ samples in another order differ in the last
    bits). A row that is not finite gets the penalties alone."""
    rng = np.random.default_rng(n)
    dt, start, target = 1e-4, 20.0, 50.0
    t = np.arange(n) * dt
    rate = rng.uniform(50.0, 2000.0, 9)[:, None]
    x = start + (target - start) * (1 - np.exp(-rate * t) * np.cos(3 * rate * t))
    x += rng.normal(0.0, 0.05, x.shape) * rng.uniform(0.3, 3.0, (9, 1)) ** 7
    x[2] = start + 0.3 * (target - start) * (1 - np.exp(-rate[2] * t))  # never reaches 90 %
    x[4, n // 3] = np.nan
    u = rng.normal(0.0, 10.0, x.shape)
    s = MetricSettings(2.0, 0.2, 200.0, 0.2)
    m, ok = step_metrics_rows(x, u, dt, start, target, s)
    assert ok.tolist() == [True] * 4 + [False] + [True] * 4
    for i in range(9):
        want = penalty_metrics(n * dt, target - start, s) if i == 4 else _one_trace_reference(
            x[i], u[i], dt, start, target, s)
        assert np.array_equal(m[i], want), i
        one, fine = step_metrics(x[i], u[i], dt, start, target, s)
        assert np.array_equal(one, m[i]) and fine == ok[i]


def test_evaluator_penalises_a_diverging_candidate():
    from tests.tuning.tune_helpers import small_config
    from tuning.search.evaluator import Candidate, SimulationEvaluator, Status

    cfg = small_config(**{"controller.u_min": -100.0, "controller.u_max": 100.0})
    ev = SimulationEvaluator(cfg)
    good = {"q11": 10.0, "q22": 1.0, "zeta": 5.0, "lambda": 0.8, "t_p": 2.0}
    res = ev.evaluate([Candidate("g0-i0", good), Candidate("g0-i1", {**good, "t_p": float("nan")})])
    assert res.statuses[1] is Status.CANDIDATE_FAULT
    assert np.all(np.isfinite(res.F)) and np.all(np.isfinite(res.G))
    assert np.all(res.G[1] > 0)


def test_balanced_chunks_give_every_worker_the_same_number():
    from tuning.search.parallel import balanced_chunk, chunks

    for n, size, workers in [(48, 10, 2), (40, 10, 2), (7, 3, 2), (1, 8, 2), (100, 8, 3)]:
        parts = chunks(list(range(n)), balanced_chunk(n, size, workers))
        assert sum(len(p) for p in parts) == n and max(len(p) for p in parts) <= size
        assert len(parts) % workers == 0 or len(parts) < workers or n < workers * 2
