"""``tuning.tune``: one tuning job from Python, exactly as ``mptsc tune`` runs it.

The config's ``[parallel] backend`` decides the evaluation as on the command line: ``"ray"``
starts a private local ray instance (or joins ``ray_address``; an instance this process already
runs is used and left running) and evaluates chunks as ray tasks; ``"serial"`` evaluates
in-process. An *evaluator* given replaces that choice (HIL, or a test's faulty evaluator).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tuning.pareto import archive_front
from tuning.search.callback import Callback
from tuning.search.config import ParallelConfig, TuneConfig, config_sha256, load_config
from tuning.search.driver import run_tune
from tuning.search.evaluator import Evaluator
from tuning.search.parallel import RayEvaluator, SerialEvaluator, start_ray, stop_ray
from tuning.search.problem import TuningProblem
from tuning.search.store import Store
from tuning.search.summary import RunSummary
from tuning.search.warm_up import warm_up

__all__ = ["TuneResult", "resolve_config", "tune"]


@dataclass(frozen=True)
class TuneResult:
    """Every archived evaluation of a run, in archive order (generation, then index).

    Unlike pymoo's ``Result.X`` / ``Result.F`` (the final population's non-dominated set),
    ``X``, ``F``, ``G``, ``ids`` and ``statuses`` hold ALL evaluations of the run; the front is
    ``front``, indices into them (``X[front]``).

    Attributes:
        X: (n, n_var) decision variables in natural units (the ``[params]`` values), columns
            ``var_names``.
        F: (n, 3) objectives (rise time s, settling time s, overshoot %), all minimised.
        G: (n, n_con) constraint values (<= 0 is feasible), columns ``constraint_names``.
        ids: (n,) candidate ids ``g<gen>-i<index>``; statuses: (n,) ``Status`` values.
        front: indices of the feasible non-dominated evaluations (front.csv's rows).
        knee: index of the front's knee point (None: empty front).
        run_dir: the run directory; summary: its :class:`RunSummary`.
        stopped: None, or where a callback stopped the run (``{"generation", "after"}``; the run
            is resumable with ``tune(..., resume=True)`` and has no final outputs yet).
    """

    X: np.ndarray
    F: np.ndarray
    G: np.ndarray
    ids: list[str]
    statuses: list[str]
    var_names: tuple[str, ...]
    constraint_names: tuple[str, ...]
    front: np.ndarray
    knee: int | None
    run_dir: Path
    summary: RunSummary
    stopped: dict | None = None

    def params(self, index: int) -> dict[str, float]:
        """The decision variables of evaluation *index* as a ``[params]`` dict."""
        return {n: float(v) for n, v in zip(self.var_names, self.X[index], strict=True)}


def resolve_config(config: str | Path | TuneConfig, workers: int | None = None,
                   ray_address: str | None = None) -> TuneConfig:
    """A loaded config with ``[parallel]`` workers / ray_address replaced when given."""
    if isinstance(config, TuneConfig):
        cfg = config
        if workers is None and ray_address is None:
            return cfg
        parallel = cfg.parallel.model_dump()
        if workers is not None:
            parallel["workers"] = workers
        if ray_address is not None:
            parallel["ray_address"] = ray_address
        return cfg.model_copy(update={"parallel": ParallelConfig.model_validate(parallel)})
    overrides: dict[str, object] = {}
    if workers is not None:
        overrides["parallel.workers"] = workers
    if ray_address is not None:
        overrides["parallel.ray_address"] = ray_address
    return load_config(config, overrides)


def tune(
    config: str | Path | TuneConfig, out: str | Path | None = None, *, workers: int | None = None,
    ray_address: str | None = None, resume: bool = False, force: bool = False,
    seed_params: str | Path | None = None, callback: Callback | None = None,
    evaluator: Evaluator | None = None, quiet: bool = True,
) -> TuneResult:
    """Run (or with *resume* continue) one NSGA-II tuning job; what ``mptsc tune CONFIG`` does.

    Args:
        config: a config file (str / Path) or a loaded :class:`TuneConfig`.
        out: the run directory (default ``runs/<run.name>``, relative to the working directory).
        workers, ray_address: override ``[parallel]`` (local ray CPUs; a cluster's ``host:port``).
        resume, force: continue an existing run directory (by replaying its archive) / overwrite it.
        seed_params: a parameter file put into the first population.
        callback: a :class:`tuning.search.callback.Callback` (after each chunk and generation;
            may stop the run, which is then left resumable and reported in ``stopped``).
        evaluator: evaluate with this instead of the backend of ``[parallel]``.
        quiet: no progress display (the CLI's ``--quiet``).

    Returns:
        The archive of the run (:class:`TuneResult`).

    Raises:
        ConfigError: a bad config (names file and field). RunDirError: the run directory cannot
        be used. InfrastructureError: evaluation failed beyond its retries (the run is resumable).
    """
    cfg = resolve_config(config, workers, ray_address)
    run_dir = Path("runs") / cfg.run.name if out is None else Path(out)
    started = False
    own = evaluator is None
    try:
        if evaluator is None:
            key = config_sha256(cfg)
            if not cfg.parallel.ray_address:  # local workers share this process's numba cache
                warm_up(cfg)
            if cfg.parallel.backend == "serial":
                evaluator = SerialEvaluator(cfg, key, cfg.parallel.chunk_size)
            else:
                started = start_ray(cfg.parallel.workers, cfg.parallel.ray_address, quiet=True)
                evaluator = RayEvaluator(cfg, key, cfg.parallel.chunk_size, cfg.parallel.max_retries)
        summary = run_tune(cfg, run_dir, resume=resume, force=force, quiet=quiet,
                           seed_params=None if seed_params is None else str(seed_params),
                           evaluator=evaluator, callback=callback)
    finally:
        if own and evaluator is not None:
            evaluator.close()
        if started:
            stop_ray()
    return _result(cfg, run_dir, summary)


def _result(cfg: TuneConfig, run_dir: Path, summary: RunSummary) -> TuneResult:
    problem = TuningProblem(cfg)
    store = Store(run_dir / "evaluations.sqlite", problem.names, problem.constraint_names)
    try:
        ids, P, F, G, statuses = store.all()
    finally:
        store.close()
    front = archive_front(F, G)
    knee = None
    if summary.knee is not None:
        knee = ids.index(summary.knee["id"])
    return TuneResult(X=P, F=F, G=G, ids=ids, statuses=statuses, var_names=tuple(problem.names),
                      constraint_names=tuple(problem.constraint_names), front=np.asarray(front, int),
                      knee=knee, run_dir=run_dir, summary=summary, stopped=summary.extra.get("stopped"))
