"""Random search baseline: uniform samples in the search coordinates (log10 for log-scale
variables), same evaluator, same budget, same hypervolume reference point as the tuning run."""

from __future__ import annotations

from typing import Any

import numpy as np

from tuning.pareto import archive_front, hypervolume
from tuning.search.config import TuneConfig
from tuning.search.evaluator import Candidate, Evaluator
from tuning.search.problem import TuningProblem


def random_search(cfg: TuneConfig, n_evals: int, evaluator: Evaluator, seed: int | None = None) -> dict[str, Any]:
    """Evaluate ``n_evals`` random candidates; returns {"F", "G", "front", "hv", "X"}."""
    problem = TuningProblem(cfg)
    rng = np.random.default_rng(cfg.algorithm.seed if seed is None else seed)
    X = problem.xl + rng.random((n_evals, problem.n_var)) * (problem.xu - problem.xl)
    params = problem.decode(X)
    cands = [Candidate(f"r-i{i}", p) for i, p in enumerate(params)]
    res = evaluator.run(cands, "train", None, None)
    front = archive_front(res.F, res.G)
    ref = np.asarray(cfg.reference_point(), float)
    return {"X": X, "F": res.F, "G": res.G, "front": front, "hv": hypervolume(res.F[front], ref)}
