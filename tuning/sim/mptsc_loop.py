"""The one compiled MPTSC loop: observer + controller (:mod:`mptsc.loop`) + plant, for L lanes.

:func:`run_mptsc` runs samples k0 .. k1 − 1 of one run (:class:`tuning.sim.loop_state.RunSlot`)
of L candidates in lockstep (1 included): the simulation calls it once over the whole scenario
for each group of candidates (:func:`tuning.sim.closed_loop.run_batch`), the bench emulators
call it per slice with one lane (``hil.bench``); the loop state between calls
(:class:`tuning.sim.loop_state.LoopState`) makes both the same bits. Per sample, in this order:

1. every running lane's controller state z, target x_f and moved bounds (its scheduled local
   model's tables) - :mod:`mptsc.loop`'s pieces;
2. the choice: with at least ``VALVE_LANES_MIN`` lanes the lane kernel
   (:func:`mptsc.kernel_lanes.select_lanes`, every lane's tables in one
   :class:`mptsc.kernel_lanes.LaneTables`; a lane that leaves its fast path gets
   :func:`mptsc.kernel.select_index` on its own tables), else :func:`mptsc.kernel.select_index`
   lane by lane - the same index either way;
3. the input (integrated and clipped in input-rate form), the record, the bench's limits;
4. the observer (:func:`mptsc.loop.observe_lanes`), the plants, divergence.

A lane that diverges or hits a limit stops (its status says why; after a divergence its outputs
are NaN) and the others go on unchanged; the call returns when every lane has stopped.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.typed import List

from mptsc.adaptive_inputs import fill_adaptive_inputs, fill_adaptive_lanes
from mptsc.kernel import select_index
from mptsc.kernel_lanes import load_lane, new_lane_tables, new_lane_workspace, select_lanes
from mptsc.loop import (
    bounds_moved,
    input_entry,
    integrate,
    model_states,
    observe_lanes,
    observer_start,
    schedule_index,
    state_entry,
    target_entry,
)
from plant_models.valve_lanes import valve_lane_workspace
from tuning.sim.loop_state import (
    STATUS_CURRENT_LIMIT,
    STATUS_OK,
    STATUS_POSITION_LIMIT,
    VALVE_LANES_MIN,
    limit_hit,
    step_plants,
    stop_diverged,
)
from tuning.sim.plant_steps import PLANT_VALVE, plant_aux, plant_position

__all__ = ["run_mptsc"]


@njit(cache=True, error_model="numpy")
def run_mptsc(plant_kind, plant_params, noise, const, lane_tables, work, state, run, rec, k0,
              k1):  # pragma: no cover - compiled
    """Samples k0 .. k1 − 1 of one MPTSC run of L lanes (module doc).

    plant_kind, plant_params (P,): the plant (:mod:`tuning.sim.plant_steps`); noise (L, K):
    the linear plant's sensor noise per lane and sample (K = 0: none); const:
    :class:`mptsc.loop.LoopConstants`; lane_tables: a typed list of L typed lists of M
    :class:`mptsc.kernel.ControllerTables` (each lane's local models); work: a
    :class:`mptsc.kernel.Workspace` of their shape; state: :class:`LoopState` (changed in
    place; ``state.k[0]`` = the next sample on return); run: :class:`RunSlot`; rec:
    :class:`LoopRecord` (lane c fills row ``run.first + c`` of scenario ``run.scenario``).
    """
    n_l = state.x.shape[0]
    lanes_ctrl = n_l >= VALVE_LANES_MIN  # the lane kernel, else the one-controller step lane by lane
    po = const.obs_phi.shape[0]
    pc = const.target.shape[1]
    pm = model_states(const)
    disturbance = po > pm
    # the tuples' arrays and scalars once (see mptsc.loop: an access in the loop counts a reference)
    thresholds, target, pattern = const.thresholds, const.target, const.pattern
    x_op, u_op, u_min, u_max, dt = const.x_op, const.u_op, const.u_min, const.u_max, const.dt
    input_rate, observer_on = const.input_rate, const.observer_on
    position_limit, current_limit = const.position_limit, const.current_limit
    scheduled = thresholds.shape[0] > 0
    adaptive = pattern[0] > 0.0
    moving = input_rate and disturbance and const.shift_bounds
    x, xhat, u, y = state.x, state.xhat, state.u, state.y
    v_prev, model, alive = state.v_prev, state.model, state.alive
    s = run.scenario
    first = run.first
    n_pre = run.n_pre
    status = rec.status
    r_y, r_x, r_u, r_aux, r_xhat = rec.y, rec.x, rec.u, rec.aux, rec.xhat
    r_z, r_x_f, r_model, r_v_prev = rec.z, rec.x_f, rec.model, rec.v_prev
    obs_phi, obs_gamma, obs_L = const.obs_phi, const.obs_gamma, const.obs_L
    recording = r_z.shape[2] > 0
    tables_now = List()  # each lane's tables of its current model
    for c in range(n_l):
        tables_now.append(lane_tables[c][model[c]])
    lanes = new_lane_tables(lane_tables[0][0], n_l if lanes_ctrl else 0)
    if lanes_ctrl:
        for c in range(n_l):
            load_lane(lanes, c, tables_now[c])
    lane_work = new_lane_workspace(lanes)
    lane_inputs, lane_x_min, lane_x_max = lanes.inputs, lanes.x_min, lanes.x_max
    z = np.zeros((pc, n_l))
    x_f = np.zeros((pc, n_l))
    z_c = np.zeros(pc)  # one lane's z, x_f for the one-controller step
    x_f_c = np.zeros(pc)
    index = np.zeros(n_l, dtype=np.int64)
    fallback = np.ones(n_l, dtype=np.bool_)
    new = np.zeros((po, n_l))
    innovation = np.zeros(n_l)
    u_plant = np.zeros(n_l)
    moved_lo = np.zeros(n_l)  # the moved bounds of each lane (one-controller steps)
    moved_hi = np.zeros(n_l)
    n_alive = 0
    n_limited = 0
    for c in range(n_l):
        n_alive += 1 if alive[c] else 0
        st = status[first + c, s]
        n_limited += 1 if st == STATUS_POSITION_LIMIT or st == STATUS_CURRENT_LIMIT else 0
    lanes_plant = plant_kind == PLANT_VALVE and n_l >= VALVE_LANES_MIN
    valve_work = valve_lane_workspace(n_l if lanes_plant else 0)
    if n_alive == 0:
        return
    for k in range(k0, k1):
        ref = run.start if k < n_pre else run.target
        ff = run.ff_start if k < n_pre else run.ff_target
        j = k - n_pre
        # 1. the controller state, target and moved bounds of every running lane
        for c in range(n_l):
            if not alive[c]:
                continue
            m = 0
            if scheduled:
                m = schedule_index(thresholds, ref - x_op, state_entry(observer_on, xhat[0, c], x[c, 0]))
                if m != model[c]:  # fetch another model's tables only on a switch
                    tables_now[c] = lane_tables[c][m]
                    if lanes_ctrl:
                        load_lane(lanes, c, tables_now[c])
                    model[c] = m
            for i in range(pc):
                x_f[i, c] = target_entry(ref, x_op, target[m, i])
            for i in range(pm):
                z[i, c] = state_entry(observer_on, xhat[i, c], x[c, i])
            if input_rate:
                d = xhat[pm, c] if disturbance else 0.0
                z[pm, c] = input_entry(u[c], u_op, d, disturbance)
                if moving:
                    lo, hi = bounds_moved(u_min, u_max, u_op, ff, d)
                    if lanes_ctrl:
                        lane_x_min[pm, c] = lo
                        lane_x_max[pm, c] = hi
                    else:  # written into the lane's tables just before its step (they share the array)
                        moved_lo[c] = lo
                        moved_hi[c] = hi
            if recording and j >= 0:
                for i in range(pc):
                    r_z[first + c, s, j, i] = z[i, c]
                    r_x_f[first + c, s, j, i] = x_f[i, c]
                r_model[first + c, s, j] = m
                r_v_prev[first + c, s, j] = v_prev[c]
        # 2. the choice
        if lanes_ctrl:
            if adaptive:
                fill_adaptive_lanes(lane_inputs, pattern, v_prev)
            select_lanes(lanes, z, x_f, lane_work, index, fallback)
        # 3. the input, the record, the limits
        for c in range(n_l):
            if not alive[c]:
                continue
            if fallback[c]:  # the one-controller step on this lane's own tables
                tables = tables_now[c]
                for i in range(pc):
                    z_c[i] = z[i, c]
                    x_f_c[i] = x_f[i, c]
                if lanes_ctrl:
                    for i in range(pc):
                        tables.x_min[i] = lane_x_min[i, c]
                        tables.x_max[i] = lane_x_max[i, c]
                elif moving:
                    tables.x_min[pm] = moved_lo[c]
                    tables.x_max[pm] = moved_hi[c]
                if adaptive:
                    fill_adaptive_inputs(tables.inputs, pattern, v_prev[c])
                idx = select_index(tables, z_c, x_f_c, work)
                v = lane_inputs[idx, c] if lanes_ctrl else tables.inputs[idx]
            else:
                v = lane_inputs[index[c], c]
            v_prev[c] = v
            u[c] = integrate(input_rate, u[c], v, dt, u_min, u_max, ff)
            u_plant[c] = u[c] + ff
            x_now = plant_position(plant_kind, plant_params, x[c])
            aux_now = plant_aux(plant_kind, plant_params, x[c])
            if j >= 0:  # the record (the arrays hoisted above: no helper taking the tuple here)
                r_y[first + c, s, j] = y[c]
                r_x[first + c, s, j] = x_now
                r_u[first + c, s, j] = u_plant[c]
                r_aux[first + c, s, j] = aux_now
                for i in range(po):
                    r_xhat[first + c, s, j, i] = xhat[i, c]
            hit = limit_hit(position_limit, current_limit, plant_kind, x_now, y[c], aux_now)
            if hit != STATUS_OK:  # stops the lane after its sample is recorded
                status[first + c, s] = hit
                alive[c] = False
                n_alive -= 1
                n_limited += 1
        if n_alive == 0:
            state.k[0] = k + 1
            return
        # 4. the observer, the plants, divergence
        if lanes_ctrl:
            observe_lanes(obs_phi, obs_gamma, obs_L, x_op, u_op, xhat, new, innovation, y, u)
        else:  # lane by lane, each row summed in a register (observe_lanes' operations, in its order)
            for c in range(n_l):
                inno = (y[c] - x_op) - xhat[0, c]
                for i in range(po):
                    acc = observer_start(obs_gamma[i], obs_L[i], u[c], u_op, inno)
                    for m in range(po):
                        acc += obs_phi[i, m] * xhat[m, c]
                    new[i, c] = acc
                for i in range(po):
                    xhat[i, c] = new[i, c]
        step_plants(plant_kind, plant_params, noise, x, y, alive, u_plant, k, lanes_plant and n_limited == 0,
                    valve_work)
        n_alive -= stop_diverged(rec, run, xhat, y, alive, j)
        if n_alive == 0:
            state.k[0] = k + 1
            return
    state.k[0] = k1
