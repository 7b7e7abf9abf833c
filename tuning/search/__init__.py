"""The NSGA-II search of ``mptsc tune``: config schema (:mod:`.config`), the pymoo problem
(:mod:`.problem`), the ask/tell driver (:mod:`.driver`), evaluators (:mod:`.evaluator`,
:mod:`.parallel`), the archive (:mod:`.store`), resume by replaying it (:mod:`.replay`), the run directory
(:mod:`.run_dir`, :mod:`.front_csv`, :mod:`.run_outputs`, :mod:`.summary`) and the random-search
baseline (:mod:`.random_search`).

Published (loaded lazily, so importing the package loads none of pymoo, ray or numba):
:func:`load_config` / :class:`TuneConfig` / :func:`config_sha256` (a tuning config),
:func:`tune` / :class:`TuneResult` / :class:`Callback` (a run, as :func:`tuning.tune`),
:func:`run_tune` (the driver with an evaluator of one's own), :class:`TuningProblem` and
:func:`load_seed_params`, the evaluators (:class:`Evaluator`, :class:`SimulationEvaluator`,
:class:`RayEvaluator` with :func:`start_ray` / :func:`stop_ray`; :class:`Candidate`,
:class:`EvaluationResult`), the archive :class:`Store`, :func:`refuse_existing` (the run directory
rule) and :class:`RunSummary` / :func:`print_summary`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mptsc.lazy_names import lazy_names

#: published name -> "module" (the same name there) or "module:name"
_LAZY = {
    "TuneConfig": "tuning.search.config",
    "load_config": "tuning.search.config",
    "config_sha256": "tuning.search.config",
    "tune": "tuning.search.api",
    "TuneResult": "tuning.search.api",
    "Callback": "tuning.search.callback",
    "run_tune": "tuning.search.driver",
    "TuningProblem": "tuning.search.problem",
    "load_seed_params": "tuning.search.problem",
    "Candidate": "tuning.search.evaluator",
    "EvaluationResult": "tuning.search.evaluator",
    "Evaluator": "tuning.search.evaluator",
    "SimulationEvaluator": "tuning.search.evaluator",
    "RayEvaluator": "tuning.search.parallel",
    "start_ray": "tuning.search.parallel",
    "stop_ray": "tuning.search.parallel",
    "Store": "tuning.search.store",
    "refuse_existing": "tuning.search.run_dir",
    "RunSummary": "tuning.search.summary",
    "print_summary": "tuning.search.summary",
}

__all__ = [
    "Callback",
    "Candidate",
    "EvaluationResult",
    "Evaluator",
    "RayEvaluator",
    "RunSummary",
    "SimulationEvaluator",
    "Store",
    "TuneConfig",
    "TuneResult",
    "TuningProblem",
    "config_sha256",
    "load_config",
    "load_seed_params",
    "print_summary",
    "refuse_existing",
    "run_tune",
    "start_ray",
    "stop_ray",
    "tune",
    # sub-modules
    "api", "callback", "config", "driver", "evaluator", "front_csv", "parallel", "problem", "progress",
    "random_search", "replay", "run_dir", "run_outputs", "simulate", "store", "summary",
]

if TYPE_CHECKING:  # pragma: no cover
    from tuning.search.api import TuneResult, tune
    from tuning.search.callback import Callback
    from tuning.search.config import TuneConfig, config_sha256, load_config
    from tuning.search.driver import run_tune
    from tuning.search.evaluator import Candidate, EvaluationResult, Evaluator, SimulationEvaluator
    from tuning.search.parallel import RayEvaluator, start_ray, stop_ray
    from tuning.search.problem import TuningProblem, load_seed_params
    from tuning.search.run_dir import refuse_existing
    from tuning.search.store import Store
    from tuning.search.summary import RunSummary, print_summary


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
