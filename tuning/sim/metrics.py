"""Step-response metrics of one closed-loop trace, aggregation over scenarios, penalties.

Definitions (time 0 = the step instant, sample k at t = k dt, step = target − start):

* rise time: first sample with (x − start)/step >= 0.9 minus first sample with >= 0.1
  (as ``control.step_info``); never reaching 90 %: the scenario duration (penalty).
* settling time: time of the sample after the last one with |x − target| >= band,
  band = max(band_step_pct % of |step|, band_stroke_pct % of stroke); still outside at the end:
  the duration.
* overshoot: 100 · max(sign(step) (x − target)) / |step|, signed in the step direction (negative:
  the target is never reached); the objective uses max(0, overshoot).
* steady-state error: |mean(x over the tail) − target|; tail = the last ``tail_fraction``.
* limit cycle: (max − min)/2 of x over the tail.
* chatter: total variation Σ|Δu| of the input over the tail.

A diverged or non-finite run gets finite penalties (:data:`PENALTY`) and a violation; nothing
here returns NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tuning.sim.config import ConstraintsConfig, MetricsConfig, SimConfig

METRIC_NAMES = ("rise_time_s", "settling_time_s", "overshoot_pct", "sse", "limit_cycle", "chatter")
OBJECTIVE_NAMES = ("rise_time_s", "settling_time_s", "overshoot_pct")
#: penalty overshoot / violation of a failed run
PENALTY_OVERSHOOT = 1000.0
PENALTY_VIOLATION = 1e3


@dataclass(frozen=True)
class MetricSettings:
    band_step_pct: float = 2.0
    band_stroke_pct: float = 0.2
    stroke: float = 200.0
    tail_fraction: float = 0.2

    @classmethod
    def from_config(cls, m: MetricsConfig) -> MetricSettings:
        return cls(m.settling_band_step_pct, m.settling_band_stroke_pct, m.stroke, m.tail_fraction)


def penalty_metrics(duration: float, step: float, settings: MetricSettings) -> np.ndarray:
    """Finite metrics of a failed run (worse than any real one)."""
    return np.array(
        [duration, duration, PENALTY_OVERSHOOT, 10.0 * abs(step) + settings.stroke,
         settings.stroke, 1e9]
    )


def step_metrics(
    x: np.ndarray, u: np.ndarray, dt: float, start: float, target: float, settings: MetricSettings
) -> tuple[np.ndarray, bool]:
    """Metrics (len(METRIC_NAMES),) of one trace x (N,) and u (N,); returns (metrics, ok)."""
    x_row, u_row = np.asarray(x, float)[None], np.asarray(u, float)[None]
    m, ok = step_metrics_rows(x_row, u_row, dt, start, target, settings)
    return m[0], bool(ok[0])


def step_metrics_rows(
    x: np.ndarray, u: np.ndarray, dt: float, start: float, target: float, settings: MetricSettings
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`step_metrics` of R traces of one scenario at once: x, u (R, N) -> metrics
    (R, len(METRIC_NAMES)) and ok (R,) bool (a row that is not finite: the penalties, not ok).
    Each row's figures are those of the row alone, bit for bit: the means and sums reduce along
    the contiguous last axis, which numpy sums pairwise per row as it does a 1-D trace."""
    x = np.asarray(x, float)
    u = np.asarray(u, float)
    n_r, n = x.shape
    duration = n * dt
    step = target - start
    out = np.tile(penalty_metrics(duration, step, settings), (n_r, 1))
    ok = np.zeros(n_r, dtype=bool)
    if n == 0:
        return out, ok
    ok = np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(u), axis=1)
    if not ok.any():
        return out, ok
    x = x[ok]
    u = u[ok]
    sign = 1.0 if step > 0 else -1.0
    e = (x - start) / step
    above10 = e >= 0.1
    above90 = e >= 0.9
    reached = above10.any(axis=1) & above90.any(axis=1)
    rise = np.where(reached, (np.argmax(above90, axis=1) - np.argmax(above10, axis=1)) * dt, duration)
    band = max(settings.band_step_pct / 100.0 * abs(step), settings.band_stroke_pct / 100.0 * settings.stroke)
    outside = np.abs(x - target) >= band
    last_out = n - 1 - np.argmax(outside[:, ::-1], axis=1)
    settling = np.where(outside.any(axis=1), np.minimum((last_out + 1) * dt, duration), 0.0)
    overshoot = 100.0 * np.max(sign * (x - target), axis=1) / abs(step)
    n_tail = max(2, int(round(settings.tail_fraction * n)))
    tail = x[:, -n_tail:]
    sse = np.abs(np.mean(tail, axis=1) - target)
    limit_cycle = 0.5 * (np.max(tail, axis=1) - np.min(tail, axis=1))
    chatter = np.sum(np.abs(np.diff(u[:, -n_tail:], axis=1)), axis=1)
    out[ok] = np.stack([rise, settling, overshoot, sse, limit_cycle, chatter], axis=1)
    return out, ok


