"""The Evaluator interface of the search and the simulation evaluator.

The driver (:func:`tuning.search.driver.run_tune`) calls ``evaluator.run(candidates, which,
pert, on_chunk) -> EvaluationResult`` (:class:`Evaluator`); :class:`SimulationEvaluator`
evaluates one chunk in one batch (``evaluate``), and the chunking evaluators of
:mod:`tuning.search.parallel` (serial, ray) and the HIL evaluator implement ``run``:

* a candidate's own fault (diverging or NaN run, parameters the controller rejects) becomes
  finite penalties plus a constraint violation with status ``CANDIDATE_FAULT``;
* an infrastructure fault (a worker died, the cluster went away) is never a penalty: the
  parallel evaluator (:mod:`tuning.search.parallel`) retries it a bounded number of times and then
  raises :class:`InfrastructureError`, which stops the run resumably.
"""

from __future__ import annotations

import enum
import os
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from tuning.search.config import TuneConfig
from tuning.sim.closed_loop import LANES, BatchResult, simulate
from tuning.sim.config import Scenario
from tuning.sim.loop_state import STATUS_OK
from tuning.sim.metrics import MetricSettings, penalty_metrics, score, step_metrics_rows
from tuning.sim.plants import loop_setup, make_plant
from tuning.sim.scenarios import Perturbation, ScenarioArrays, scenario_arrays


class Status(enum.StrEnum):
    COMPLETE = "COMPLETE"
    RETRIED = "RETRIED"
    CANDIDATE_FAULT = "CANDIDATE_FAULT"
    TIMEOUT = "TIMEOUT"
    INTERRUPTED = "INTERRUPTED"
    SCREENED_OUT = "SCREENED_OUT"


@dataclass(frozen=True)
class Candidate:
    id: str  # g<gen>-i<index>
    params: dict  # decision variable name -> value (natural units)


@dataclass
class EvaluationResult:
    F: np.ndarray  # (n, 3)
    G: np.ndarray  # (n, n_constraints)
    statuses: list[Status]
    trace_refs: list[str | None]
    metrics: np.ndarray | None = None  # (n, len(METRIC_NAMES)) aggregated
    wall_time: np.ndarray | None = None  # (n,) s per candidate (chunk time / chunk size)
    worker: list[str] = field(default_factory=list)
    #: kind = "mpc": samples whose QP failed (input held) per candidate, over its scenarios (n,)
    #: int64; None for the other controllers
    qp_fallbacks: np.ndarray | None = None


#: called after each finished chunk with (indices into the candidate list, its result)
OnChunk = Callable[[list[int], EvaluationResult], None]


class Evaluator(Protocol):
    """What the driver evaluates with (serial, ray, HIL)."""

    def run(self, candidates: Sequence[Candidate], which: str = "train", pert: Perturbation | None = None,
            on_chunk: OnChunk | None = None) -> EvaluationResult:
        """Evaluate *candidates* on the config's ``"train"`` or ``"validation"`` scenarios
        (plant perturbed by *pert*); *on_chunk* is called as chunks finish (archive commits)."""

    def close(self) -> None:
        """Release workers / benches."""


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


class SimulationEvaluator:
    """Evaluates candidates in one batch per :meth:`evaluate` (the caller chunks)."""

    def __init__(self, cfg: TuneConfig, run_seed: int | None = None, lanes: int = LANES) -> None:
        if isinstance(lanes, bool) or not isinstance(lanes, int) or lanes < 1:
            raise ValueError(f"lanes: must be an integer >= 1, got {lanes!r}")
        self.cfg = cfg
        #: candidates the compiled loop advances in lockstep on the valve (1: one by one)
        self.lanes = lanes
        self.run_seed = cfg.algorithm.seed if run_seed is None else run_seed
        self.plant = make_plant(cfg)
        self.setup = loop_setup(cfg, self.plant)
        self.settings = MetricSettings.from_config(cfg.metrics)
        self.u_ss_gain = float(self.setup.eq1[-1]) if cfg.controller.input_rate else 0.0

    def simulate(self, candidates: Sequence[Candidate], scenarios: Sequence[Scenario],
                 pert: Perturbation | None = None, *,
                 controller_record: bool = False) -> tuple[BatchResult, ScenarioArrays]:
        """The candidates on the scenarios (plant perturbed by *pert*) in one compiled batch;
        *controller_record*: also record what the controller saw (``BatchResult.record``)."""
        arrays = scenario_arrays(
            self.plant, list(scenarios), [c.id for c in candidates], self.run_seed, self.u_ss_gain, pert
        )
        return simulate(
            self.setup, [c.params for c in candidates], arrays.plant_params, arrays.states,
            arrays.seeds, arrays.starts, arrays.targets, arrays.durations,
            self.cfg.scenarios.pre_roll_s, arrays.u0, self.lanes, controller_record,
        ), arrays

    def evaluate(
        self, candidates: Sequence[Candidate], scenarios: Sequence | None = None,
        pert: Perturbation | None = None,
    ) -> EvaluationResult:
        scenarios = list(self.cfg.scenarios.train if scenarios is None else scenarios)
        t0 = time.perf_counter()
        n = len(candidates)
        ok_idx = [i for i, c in enumerate(candidates) if _params_ok(c.params)]
        per_all = np.zeros((n, len(scenarios), 6))  # per candidate and scenario
        good = np.zeros(n, dtype=bool)
        good[ok_idx] = True
        fallbacks = np.zeros(n, dtype=np.int64) if self.cfg.controller.kind == "mpc" else None
        for s, sc in enumerate(scenarios):
            per_all[~good, s] = penalty_metrics(sc.duration_s, sc.target - sc.start, self.settings)
        if ok_idx:
            batch, arrays = self.simulate([candidates[i] for i in ok_idx], scenarios, pert)
            for s, sc in enumerate(scenarios):
                ns = int(batch.n_steps[s])
                m, fine = step_metrics_rows(
                    batch.x[:, s, :ns], batch.u[:, s, :ns], batch.dt, sc.start, sc.target, self.settings
                )
                fine &= batch.status[:, s] == STATUS_OK
                m[~fine] = penalty_metrics(ns * batch.dt, sc.target - sc.start, self.settings)
                per_all[ok_idx, s] = m
                good[ok_idx] &= fine
            if fallbacks is not None and batch.qp_fallbacks is not None:
                fallbacks[ok_idx] = batch.qp_fallbacks.sum(axis=1)
        statuses = [Status.COMPLETE if g else Status.CANDIDATE_FAULT for g in good]
        F, G, metrics = score(per_all, ~good, self.cfg)
        wall = (time.perf_counter() - t0) / max(n, 1)
        return EvaluationResult(
            F=F, G=G, statuses=statuses, trace_refs=[c.id for c in candidates], metrics=metrics,
            wall_time=np.full(n, wall), worker=[worker_name()] * n, qp_fallbacks=fallbacks,
        )


def _params_ok(params: dict) -> bool:
    return all(np.isfinite(float(v)) for v in params.values())
