"""The batch of closed-loop runs: every candidate on every scenario, through one compiled loop.

:func:`simulate` (Python) builds the job's fixed part (:class:`LoopSetup`, :func:`make_setup`;
its :class:`mptsc.loop.LoopConstants`, :func:`loop_constants`), the candidates' controller
tables and the record, and calls :func:`run_batch`, which runs the candidates in groups of
``lanes`` on each scenario through the one MPTSC loop (:func:`tuning.sim.mptsc_loop.run_mptsc`)
or the PID baseline's (:func:`tuning.sim.pid_loop.run_pid`). The plant is chosen by an integer
(:mod:`tuning.sim.plant_steps`); the true position is recorded for the metrics, the measured
one feeds the observer.

Noise: the linear plant's sensor noise is drawn per (candidate, scenario) from ``seeds[c, s]``,
so a run does not depend on how candidates are grouped into calls (the valve's noise is part of
its state).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.typed import List

from mptsc.adaptive_inputs import FIXED_SET, adaptive_inputs, adaptive_pattern
from mptsc.condensed_mpc import CondensedQp, SoftBox
from mptsc.daqp_qp import DaqpQp
from mptsc.errors import ConfigError
from mptsc.input_rate import InputRateModel, input_rate_form
from mptsc.inputs import equidistant_inputs
from mptsc.kernel import ControllerTables, assemble_tables, new_workspace
from mptsc.loop import LoopConstants
from mptsc.prediction import PredictionMode, prediction_matrices, ramp_then_hold
from tuning.sim.estimator import build_observer
from tuning.sim.loop_state import STATUS_DIVERGED, LoopRecord, LoopState, RunSlot, new_record, start_state
from tuning.sim.mpc import candidate_qps
from tuning.sim.mpc_loop import run_mpc
from tuning.sim.mptsc_loop import run_mptsc
from tuning.sim.pid import N_STATE as PID_STATES
from tuning.sim.pid_loop import run_pid
from tuning.sim.plant_steps import LINEAR_NOISE_INDEX, PLANT_LINEAR, draw_noise

#: candidates advanced in lockstep per compiled loop (:func:`run_batch`); the valve configs' ray
#: chunk (``parallel.chunk_size``) is one such group (48 / 24: one per worker of 2). The MPTSC
#: step in lanes runs loops of L iterations, so its per-loop cost needs L: 12 lanes gave 1.3-1.4x
#: the scalar loop, 24 1.8-2.0x, 48 2.0-2.2x (valve, default config)
LANES = 24


class StackedTables(NamedTuple):
    """The controller tables of C candidates and M local models, stacked along leading axes:
    phi (C, M, n_p, pc, pc), gamma (C, M, n_p, pc), factor (C, M, m, pc), gamma_f (C, M, n_p,
    m), weights (C, M, n_p), zeta (C,), reach (C, M, n_p, pc); shared: inputs (n_u,), r,
    x_min, x_max (pc,), bounded (n_b,) int64 (see :class:`mptsc.kernel.ControllerTables`)."""

    phi: np.ndarray
    gamma: np.ndarray
    factor: np.ndarray
    gamma_f: np.ndarray
    inputs: np.ndarray
    weights: np.ndarray
    r: float
    zeta: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray
    bounded: np.ndarray
    reach: np.ndarray


class BatchScenarios(NamedTuple):
    """The S scenarios of a batch: plant_params (S, P), start inputs u0 (S,) [%], starts and
    targets (S,) [% stroke], the static-map feed-forward at each (S,) [%] (zeros without it),
    recorded samples n_steps (S,) int64 and the pre-roll samples n_pre."""

    plant_params: np.ndarray
    u0: np.ndarray
    starts: np.ndarray
    targets: np.ndarray
    ff_starts: np.ndarray
    ff_targets: np.ndarray
    n_steps: np.ndarray
    n_pre: int


@njit(cache=True)
def _lane_tables(tabs, c0, c1):  # pragma: no cover - compiled
    """Typed list (one per candidate c0 .. c1 − 1) of typed lists of its local models' tables
    (sharing the inputs and bounds arrays), and a :class:`mptsc.kernel.Workspace` of their shape
    (made here: indexing a typed list from Python would compile a getitem on every run)."""
    lane_tables = List()
    for c in range(c0, c1):
        tables_set = List()
        for m in range(tabs.phi.shape[1]):
            tables_set.append(ControllerTables(
                tabs.phi[c, m], tabs.gamma[c, m], tabs.factor[c, m], tabs.gamma_f[c, m], tabs.inputs,
                tabs.weights[c, m], tabs.r, tabs.zeta[c], tabs.x_min, tabs.x_max, tabs.bounded, tabs.reach[c, m],
            ))
        lane_tables.append(tables_set)
    return lane_tables, new_workspace(lane_tables[0][0])


def _scenario_start(plant_kind: int, scen: BatchScenarios, s: int, states: np.ndarray, seeds: np.ndarray, c0: int,
                    c1: int, const: LoopConstants) -> tuple[np.ndarray, np.ndarray, RunSlot, LoopState]:
    """Scenario *s* for candidates c0..c1: its plant parameters, the lanes' measurement noise
    (linear plant; (n_l, 0) without), the run slot and the start state (from states[c0:c1, s])."""
    n_l = c1 - c0
    params = scen.plant_params[s]
    n_run = scen.n_pre + int(scen.n_steps[s])
    std = float(params[LINEAR_NOISE_INDEX]) if plant_kind == PLANT_LINEAR else 0.0
    noise = np.zeros((n_l, n_run if std > 0.0 else 0))
    if std > 0.0:
        for c in range(n_l):
            draw_noise(seeds[c0 + c, s], std, noise[c])
    run = RunSlot(s, c0, float(scen.starts[s]), float(scen.targets[s]), float(scen.ff_starts[s]),
                  float(scen.ff_targets[s]), scen.n_pre, int(scen.n_steps[s]))
    state = start_state(plant_kind, params, np.ascontiguousarray(states[c0:c1, s]), const, run,
                        np.full(n_l, scen.u0[s]))
    return params, noise, run, state


def run_batch(plant_kind: int, scen: BatchScenarios, states: np.ndarray, seeds: np.ndarray, tabs: StackedTables,
              use_pid: bool, pid_gains: np.ndarray, const: LoopConstants, rec: LoopRecord, lanes: int) -> None:
    """All candidates c x scenarios s, ``lanes`` candidates in lockstep per run: states (C, S,
    n) plant start states (the final ones on return), seeds (C, S) the linear plant's noise
    seeds, scen :class:`BatchScenarios`, tabs :class:`StackedTables` (with the adaptive input
    set, ``tabs.inputs`` is rewritten every sample; with moved bounds ``x_min``/``x_max``: pass
    copies), pid_gains (C, 5) (the PID baseline if ``use_pid``), const
    :class:`mptsc.loop.LoopConstants`, rec :class:`tuning.sim.loop_state.LoopRecord` (C, S, ...).
    The linear plant's noise is drawn per candidate and scenario from ``seeds[c, s]``
    (:func:`tuning.sim.plant_steps.draw_noise`), so a run does not depend on the grouping.

    A Python loop over the groups and scenarios around the compiled runs: each compiled loop
    is compiled (and its machine code generated) once, not again inside a compiled driver,
    and a job compiles only the loop it runs (MPTSC or PID)."""
    n_c, n_s = states.shape[0], states.shape[1]
    n_lane = max(1, lanes)
    for c0 in range(0, n_c, n_lane):
        c1 = min(c0 + n_lane, n_c)
        n_l = c1 - c0
        lane_tables, work = (None, None) if use_pid else _lane_tables(tabs, c0, c1)
        for s in range(n_s):
            params, noise, run, state = _scenario_start(plant_kind, scen, s, states, seeds, c0, c1, const)
            if lane_tables is None:
                pstate = np.zeros((n_l, PID_STATES))
                pstate[:, 0] = scen.u0[s]  # bumpless: the integrator holds the start input
                run_pid(plant_kind, params, noise, const, np.ascontiguousarray(pid_gains[c0:c1]), pstate, state,
                        run, rec)
            else:
                run_mptsc(plant_kind, params, noise, const, lane_tables, work, state, run, rec, 0,
                          run.n_pre + run.n_steps)
            states[c0:c1, s] = state.x


# ------------------------------------------------------------------------------ Python side


@dataclass
class LoopSetup:
    """Everything fixed for a job: plant functions, model, observer, input set, bounds."""

    plant_kind: int  # PLANT_LINEAR | PLANT_VALVE
    x_op: float
    u_op: float
    model_A: np.ndarray  # controller model (p, p)
    model_B: np.ndarray
    dt: float
    kind: str  # "mptsc" | "pid" | "mpc"
    input_rate: bool
    observer_on: bool
    inputs: np.ndarray
    ctrl_A: np.ndarray  # augmented if input-rate
    ctrl_B: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray
    eq1: np.ndarray
    q_diag: np.ndarray  # (pc,)
    active: np.ndarray  # rows of the Q factor
    r: float
    n_points: int
    prediction: PredictionMode
    u_min: float
    u_max: float
    obs_Phi: np.ndarray
    obs_Gamma: np.ndarray
    obs_L: np.ndarray
    #: adaptive input set [n_coarse, δ, lo, hi, ρ] (mptsc.adaptive_inputs); zeros: the fixed set
    pattern: np.ndarray
    #: the u bounds bound the applied input (moved by the disturbance estimate every sample)
    shift_bounds: bool
    #: local models (model 0 = the observer's and ctrl_A/ctrl_B/eq1 above): (ctrl_A, ctrl_B) each
    ctrl_models: list[tuple[np.ndarray, np.ndarray]]
    #: (M, pc) unit-step equilibrium of each local model (row 0 = eq1)
    eq1_set: np.ndarray
    #: (M - 1,) schedule thresholds [% stroke] (plant_models.identification.model_set)
    thresholds: np.ndarray
    #: static-map feed-forward: positions (G,) [% stroke] and the map's residual against model
    #: 0's linear holding input there (G,) [%] (:func:`feedforward`); empty: none
    ff_x: np.ndarray
    ff_u: np.ndarray
    #: per local model (M,): prediction points over which a candidate rate acts before its input
    #: is held (mptsc.prediction.ramp_then_hold); 0: the whole horizon
    ramp_points: tuple[int, ...]
    #: the bounds of the controller's move (input-rate form: [v_min, v_max] %/s, else [u_min,
    #: u_max] %): the MPC's hard input bounds
    move_bounds: tuple[float, float] = (-math.inf, math.inf)
    #: kind = "mpc": the soft state box (None: hard)
    mpc_soft: SoftBox | None = None
    #: kind = "mpc": makes the QP solver workspace of one lane, local model and scenario from its
    #: condensed QP (DAQP's; ``mptsc benchmark knee`` passes a subclass that times every solve)
    qp_solver: Callable[[CondensedQp], DaqpQp] = DaqpQp

    @property
    def n_models(self) -> int:
        """Number of local models (1: the paper's single model)."""
        return len(self.ctrl_models)


def _controller_form(A: np.ndarray, B: np.ndarray,
                     input_rate: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, InputRateModel]:
    """(ctrl_A, ctrl_B, eq1, input-rate form) of the model A (p, p), B (p,)."""
    aug = input_rate_form(A, B)
    eq_plant = aug.equilibrium(1.0)  # [x (p), u_ss]
    if input_rate:
        return aug.A, aug.B, eq_plant, aug
    p = A.shape[0]
    return A, B, eq_plant[:p], aug


def make_setup(cfg, model_A, model_B, plant_kind, x_op=0.0, u_op=0.0, extra_models=(),
               thresholds=(), static_map=None) -> LoopSetup:
    """Build the fixed part of the loop from a :class:`tuning.sim.config.SimConfig`.

    model_A (p, p), model_B (p,): the controller's (and observer's) model; extra_models: more
    local models (A, B) of the same order, scheduled by ``thresholds`` (% stroke, ascending,
    len(extra_models) values; :mod:`plant_models.identification.model_set`); static_map:
    (x (G,), u (G,)) holding input at rest, used if ``controller.static_map_feedforward``."""

    c = cfg.controller
    A = np.asarray(model_A, float)
    B = np.asarray(model_B, float).reshape(-1)
    p = A.shape[0]
    dt = cfg.plant.sample_time_s
    ctrl_A, ctrl_B, eq1, aug = _controller_form(A, B, c.input_rate)
    if len(thresholds) != len(extra_models):
        raise ValueError(f"thresholds: needs {len(extra_models)} values, got {len(thresholds)}")
    ctrl_models = [(ctrl_A, ctrl_B)]
    eq_rows = [eq1]
    for A_m, B_m in extra_models:
        A_m = np.asarray(A_m, float)
        if A_m.shape != A.shape:
            raise ValueError(f"extra_models: every local model needs {p} states, got {A_m.shape[0]}")
        cA, cB, e1, _ = _controller_form(A_m, np.asarray(B_m, float).reshape(-1), c.input_rate)
        ctrl_models.append((cA, cB))
        eq_rows.append(e1)
    if c.input_rate:
        lo, hi = c.v_min, c.v_max
        x_min, x_max = aug.state_bounds(c.u_min, c.u_max)
    else:
        lo, hi = c.u_min, c.u_max
        x_min, x_max = np.full(p, -np.inf), np.full(p, np.inf)
    if c.input_set == "adaptive":
        pattern = adaptive_pattern(lo, hi, c.n_u, c.n_fine, c.fine_step,
                                   c.fine_ratio if c.fine_grid == "geometric" else None)
        inputs = adaptive_inputs(pattern, 0.0, c.n_u)  # the set at rest (max |v| as the fixed one)
    else:
        pattern = FIXED_SET.copy()
        inputs = equidistant_inputs(lo, hi, c.n_u)
    ff_x, ff_u = np.zeros(0), np.zeros(0)
    if c.static_map_feedforward and c.kind == "mptsc":
        if static_map is None:
            raise ConfigError("controller.static_map_feedforward: the model file has no [static_map]")
        ff_x = np.asarray(static_map[0], float)
        ff_u = np.asarray(static_map[1], float) - (u_op + (ff_x - x_op) * eq1[-1])
    pc = ctrl_A.shape[0]
    q = np.zeros(pc)
    given = np.asarray(c.q_diag, float)[:pc]
    q[: given.size] = given
    active = np.array(sorted({0, 1} | {i for i in range(pc) if q[i] > 0}), dtype=np.int64)
    obs_Phi, obs_Gamma, obs_L = build_observer(cfg.observer, A, B, dt)
    return LoopSetup(
        plant_kind=int(plant_kind), x_op=float(x_op), u_op=float(u_op), model_A=A, model_B=B, dt=dt, kind=c.kind,
        input_rate=c.input_rate, observer_on=cfg.observer.enabled, inputs=inputs,
        ctrl_A=ctrl_A, ctrl_B=ctrl_B, x_min=np.asarray(x_min, float), x_max=np.asarray(x_max, float),
        eq1=np.ascontiguousarray(eq1), q_diag=q, active=active, r=c.r, n_points=c.n_points,
        prediction=c.prediction, u_min=c.u_min, u_max=c.u_max,
        obs_Phi=np.ascontiguousarray(obs_Phi), obs_Gamma=np.ascontiguousarray(obs_Gamma),
        obs_L=np.ascontiguousarray(obs_L), pattern=pattern,
        shift_bounds=bool(c.bound_applied_input and c.input_rate and cfg.observer.disturbance),
        ctrl_models=ctrl_models, eq1_set=np.ascontiguousarray(np.array(eq_rows, float)),
        thresholds=np.asarray(thresholds, dtype=np.float64).reshape(-1),
        ff_x=ff_x, ff_u=ff_u, ramp_points=c.ramp_points_per_model(len(ctrl_models)), move_bounds=(float(lo), float(hi)),
        mpc_soft=SoftBox(c.mpc.slack_linear, c.mpc.slack_quadratic) if c.mpc.soft_state else None,
    )


def feedforward(setup: LoopSetup, x_ref: np.ndarray | float) -> np.ndarray:
    """The static-map feed-forward [%] at reference(s) *x_ref* [% stroke]: the identified
    holding input minus model 0's linear one (u_op + (x − x_op) / DC gain), interpolated
    piecewise linearly (constant beyond the map's ends); zeros without the option."""
    x = np.asarray(x_ref, float)
    if setup.ff_x.size == 0:
        return np.zeros_like(x)
    return np.interp(x, setup.ff_x, setup.ff_u)


def candidate_tables(setup: LoopSetup, prm: dict, model: int = 0) -> ControllerTables:
    """The MPTSC tables of one candidate (q11, q22, zeta, lambda, t_p; natural units) with local
    model *model*. The weight factor keeps a row per active state (zero rows allowed) so a batch
    shares its shape."""
    pc = setup.ctrl_A.shape[0]
    ctrl_A, ctrl_B = setup.ctrl_models[model]
    phi, gamma = prediction_matrices(ctrl_A, ctrl_B, float(prm["t_p"]), setup.n_points, setup.prediction)
    if setup.ramp_points[model]:
        gamma = ramp_then_hold(gamma, setup.ramp_points[model])
    q = setup.q_diag.copy()
    q[0] = prm["q11"]
    q[1] = prm["q22"]
    factor = np.zeros((setup.active.size, pc))
    for row, col in enumerate(setup.active):
        factor[row, col] = math.sqrt(q[col])
    return assemble_tables(phi, gamma, factor, setup.inputs, dt_j=float(prm["t_p"]) / setup.n_points,
                           lam=float(prm["lambda"]), r=setup.r, zeta=float(prm["zeta"]),
                           x_min=setup.x_min, x_max=setup.x_max)


def stack_tables(setup: LoopSetup, params: list[dict]) -> dict:
    """Controller tables of each candidate (MPTSC params dicts q11,q22,zeta,lambda,t_p) and
    local model, stacked along leading (candidate, model) axes: phi (C, M, n_p, pc, pc), ...,
    zeta (C,) (the PID baseline gets unused identity tables)."""
    n = len(params)
    pc = setup.ctrl_A.shape[0]
    n_p = setup.n_points
    m = setup.active.size
    nm = setup.n_models
    out = dict(phi=np.zeros((n, nm, n_p, pc, pc)), gamma=np.zeros((n, nm, n_p, pc)),
               factor=np.zeros((n, nm, m, pc)), gamma_f=np.zeros((n, nm, n_p, m)),
               weights=np.zeros((n, nm, n_p)), zeta=np.zeros(n), reach=np.zeros((n, nm, n_p, pc)))
    for i, prm in enumerate(params):
        if setup.kind != "mptsc":
            out["phi"][i] = np.eye(pc)
            continue
        for j in range(nm):
            tables = candidate_tables(setup, prm, j)
            for name in ("phi", "gamma", "factor", "gamma_f", "weights", "reach"):
                out[name][i, j] = getattr(tables, name)
        out["zeta"][i] = tables.zeta
    out["bounded"] = np.flatnonzero(np.isfinite(setup.x_min) | np.isfinite(setup.x_max)).astype(np.int64)
    return out


def loop_constants(setup: LoopSetup, position_limit: float = math.inf,
                   current_limit: float = math.inf) -> LoopConstants:
    """The :class:`mptsc.loop.LoopConstants` of *setup* (the one builder of them from a
    resolved config's set-up), with a bench's position [% stroke] and current [A] limits
    (inf: none, as in simulation)."""
    return LoopConstants(
        obs_phi=np.ascontiguousarray(setup.obs_Phi, dtype=np.float64),
        obs_gamma=np.ascontiguousarray(setup.obs_Gamma, dtype=np.float64),
        obs_L=np.ascontiguousarray(setup.obs_L, dtype=np.float64),
        target=np.ascontiguousarray(setup.eq1_set, dtype=np.float64),
        thresholds=np.ascontiguousarray(setup.thresholds, dtype=np.float64),
        pattern=np.ascontiguousarray(setup.pattern, dtype=np.float64),
        x_op=float(setup.x_op), u_op=float(setup.u_op), u_min=float(setup.u_min), u_max=float(setup.u_max),
        dt=float(setup.dt), input_rate=bool(setup.input_rate), observer_on=bool(setup.observer_on),
        shift_bounds=bool(setup.shift_bounds), position_limit=float(position_limit),
        current_limit=float(current_limit),
    )


def stacked_tables(setup: LoopSetup, params: list[dict]) -> StackedTables:
    """:func:`stack_tables` as the compiled batch takes them (own copies of the shared inputs
    and bounds: the loop rewrites them with the adaptive set and the moved bounds)."""
    t = stack_tables(setup, params)
    return StackedTables(t["phi"], t["gamma"], t["factor"], t["gamma_f"], setup.inputs.copy(), t["weights"],
                         float(setup.r), t["zeta"], setup.x_min.copy(), setup.x_max.copy(), t["bounded"], t["reach"])


@dataclass
class BatchResult:
    y: np.ndarray  # (C, S, N) measured x1
    x: np.ndarray  # (C, S, N) true x1
    u: np.ndarray  # (C, S, N)
    xhat: np.ndarray  # (C, S, N, p)
    aux: np.ndarray  # (C, S, N) plant extra signal (valve: coil current in A)
    status: np.ndarray  # (C, S) STATUS_*
    n_steps: np.ndarray  # (S,)
    dt: float
    #: what the controller saw (:class:`tuning.sim.loop_state.LoopRecord`'s z, x_f, model,
    #: v_prev; sample axis of length 0 unless ``simulate(..., controller_record=True)``)
    record: LoopRecord | None = None
    #: kind = "mpc": samples whose QP failed (the input held), (C, S) int64; None otherwise
    qp_fallbacks: np.ndarray | None = None


def simulate(
    setup: LoopSetup,
    params: list[dict],
    plant_params: np.ndarray,
    states: np.ndarray,
    seeds: np.ndarray,
    starts: np.ndarray,
    targets: np.ndarray,
    durations: np.ndarray,
    pre_roll_s: float,
    u0: np.ndarray,
    lanes: int = LANES,
    controller_record: bool = False,
) -> BatchResult:
    """Run every candidate (``params``: list of dicts) on every scenario (:func:`run_batch`),
    ``lanes`` candidates in lockstep (1: one by one; the results are the same bits).

    plant_params (S, P), states (C, S, n) start states (changed: the final ones), seeds (C, S),
    starts, targets, durations [s], u0 (S,); *controller_record*: also record what the
    controller saw at every sample (z, x_f, local model, previous input (rate))."""
    n_c = len(params)
    n_s = len(starts)
    dt = setup.dt
    n_steps = np.array([int(round(d / dt)) for d in durations], dtype=np.int64)
    n_max = int(n_steps.max())
    n_pre = int(round(pre_roll_s / dt))
    pid_gains = np.zeros((n_c, 5))
    if setup.kind == "pid":
        for i, prm in enumerate(params):
            pid_gains[i] = [prm["kp"], prm["ki"], prm["kd"], prm["kp_far"], prm["e_knee"]]
    rec = new_record(n_c, n_s, n_max, setup.obs_Phi.shape[0], setup.eq1.shape[0], controller_record)
    starts = np.asarray(starts, float)
    targets = np.asarray(targets, float)
    scen = BatchScenarios(np.ascontiguousarray(plant_params, dtype=np.float64), np.asarray(u0, float), starts,
                          targets, feedforward(setup, starts), feedforward(setup, targets), n_steps, n_pre)
    fallbacks = None
    if setup.kind == "mpc":
        fallbacks = run_mpc_batch(setup, params, scen, np.ascontiguousarray(states, dtype=np.float64),
                                  np.ascontiguousarray(seeds, dtype=np.int64), loop_constants(setup), rec, int(lanes))
    else:
        run_batch(setup.plant_kind, scen, np.ascontiguousarray(states, dtype=np.float64),
                  np.ascontiguousarray(seeds, dtype=np.int64), stacked_tables(setup, params), setup.kind == "pid",
                  pid_gains, loop_constants(setup), rec, int(lanes))
    return BatchResult(y=rec.y, x=rec.x, u=rec.u, xhat=rec.xhat, aux=rec.aux, status=rec.status, n_steps=n_steps,
                       dt=dt, record=rec if controller_record else None, qp_fallbacks=fallbacks)


def run_mpc_batch(setup: LoopSetup, params: list[dict], scen: BatchScenarios, states: np.ndarray,
                  seeds: np.ndarray, const: LoopConstants, rec: LoopRecord, lanes: int) -> np.ndarray:
    """:func:`run_batch` for ``kind = "mpc"``: every candidate (MPC params dicts,
    :mod:`tuning.sim.mpc`) on every scenario, ``lanes`` candidates per run of
    :func:`tuning.sim.mpc_loop.run_mpc`, each with one DAQP workspace per local model, made
    anew for every scenario (the warm start begins cold on each run). A candidate whose QPs
    cannot be built (no DARE solution, DAQP's setup refuses its H) is marked diverged on every
    scenario (a candidate fault). Returns the
    failed (held) samples (C, S) int64."""
    n_c, n_s = states.shape[0], states.shape[1]
    fallbacks = np.zeros((n_c, n_s), dtype=np.int64)
    qps: list[list[CondensedQp] | None] = []
    for prm in params:
        try:
            candidate = candidate_qps(setup, prm)
            for qp in candidate:  # DAQP's setup once here, so a candidate it refuses is known up front
                DaqpQp(qp)  # the plain workspace: the check is not a sample (qp_solver may time them)
            qps.append(candidate)
        except ValueError:
            qps.append(None)
    n_lane = max(1, lanes)
    for c0 in range(0, n_c, n_lane):
        c1 = min(c0 + n_lane, n_c)
        n_l = c1 - c0
        for s in range(n_s):
            params_s, noise, run, state = _scenario_start(setup.plant_kind, scen, s, states, seeds, c0, c1, const)
            lane_qps: list[list[DaqpQp]] = []
            for c in range(n_l):
                built = qps[c0 + c]
                if built is None:
                    state.alive[c] = False
                    rec.status[c0 + c, s] = STATUS_DIVERGED
                    lane_qps.append([])
                else:
                    lane_qps.append([setup.qp_solver(qp) for qp in built])
            fallbacks[c0:c1, s] = run_mpc(setup.plant_kind, params_s, noise, const, lane_qps, setup.x_min,
                                          setup.x_max, state, run, rec)
            states[c0:c1, s] = state.x
    return fallbacks
