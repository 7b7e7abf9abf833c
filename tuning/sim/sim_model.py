"""One candidate on one scenario, for the bench side of HIL and the HIL screening.

:class:`SimModel` - for one validated config: the compiled loop set-up (observer, controller
model, input set, bounds), the plant's per-scenario parameter vectors, start states and start
inputs, the controller tables of a candidate (:meth:`SimModel.prepare`: what the bench emulator
needs to run tuning's one compiled MPTSC loop, :func:`tuning.sim.mptsc_loop.run_mptsc`, in
slices - bit identity with the one-call simulation by construction), the scenario table
(train then validation scenarios; a bench's ``scenario_id`` is an index into it),
:meth:`SimModel.simulate` ("run this candidate on this scenario in simulation", with the
one-call compiled loop) and the per-scenario metrics with the same code as the simulation
evaluator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numba.typed import List

from mptsc.kernel import ControllerTables, Workspace, make_workspace
from mptsc.parameters import MPTSC_PARAMETERS
from plant_models.valve_params import P_NOISE_PCT
from tuning.sim.closed_loop import feedforward, simulate, stack_tables
from tuning.sim.config import Scenario, SimConfig
from tuning.sim.loop_state import STATUS_OK
from tuning.sim.metrics import MetricSettings, penalty_metrics, step_metrics
from tuning.sim.plant_steps import LINEAR_NOISE_INDEX
from tuning.sim.plants import loop_setup, make_plant
from tuning.sim.scenarios import Perturbation, noise_seed

__all__ = ["Prepared", "SimModel"]


@dataclass
class Prepared:
    """Everything one run of one candidate on one scenario needs (compiled-loop arguments)."""

    plant_params: np.ndarray
    state: np.ndarray
    #: numba typed List of ControllerTables, one per local model (they share inputs, x_min, x_max)
    tables: List
    work: Workspace
    u0: float
    start: float
    target: float
    n_pre: int
    n_steps: int
    #: static-map feed-forward [%] at the start and the target (0.0 without it)
    ff_start: float = 0.0
    ff_target: float = 0.0


def _noise_index(kind: str) -> int:
    return LINEAR_NOISE_INDEX if kind == "linear" else P_NOISE_PCT


class SimModel:
    """Tuning's simulation pieces for one config.

    Args:
        cfg: validated config (a :class:`tuning.sim.config.SimConfig`, e.g. a tuning config).
        sensor_noise: False zeroes the measurement noise of the plant (valve sensor noise or
            the linear plant's noise); True keeps the config's.
        run_seed: seed of the noise streams (a tuning job's ``algorithm.seed``).
    """

    def __init__(self, cfg: SimConfig, *, sensor_noise: bool = True, run_seed: int) -> None:
        if cfg.controller.kind != "mptsc":
            raise ValueError(f"controller.kind: the bench runs the MPTSC, got {cfg.controller.kind!r}")
        self.cfg = cfg
        self.sensor_noise = sensor_noise
        self.run_seed = run_seed
        self.plant = make_plant(cfg)
        self.setup = loop_setup(cfg, self.plant)
        self.settings = MetricSettings.from_config(cfg.metrics)
        self.u_ss_gain = float(self.setup.eq1[-1]) if cfg.controller.input_rate else 0.0
        self.dt = float(self.setup.dt)

    # ------------------------------------------------------------------ scenarios
    def scenario_table(self) -> list[Scenario]:
        """Train scenarios followed by validation scenarios (bench ``scenario_id`` = index)."""
        return list(self.cfg.scenarios.train) + list(self.cfg.scenarios.validation)

    def scenarios(self, which: str) -> list[Scenario]:
        """The config's ``"train"`` or ``"validation"`` scenarios."""
        if which not in ("train", "validation"):
            raise ValueError(f"which: expected 'train' or 'validation', got {which!r}")
        return list(self.cfg.scenarios.train if which == "train" else self.cfg.scenarios.validation)

    def scenario_id(self, scenario: Scenario) -> int:
        """Index of *scenario* in :meth:`scenario_table` (compared by value)."""
        for i, s in enumerate(self.scenario_table()):
            if s == scenario:
                return i
        raise ValueError(f"scenario {getattr(scenario, 'name', scenario)!r} is not in the bench's scenario table")

    def n_steps(self, scenario: Scenario) -> int:
        """Recorded samples of *scenario* (duration / dt)."""
        return int(round(scenario.duration_s / self.dt))

    def pre_roll_steps(self) -> int:
        """Loop samples before the step (``scenarios.pre_roll_s`` / dt), not recorded."""
        return int(round(self.cfg.scenarios.pre_roll_s / self.dt))

    # ------------------------------------------------------------------ one run
    def plant_params(self, scenario: Scenario, pert: Perturbation | None = None) -> np.ndarray:
        """The plant parameter vector of *scenario* (noise zeroed unless ``sensor_noise``)."""
        p = np.array(self.plant.params(scenario, pert or Perturbation()), dtype=np.float64)
        if not self.sensor_noise:
            p[_noise_index(self.plant.kind)] = 0.0
        return p

    def seed(self, candidate_id: str, scenario_index: int, scenario: Scenario) -> int:
        """Noise seed of (candidate, scenario), as the simulation evaluator derives it."""
        return noise_seed(self.run_seed, candidate_id, scenario_index, scenario.seed)

    def prepare(self, params: dict[str, float], scenario: Scenario, seed: int) -> Prepared:
        """Loop arguments for *params* (q11, q22, zeta, lambda, t_p) on *scenario*.

        Raises:
            ValueError: parameters the controller cannot use (non-finite tables).
        """
        setup = self.setup
        for name in MPTSC_PARAMETERS:
            if name not in params or not np.isfinite(float(params[name])):
                raise ValueError(f"params.{name}: missing or not finite")
        pp = self.plant_params(scenario)
        state = np.ascontiguousarray(self.plant.initial_state(pp, scenario.start, int(seed)), dtype=np.float64)
        u0 = float(self.plant.start_input(state, scenario.start, self.u_ss_gain))
        tb = stack_tables(setup, [dict(params)])
        for key in ("phi", "gamma", "factor", "gamma_f", "weights", "reach"):
            if not np.all(np.isfinite(tb[key])):
                raise ValueError(f"params: controller table {key} is not finite")
        inputs, x_min, x_max = setup.inputs.copy(), setup.x_min.copy(), setup.x_max.copy()  # shared by the models
        tables = List([
            ControllerTables(
                tb["phi"][0, m], tb["gamma"][0, m], tb["factor"][0, m], tb["gamma_f"][0, m], inputs,
                tb["weights"][0, m], float(setup.r), float(tb["zeta"][0]), x_min, x_max,
                tb["bounded"], tb["reach"][0, m],
            )
            for m in range(setup.n_models)
        ])
        return Prepared(pp, state, tables, make_workspace(tables[0]), u0, float(scenario.start),
                        float(scenario.target), self.pre_roll_steps(), self.n_steps(scenario),
                        float(feedforward(setup, scenario.start)), float(feedforward(setup, scenario.target)))

    def simulate(self, params: dict[str, float], scenario: Scenario, candidate_id: str = "bench",
                 scenario_index: int = 0, seed: int | None = None) -> dict[str, Any]:
        """Run *params* on *scenario* with tuning's one-call compiled loop.

        Returns:
            dict with ``t`` [s], ``x_ref``, ``x1`` (true position) [%], ``u`` [%],
            ``i_coil`` [A] (each (n,), NaN after a divergence), ``status`` (int,
            ``tuning.sim.loop_state.STATUS_*``), ``ok`` (bool).
        """
        if seed is None:
            seed = self.seed(candidate_id, scenario_index, scenario)
        pp = self.plant_params(scenario)
        state = self.plant.initial_state(pp, scenario.start, int(seed))
        u0 = float(self.plant.start_input(state, scenario.start, self.u_ss_gain))
        batch = simulate(
            self.setup, [dict(params)], pp[None, :], np.asarray(state, float)[None, None, :],
            np.array([[seed]], dtype=np.int64), np.array([scenario.start], float),
            np.array([scenario.target], float), np.array([scenario.duration_s], float),
            self.cfg.scenarios.pre_roll_s, np.array([u0]),
        )
        n = int(batch.n_steps[0])
        return {
            "t": np.arange(n) * batch.dt,
            "x_ref": np.full(n, float(scenario.target)),
            "x1": batch.x[0, 0, :n].copy(),
            "u": batch.u[0, 0, :n].copy(),
            "i_coil": batch.aux[0, 0, :n].copy(),
            "status": int(batch.status[0, 0]),
            "ok": bool(batch.status[0, 0] == STATUS_OK),
        }

    # ------------------------------------------------------------------ metrics
    def scenario_metrics(self, trace: dict[str, np.ndarray] | None, scenario: Scenario) -> tuple[np.ndarray, bool]:
        """tuning.sim.metrics.step_metrics of one trace (x1, u); ``None`` or a bad trace gives
        the penalty metrics and ``False``."""
        if trace is None:
            return penalty_metrics(scenario.duration_s, scenario.target - scenario.start, self.settings), False
        m, ok = step_metrics(np.asarray(trace["x1"], float), np.asarray(trace["u"], float), self.dt,
                             scenario.start, scenario.target, self.settings)
        if not ok:
            m = penalty_metrics(scenario.duration_s, scenario.target - scenario.start, self.settings)
        return m, ok

    def penalty(self, scenario: Scenario) -> np.ndarray:
        """Penalty metrics of a failed run on *scenario*."""
        return penalty_metrics(scenario.duration_s, scenario.target - scenario.start, self.settings)
