"""``mptsc benchmark knee RUN [RUN ...]``: the compute per 10 kHz sample of each run's knee on the
valve, timed the same way for MPTSC and the linear MPC (``controller.kind = "mpc"``).

Both controllers run the knee's closed loop on the run's own config (its training scenarios, one
lane, the loop of ``mptsc tune``); what is timed is the controller's choice per sample, not the
observer, the schedule or the plant, which both share:

- MPTSC: the adaptive input set placed at the previous input plus ``mptsc.kernel.select_index``
  on the local model's tables, replayed over the states (z, x_f, model, previous input) the loop
  recorded. ``step`` times each compiled step between two clock reads (clock overhead included,
  see :func:`tuning.benchmark.timing.timer_overhead_seconds`); ``in loop`` is the mean of the
  compiled replay (no clock); ``python call`` one call from Python per sample. The state box is
  the configured one (the loop moves the input bound with the disturbance estimate; the step
  does the same operations either way).
- MPC: DAQP inside the loop itself (the QP of every sample exactly as the loop solves it, warm
  start included): ``solve`` is DAQP's own solve time (``info['solve_time']``), ``python call``
  the call of :meth:`mptsc.daqp_qp.DaqpQp.solve_vectors` (DAQP's ``update()`` + ``solve()``) from
  Python. The QP vectors (linear term, row bounds) are computed in compiled code for every
  lane before it, as MPTSC computes its free response inside its step: not in these figures.

Figures are µs, median / p99 / max over every sample of the scenarios.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from mptsc.adaptive_inputs import fill_adaptive_inputs
from mptsc.condensed_mpc import CondensedQp
from mptsc.daqp_qp import DaqpQp
from mptsc.kernel import ControllerTables, Workspace, make_workspace, select_index
from tuning.benchmark.timing import clock_ns, step_statistics
from tuning.front.run_reader import RunReader
from tuning.front.unseen import knee_candidate
from tuning.search.evaluator import Candidate, SimulationEvaluator
from tuning.sim import candidate_tables

__all__ = ["KneeCompute", "knee_compute"]


@dataclass(frozen=True)
class KneeCompute:
    """One run's knee: run name, controller kind, knee id, samples timed, and per figure
    (``step``, ``in loop``, ``python call`` for MPTSC; ``solve``, ``python call`` for the MPC) its
    ``median``, ``p99`` and ``max`` [µs] (``in loop``: the mean in all three)."""

    run: str
    kind: str
    knee: str
    samples: int
    figures: dict[str, dict[str, float]]


class _TimedDaqpQp(DaqpQp):
    """DAQP's workspace that keeps every solve's time: DAQP's own and the Python call's [s]."""

    def __init__(self, qp: CondensedQp, solves: list[float], calls: list[float]) -> None:
        super().__init__(qp)
        self._solves = solves
        self._calls = calls

    def solve_vectors(self, f: np.ndarray, upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter_ns()
        w = super().solve_vectors(f, upper, lower)
        self._calls.append((time.perf_counter_ns() - t0) * 1e-9)
        self._solves.append(self.last_solve_s)
        return w


@njit(cache=True)
def _choose(tables: ControllerTables, pattern: np.ndarray, v_prev: float, z: np.ndarray, x_f: np.ndarray,
            work: Workspace) -> int:  # pragma: no cover - compiled
    """One MPTSC choice: the adaptive set at v_prev (pattern[0] = 0: the fixed set), then the step."""
    if pattern[0] > 0.0:
        fill_adaptive_inputs(tables.inputs, pattern, v_prev)
    return select_index(tables, z, x_f, work)


@njit(cache=True)
def _replay(tables: ControllerTables, pattern: np.ndarray, v_prev: np.ndarray, z: np.ndarray, x_f: np.ndarray,
            work: Workspace, repeats: int) -> int:  # pragma: no cover - compiled
    s = 0
    for _ in range(repeats):
        for k in range(z.shape[0]):
            s += _choose(tables, pattern, v_prev[k], z[k], x_f[k], work)
    return s


@njit(cache=False)
def _timed(tables: ControllerTables, pattern: np.ndarray, v_prev: np.ndarray, z: np.ndarray, x_f: np.ndarray,
           work: Workspace, out_ns: np.ndarray, clock: np.ndarray) -> int:  # pragma: no cover - compiled
    s = 0
    for k in range(z.shape[0]):
        t0 = clock_ns(clock)
        s += _choose(tables, pattern, v_prev[k], z[k], x_f[k], work)
        out_ns[k] = clock_ns(clock) - t0
    return s


def _in_loop_seconds(tables: ControllerTables, pattern: np.ndarray, v_prev: np.ndarray, z: np.ndarray,
                     x_f: np.ndarray, min_seconds: float) -> float:
    work = make_workspace(tables)
    _replay(tables, pattern, v_prev[:2], z[:2], x_f[:2], work, 1)
    repeats, elapsed = 1, 0.0
    while elapsed < min_seconds:
        t0 = time.perf_counter()
        _replay(tables, pattern, v_prev, z, x_f, work, repeats)
        elapsed = time.perf_counter() - t0
        repeats *= 2
    return elapsed / (repeats // 2 * z.shape[0])


def _mptsc(ev: SimulationEvaluator, cand: Candidate, min_seconds: float) -> tuple[int, dict[str, dict[str, float]]]:
    scenarios = list(ev.cfg.scenarios.train)
    batch, _ = ev.simulate([cand], scenarios, controller_record=True)
    seen = batch.record
    if seen is None:  # pragma: no cover - asked for above
        raise RuntimeError("the simulation did not record what the controller saw")
    n = [int(k) for k in batch.n_steps]
    z = np.concatenate([seen.z[0, s, : n[s]] for s in range(len(scenarios))])
    x_f = np.concatenate([seen.x_f[0, s, : n[s]] for s in range(len(scenarios))])
    model = np.concatenate([seen.model[0, s, : n[s]] for s in range(len(scenarios))])
    v_prev = np.concatenate([seen.v_prev[0, s, : n[s]] for s in range(len(scenarios))])
    keep = np.all(np.isfinite(z), axis=1) & np.all(np.isfinite(x_f), axis=1)
    pattern = np.asarray(ev.setup.pattern, dtype=np.float64)
    step_ns, call_s = [], []
    loop_s, counts = [], []  # per local model: the mean in-loop step and its samples
    clock = np.zeros(2, dtype=np.int64)
    for m in sorted(set(model[keep].tolist())):
        rows = keep & (model == m)
        zm, fm, vm = (np.ascontiguousarray(a[rows]) for a in (z, x_f, v_prev))
        tables = candidate_tables(ev.setup, cand.params, int(m))
        work = make_workspace(tables)
        out = np.zeros(zm.shape[0], dtype=np.int64)
        _timed(tables, pattern, vm[:2], zm[:2], fm[:2], work, out[:2], clock)  # compile
        _timed(tables, pattern, vm, zm, fm, work, out, clock)
        step_ns.append(out)
        for k in range(zm.shape[0]):
            t0 = time.perf_counter_ns()
            _choose(tables, pattern, float(vm[k]), zm[k], fm[k], work)
            call_s.append((time.perf_counter_ns() - t0) * 1e-9)
        loop_s.append(_in_loop_seconds(tables, pattern, vm, zm, fm, min_seconds))
        counts.append(zm.shape[0])
    mean_loop = float(np.average(loop_s, weights=counts)) * 1e6
    return int(keep.sum()), {"step": step_statistics(np.concatenate(step_ns) * 1e-9),
                             "in loop": {"median": mean_loop, "p99": mean_loop, "max": mean_loop},
                             "python call": step_statistics(np.asarray(call_s))}


def _mpc(ev: SimulationEvaluator, cand: Candidate) -> tuple[int, dict[str, dict[str, float]]]:
    solves: list[float] = []
    calls: list[float] = []
    ev.setup = dataclasses.replace(ev.setup, qp_solver=lambda qp: _TimedDaqpQp(qp, solves, calls))
    ev.simulate([cand], list(ev.cfg.scenarios.train))
    return len(calls), {"solve": step_statistics(np.asarray(solves)), "python call": step_statistics(np.asarray(calls))}


def knee_compute(run_dir: str | Path, min_seconds: float = 0.2) -> KneeCompute:
    """The compute per sample of the knee of the run at *run_dir* (module doc); *min_seconds*:
    the minimum timing of MPTSC's compiled replay per local model.

    Raises:
        ValueError: a run whose controller is neither MPTSC nor the MPC (the PID), named.
    """
    reader = RunReader(run_dir)
    kind = reader.config().get("controller", {}).get("kind", "mptsc")
    if kind not in ("mptsc", "mpc"):
        raise ValueError(f"{reader.path}: controller.kind = {kind!r}: benchmark knee times MPTSC and the MPC only")
    cfg, cand = knee_candidate(reader)
    ev = SimulationEvaluator(cfg, lanes=1)
    n, figures = _mptsc(ev, cand, min_seconds) if kind == "mptsc" else _mpc(ev, cand)
    return KneeCompute(reader.name, kind, cand.id, n, figures)
