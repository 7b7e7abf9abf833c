"""``mptsc front verify``: re-run one candidate several times and report the spread."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from tuning.front.run_reader import RunReader
from tuning.search.config import load_config
from tuning.search.evaluator import Candidate, EvaluationResult, SimulationEvaluator
from tuning.sim.config import Scenario
from tuning.sim.metrics import OBJECTIVE_NAMES


class ScenarioEvaluator(Protocol):
    """What verify re-runs with: ``evaluate`` on given scenarios (the simulator's and the HIL evaluator)."""

    def evaluate(self, candidates: Sequence[Candidate],
                 scenarios: Sequence[Scenario] | None = None) -> EvaluationResult: ...


@dataclass(frozen=True)
class Verification:
    """Objectives F (repeats, 3) of the re-runs, their statuses, and the tuning-time F (3,)."""

    candidate_id: str
    F: np.ndarray
    statuses: list[str]
    tuned: np.ndarray

    def table(self) -> list[dict[str, float | str]]:
        """One row per objective: tuned value, mean, std, min, max of the re-runs."""
        return [
            {"objective": name, "tuned": float(self.tuned[k]), "mean": float(self.F[:, k].mean()),
             "std": float(self.F[:, k].std(ddof=1)) if len(self.F) > 1 else 0.0,
             "min": float(self.F[:, k].min()), "max": float(self.F[:, k].max())}
            for k, name in enumerate(OBJECTIVE_NAMES)
        ]


def verify_candidate(evaluator: ScenarioEvaluator, candidate_id: str, params: dict[str, float],
                     tuned: np.ndarray, scenarios: Sequence[Scenario], repeats: int) -> Verification:
    """Evaluate ``params`` ``repeats`` times as new experiments ``<id>-verify<k>`` (a new id
    means new sensor noise in simulation and a new recorded experiment on a bench)."""
    if repeats < 1:
        raise ValueError(f"--repeats: must be >= 1, got {repeats}")
    runs = [Candidate(f"{candidate_id}-verify{k}", dict(params)) for k in range(repeats)]
    result = evaluator.evaluate(runs, scenarios)
    return Verification(candidate_id, np.asarray(result.F, float),
                        [getattr(s, "value", str(s)) for s in result.statuses], np.asarray(tuned, float))


def verify_run(run: str | Path | RunReader, candidate_id: str, repeats: int,
               evaluator: ScenarioEvaluator | None = None) -> Verification:
    """``mptsc front verify``: re-run the candidate *candidate_id* of the run directory *run*
    *repeats* times on its config's training scenarios, with *evaluator* (default: the
    simulator of the run's ``config.toml``; a HIL campaign's :func:`hil.host.make_evaluator`
    re-runs it on benches)."""
    reader = run if isinstance(run, RunReader) else RunReader(run)
    archive = reader.archive()
    index = archive.index_of(candidate_id)
    cfg = load_config(reader.path / "config.toml")
    params = {n: float(v) for n, v in zip(archive.var_names, archive.P[index], strict=True)}
    if evaluator is None:
        evaluator = SimulationEvaluator(cfg)
    return verify_candidate(evaluator, candidate_id, params, archive.F[index], list(cfg.scenarios.train), repeats)
