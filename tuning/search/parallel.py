"""Chunked evaluation: each chunk is one batch of many candidates (:func:`tuning.sim.closed_loop.run_batch`);
chunks run as ray tasks on all local cores (or on a cluster with ``--ray-address``), or in-process (serial).

Infrastructure faults (the worker process died, the node went away, an exception outside the
candidate's simulation) are retried up to ``max_retries`` times per chunk; the chunk's candidates
are then recorded with status RETRIED. After that :class:`InfrastructureError` is raised and the
run stops (resumable: finished chunks are already committed).

Tests inject faults through the evaluator, never through this module: :class:`RayEvaluator`
takes the task function (``chunk_fn``, default :func:`evaluate_chunk`).
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

import numpy as np

from tuning.errors import InfrastructureError
from tuning.search.config import TuneConfig
from tuning.search.evaluator import (
    Candidate,
    EvaluationResult,
    SimulationEvaluator,
    Status,
)
from tuning.sim.config import Scenario
from tuning.sim.scenarios import Perturbation

log = logging.getLogger(f"mptsc.{__name__}")

_T = TypeVar("_T")

_EVALUATORS: dict[str, SimulationEvaluator] = {}


def _evaluator_for(cfg: TuneConfig, key: str) -> SimulationEvaluator:
    ev = _EVALUATORS.get(key)
    if ev is None:
        ev = SimulationEvaluator(cfg)
        _EVALUATORS.clear()
        _EVALUATORS[key] = ev
    return ev


def _scenarios(cfg: TuneConfig, which: str) -> list[Scenario]:
    return list(cfg.scenarios.train if which == "train" else cfg.scenarios.validation)


def evaluate_chunk(cfg: TuneConfig, key: str, candidates: list[Candidate], which: str,
                   pert: Perturbation | None) -> EvaluationResult:
    """One chunk: the candidates on the *which* (``"train"`` / ``"validation"``) scenarios of
    *cfg* (plant perturbation *pert* or None) in one batch; the simulation evaluator is
    cached per process under the config hash *key*."""
    ev = _evaluator_for(cfg, key)
    return ev.evaluate(candidates, _scenarios(cfg, which), pert)


def chunks(candidates: Sequence[_T], size: int) -> list[list[_T]]:
    return [list(candidates[i : i + size]) for i in range(0, len(candidates), size)]


def balanced_chunk(n: int, chunk_size: int, workers: int) -> int:
    """Chunk length <= chunk_size giving a number of chunks that is a multiple of ``workers``
    (so no worker gets one chunk more than the others; results never depend on it)."""
    if n <= 0:
        return max(chunk_size, 1)
    n_chunks = max(math.ceil(n / chunk_size), 1)
    n_chunks = math.ceil(n_chunks / workers) * workers
    return max(1, math.ceil(n / n_chunks))


OnChunk = Callable[[list[int], EvaluationResult], None]


class SerialEvaluator:
    """In-process chunked evaluation (no ray)."""

    def __init__(self, cfg: TuneConfig, key: str, chunk_size: int) -> None:
        self.cfg = cfg
        self.key = key
        self.chunk_size = chunk_size
        self.workers = 1

    def run(self, candidates: Sequence[Candidate], which: str = "train", pert: Perturbation | None = None,
            on_chunk: OnChunk | None = None) -> EvaluationResult:
        results: dict[int, EvaluationResult] = {}
        positions = list(range(len(candidates)))
        for part in chunks(positions, self.chunk_size):
            res = evaluate_chunk(self.cfg, self.key, [candidates[i] for i in part], which, pert)
            results[part[0]] = res
            if on_chunk:
                on_chunk(part, res)
        return merge(results, len(candidates))

    def close(self) -> None:
        pass


def merge(results: dict[int, EvaluationResult], n: int) -> EvaluationResult:
    order = sorted(results)
    if not order:
        return EvaluationResult(np.zeros((0, 3)), np.zeros((0, 0)), [], [], np.zeros((0, 6)), np.zeros(0), [])
    F = np.concatenate([results[k].F for k in order])
    G = np.concatenate([results[k].G for k in order])
    M = np.concatenate([results[k].metrics for k in order])
    W = np.concatenate([results[k].wall_time for k in order])
    st = sum((results[k].statuses for k in order), [])
    tr = sum((results[k].trace_refs for k in order), [])
    wk = sum((results[k].worker for k in order), [])
    if F.shape[0] != n:  # a chunk went missing: never tell the algorithm a partial generation
        raise RuntimeError(f"merge: {F.shape[0]} results for {n} candidates")
    fb = [f for k in order if (f := results[k].qp_fallbacks) is not None]
    qp_fallbacks: np.ndarray | None = np.concatenate(fb) if len(fb) == len(order) else None
    return EvaluationResult(F, G, st, tr, M, W, wk, qp_fallbacks)


#: Our packages: shipped to every node of a cluster through ray's runtime_env (py_modules).
PACKAGES = ("mptsc", "plant_models", "tuning", "hil")

#: numba's cache on cluster nodes (the packages arrive in ray's read-mostly session directory,
#: a new path per upload; a fixed writable directory lets every worker of a node share it).
DEFAULT_NUMBA_CACHE_DIR = "/tmp/mptsc-numba-cache"

#: one BLAS thread per worker process (tiny matrices, shared cores)
_BLAS_THREADS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def cluster_runtime_env(numba_cache_dir: str = DEFAULT_NUMBA_CACHE_DIR) -> dict[str, Any]:
    """The ray ``runtime_env`` of a job on an existing cluster: the four packages as
    ``py_modules`` (the source folders of this process's imports, without caches), so the nodes
    need neither our code installed nor a PYTHONPATH, and always run the driver's version;
    ``env_vars`` with *numba_cache_dir* as ``NUMBA_CACHE_DIR`` (an absolute path that every
    node can create and write) and one BLAS thread per worker."""
    import importlib

    modules = []
    for name in PACKAGES:
        init = importlib.import_module(name).__file__
        assert init is not None  # our packages are regular packages (an __init__.py each)
        modules.append(os.path.dirname(init))
    return {
        "py_modules": modules,
        "excludes": ["__pycache__", "*.pyc", "*.nbi", "*.nbc"],
        "env_vars": {"NUMBA_CACHE_DIR": numba_cache_dir, **_BLAS_THREADS},
    }


def start_ray(workers: int, address: str = "", quiet: bool = True,
              numba_cache_dir: str = DEFAULT_NUMBA_CACHE_DIR) -> bool:
    """Start a private local ray instance (``address="local"``: never join a stale one) or
    connect to the cluster at ``address`` (``host:port``), shipping our packages with
    :func:`cluster_runtime_env`. Returns True if this process started ray (and so must stop it).

    The local instance gets the source tree through PYTHONPATH (its workers are children of
    this process; numba's cache stays next to the sources); a cluster's nodes get it only
    through the runtime_env."""
    import ray

    if ray.is_initialized():
        return False
    for var, value in _BLAS_THREADS.items():
        os.environ.setdefault(var, value)  # local workers inherit the driver's environment
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    logging.getLogger("ray").setLevel(logging.ERROR)
    kwargs: dict[str, Any] = dict(log_to_driver=False, configure_logging=False, logging_level=logging.ERROR)
    if address:
        runtime_env = cluster_runtime_env(numba_cache_dir)
        log.info("joining the ray cluster at %s; shipping %s (runtime_env py_modules)", address,
                 ", ".join(PACKAGES))
        with _quiet_fds() if quiet else contextlib.nullcontext():
            ray.init(address=address, runtime_env=runtime_env, **kwargs)
        return True
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = os.environ.get("PYTHONPATH", "")
    if repo not in path.split(os.pathsep):
        os.environ["PYTHONPATH"] = repo + (os.pathsep + path if path else "")
    try:
        with _quiet_fds() if quiet else contextlib.nullcontext():
            ray.init(address="local", _node_ip_address="127.0.0.1", num_cpus=workers, include_dashboard=False,
                     **kwargs)
    except Exception as exc:  # ray raises a bare Exception for a node that did not start
        if "timed out during startup" not in str(exc):
            raise
        raise InfrastructureError(ray_start_timeout_message(str(exc))) from exc
    return True


def ray_start_timeout_message(detail: str) -> str:
    """What to tell a user whose local ray node did not start in time (a slow or loaded
    machine, a VM, a temporary folder on a slow file system)."""
    tmp = os.path.join(os.environ.get("RAY_TMPDIR") or os.environ.get("TMPDIR") or "/tmp", "ray")
    return (f"ray's local node did not start in time ({detail.rstrip('.')}); the machine is too slow or "
            f"too loaded for ray's start-up waits. Options: run the HIL benches without ray "
            f"([hil] backend = \"threads\") or the tuning serially ([parallel] backend = \"serial\"); "
            f"give ray's raylet more time (environment RAY_raylet_start_wait_time_s, seconds); "
            f"put ray's temporary folder on a local disk (environment RAY_TMPDIR, now {tmp})")


@contextlib.contextmanager
def _quiet_fds() -> Iterator[None]:
    """Silence stdout/stderr at the file-descriptor level (ray's C++ core writes there)."""
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        with contextlib.redirect_stderr(io.StringIO()):
            yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def stop_ray(quiet: bool = True) -> None:
    import ray

    if ray.is_initialized():
        with _quiet_fds() if quiet else contextlib.nullcontext():
            ray.shutdown()


ChunkFn = Callable[..., EvaluationResult]

#: ray's remote function of each chunk function
_REMOTE: dict[ChunkFn, Any] = {}


def _remote(fn: ChunkFn) -> Any:
    remote = _REMOTE.get(fn)
    if remote is None:
        import ray

        remote = _REMOTE[fn] = ray.remote(num_cpus=1, max_retries=0)(fn)
    return remote


class RayEvaluator:
    """Chunks as ray tasks; ray must be initialised (see :func:`start_ray`).

    *chunk_fn*: the task function, called on a worker as ``chunk_fn(cfg, key, candidates,
    which, pert)`` (default :func:`evaluate_chunk`; tests pass one whose worker dies)."""

    def __init__(self, cfg: TuneConfig, key: str, chunk_size: int, max_retries: int,
                 chunk_fn: ChunkFn | None = None) -> None:
        import ray

        self.chunk_fn = evaluate_chunk if chunk_fn is None else chunk_fn
        self.cfg = cfg
        self.key = key
        self.chunk_size = chunk_size
        self.max_retries = max_retries
        self.cfg_ref = ray.put(cfg)
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.retried_chunks = 0

    def run(self, candidates: Sequence[Candidate], which: str = "train", pert: Perturbation | None = None,
            on_chunk: OnChunk | None = None) -> EvaluationResult:
        import ray
        from ray.exceptions import RayError

        fn = _remote(self.chunk_fn)
        parts = chunks(list(range(len(candidates))), balanced_chunk(len(candidates), self.chunk_size, self.workers))
        pending: dict[Any, list[int]] = {}  # ray ObjectRef -> positions
        attempts: dict[int, int] = {}
        for part in parts:
            ref = fn.remote(self.cfg_ref, self.key, [candidates[i] for i in part], which, pert)
            pending[ref] = part
            attempts[part[0]] = 0
        results: dict[int, EvaluationResult] = {}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            ref = done[0]
            part = pending.pop(ref)
            try:
                res = ray.get(ref)
            except RayError as exc:
                attempts[part[0]] += 1
                if attempts[part[0]] > self.max_retries:
                    for r in pending:
                        ray.cancel(r, force=True)
                    raise InfrastructureError(
                        f"chunk of {[candidates[i].id for i in part][:3]}... failed "
                        f"{attempts[part[0]]} times: {type(exc).__name__}: {str(exc).splitlines()[0]}"
                    ) from exc
                self.retried_chunks += 1
                new = fn.remote(self.cfg_ref, self.key, [candidates[i] for i in part], which, pert)
                pending[new] = part
                continue
            if attempts[part[0]] > 0:
                res.statuses = [Status.RETRIED if s is Status.COMPLETE else s for s in res.statuses]
            results[part[0]] = res
            if on_chunk:
                try:
                    on_chunk(part, res)
                except BaseException:  # e.g. a callback stopped the run: drop the other chunks
                    for r in pending:
                        ray.cancel(r, force=True)
                    raise
        return merge(results, len(candidates))

    def close(self) -> None:
        pass
