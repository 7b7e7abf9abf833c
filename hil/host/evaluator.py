"""``HilEvaluator``: tuning's Evaluator interface with the experiments run on benches over CAN.

For a batch of candidates: pre-flight of every bench (once, before the first experiment:
reachable, IDLE, free, hashes equal - else a clear error), screening of every candidate in
simulation (one the simulation shows hitting a bench limit or diverging is SCREENED_OUT:
penalty + violation, never sent to a bench), then the others on the benches (one candidate at
a time per bench, all benches in parallel), objectives from the measured traces with the SAME
metric and scoring code as the simulation (:func:`tuning.sim.metrics.score`).

Statuses: COMPLETE; RETRIED (complete after recorded infrastructure retries); CANDIDATE_FAULT
(a limit abort on the bench, or a trace the metrics reject: penalty + violation);
SCREENED_OUT. Infrastructure faults beyond the retry budget raise ``InfrastructureError``
(tuning stops resumably). Perturbed-plant robustness runs are simulation-only and refused.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.config.ident import BenchSettings
from hil.host.journal import Journal
from hil.host.pool import CandidateJob
from hil.host.runner import ScenarioJob, ScenarioRun
from hil.protocol.params import BenchParams
from tuning.search.evaluator import Candidate, EvaluationResult, OnChunk, Status
from tuning.sim.metrics import score
from tuning.sim.sim_model import SimModel

if TYPE_CHECKING:
    from hil.host.can_log import FrameLogger


def float32_params(params: dict[str, float]) -> dict[str, float]:
    """The candidate as the bench receives it (float32-rounded, back to float)."""
    return BenchParams.from_params(params, 0).as_float32().as_params()


def screen_trace(trace: dict[str, Any], position_limit: float, current_limit: float) -> str | None:
    """Why a simulated trace would hit a bench limit or diverged (None: fine)."""
    if not trace["ok"]:
        return "diverged in simulation"
    x = np.asarray(trace["x1"], float)
    i = np.asarray(trace["i_coil"], float)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(i))):
        return "non-finite simulated trace"
    if x.size and float(np.max(np.abs(x))) > position_limit:
        k = int(np.argmax(np.abs(x) > position_limit))
        return f"simulated |x1| {abs(x[k]):.2f} % > {position_limit:g} % at sample {k}"
    if i.size and float(np.max(np.abs(i))) > current_limit:
        k = int(np.argmax(np.abs(i) > current_limit))
        return f"simulated |i_coil| {abs(i[k]):.3f} A > {current_limit:g} A at sample {k}"
    return None


def result_from_metrics(
    cfg: Any, per_candidate: Sequence[np.ndarray], statuses: Sequence[Status], ids: Sequence[str],
    wall_s: Sequence[float] | np.ndarray, workers: Sequence[str],
) -> EvaluationResult:
    """F, G of (S, 6) per-scenario metrics of each candidate, scored as the simulation
    evaluator scores them; CANDIDATE_FAULT / SCREENED_OUT get the violation penalty."""
    faulted = np.array([st in (Status.CANDIDATE_FAULT, Status.SCREENED_OUT) for st in statuses])
    F, G, metrics = score(list(per_candidate), faulted, cfg)
    return EvaluationResult(
        F=F, G=G, statuses=list(statuses), trace_refs=list(ids), metrics=metrics,
        wall_time=np.asarray(wall_s, float).reshape(len(per_candidate)), worker=list(workers),
    )


class HilEvaluator:
    """Evaluator over a pool of benches (:class:`hil.host.pool.ThreadBenchPool` or the ray pool).

    Args:
        sim: the tuning config's simulation pieces (scenario table, metrics, screening).
        pool: benches (``names``, ``preflight()``, ``run(jobs, on_done)``, ``close()``).
        settings: the benches' limits (screening uses the same).
        screen: simulate every candidate first (SCREENED_OUT ones never reach a bench).
        journal: where screening decisions are recorded (None: not recorded); or
        run_dir: open the journal there on first use (no file is created before).
        on_first_run: called once before the first experiment (e.g. to start frame logging).
    """

    def __init__(self, sim: SimModel, pool: Any, *, settings: BenchSettings, screen: bool = True,
                 journal: Journal | None = None, run_dir: Any = None,
                 on_first_run: Callable[[], None] | None = None) -> None:
        self.sim = sim
        self.cfg = sim.cfg
        self.pool = pool
        self.settings = settings
        self.screen = screen
        self._journal = journal
        self.run_dir = run_dir
        self.on_first_run = on_first_run
        self._started = False
        self.workers = len(pool.names)
        self.preflight_info: list[dict[str, Any]] | None = None
        self.screened_out = 0
        self.attempt_log: list[tuple[str, str, str]] = []
        #: the campaign's CAN frame loggers (:func:`hil.host.campaign.make_evaluator`), stopped by close()
        self.frame_loggers: list[FrameLogger] = []
        #: attempts a resumed campaign found STARTED and marked INTERRUPTED
        self.resumed_interrupted = 0

    @property
    def journal(self) -> Journal | None:
        """The journal (opened on first use when given a run directory)."""
        if self._journal is None and self.run_dir is not None:
            self._journal = Journal(self.run_dir)
        return self._journal

    def preflight(self) -> list[dict[str, Any]]:
        """Pre-flight all benches now (done automatically before the first experiment)."""
        t0 = time.perf_counter()
        self.preflight_info = self.pool.preflight()
        self.preflight_s = time.perf_counter() - t0
        return self.preflight_info

    # ------------------------------------------------------------------ Evaluator
    def evaluate(self, candidates: Sequence[Candidate], scenarios: Sequence | None = None) -> EvaluationResult:
        """tuning's Evaluator interface: F, G, statuses for *candidates* on *scenarios*
        (default the config's train scenarios)."""
        scen = list(self.cfg.scenarios.train if scenarios is None else scenarios)
        return self._evaluate(list(candidates), scen, None)

    def run(self, candidates: Sequence[Candidate], which: str = "train", pert: object = None,
            on_chunk: OnChunk | None = None) -> EvaluationResult:
        """The tuning driver's call (``tuning.search.driver.run_tune``): *on_chunk* gets each candidate
        as soon as it is done (so a killed run keeps it)."""
        if pert is not None:
            raise ValueError("HIL: perturbed plants exist only in simulation; set [robustness] enabled = false")
        return self._evaluate(list(candidates), self.sim.scenarios(which), on_chunk)

    def close(self) -> None:
        """Close the benches' runners and the journal; stop the frame loggers."""
        try:
            self.pool.close()
            if self._journal is not None:
                self._journal.close()
                self._journal = None
        finally:
            for lg in self.frame_loggers:
                lg.stop()

    # ------------------------------------------------------------------ internals
    def _screen(self, cand: Candidate, scen: list, index_of: list[int]) -> str | None:
        p32 = float32_params(cand.params)
        for s, sc in zip(index_of, scen, strict=True):
            tr = self.sim.simulate(p32, sc, cand.id, s)
            why = screen_trace(tr, self.settings.position_limit_percent, self.settings.current_limit_A)
            if why is not None:
                return f"scenario {s} ({sc.name}): {why}"
        return None

    def _evaluate(self, cands: list[Candidate], scen: list, on_chunk: OnChunk | None) -> EvaluationResult:
        if not self._started and cands:
            self._started = True
            if self.on_first_run is not None:
                self.on_first_run()
        n = len(cands)
        table_ids = [self.sim.scenario_id(sc) for sc in scen]
        index_of = list(range(len(scen)))
        per: list[np.ndarray | None] = [None] * n
        status: list[Status | None] = [None] * n
        wall = np.zeros(n)
        worker = [""] * n
        jobs: list[CandidateJob] = []
        scen_jobs = tuple(
            ScenarioJob(i, table_ids[i], self.sim.n_steps(sc), float(sc.duration_s)) for i, sc in enumerate(scen)
        )

        def emit(pos: int) -> None:
            if on_chunk is not None:
                m, st = per[pos], status[pos]
                assert m is not None and st is not None  # set before every emit
                on_chunk([pos], result_from_metrics(self.cfg, [m], [st], [cands[pos].id], [wall[pos]], [worker[pos]]))

        for pos, c in enumerate(cands):
            if not all(np.isfinite(float(v)) for v in c.params.values()):
                per[pos] = np.array([self.sim.penalty(sc) for sc in scen])
                status[pos] = Status.CANDIDATE_FAULT
                worker[pos] = "host"
                emit(pos)
                continue
            if self.screen:
                t0 = time.perf_counter()
                why = self._screen(c, scen, index_of)
                if why is not None:
                    per[pos] = np.array([self.sim.penalty(sc) for sc in scen])
                    status[pos] = Status.SCREENED_OUT
                    wall[pos] = time.perf_counter() - t0
                    worker[pos] = "screening"
                    self.screened_out += 1
                    if self.journal is not None:
                        eid = self.journal.begin(c.id, -1, "screening", tuple(float32_params(c.params).values()))
                        self.journal.finish(eid, Status.SCREENED_OUT.value, why)
                    emit(pos)
                    continue
            jobs.append(CandidateJob(pos, c.id, dict(c.params), scen_jobs))

        def on_done(job: CandidateJob, runs: list[ScenarioRun], bench: str, w: float) -> None:
            pos = job.position
            rows = []
            st = Status.COMPLETE
            for sc, r in zip(scen, runs, strict=True):
                self.attempt_log.extend(r.attempts)
                if r.status == "CANDIDATE_FAULT" or r.channels is None:
                    rows.append(self.sim.penalty(sc))
                    st = Status.CANDIDATE_FAULT
                    continue
                m, ok = self.sim.scenario_metrics(r.channels, sc)
                rows.append(m)
                if not ok:
                    st = Status.CANDIDATE_FAULT
                elif r.status == "RETRIED" and st is Status.COMPLETE:
                    st = Status.RETRIED
            per[pos] = np.array(rows)
            status[pos] = st
            wall[pos] = w
            worker[pos] = bench
            emit(pos)

        if jobs:
            if self.preflight_info is None:
                self.preflight()
            self.pool.run(jobs, on_done)
        per_done = [m for m in per if m is not None]
        status_done = [st for st in status if st is not None]
        assert len(per_done) == len(status_done) == n  # pool.run returns when every job is done
        return result_from_metrics(self.cfg, per_done, status_done, [c.id for c in cands], wall, worker)
