"""Benches as ray actors: one actor per bench (``max_restarts=0``, ``max_task_retries=0``: ray
never repeats bench work on its own), one candidate at a time per actor; each actor opens its
own bus from the bench's bus-config dict. Same interface as :class:`hil.host.pool.ThreadBenchPool`.

Placement: a bench with a ``node`` (``[[hil.benches]] node = "rig-a"``) has its actor pinned to
the ray node that offers the custom resource ``bench:rig-a`` (``ray start --address HEAD:PORT
--resources '{"bench:rig-a": 1}'`` on the PC with the bench's CAN adapter; each actor holds
:data:`BENCH_RESOURCE_SHARE` of it, so one PC may serve several benches); a bench without one runs
on the driver's node (hard node affinity), never wherever ray finds room. A bench whose resource
no node of the cluster offers is refused before any actor is made (:func:`check_bench_resources`):
ray would otherwise keep the actor pending and the campaign would wait in silence.
"""

from __future__ import annotations

import socket
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from typing import Any

from hil.errors import BenchUnreachable
from hil.host.pool import CandidateJob, OnDone
from hil.host.runner import BenchRunner, RetryPolicy
from tuning.errors import InfrastructureError

_ACTOR = None

#: how much of its node's ``bench:<node>`` resource one bench actor holds (a fraction: one
#: ``ray start ... --resources '{"bench:rig-a": 1}'`` serves any number of benches of that PC)
BENCH_RESOURCE_SHARE = 0.001


def bench_resource(node: str) -> str:
    """The custom ray resource a bench PC offers for ``node``: ``bench:<node>``."""
    return f"bench:{node}"


def check_bench_resources(benches: Sequence[tuple[str, str | None]], offered: Mapping[str, float]) -> None:
    """Every (name, node) bench with a node finds ``bench:<node>`` among *offered* (the cluster's
    resources, ``ray.cluster_resources()``).

    Raises:
        BenchUnreachable: one line naming each bench without its resource and the resource.
    """
    missing = [(name, bench_resource(node)) for name, node in benches
               if node is not None and offered.get(bench_resource(node), 0.0) < BENCH_RESOURCE_SHARE]
    if missing:
        raise BenchUnreachable("; ".join(
            f"bench {name}: no ray node offers the resource {res} (on the bench's PC: ray start --address "
            f"HEAD:PORT --resources '{{\"{res}\": 1}}')" for name, res in missing))


class _BenchActorImpl:
    """The actor body: a :class:`hil.host.runner.BenchRunner` in its own process."""

    def __init__(self, name: str, bus_config: dict, base_id: int, config_hash: int, run_dir: str | None,
                 policy: dict, measurement_formats: tuple[str, ...] = ("npz",)) -> None:
        self.name = name
        self.init_error = ""
        self.runner = None
        try:
            self.runner = BenchRunner(name, base_id=base_id, config_hash=config_hash, bus_config=bus_config,
                                      run_dir=run_dir, policy=RetryPolicy(**policy),
                                      measurement_formats=tuple(measurement_formats))
        except ValueError as exc:  # the bus does not open: reported by preflight, not as a dead actor
            self.init_error = str(exc)

    def _need_runner(self) -> BenchRunner:
        if self.runner is None:
            raise BenchUnreachable(f"bench {self.name}: {self.init_error}")
        return self.runner

    def preflight(self) -> dict:
        return self._need_runner().preflight()

    def run_candidate(self, candidate_id: str, params: dict, jobs: list) -> list:
        return self._need_runner().run_candidate(candidate_id, params, jobs)

    def node_info(self) -> dict:
        """Where this actor runs: ray ``node_id`` and ``host`` name."""
        import ray

        return {"node_id": ray.get_runtime_context().get_node_id(), "host": socket.gethostname()}

    def close(self) -> None:
        if self.runner is not None:
            self.runner.close()


def bench_actor_class() -> Any:
    """The ray actor class (created on first use, so importing this module needs no ray)."""
    global _ACTOR
    if _ACTOR is None:
        import ray

        _ACTOR = ray.remote(num_cpus=0, max_restarts=0, max_task_retries=0)(_BenchActorImpl)
    return _ACTOR


