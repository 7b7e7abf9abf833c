"""The pymoo Problem of a tuning job: THE one place mapping decision vectors to controller params.

The optimizer sees each decision variable in its search coordinates: ``log10(value)`` for
variables with ``log = true`` in the config, the value itself otherwise; bounds accordingly.

``mptsc tune`` evaluates through its ask/tell driver (:mod:`tuning.search.driver`: archive,
checkpoints, resume, ray). The problem is also a plain vectorised pymoo problem, so
``pymoo.optimize.minimize(TuningProblem(cfg), NSGA2(...), ...)`` works on it directly - without
the archive, the run directory and resume, and evaluated by the given evaluator (default: in this
process, serially).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pymoo.core.problem import Problem

from mptsc.errors import ConfigError
from tuning.params_file import read_params_tables
from tuning.search.config import TuneConfig, config_sha256
from tuning.search.evaluator import Candidate, Evaluator
from tuning.search.parallel import SerialEvaluator
from tuning.sim.metrics import OBJECTIVE_NAMES


class TuningProblem(Problem):
    """The decision space of a tuning config: 3 objectives (rise, settling, overshoot) and one
    inequality constraint (<= 0 feasible) per active limit.

    Args:
        cfg: the tuning config (:class:`tuning.search.config.TuneConfig`).
        evaluator: what :meth:`_evaluate` (pymoo's ``minimize``) evaluates with, anything with
            ``run(candidates, which, pert, on_chunk)`` (:class:`tuning.search.evaluator.Evaluator`);
            default a serial in-process :class:`tuning.search.parallel.SerialEvaluator`.
    """

    def __init__(self, cfg: TuneConfig, evaluator: Evaluator | None = None) -> None:
        self._cfg = cfg
        self._evaluator = evaluator
        self._n_evaluated = 0
        self.names = tuple(cfg.decision_names)
        self.log = np.array([cfg.decision[n].log for n in self.names])
        lo = np.array([cfg.decision[n].lower for n in self.names], float)
        hi = np.array([cfg.decision[n].upper for n in self.names], float)
        self.natural_lower = lo
        self.natural_upper = hi
        xl = np.where(self.log, np.log10(np.where(self.log, lo, 1.0)), lo)
        xu = np.where(self.log, np.log10(np.where(self.log, hi, 1.0)), hi)
        self.constraint_names = tuple(cfg.constraint_names)
        self.objective_names = OBJECTIVE_NAMES
        super().__init__(n_var=len(self.names), n_obj=3, n_ieq_constr=len(self.constraint_names), xl=xl, xu=xu)

    def decode(self, X: np.ndarray) -> list[dict[str, float]]:
        """Decision vectors (n, n_var) in search coordinates -> parameter dicts (natural units)."""
        X = np.atleast_2d(np.asarray(X, float))
        values = np.where(self.log, 10.0 ** X, X)
        values = np.clip(values, self.natural_lower, self.natural_upper)
        return [{n: float(v) for n, v in zip(self.names, row, strict=True)} for row in values]

    def encode(self, params: dict) -> np.ndarray:
        """A parameter dict (natural units; every decision variable) -> search coordinates."""
        missing = [n for n in self.names if n not in params]
        if missing:
            raise ValueError(f"params.{missing[0]}: missing")
        out = []
        for n, lg, lo, hi in zip(self.names, self.log, self.natural_lower, self.natural_upper, strict=True):
            v = float(params[n])
            if not math.isfinite(v) or v < lo or v > hi:
                raise ValueError(f"params.{n}: {v} outside the bounds [{lo}, {hi}]")
            out.append(math.log10(v) if lg else v)
        return np.array(out)

    def _evaluate(self, x: np.ndarray, out: dict, *args: object, **kwargs: object) -> None:
        """Vectorised evaluation of x (n, n_var) into ``out["F"]`` (n, 3) and ``out["G"]``
        (n, n_constraints) on the train scenarios. Candidates are numbered ``m<k>`` in call order
        (their noise seeds follow from that), so a seeded ``minimize`` is reproducible."""
        if self._evaluator is None:
            self._evaluator = SerialEvaluator(self._cfg, config_sha256(self._cfg), self._cfg.parallel.chunk_size)
        params = self.decode(x)
        cands = [Candidate(f"m{self._n_evaluated + i}", p) for i, p in enumerate(params)]
        self._n_evaluated += len(cands)
        res = self._evaluator.run(cands, "train", None, None)
        out["F"] = res.F
        if self.n_ieq_constr:
            out["G"] = res.G


def load_seed_params(path: str | Path, problem: TuningProblem) -> np.ndarray:
    """``--seed-params FILE``: a parameter file (:mod:`tuning.params_file`; ``[params]`` or
    ``[[params]]``) of the decision variables -> rows (k, n_var) in search coordinates.

    Raises:
        ConfigError: unreadable file or a name that is not a decision variable.
    """
    tables = read_params_tables(path)
    for t in tables:
        unknown = [k for k in t if k not in problem.names]
        if unknown:
            raise ConfigError(f"params.{unknown[0]}: not a decision variable ({', '.join(problem.names)})")
    return np.array([problem.encode(t) for t in tables])
