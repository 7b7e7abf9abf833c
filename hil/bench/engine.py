"""What the emulated bench's experiment engines share: :class:`BenchEngine` and :class:`SliceResult`.

An engine runs one MPTSC experiment at 10 kHz in slices for
:class:`hil.bench.endpoint.BenchEndpoint`: ``begin`` prepares it (controller tables of the
received float32 parameters, plant at the scenario's start), ``advance`` runs the next slice,
``abort`` commands the safe state and simulates ``safe_settle_s`` more. The record holds x_ref,
x1, u [%] and coil current [A] per 10 kHz sample up to the end (or the sample that hit a limit).
The plant is a subclass's: :class:`hil.bench.emulator.ValveBenchEngine` (the nonlinear valve) or
:class:`hil.bench.linear_engine.LinearModelEngine` (the identified linear model, as the C bench's
sim port).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.typed import List

from hil.config.ident import BenchSettings
from hil.errors import EngineError
from hil.protocol.codec import Limit, Outcome
from hil.protocol.params import BenchParams
from hil.protocol.record import MAX_SAMPLES
from tuning.sim.closed_loop import loop_constants
from tuning.sim.config import Scenario
from tuning.sim.loop_state import (
    STATUS_CURRENT_LIMIT,
    STATUS_DIVERGED,
    STATUS_OK,
    STATUS_POSITION_LIMIT,
    LoopRecord,
    LoopState,
    RunSlot,
    new_record,
    start_state,
)
from tuning.sim.mptsc_loop import run_mptsc
from tuning.sim.sim_model import Prepared, SimModel

CHANNELS = ("x_ref", "x1", "u", "i_coil")


@dataclass
class SliceResult:
    """What one :meth:`BenchEngine.advance` did.

    Attributes:
        finished: the experiment ended (normally or by a limit/divergence).
        outcome: RESULT outcome when finished.
        limit: RESULT limit when finished by a limit.
        sim_s: simulated time of this slice [s].
    """

    finished: bool
    outcome: Outcome = Outcome.COMPLETE
    limit: Limit = Limit.NONE
    sim_s: float = 0.0


class BenchEngine:
    """Experiment engine of the emulated bench; subclasses bring the plant.

    Subclasses implement ``_start(prep, scenario, seed)`` (the plant at the scenario's start,
    then :meth:`_start_loop`; *seed* of this experiment's noise stream) and ``_settle_safe(n)``
    (n samples in the safe state: ``{"x1", "i_coil"}`` (n,) each). The slices run tuning's one
    compiled MPTSC loop (:func:`tuning.sim.mptsc_loop.run_mptsc`) with one lane, so a run cut
    into slices has the bits of the one-call simulation.

    Args:
        model: the tuning-side simulation pieces (with the bench's noise setting).
        settings: limits enforced on every sample.
        safe_settle_s: simulated time after an abort, safe state held [s].

    Attributes:
        plant: the emulated plant's name (``[bench] plant`` of the emulator config).
    """

    plant = ""

    def __init__(self, model: SimModel, settings: BenchSettings, *, safe_settle_s: float = 0.05) -> None:
        self.model = model
        self.settings = settings
        self.safe_settle_s = safe_settle_s
        self.dt = model.dt
        self.table = model.scenario_table()
        self._prep: Prepared | None = None
        self._k = 0
        self._info = np.zeros(2, dtype=np.int64)  # [loop samples done, samples recorded]
        self._out = {name: np.zeros(0) for name in CHANNELS}
        self.n_recorded = 0
        self.safe_trace: dict[str, np.ndarray] | None = None
        self.final_state: np.ndarray | None = None
        self._n_experiments = 0

    # ------------------------------------------------------------------ the plant's part
    def _start(self, prep: Prepared, scenario: Scenario, seed: int) -> None:
        raise NotImplementedError

    def _start_loop(self, prep: Prepared, plant: tuple[int, np.ndarray, np.ndarray], x0: np.ndarray,
                    u0: float, measured: bool) -> None:
        """Set the loop up for *prep*: *plant* = (kind, parameter vector, pre-drawn noise (1,
        K)) of :mod:`tuning.sim.plant_steps`, start state x0 (n,) (stepped in place), start
        input u0 [%]; the record's x1 is the *measured* position, or the true one."""
        s = self.model.setup
        self._plant = plant
        self._const = loop_constants(s, float(self.settings.position_limit_percent),
                                     float(self.settings.current_limit_A))
        self._run = RunSlot(0, 0, float(prep.start), float(prep.target), float(prep.ff_start), float(prep.ff_target),
                            int(prep.n_pre), int(prep.n_steps))
        self._lanes = List([prep.tables])
        self._state: LoopState = start_state(plant[0], plant[1], x0[None, :], self._const, self._run,
                                             np.array([float(u0)]))
        rec: LoopRecord = new_record(1, 1, prep.n_steps, s.obs_Phi.shape[0], s.eq1.shape[0])
        self._rec = rec
        self._out = {"x_ref": np.full(prep.n_steps, float(prep.target)), "x1": (rec.y if measured else rec.x)[0, 0],
                     "u": rec.u[0, 0], "i_coil": rec.aux[0, 0]}

    def _slice(self, k0: int, k1: int) -> int:
        """Loop samples k0 .. k1 − 1: ``STATUS_OK`` (running, or done at the end) or the
        ``tuning.sim.loop_state.STATUS_*`` that stopped it."""
        prep = self._experiment()
        kind, params, noise = self._plant
        run_mptsc(kind, params, noise, self._const, self._lanes, prep.work, self._state, self._run, self._rec, k0, k1)
        k_next = int(self._state.k[0])
        self._info[0] = k_next
        self._info[1] = max(k_next - prep.n_pre, 0)
        return STATUS_OK if self._state.alive[0] else int(self._rec.status[0, 0])

    def _settle_safe(self, n: int) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _plant_state(self) -> np.ndarray:
        """The plant's state now (kept as ``final_state`` when an experiment ends)."""
        raise NotImplementedError

    def _experiment(self) -> Prepared:
        """The running experiment's loop arguments (for the plant's part above)."""
        if self._prep is None:
            raise EngineError("no experiment running")
        return self._prep

    # ------------------------------------------------------------------ shared
    def warm_up(self) -> None:
        """Run a few samples once so the compiled loop is loaded (numba) before the bench
        serves: the first experiment then starts without a compile pause."""
        if not self.table:
            return
        bp = BenchParams(1.0, 1e-6, 10.0, 0.9, 0.002, 0)
        self.begin(bp)
        self.advance(10 * self.dt)
        self.abort()
        self.discard()
        self._n_experiments = 0
        self.safe_trace = None
        self.final_state = None

    def _next_seed(self, scenario: Scenario) -> int:
        # a new noise stream per experiment (a real sensor never repeats its noise)
        self._n_experiments += 1
        return (int(scenario.seed) * 1_000_003 + self._n_experiments) & 0x7FFFFFFF

    @property
    def n_scenarios(self) -> int:
        """Number of entries of the scenario table (valid scenario ids 0..n-1)."""
        return len(self.table)

    def expected_samples(self, scenario_id: int) -> int:
        """Recorded samples of a complete run of *scenario_id*."""
        return self.model.n_steps(self.table[scenario_id])

    def check(self, params: BenchParams) -> None:
        """Raise :class:`EngineError` if *params* cannot run (unknown scenario, bad tables)."""
        if not 0 <= params.scenario_id < len(self.table):
            raise EngineError(f"scenario_id {params.scenario_id} not in 0..{len(self.table) - 1}")
        if self.expected_samples(params.scenario_id) > MAX_SAMPLES:
            raise EngineError(f"scenario {params.scenario_id} longer than {MAX_SAMPLES} samples")

    def begin(self, params: BenchParams) -> None:
        """Prepare an experiment with *params* (float32 values as the bench holds them)."""
        self.check(params)
        sc = self.table[params.scenario_id]
        seed = self._next_seed(sc)
        try:
            prep = self.model.prepare(params.as_params(), sc, seed=seed)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise EngineError(str(exc)) from exc
        self._info = np.zeros(2, dtype=np.int64)
        self._k = 0
        self.n_recorded = 0
        self.safe_trace = None
        self.final_state = None
        self._start(prep, sc, seed)
        self._prep = prep

    @property
    def running(self) -> bool:
        """An experiment is prepared and not finished."""
        return self._prep is not None

    def advance(self, max_s: float) -> SliceResult:
        """Run up to *max_s* [s] of simulated time."""
        prep = self._prep
        if prep is None:
            raise EngineError("no experiment running")
        total = prep.n_pre + prep.n_steps
        n = max(1, int(round(max_s / self.dt)))
        code = self._slice(self._k, min(self._k + n, total))
        sim_s = (int(self._info[0]) - self._k) * self.dt
        self._k = int(self._info[0])
        self.n_recorded = int(self._info[1])
        if code == STATUS_POSITION_LIMIT:
            self._to_safe()
            return SliceResult(True, Outcome.LIMIT_ABORT, Limit.POSITION, sim_s)
        if code == STATUS_CURRENT_LIMIT:
            self._to_safe()
            return SliceResult(True, Outcome.LIMIT_ABORT, Limit.CURRENT, sim_s)
        if code == STATUS_DIVERGED:
            # the last sample may hold non-finite values: drop it, abort as a position limit
            self.n_recorded = max(self.n_recorded - 1, 0)
            self._to_safe()
            return SliceResult(True, Outcome.LIMIT_ABORT, Limit.POSITION, sim_s)
        if self._k >= total:
            self.final_state = self._plant_state().copy()
            self._prep = None
            return SliceResult(True, Outcome.COMPLETE, Limit.NONE, sim_s)
        return SliceResult(False, sim_s=sim_s)

    def abort(self) -> None:
        """Abort the running experiment: safe state now (the record keeps what was recorded)."""
        if self._prep is not None:
            self._to_safe()

    def _to_safe(self) -> None:
        self.safe_trace = self._settle_safe(int(round(self.safe_settle_s / self.dt)))
        self.final_state = self._plant_state().copy()
        self._prep = None

    def record(self) -> dict[str, np.ndarray]:
        """Recorded channels of the last experiment (physical units, n_recorded samples)."""
        if self._prep is not None:
            raise EngineError("experiment still running")
        n = self.n_recorded
        return {k: v[:n].copy() for k, v in self._out.items()}

    def discard(self) -> None:
        """Forget the record."""
        self._out = {k: np.zeros(0) for k in CHANNELS}
        self.n_recorded = 0
