"""The closed loop of the linear MPC (``controller.kind = "mpc"``) for L lanes: DAQP in a Python
loop between two compiled halves of a sample.

Per sample k, for the L lanes of one run (:class:`tuning.sim.loop_state.RunSlot`):

1. :func:`mpc_prepare` (compiled): every running lane's local model (the schedule), controller
   state z, target x_f and this sample's state box (the input entry moved by the disturbance
   estimate with ``bound_applied_input``), with :mod:`mptsc.loop`'s pieces, as the MPTSC loop;
2. Python: one DAQP solve per running lane on its local model's QP
   (:class:`mptsc.daqp_qp.DaqpQp`, warm-started by its own previous solve); a failed solve
   holds the previous input (input-rate form: rate 0; direct form: the previous u) and is
   counted per lane;
3. :func:`mpc_advance` (compiled): the input (integrated and clipped as the MPTSC loop's
   :func:`mptsc.loop.integrate`), the record, the bench limits, the shared observer
   (:func:`mptsc.loop.observe_lanes`), the plants (:func:`tuning.sim.loop_state.step_plants`),
   divergence.

The QP of a sample is the heavy part (``mptsc benchmark controller``'s DAQP peers and
``docs/results/`` give the figures); the two compiled calls per sample are shared by the L lanes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from mptsc.condensed_mpc import CondensedQp
from mptsc.daqp_qp import DAQP_INF, DaqpQp
from mptsc.loop import (
    LoopConstants,
    bounds_moved,
    input_entry,
    integrate,
    model_states,
    observe_lanes,
    schedule_index,
    state_entry,
    target_entry,
)
from plant_models.valve_lanes import valve_lane_workspace
from tuning.sim.loop_state import (
    STATUS_OK,
    VALVE_LANES_MIN,
    LoopRecord,
    LoopState,
    RunSlot,
    limit_hit,
    record_samples,
    step_plants,
    stop_diverged,
)
from tuning.sim.plant_steps import PLANT_VALVE, plant_aux, plant_position

__all__ = ["QpStack", "mpc_advance", "mpc_prepare", "qp_vectors", "run_mpc", "stack_qps"]


class QpStack(NamedTuple):
    """The per-sample data of L lanes' QPs of M local models, zero-padded to the largest
    (n variables, m rows): f_z, f_f (L, M, n, pc); f_const, var_lo, var_hi (L, M, n); row_z
    (L, M, m, pc); row_state (L, M, m) int64; row_sign (L, M, m); n_var, n_row (L, M) int64
    (:class:`mptsc.condensed_mpc.CondensedQp`'s fields)."""

    f_z: np.ndarray
    f_f: np.ndarray
    f_const: np.ndarray
    var_lo: np.ndarray
    var_hi: np.ndarray
    row_z: np.ndarray
    row_state: np.ndarray
    row_sign: np.ndarray
    n_var: np.ndarray
    n_row: np.ndarray


def stack_qps(qps: list[list[CondensedQp]], pc: int, n_models: int) -> QpStack:
    """:class:`QpStack` of qps[c][m] (a lane without QPs, [], stays zero)."""
    n_l = len(qps)
    n = max([qp.H.shape[0] for lane in qps for qp in lane], default=1)
    m = max([qp.A.shape[0] for lane in qps for qp in lane], default=0)
    st = QpStack(np.zeros((n_l, n_models, n, pc)), np.zeros((n_l, n_models, n, pc)), np.zeros((n_l, n_models, n)),
                 np.zeros((n_l, n_models, n)), np.zeros((n_l, n_models, n)), np.zeros((n_l, n_models, m, pc)),
                 np.zeros((n_l, n_models, m), dtype=np.int64), np.zeros((n_l, n_models, m)),
                 np.zeros((n_l, n_models), dtype=np.int64), np.zeros((n_l, n_models), dtype=np.int64))
    for c, lane in enumerate(qps):
        for j, qp in enumerate(lane):
            nv, nr = qp.H.shape[0], qp.A.shape[0]
            st.f_z[c, j, :nv] = qp.f_z
            st.f_f[c, j, :nv] = qp.f_f
            st.f_const[c, j, :nv] = qp.f_const
            st.var_lo[c, j, :nv] = np.maximum(qp.var_lo, -DAQP_INF)
            st.var_hi[c, j, :nv] = np.minimum(qp.var_hi, DAQP_INF)
            st.row_z[c, j, :nr] = qp.row_z
            st.row_state[c, j, :nr] = qp.row_state
            st.row_sign[c, j, :nr] = qp.row_sign
            st.n_var[c, j] = nv
            st.n_row[c, j] = nr
    return st


@njit(cache=True)
def qp_vectors(st, model, alive, z, x_f, box_lo, box_hi, f, upper, lower):  # pragma: no cover - compiled
    """Step 1's QP data of every running lane c on its model m = model[c]: f[c, :n] = f_const +
    f_z z + f_f x_f; upper, lower[c, :n + m] the simple bounds then the rows' bounds (the box of
    this sample less row_z z; DAQP's ±1e30 where a row is one-sided), as
    :meth:`mptsc.daqp_qp.DaqpQp.vectors` computes them one lane at a time."""
    pc = z.shape[0]
    for c in range(z.shape[1]):
        if not alive[c]:
            continue
        m = model[c]
        nv = st.n_var[c, m]
        for i in range(nv):
            acc = st.f_const[c, m, i]
            for j in range(pc):
                acc += st.f_z[c, m, i, j] * z[j, c]
            for j in range(pc):
                acc += st.f_f[c, m, i, j] * x_f[j, c]
            f[c, i] = acc
            upper[c, i] = st.var_hi[c, m, i]
            lower[c, i] = st.var_lo[c, m, i]
        for r in range(st.n_row[c, m]):
            off = 0.0
            for j in range(pc):
                off += st.row_z[c, m, r, j] * z[j, c]
            i = st.row_state[c, m, r]
            sign = st.row_sign[c, m, r]
            upper[c, nv + r] = min(box_hi[i, c] - off, DAQP_INF) if sign >= 0.0 else DAQP_INF
            lower[c, nv + r] = max(box_lo[i, c] - off, -DAQP_INF) if sign <= 0.0 else -DAQP_INF


@njit(cache=True)
def mpc_prepare(const, state, run, k, x_min, x_max, z, x_f, box_lo, box_hi):  # pragma: no cover - compiled
    """Step 1 of sample k (module doc): writes z, x_f, box_lo, box_hi (pc, L) and
    ``state.model`` of every running lane; x_min, x_max (pc,) the configured box."""
    n_l = state.x.shape[0]
    po = const.obs_phi.shape[0]
    pc = const.target.shape[1]
    pm = model_states(const)
    disturbance = po > pm
    ref = run.start if k < run.n_pre else run.target
    ff = run.ff_start if k < run.n_pre else run.ff_target
    moving = const.input_rate and disturbance and const.shift_bounds
    for c in range(n_l):
        if not state.alive[c]:
            continue
        m = 0
        if const.thresholds.shape[0] > 0:
            m = schedule_index(const.thresholds, ref - const.x_op,
                               state_entry(const.observer_on, state.xhat[0, c], state.x[c, 0]))
        state.model[c] = m
        for i in range(pc):
            x_f[i, c] = target_entry(ref, const.x_op, const.target[m, i])
            box_lo[i, c] = x_min[i]
            box_hi[i, c] = x_max[i]
        for i in range(pm):
            z[i, c] = state_entry(const.observer_on, state.xhat[i, c], state.x[c, i])
        if const.input_rate:
            d = state.xhat[pm, c] if disturbance else 0.0
            z[pm, c] = input_entry(state.u[c], const.u_op, d, disturbance)
            if moving:
                lo, hi = bounds_moved(const.u_min, const.u_max, const.u_op, ff, d)
                box_lo[pm, c] = lo
                box_hi[pm, c] = hi


@njit(cache=True)
def mpc_advance(plant_kind, plant_params, noise, const, state, run, rec, k, v, z, x_f,
                valve_work):  # pragma: no cover - compiled
    """Step 3 of sample k (module doc) with the lanes' moves v (L,) (NaN: lane c's QP failed,
    its input is held) chosen at z, x_f (pc, L) (recorded with the controller record,
    as the MPTSC loop records them, with the previous move); returns the lanes still running."""
    n_l = state.x.shape[0]
    po = const.obs_phi.shape[0]
    x, u, y, alive, xhat = state.x, state.u, state.y, state.alive, state.xhat
    ff = run.ff_start if k < run.n_pre else run.ff_target
    j = k - run.n_pre
    u_plant = np.zeros(n_l)
    x_now = np.zeros(n_l)
    aux_now = np.zeros(n_l)
    if rec.z.shape[2] > 0 and j >= 0:
        for c in range(n_l):
            if alive[c]:
                for i in range(z.shape[0]):
                    rec.z[run.first + c, run.scenario, j, i] = z[i, c]
                    rec.x_f[run.first + c, run.scenario, j, i] = x_f[i, c]
                rec.model[run.first + c, run.scenario, j] = state.model[c]
                rec.v_prev[run.first + c, run.scenario, j] = state.v_prev[c]
    for c in range(n_l):
        if not alive[c]:
            continue
        if not np.isnan(v[c]):
            state.v_prev[c] = v[c]
            u[c] = integrate(const.input_rate, u[c], v[c], const.dt, const.u_min, const.u_max, ff)
        elif const.input_rate:
            state.v_prev[c] = 0.0
        u_plant[c] = u[c] + ff
        x_now[c] = plant_position(plant_kind, plant_params, x[c])
        aux_now[c] = plant_aux(plant_kind, plant_params, x[c])
    record_samples(rec, run, j, y, x_now, u_plant, aux_now, xhat, alive)
    n_alive = 0
    for c in range(n_l):
        if not alive[c]:
            continue
        hit = limit_hit(const.position_limit, const.current_limit, plant_kind, x_now[c], y[c], aux_now[c])
        if hit != STATUS_OK:
            rec.status[run.first + c, run.scenario] = hit
            alive[c] = False
        else:
            n_alive += 1
    if n_alive == 0:
        return 0
    new = np.zeros((po, n_l))
    innovation = np.zeros(n_l)
    observe_lanes(const.obs_phi, const.obs_gamma, const.obs_L, const.x_op, const.u_op, xhat, new, innovation, y, u)
    lanes_plant = plant_kind == PLANT_VALVE and n_l >= VALVE_LANES_MIN and n_alive == n_l
    step_plants(plant_kind, plant_params, noise, x, y, alive, u_plant, k, lanes_plant, valve_work)
    n_alive -= stop_diverged(rec, run, xhat, y, alive, j)
    return n_alive


def run_mpc(plant_kind: int, plant_params: np.ndarray, noise: np.ndarray, const: LoopConstants,
            qps: list[list[DaqpQp]], x_min: np.ndarray, x_max: np.ndarray, state: LoopState, run: RunSlot,
            rec: LoopRecord) -> np.ndarray:
    """The whole run (pre-roll and steps) of L MPC lanes: qps[c][m] lane c's QP of local model m
    (one DAQP workspace each; [] for a lane that does not run); x_min, x_max (pc,) the
    configured state box; the other arguments as :func:`tuning.sim.mptsc_loop.run_mptsc`.
    Returns the failed (held) samples per lane (L,) int64."""
    n_l = state.x.shape[0]
    pc = const.target.shape[1]
    st = stack_qps([[d.qp for d in lane] for lane in qps], pc, const.target.shape[0])
    n_max = st.f_z.shape[2]
    f = np.zeros((n_l, n_max))
    upper = np.zeros((n_l, n_max + st.row_z.shape[2]))
    lower = np.zeros_like(upper)
    z = np.zeros((pc, n_l))
    x_f = np.zeros((pc, n_l))
    box_lo = np.zeros((pc, n_l))
    box_hi = np.zeros((pc, n_l))
    v = np.zeros(n_l)  # this sample's moves, NaN where the QP failed
    fallbacks = np.zeros(n_l, dtype=np.int64)
    lanes_plant = plant_kind == PLANT_VALVE and n_l >= VALVE_LANES_MIN
    valve_work = valve_lane_workspace(n_l if lanes_plant else 0)
    alive, model = state.alive, state.model
    # per lane and model: its solver, the views of its vectors and its move scale, made once (the
    # Python loop below is the per-sample overhead besides DAQP itself)
    calls = [[(qps[c][m].solve_vectors, f[c, :nv], upper[c, :nv + nr], lower[c, :nv + nr], qps[c][m].qp.scale)
              for m, (nv, nr) in enumerate(zip(st.n_var[c].tolist(), st.n_row[c].tolist(), strict=True))
              if m < len(qps[c])] for c in range(n_l)]
    lanes = range(n_l)
    for k in range(run.n_pre + run.n_steps):
        mpc_prepare(const, state, run, k, x_min, x_max, z, x_f, box_lo, box_hi)
        qp_vectors(st, model, alive, z, x_f, box_lo, box_hi, f, upper, lower)
        running = alive.tolist()
        models = model.tolist()
        for c in lanes:
            if not running[c]:
                continue
            solve, f_c, up_c, lo_c, scale = calls[c][models[c]]
            move = float(solve(f_c, up_c, lo_c)[0]) * scale
            if math.isfinite(move):
                v[c] = move
            else:
                v[c] = math.nan
                fallbacks[c] += 1
        if mpc_advance(plant_kind, plant_params, noise, const, state, run, rec, k, v, z, x_f, valve_work) == 0:
            break
    state.k[0] = run.n_pre + run.n_steps
    return fallbacks