def aggregate(per_scenario: np.ndarray, how: str) -> np.ndarray:
    """(S, M) -> (M,): worst case (max) or mean over scenarios."""
    if how == "worst":
        return per_scenario.max(axis=0)
    if how == "mean":
        return per_scenario.mean(axis=0)
    raise ValueError(f"aggregation: expected 'worst' or 'mean', got {how!r}")


def objectives(metrics: np.ndarray) -> np.ndarray:
    """F = [rise, settling, max(0, overshoot)] from aggregated metrics."""
    return np.array([metrics[0], metrics[1], max(0.0, metrics[2])])


def constraints(metrics: np.ndarray, cfg_constraints: ConstraintsConfig) -> np.ndarray:
    """G (<= 0 feasible) for the limits that are set: overshoot, sse, limit cycle."""
    g = []
    c = cfg_constraints
    if c.overshoot_pct_max is not None:
        g.append(metrics[2] - c.overshoot_pct_max)
    if c.sse_max is not None:
        g.append(metrics[3] - c.sse_max)
    if c.limit_cycle_max is not None:
        g.append(metrics[4] - c.limit_cycle_max)
    return np.array(g, dtype=float)


def score(
    per_scenario: list[np.ndarray] | np.ndarray, faulted: np.ndarray, cfg: SimConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Objectives and constraints of a batch - the ONE mapping used by the simulation
    evaluator and the HIL evaluator.

    Args:
        per_scenario: per candidate, its (S, len(METRIC_NAMES)) scenario metrics (penalties
            where a run failed).
        faulted: (n,) bool - candidates whose own fault (divergence, rejected parameters, a bench
            limit) gets the violation penalty on every constraint.
        cfg: the config's ``metrics`` (aggregation) and ``constraints`` are used.

    Returns:
        F (n, 3), G (n, n_constraints), aggregated metrics (n, len(METRIC_NAMES)); never NaN.
    """
    n = len(per_scenario)
    metrics = np.zeros((n, len(METRIC_NAMES)))
    for i, per in enumerate(per_scenario):
        metrics[i] = aggregate(np.asarray(per, float), cfg.metrics.aggregation)
    F = np.array([objectives(m) for m in metrics]).reshape(n, 3)
    n_g = len(cfg.constraint_names)
    G = np.array([constraints(m, cfg.constraints) for m in metrics]).reshape(n, n_g)
    if n_g:
        bad = np.asarray(faulted, bool).reshape(n)
        G[bad] = np.maximum(G[bad], PENALTY_VIOLATION)
    F = np.nan_to_num(F, nan=1e9, posinf=1e9, neginf=-1e9)
    G = np.nan_to_num(G, nan=PENALTY_VIOLATION, posinf=PENALTY_VIOLATION, neginf=-PENALTY_VIOLATION)
    return F, G, metrics
