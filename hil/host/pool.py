"""Run candidate jobs on several benches at once, one job at a time per bench.

:class:`ThreadBenchPool` drives :class:`hil.host.runner.BenchRunner` objects in threads (one per
bench); :class:`hil.host.ray_pool.RayBenchPool` does the same with ray actors. Both call
``on_done`` in the CALLING thread (results go to SQLite stores that belong to it), stop
handing out jobs after the first error, wait for the jobs in flight and re-raise it.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from hil.host.runner import BenchRunner, ScenarioJob, ScenarioRun


@dataclass(frozen=True)
class CandidateJob:
    """A candidate to run: position in the batch, id, parameters, scenarios."""

    position: int
    candidate_id: str
    params: dict[str, float]
    scenarios: tuple[ScenarioJob, ...]


#: on_done(job, runs, bench name, wall time [s])
OnDone = Callable[[CandidateJob, list[ScenarioRun], str, float], None]


class ThreadBenchPool:
    """Benches driven by threads of this process (see module doc)."""

    def __init__(self, runners: Sequence[BenchRunner]) -> None:
        if not runners:
            raise ValueError("ThreadBenchPool needs at least one bench")
        self.runners = list(runners)
        self.names = [r.name for r in self.runners]

    def preflight(self) -> list[dict[str, Any]]:
        """Pre-flight every bench (in parallel); the first failure is raised."""
        out: list[dict[str, Any] | BaseException | None] = [None] * len(self.runners)

        def one(i: int) -> None:
            try:
                out[i] = self.runners[i].preflight()
            except BaseException as exc:  # noqa: BLE001 - re-raised below
                out[i] = exc

        threads = [threading.Thread(target=one, args=(i,)) for i in range(len(self.runners))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        infos: list[dict[str, Any]] = []
        for o in out:
            if isinstance(o, BaseException):
                raise o
            assert o is not None  # every thread stored its answer or its error
            infos.append(o)
        return infos

    def run(self, jobs: Sequence[CandidateJob], on_done: OnDone) -> None:
        """Run *jobs* (each bench one at a time); returns when all are done."""
        todo: queue.Queue[CandidateJob] = queue.Queue()
        for j in jobs:
            todo.put(j)
        results: queue.Queue[tuple[CandidateJob | None, Any, str, float]] = queue.Queue()
        stop = threading.Event()

        def worker(r: BenchRunner) -> None:
            while not stop.is_set():
                try:
                    job = todo.get_nowait()
                except queue.Empty:
                    break
                t0 = time.perf_counter()
                try:
                    runs = r.run_candidate(job.candidate_id, job.params, list(job.scenarios))
                except BaseException as exc:  # noqa: BLE001 - handed to the caller
                    stop.set()
                    results.put((job, exc, r.name, time.perf_counter() - t0))
                    break
                results.put((job, runs, r.name, time.perf_counter() - t0))
            results.put((None, None, r.name, 0.0))

        threads = [threading.Thread(target=worker, args=(r,), name=f"bench-{r.name}", daemon=True)
                   for r in self.runners]
        for t in threads:
            t.start()
        alive = len(threads)
        error: BaseException | None = None
        while alive:
            job, res, name, wall = results.get()
            if job is None:
                alive -= 1
                continue
            if isinstance(res, BaseException):
                error = error or res
                continue
            on_done(job, res, name, wall)  # finished experiments are kept even after an error
        for t in threads:
            t.join()
        if error is not None:
            raise error

    def close(self) -> None:
        """Close every runner."""
        for r in self.runners:
            r.close()
