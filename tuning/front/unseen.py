"""Knees on steps no config contains: a generated step set, simulated with each run's own config.

The issue-12 check of "the advantage holds on steps it was not tuned on": steps within ±90 %
stroke, alternating up and down, supply pressure 50–300 bar, drawn from a seeded generator
(:func:`unseen_steps`); each run's knee (pymoo HighTradeoffPoints, as ``mptsc front pick
--knee``) re-simulated on them with the run's own config (:func:`knee_on_steps`), and the means
compared (:func:`unseen_table`). ``mptsc front unseen RUN_A RUN_B`` prints it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tuning.front.inspect import pick_index
from tuning.front.run_reader import RunReader
from tuning.search.config import TuneConfig, load_config
from tuning.search.evaluator import Candidate, SimulationEvaluator
from tuning.sim.config import Scenario
from tuning.sim.metrics import step_metrics

__all__ = ["StepResult", "knee_on_steps", "unseen_steps", "unseen_table"]


def unseen_steps(n: int = 20, seed: int = 2026, *, max_abs_percent: float = 90.0,
                 pressure_bar: tuple[float, float] = (50.0, 300.0), min_step_percent: float = 2.0,
                 duration_s: float = 0.2) -> list[Scenario]:
    """*n* step scenarios: start and target uniform in ±max_abs_percent [% stroke] with
    |target − start| >= min_step_percent, even indices stepping up and odd ones down, pressure
    uniform in *pressure_bar* [bar], noise seeds 1000 + i (named ``unseen-<i>``)."""
    if n < 1:
        raise ValueError(f"n: must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    out: list[Scenario] = []
    while len(out) < n:
        a, b = rng.uniform(-max_abs_percent, max_abs_percent, 2)
        if abs(b - a) < min_step_percent:
            continue
        i = len(out)
        lo, hi = sorted((float(a), float(b)))
        start, target = (lo, hi) if i % 2 == 0 else (hi, lo)
        out.append(Scenario(name=f"unseen-{i}", start=round(start, 2), target=round(target, 2),
                            duration_s=duration_s, pressure_bar=round(float(rng.uniform(*pressure_bar)), 1),
                            seed=1000 + i))
    return out


@dataclass(frozen=True)
class StepResult:
    """One controller's knee on the step set: per-step rise, settling [s], overshoot [%] (S,),
    and whether each run met the metric's validity checks."""

    run: str
    candidate_id: str
    rise_s: np.ndarray
    settling_s: np.ndarray
    overshoot_pct: np.ndarray
    ok: np.ndarray

    def summary(self) -> dict[str, Any]:
        """Means (and the worst settling time) over the steps; times in ms."""
        return {"run": self.run, "knee": self.candidate_id,
                "mean_rise_ms": float(np.mean(self.rise_s) * 1e3),
                "mean_settling_ms": float(np.mean(self.settling_s) * 1e3),
                "mean_overshoot_pct": float(np.mean(self.overshoot_pct)),
                "worst_settling_ms": float(np.max(self.settling_s) * 1e3),
                "n_steps": int(self.rise_s.size), "n_ok": int(np.sum(self.ok))}


def knee_candidate(reader: RunReader) -> tuple[TuneConfig, Candidate]:
    """The run's own config (``config.toml`` of the run directory) and its knee as a candidate
    (id and decision variables in natural units)."""
    archive = reader.archive()
    index = pick_index(archive, knee=True)
    params = {name: float(v) for name, v in zip(archive.var_names, archive.P[index], strict=True)}
    return load_config(reader.path / "config.toml"), Candidate(str(archive.ids[index]), params)


def knee_on_steps(reader: RunReader, steps: list[Scenario]) -> StepResult:
    """The knee of the run at *reader* re-simulated on *steps* with the run's own config
    (:func:`knee_candidate`; the steps replace its scenarios)."""
    cfg, knee = knee_candidate(reader)
    evaluator = SimulationEvaluator(cfg)
    batch, _ = evaluator.simulate([knee], steps)
    rows, oks = [], []
    for s, sc in enumerate(steps):
        n = int(batch.n_steps[s])
        m, ok = step_metrics(batch.x[0, s, :n], batch.u[0, s, :n], batch.dt, sc.start, sc.target,
                             evaluator.settings)
        rows.append(m[:3])
        oks.append(ok)
    r = np.asarray(rows, float)
    return StepResult(reader.name, knee.id, r[:, 0], r[:, 1], r[:, 2], np.asarray(oks, bool))


def unseen_table(a: StepResult, *others: StepResult) -> dict[str, Any]:
    """Every run's summary (A first) and the issue-12 verdict of A against each other run: A's
    mean settling <= the other's and A's mean overshoot <= the other's + 1 point
    (``verdicts``, one per other run; ``settling_ok`` / ``overshoot_ok``: against the first)."""
    if not others:
        raise ValueError("unseen: needs two or more runs")
    sa = a.summary()
    rest = [o.summary() for o in others]
    verdicts = [{"run": sb["run"], "settling_ok": bool(sa["mean_settling_ms"] <= sb["mean_settling_ms"]),
                 "overshoot_ok": bool(sa["mean_overshoot_pct"] <= sb["mean_overshoot_pct"] + 1.0)} for sb in rest]
    return {"runs": [sa, *rest], "settling_ok": verdicts[0]["settling_ok"],
            "overshoot_ok": verdicts[0]["overshoot_ok"], "verdicts": verdicts}