class RayBenchPool:
    """Benches driven by ray actors (ray must be initialised).

    Args:
        benches: (name, bus_config, base_id, node) per bench; node None: the driver's node (see
            the module doc).
        config_hash: expected controller-configuration hash.
        run_dir: run directory for the journals (None: none).
        policy: ``hil.host.runner.RetryPolicy``.
        measurement_formats: how the journals keep measurements (``hil.host.journal.Journal``).

    Raises:
        BenchUnreachable: a bench's node offers no ``bench:<node>`` in the cluster
            (:func:`check_bench_resources`; no actor was made).
    """

    def __init__(self, benches: Sequence[tuple[str, dict, int, str | None]], *, config_hash: int,
                 run_dir: str | None, policy: Any, measurement_formats: tuple[str, ...] = ("npz",)) -> None:
        import ray
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        check_bench_resources([(b[0], b[3]) for b in benches], ray.cluster_resources())
        cls = bench_actor_class()
        here = NodeAffinitySchedulingStrategy(node_id=ray.get_runtime_context().get_node_id(), soft=False)
        self.names = [b[0] for b in benches]
        self.actors = [
            (cls.options(scheduling_strategy=here) if node is None else
             cls.options(resources={bench_resource(node): BENCH_RESOURCE_SHARE}))
            .remote(n, cfg, base, config_hash, run_dir, asdict(policy), tuple(measurement_formats))
            for n, cfg, base, node in benches]

    def node_info(self) -> list[dict]:
        """Where each bench's actor runs (``hil.benches`` order): ray ``node_id`` and ``host``."""
        return [self._get(a.node_info.remote()) for a in self.actors]

    def _get(self, ref: Any) -> Any:
        import ray
        from ray.exceptions import RayError, RayTaskError

        try:
            return ray.get(ref)
        except RayTaskError as exc:
            cause = exc.cause if hasattr(exc, "cause") else None
            if isinstance(cause, Exception) and not isinstance(cause, RayError):
                raise cause from exc
            raise InfrastructureError(f"bench actor failed: {str(exc).splitlines()[0]}") from exc
        except RayError as exc:
            raise InfrastructureError(f"bench actor died: {type(exc).__name__}: {str(exc).splitlines()[0]}") from exc

    def preflight(self) -> list[dict]:
        """Pre-flight every bench in parallel; the first failure is raised."""
        refs = [a.preflight.remote() for a in self.actors]
        out = []
        first: BaseException | None = None
        for r in refs:
            try:
                out.append(self._get(r))
            except BaseException as exc:  # noqa: BLE001 - re-raised after all returned
                first = first or exc
        if first is not None:
            raise first
        return out

    def run(self, jobs: Sequence[CandidateJob], on_done: OnDone) -> None:
        """Run *jobs*, one at a time per actor; *on_done* in this thread; waits for all."""
        import time

        import ray

        todo = list(jobs)[::-1]
        free = list(range(len(self.actors)))
        pending: dict[Any, tuple[int, CandidateJob, float]] = {}
        error: BaseException | None = None
        while todo or pending:
            while todo and free and error is None:
                a = free.pop(0)
                job = todo.pop()
                ref = self.actors[a].run_candidate.remote(job.candidate_id, job.params, list(job.scenarios))
                pending[ref] = (a, job, time.perf_counter())
            if not pending:
                break
            done, _ = ray.wait(list(pending), num_returns=1)
            a, job, t0 = pending.pop(done[0])
            free.append(a)
            try:
                runs = self._get(done[0])
            except BaseException as exc:  # noqa: BLE001 - stop dispatching, re-raise below
                error = error or exc
                continue
            on_done(job, runs, self.names[a], time.perf_counter() - t0)
        if error is not None:
            raise error

    def close(self) -> None:
        """Close the runners and end the actors."""
        import ray

        for a in self.actors:
            try:
                ray.get(a.close.remote(), timeout=30)
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass
            ray.kill(a, no_restart=True)
