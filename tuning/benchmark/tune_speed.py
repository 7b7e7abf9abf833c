"""``mptsc benchmark tune``: evaluations/s of a fixed tuning job with 1 and 2 workers, the time per
generation spent outside evaluation, and the hypervolume against random search.

The same job runs in one process on a local ray instance per worker count: one warm-up generation
(worker start-up and numba cache loading are a one-off per ray instance, not measured), then the
job; with 2 workers, random search with the same evaluation budget follows.
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tuning.search.config import TuneConfig, config_sha256, load_config
from tuning.search.driver import run_tune
from tuning.search.evaluator import Evaluator
from tuning.search.parallel import RayEvaluator, start_ray, stop_ray
from tuning.search.random_search import random_search
from tuning.search.store import Store
from tuning.search.summary import RunSummary

__all__ = ["TuneBenchmark", "WorkerFigures", "tune_benchmark"]


@dataclass(frozen=True)
class WorkerFigures:
    """One worker count: the run's summary, evaluations/s during evaluation, and the seconds of
    its generations in all and in evaluation."""

    summary: RunSummary
    rate: float
    generation_s: float
    evaluation_s: float


@dataclass(frozen=True)
class TuneBenchmark:
    """The job's config, the figures with 1 and 2 workers, and the random search's result
    (``hv``, ``front``) at the 2-worker run's evaluation count."""

    config: TuneConfig
    one: WorkerFigures
    two: WorkerFigures
    random: dict[str, Any]

    @property
    def speedup(self) -> float:
        """evaluations/s with 2 workers over 1."""
        return self.two.rate / self.one.rate

    @property
    def overhead_percent(self) -> float:
        """Share of the 2-worker generations' time spent outside evaluation [%]."""
        return (self.two.generation_s - self.two.evaluation_s) / self.two.generation_s * 100.0


def _job(cfg: TuneConfig, out: Path, evaluator: Evaluator) -> RunSummary:
    return run_tune(cfg, out, force=True, quiet=True, evaluator=evaluator, finalize=False)


def tune_benchmark(config: str | Path, overrides: Mapping[str, object] | None = None) -> TuneBenchmark:
    """Measure the job of *config* (a tuning config file) with *overrides* (dotted keys; the
    robustness check is always off) as the module doc says."""
    overrides = {**(overrides or {}), "robustness.enabled": False}
    cfg = load_config(config, overrides)
    key = config_sha256(cfg)
    figures: dict[int, WorkerFigures] = {}
    rs: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            start_ray(workers, "", quiet=True)
            try:
                ev = RayEvaluator(cfg, key, cfg.parallel.chunk_size, cfg.parallel.max_retries)
                warm = load_config(config, {**overrides, "algorithm.n_gen": 1})
                _job(warm, Path(tmp) / f"warm{workers}", ev)
                s = _job(cfg, Path(tmp) / f"w{workers}", ev)
                st = Store(s.out / "evaluations.sqlite", (), ())
                gens = st.generations()
                st.close()
                gen_s = sum(g[4] for g in gens)
                eval_s = sum(g[5] for g in gens)
                figures[workers] = WorkerFigures(s, s.n_evals / eval_s, gen_s, eval_s)
                if workers == 2:
                    rs = random_search(cfg, s.n_evals, ev)
            finally:
                stop_ray()
    return TuneBenchmark(cfg, figures[1], figures[2], rs)
