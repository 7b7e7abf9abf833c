"""Compiled closed loops: observer + controller (MPTSC in input-rate form, or the PID baseline)
+ plant, batched over candidates and scenarios in ONE compiled call.

The plant is chosen by an integer (:data:`PLANT_LINEAR`: exact ZOH of a linear model with
optional Gaussian sensor noise; :data:`PLANT_VALVE`: ``plant_models.valve.valve_step``, one call =
one 10 kHz sample with its RK4 substeps); the true position is recorded for the metrics, the
measured one feeds the observer.

Per sample k (dt = one control sample; at 10 kHz observer, controller and the valve substeps
all run here)::

    z = [x̂, u] (input-rate) or x̂           controller state (x̂ = true state if no observer)
    v = inputs[select_index(tables, z, x_ref · eq1, work)]
    u = clip(u + v dt, u_min, u_max)         (input-rate; direct form: u = v)
    x̂ ← Φ x̂ + Γ u + L (y − x̂1);   y ← plant.step(u)

Noise: numba's generator is seeded per (candidate, scenario) with ``seeds[c, s]``, so a run does
not depend on how candidates are grouped into calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numba.typed import List

from mptsc.adaptive_inputs import (
    FIXED_SET,
    adaptive_inputs,
    adaptive_pattern,
    fill_adaptive_inputs,
    fill_adaptive_lanes,
)
from mptsc.discretize import zoh
from mptsc.errors import ConfigError
from mptsc.input_rate import InputRateModel, input_rate_form
from mptsc.inputs import equidistant_inputs
from mptsc.kernel import ControllerTables, assemble_tables, new_workspace, select_index
from mptsc.kernel_lanes import load_lane, new_lane_tables, new_lane_workspace, select_lanes
from mptsc.prediction import PredictionMode, prediction_matrices, ramp_then_hold
from plant_models.valve import valve_coil_current, valve_position, valve_step
from plant_models.valve_lanes import valve_lane_workspace, valve_step_lanes
from tuning.sim.estimator import build_observer
from tuning.sim.pid import N_STATE as PID_STATES
from tuning.sim.pid import pid_step

#: |x1| above which a run counts as diverged (position units)
DIVERGED = 1e6

STATUS_OK = 0
STATUS_DIVERGED = 1


# ------------------------------------------------------------------------------ linear plant


@njit(cache=True)
def linear_step(params, state, u):  # pragma: no cover - compiled
    """params = [p, noise_std, Φ (p·p row-major), Γ (p)]; state (p,)."""
    p = int(params[0])
    noise = params[1]
    tmp0 = 0.0
    new = np.empty(p)
    for i in range(p):
        s = params[2 + p * p + i] * u
        for k in range(p):
            s += params[2 + i * p + k] * state[k]
        new[i] = s
    for i in range(p):
        state[i] = new[i]
    tmp0 = state[0]
    if noise > 0.0:
        tmp0 += noise * np.random.standard_normal()
    return tmp0


#: index of the sensor-noise standard deviation in :func:`linear_params`' vector
LINEAR_NOISE_INDEX = 1


def linear_params(A: np.ndarray, B: np.ndarray, dt: float, noise_std: float) -> np.ndarray:
    """Parameter vector [p, noise_std, Φ (row-major), Γ] of :func:`linear_step` for the ZOH
    of x' = A x + B u at sample time *dt* [s]."""
    Phi, Gamma = zoh(np.asarray(A, float), np.asarray(B, float).reshape(-1), dt)
    p = Phi.shape[0]
    return np.concatenate([[float(p), float(noise_std)], Phi.reshape(-1), Gamma])


PLANT_LINEAR = 0
PLANT_VALVE = 1


@njit(cache=True)
def plant_step(kind, params, state, u):  # pragma: no cover - compiled
    if kind == PLANT_VALVE:
        return valve_step(params, state, u)
    return linear_step(params, state, u)


@njit(cache=True)
def plant_position(kind, params, state):  # pragma: no cover - compiled
    if kind == PLANT_VALVE:
        return valve_position(state)
    return state[0]


@njit(cache=True)
def plant_aux(kind, params, state):  # pragma: no cover - compiled
    if kind == PLANT_VALVE:
        return valve_coil_current(state)
    return 0.0


# ------------------------------------------------------------------------------ the loop


@njit(cache=True)
def initial_xhat(obs_n, eq1, input_rate, start, x_op, u0, u_op):  # pragma: no cover - compiled
    """Observer start state (obs_n,): the model equilibrium at *start* (plus, with an
    input-disturbance observer, the disturbance that explains the start input *u0*)."""
    pm = eq1.shape[0] - 1 if input_rate else eq1.shape[0]
    xhat = np.zeros(obs_n)
    for i in range(pm):
        xhat[i] = (start - x_op) * eq1[i]
    if obs_n > pm and input_rate:
        # input disturbance that explains the start input: model equilibrium vs what holds it
        xhat[pm] = (start - x_op) * eq1[pm] - (u0 - u_op)
    return xhat


@njit(cache=True, inline="always")
def schedule_index(thresholds, ref_dev, x1_dev):  # pragma: no cover - compiled
    """The local model that serves this sample: the number of ``thresholds`` (ascending,
    % stroke) that the remaining step |ref_dev − x1_dev| reaches (x1_dev the observer's x̂1;
    both in deviation from the operating point); the rule of
    :func:`plant_models.identification.model_set.scheduled_model`."""
    e = abs(ref_dev - x1_dev)
    m = 0
    for t in range(thresholds.shape[0]):
        if e >= thresholds[t]:
            m += 1
    return m


@njit(cache=True)
def mptsc_decision(tables_set, work, z, x_f, xhat, state, u, ref, eq1_set, thresholds, x_op, u_op,
                   observer_on, input_rate, u_min, u_max, dt, pattern, v_prev,
                   shift_bounds, ff):  # pragma: no cover - compiled
    """One MPTSC sample: pick the scheduled model m (:func:`schedule_index`), form the
    controller state z = [x̂ (or x), u] and the target x_f = (ref − x_op) eq1_set[m] (scratch
    arrays z, x_f of shape (pc,)), choose the input (rate) with model m's tables
    (``tables_set[m]``, a typed list sharing inputs/x_min/x_max arrays) and
    return the new input u (input-rate: integrated over dt and clipped). The bench emulator's
    sliced loop calls it; :func:`_run_lanes` spells the same steps out inline, because a call
    boundary here costs about a quarter of the loop's speed (numba reference-counts the ~20
    arrays passed on every call, and inline="always" did not win it back).
    KEEP IN SYNC with the inline copies in _run_lanes() and _run_mptsc_lanes() (lane last);
    tests/hil/bench/test_emulator_equivalence.py checks that both give the same bits.
    With an adaptive input set (``pattern[0] > 0``, :mod:`mptsc.adaptive_inputs`) the candidates
    are placed at ``v_prev[0]`` (the previous input (rate), updated here) before the choice.
    ``shift_bounds`` (input-rate with the disturbance observer): the u bounds of the controller
    state u + d are moved by the estimate d, so they bound the applied u (written into
    ``tables.x_min``/``x_max`` every sample). ``ff``: the static-map feed-forward of this
    sample's reference (:func:`feedforward`; 0 without it): u is the controller's (linear-model)
    input, the plant gets u + ff, so the bounds on u are [u_min − ff, u_max − ff]."""
    pc = eq1_set.shape[1]
    pm = pc - 1 if input_rate else pc
    m = schedule_index(thresholds, ref - x_op, xhat[0] if observer_on else state[0])
    tables = tables_set[m]
    for i in range(pc):
        x_f[i] = (ref - x_op) * eq1_set[m, i]
    for i in range(pm):
        z[i] = xhat[i] if observer_on else state[i]
    if input_rate:
        z[pm] = u - u_op
        if xhat.shape[0] > pm:
            z[pm] += xhat[pm]
            if shift_bounds:
                tables.x_min[pm] = u_min - ff - u_op + xhat[pm]
                tables.x_max[pm] = u_max - ff - u_op + xhat[pm]
    if pattern[0] > 0.0:
        fill_adaptive_inputs(tables.inputs, pattern, v_prev[0])
    v = tables.inputs[select_index(tables, z, x_f, work)]
    v_prev[0] = v
    if input_rate:
        return min(max(u + v * dt, u_min - ff), u_max - ff)
    return v


@njit(cache=True)
def observer_update(xhat, new, obs_Phi, obs_Gamma, obs_L, y, u, x_op, u_op):  # pragma: no cover
    """Predictor-form Luenberger update in place: x̂ ← Φ x̂ + Γ (u − u_op) + L ((y − x_op) − x̂₁).
    KEEP IN SYNC with the inline copies in _run_lanes() and _run_mptsc_lanes() (bit identity
    tested)."""
    po = xhat.shape[0]
    innovation = (y - x_op) - xhat[0]
    for i in range(po):
        s = obs_Gamma[i] * (u - u_op) + obs_L[i] * innovation
        for m in range(po):
            s += obs_Phi[i, m] * xhat[m]
        new[i] = s
    for i in range(po):
        xhat[i] = new[i]


#: fewest lanes for which the valve's lane step (:mod:`plant_models.valve_lanes`) is used; below
#: it the lanes step their valves one by one (the vector loop does not pay for 1 to 3 lanes)
VALVE_LANES_MIN = 4

#: candidates advanced in lockstep per compiled loop on the valve (:func:`run_batch`); the valve
#: configs' ray chunk (``parallel.chunk_size``) is one such group (48 / 24: one per worker of 2).
#: The MPTSC step in lanes runs loops of L iterations, so its per-loop cost needs L: 12 lanes
#: gave 1.3-1.4x the scalar loop, 24 1.8-2.0x, 48 2.0-2.2x (valve, default config)
LANES = 24


@njit(cache=True, inline="always")
def _check_diverged(c, j, n_steps, y, x1_hat, y_out, x_out, u_out, aux_out, status_out):  # pragma: no cover
    """Whether lane c diverged at sample j (|y| or |x̂1| out of range, or not finite); if so its
    outputs from sample j + 1 on are NaN and its status is STATUS_DIVERGED."""
    if abs(y) < DIVERGED and math.isfinite(x1_hat) and abs(x1_hat) < 1e12:
        return False
    for jj in range(j + 1 if j >= 0 else 0, n_steps):
        y_out[c, jj] = np.nan
        x_out[c, jj] = np.nan
        u_out[c, jj] = np.nan
        aux_out[c, jj] = np.nan
    status_out[c] = STATUS_DIVERGED
    return True


@njit(cache=True)
def _run_lanes(
    plant_kind, plant_params, states,
    lane_tables, work, use_pid, pid_gains, pid_state,
    obs_Phi, obs_Gamma, obs_L, observer_on, input_rate, eq1_set, thresholds,
    u_min, u_max, u0, dt, start, target, n_pre, n_steps, x_op, u_op, pattern, shift_bounds,
    ff_start, ff_target, y_out, x_out, u_out, xhat_out, aux_out, status_out,
):  # pragma: no cover - compiled
    """L candidates (lanes) on one scenario in lockstep: states (L, n), lane_tables (L lists of
    M tables), pid_gains (L, 5), pid_state (L, PID_STATES); outputs y_out/x_out/u_out/aux_out
    (L, N), xhat_out (L, N, po), status_out (L,). Per sample, each live lane's observer and
    controller run in turn (the same operations as one candidate alone), then the plants of
    all lanes step together (the valve: :func:`valve_step_lanes`, vectorised across lanes).
    A lane that diverges is masked from then on: its outputs are NaN, its controller no longer
    runs, and the other lanes go on unchanged (each lane's numbers are its own)."""
    n_l = states.shape[0]
    po = obs_Phi.shape[0]  # observer states (model states, + input disturbance if any)
    pc = eq1_set.shape[1]  # controller states
    pm = pc - 1 if input_rate else pc  # model states
    z = np.zeros(pc)
    x_f = np.zeros(pc)
    u = np.full(n_l, u0 - ff_start)  # the controller's (linear-model) input; the plant gets u + ff
    xhat = np.zeros((n_l, po))
    for c in range(n_l):
        xhat[c] = initial_xhat(po, eq1_set[0], input_rate, start, x_op, u[c], u_op)
    scheduled = thresholds.shape[0] > 0
    tables_now = List()  # each lane's tables of its current model
    for c in range(n_l):
        tables_now.append(lane_tables[c][0])
    m_tables = np.zeros(n_l, dtype=np.int64)
    new = np.zeros(po)
    v_prev = np.zeros(n_l)  # previous input (rate): places an adaptive input set
    adaptive = pattern[0] > 0.0
    alive = np.ones(n_l, dtype=np.bool_)
    n_alive = n_l
    y = np.zeros(n_l)
    u_plant = np.zeros(n_l)
    for c in range(n_l):
        y[c] = plant_position(plant_kind, plant_params, states[c])
    lanes_step = plant_kind == PLANT_VALVE and n_l >= VALVE_LANES_MIN
    lane_work = valve_lane_workspace(n_l if lanes_step else 0)
    for k in range(n_pre + n_steps):
        ref = start if k < n_pre else target
        ff = ff_start if k < n_pre else ff_target
        j = k - n_pre
        for c in range(n_l):
            if not alive[c]:
                continue
            if use_pid:
                u[c] = pid_step(pid_gains[c], pid_state[c], ref, y[c], dt, u_min, u_max)
            else:
                # KEEP IN SYNC with mptsc_decision() (same steps, same order; inlined for speed,
                # see its docstring); tests/hil/bench/test_emulator_equivalence.py guards the bits.
                m = 0
                if scheduled:
                    m = schedule_index(thresholds, ref - x_op, xhat[c, 0] if observer_on else states[c, 0])
                    if m != m_tables[c]:  # fetch another model's tables only on a switch
                        tables_now[c] = lane_tables[c][m]
                        m_tables[c] = m
                tables = tables_now[c]
                for i in range(pc):
                    x_f[i] = (ref - x_op) * eq1_set[m, i]
                for i in range(pm):
                    z[i] = xhat[c, i] if observer_on else states[c, i]
                if input_rate:
                    z[pm] = u[c] - u_op
                    if po > pm:
                        z[pm] += xhat[c, pm]
                        if shift_bounds:
                            tables.x_min[pm] = u_min - ff - u_op + xhat[c, pm]
                            tables.x_max[pm] = u_max - ff - u_op + xhat[c, pm]
                if adaptive:
                    fill_adaptive_inputs(tables.inputs, pattern, v_prev[c])
                idx = select_index(tables, z, x_f, work)
                v = tables.inputs[idx]
                v_prev[c] = v
                if input_rate:
                    u[c] = min(max(u[c] + v * dt, u_min - ff), u_max - ff)
                else:
                    u[c] = v
            u_plant[c] = u[c] + ff
            if j >= 0:
                y_out[c, j] = y[c]
                x_out[c, j] = plant_position(plant_kind, plant_params, states[c])
                u_out[c, j] = u_plant[c]
                aux_out[c, j] = plant_aux(plant_kind, plant_params, states[c])
                for i in range(po):
                    xhat_out[c, j, i] = xhat[c, i]
            # KEEP IN SYNC with observer_update() (inlined for speed; same bit-identity test).
            innovation = (y[c] - x_op) - xhat[c, 0]
            for i in range(po):
                s = obs_Gamma[i] * (u[c] - u_op) + obs_L[i] * innovation
                for mm in range(po):
                    s += obs_Phi[i, mm] * xhat[c, mm]
                new[i] = s
            for i in range(po):
                xhat[c, i] = new[i]
        if lanes_step:  # every lane steps (a masked one too: its numbers are never read)
            valve_step_lanes(plant_params, states, u_plant, y, lane_work)
        else:
            for c in range(n_l):
                if alive[c]:
                    y[c] = plant_step(plant_kind, plant_params, states[c], u_plant[c])
        for c in range(n_l):
            if alive[c] and _check_diverged(c, j, n_steps, y[c], xhat[c, 0], y_out, x_out, u_out,
                                            aux_out, status_out):
                alive[c] = False
                n_alive -= 1
        if n_alive == 0:
            return


@njit(cache=True, error_model="numpy")
def _run_mptsc_lanes(
    plant_params, states, lane_tables, work,
    obs_Phi, obs_Gamma, obs_L, observer_on, input_rate, eq1_set, thresholds,
    u_min, u_max, u0, dt, start, target, n_pre, n_steps, x_op, u_op, pattern, shift_bounds,
    ff_start, ff_target, y_out, x_out, u_out, xhat_out, aux_out, status_out,
):  # pragma: no cover - compiled
    """:func:`_run_lanes` for MPTSC on the valve with the controllers in lanes too: L >=
    VALVE_LANES_MIN candidates on one scenario, every controller and observer quantity stored
    lane last (z, x_f, x̂ of shape (·, L); the tables of each lane's current model in one
    :class:`mptsc.kernel_lanes.LaneTables`), so the MPTSC step (:func:`select_lanes`, with the
    adaptive input set :func:`fill_adaptive_lanes`), the observer and the valve are each one
    loop vectorised across the lanes. Each lane performs the operations of
    :func:`_run_lanes` in their order (the same bits); a lane whose step leaves the lane
    kernel's fast path gets :func:`select_index` on its own tables, as in :func:`_run_lanes`.
    Arguments and outputs as for :func:`_run_lanes` (no PID)."""
    n_l = states.shape[0]
    po = obs_Phi.shape[0]
    pc = eq1_set.shape[1]
    pm = pc - 1 if input_rate else pc
    u = np.full(n_l, u0 - ff_start)
    xhat = np.zeros((po, n_l))
    for c in range(n_l):
        x0 = initial_xhat(po, eq1_set[0], input_rate, start, x_op, u[c], u_op)
        for i in range(po):
            xhat[i, c] = x0[i]
    scheduled = thresholds.shape[0] > 0
    lanes = new_lane_tables(lane_tables[0][0], n_l)
    for c in range(n_l):
        load_lane(lanes, c, lane_tables[c][0])
    lane_work = new_lane_workspace(lanes)
    m_tables = np.zeros(n_l, dtype=np.int64)
    z = np.zeros((pc, n_l))
    x_f = np.zeros((pc, n_l))
    z_c = np.zeros(pc)  # one lane's z, x_f for the one-controller step
    x_f_c = np.zeros(pc)
    index = np.zeros(n_l, dtype=np.int64)
    fallback = np.zeros(n_l, dtype=np.bool_)
    new = np.zeros((po, n_l))
    innovation = np.zeros(n_l)
    v_prev = np.zeros(n_l)
    adaptive = pattern[0] > 0.0
    alive = np.ones(n_l, dtype=np.bool_)
    n_alive = n_l
    y = np.zeros(n_l)
    u_plant = np.zeros(n_l)
    for c in range(n_l):
        y[c] = valve_position(states[c])
    valve_work = valve_lane_workspace(n_l)
    for k in range(n_pre + n_steps):
        ref = start if k < n_pre else target
        ff = ff_start if k < n_pre else ff_target
        j = k - n_pre
        # the controller state and target of every lane (steps of mptsc_decision, in its order)
        for c in range(n_l):
            if not alive[c]:
                continue
            m = 0
            if scheduled:
                m = schedule_index(thresholds, ref - x_op, xhat[0, c] if observer_on else states[c, 0])
                if m != m_tables[c]:  # load another model's tables only on a switch
                    load_lane(lanes, c, lane_tables[c][m])
                    m_tables[c] = m
            for i in range(pc):
                x_f[i, c] = (ref - x_op) * eq1_set[m, i]
            for i in range(pm):
                z[i, c] = xhat[i, c] if observer_on else states[c, i]
            if input_rate:
                z[pm, c] = u[c] - u_op
                if po > pm:
                    z[pm, c] += xhat[pm, c]
                    if shift_bounds:
                        lanes.x_min[pm, c] = u_min - ff - u_op + xhat[pm, c]
                        lanes.x_max[pm, c] = u_max - ff - u_op + xhat[pm, c]
        if adaptive:
            fill_adaptive_lanes(lanes.inputs, pattern, v_prev)
        select_lanes(lanes, z, x_f, lane_work, index, fallback)
        for c in range(n_l):
            if not alive[c]:
                continue
            idx = index[c]
            if fallback[c]:  # the one-controller step on this lane's own tables
                tables = lane_tables[c][m_tables[c]]
                for i in range(pc):
                    z_c[i] = z[i, c]
                    x_f_c[i] = x_f[i, c]
                    tables.x_min[i] = lanes.x_min[i, c]
                    tables.x_max[i] = lanes.x_max[i, c]
                if adaptive:
                    fill_adaptive_inputs(tables.inputs, pattern, v_prev[c])
                idx = select_index(tables, z_c, x_f_c, work)
            v = lanes.inputs[idx, c]
            v_prev[c] = v
            if input_rate:
                u[c] = min(max(u[c] + v * dt, u_min - ff), u_max - ff)
            else:
                u[c] = v
            u_plant[c] = u[c] + ff
            if j >= 0:
                st = states[c]
                y_out[c, j] = y[c]
                x_out[c, j] = valve_position(st)
                u_out[c, j] = u_plant[c]
                aux_out[c, j] = valve_coil_current(st)
                for i in range(po):
                    xhat_out[c, j, i] = xhat[i, c]
        # the observer of every lane (steps of observer_update, in its order)
        for c in range(n_l):
            innovation[c] = (y[c] - x_op) - xhat[0, c]
        for i in range(po):
            g = obs_Gamma[i]
            gain = obs_L[i]
            row = new[i]
            for c in range(n_l):
                row[c] = g * (u[c] - u_op) + gain * innovation[c]
            for mm in range(po):
                a = obs_Phi[i, mm]
                xm = xhat[mm]
                for c in range(n_l):
                    row[c] += a * xm[c]
        for i in range(po):
            for c in range(n_l):
                xhat[i, c] = new[i, c]
        valve_step_lanes(plant_params, states, u_plant, y, valve_work)
        for c in range(n_l):
            if alive[c] and _check_diverged(c, j, n_steps, y[c], xhat[0, c], y_out, x_out, u_out,
                                            aux_out, status_out):
                alive[c] = False
                n_alive -= 1
        if n_alive == 0:
            return


@njit(cache=True)
def run_batch(
    plant_kind, plant_params, states, seeds,
    phi, gamma, factor, gamma_f, inputs, weights, r, zeta, x_min, x_max, bounded, reach,
    use_pid, pid_gains,
    obs_Phi, obs_Gamma, obs_L, observer_on, input_rate, eq1_set, thresholds,
    u_min, u_max, u0, dt, starts, targets, n_pre, n_steps, x_op, u_op, pattern, shift_bounds,
    ff_starts, ff_targets, y_out, x_out, u_out, xhat_out, aux_out, status_out, lanes,
):  # pragma: no cover - compiled
    """All candidates c x scenarios s: plant_params (S, P), states (C, S, n), seeds (C, S),
    tables stacked over C and the local models M (phi (C, M, n_p, pc, pc), ...; eq1_set (M, pc),
    thresholds (M - 1,): the schedule, see :func:`schedule_index`), pid_gains (C, 5), u0 (S,),
    starts/targets (S,), n_steps (S,)
    (outputs padded to the longest: y_out/x_out/u_out (C, S, N), xhat_out (C, S, N, p));
    pattern (5,): the adaptive input set (:mod:`mptsc.adaptive_inputs`; pattern[0] = 0: the
    fixed set ``inputs``), which then rewrites ``inputs`` on every sample; shift_bounds: see
    :func:`mptsc_decision` (rewrites ``x_min``/``x_max``: pass copies); ff_starts, ff_targets (S,):
    the static-map feed-forward at each scenario's start and target (zeros without it).
    ``lanes``: candidates per lane loop on the valve: :func:`_run_mptsc_lanes` for MPTSC with at
    least VALVE_LANES_MIN of them, else :func:`_run_lanes` (the linear plant draws its noise
    from numba's generator, seeded per candidate and scenario, so it runs one lane)."""
    n_c = states.shape[0]
    n_s = states.shape[1]
    n_m = phi.shape[1]
    n_lane = max(1, lanes) if plant_kind == PLANT_VALVE else 1
    for c0 in range(0, n_c, n_lane):
        c1 = min(c0 + n_lane, n_c)
        lane_tables = List()
        for c in range(c0, c1):
            tables_set = List()
            for m in range(n_m):
                tables_set.append(ControllerTables(
                    phi[c, m], gamma[c, m], factor[c, m], gamma_f[c, m], inputs, weights[c, m], r, zeta[c],
                    x_min, x_max, bounded, reach[c, m],
                ))
            lane_tables.append(tables_set)
        work = new_workspace(lane_tables[0][0])
        controller_lanes = plant_kind == PLANT_VALVE and not use_pid and c1 - c0 >= VALVE_LANES_MIN
        for s in range(n_s):
            np.random.seed(seeds[c0, s])
            pstate = np.zeros((c1 - c0, PID_STATES))
            pstate[:, 0] = u0[s]  # bumpless: the integrator holds the start input
            lane_states = np.ascontiguousarray(states[c0:c1, s])
            if controller_lanes:
                _run_mptsc_lanes(
                    plant_params[s], lane_states, lane_tables, work,
                    obs_Phi, obs_Gamma, obs_L, observer_on, input_rate, eq1_set, thresholds,
                    u_min, u_max, u0[s], dt, starts[s], targets[s], n_pre, n_steps[s], x_op, u_op, pattern,
                    shift_bounds, ff_starts[s], ff_targets[s], y_out[c0:c1, s], x_out[c0:c1, s],
                    u_out[c0:c1, s], xhat_out[c0:c1, s], aux_out[c0:c1, s], status_out[c0:c1, s],
                )
                states[c0:c1, s] = lane_states
                continue
            _run_lanes(
                plant_kind, plant_params[s], lane_states,
                lane_tables, work, use_pid, pid_gains[c0:c1], pstate,
                obs_Phi, obs_Gamma, obs_L, observer_on, input_rate, eq1_set, thresholds,
                u_min, u_max, u0[s], dt, starts[s], targets[s], n_pre, n_steps[s], x_op, u_op, pattern,
                shift_bounds, ff_starts[s], ff_targets[s], y_out[c0:c1, s], x_out[c0:c1, s], u_out[c0:c1, s],
                xhat_out[c0:c1, s], aux_out[c0:c1, s], status_out[c0:c1, s],
            )
            states[c0:c1, s] = lane_states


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
    kind: str  # "mptsc" | "pid"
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
        ff_x=ff_x, ff_u=ff_u, ramp_points=c.ramp_points_per_model(len(ctrl_models)),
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
) -> BatchResult:
    """Run every candidate (``params``: list of dicts) on every scenario in one compiled call,
    ``lanes`` candidates in lockstep on the valve (1: one by one; the results are the same bits)."""
    n_c = len(params)
    n_s = len(starts)
    dt = setup.dt
    n_steps = np.array([int(round(d / dt)) for d in durations], dtype=np.int64)
    n_max = int(n_steps.max())
    n_pre = int(round(pre_roll_s / dt))
    p = setup.obs_Phi.shape[0]
    tables = stack_tables(setup, params)
    pid_gains = np.zeros((n_c, 5))
    if setup.kind == "pid":
        for i, prm in enumerate(params):
            pid_gains[i] = [prm["kp"], prm["ki"], prm["kd"], prm["kp_far"], prm["e_knee"]]
    y = np.full((n_c, n_s, n_max), np.nan)
    x = np.full((n_c, n_s, n_max), np.nan)
    u = np.full((n_c, n_s, n_max), np.nan)
    xhat = np.full((n_c, n_s, n_max, p), np.nan)
    aux = np.full((n_c, n_s, n_max), np.nan)
    status = np.zeros((n_c, n_s), dtype=np.int64)
    run_batch(
        setup.plant_kind, np.ascontiguousarray(plant_params, dtype=np.float64),
        np.ascontiguousarray(states, dtype=np.float64), np.ascontiguousarray(seeds, dtype=np.int64),
        tables["phi"], tables["gamma"], tables["factor"], tables["gamma_f"], setup.inputs.copy(),
        tables["weights"], float(setup.r), tables["zeta"], setup.x_min.copy(), setup.x_max.copy(),
        tables["bounded"], tables["reach"],
        setup.kind == "pid", pid_gains,
        setup.obs_Phi, setup.obs_Gamma, setup.obs_L, bool(setup.observer_on), bool(setup.input_rate),
        setup.eq1_set, setup.thresholds, float(setup.u_min), float(setup.u_max), np.asarray(u0, float), dt,
        np.asarray(starts, float), np.asarray(targets, float), n_pre, n_steps, setup.x_op, setup.u_op,
        setup.pattern, bool(setup.shift_bounds), feedforward(setup, np.asarray(starts, float)),
        feedforward(setup, np.asarray(targets, float)), y, x, u, xhat, aux, status, int(lanes),
    )
    return BatchResult(y=y, x=x, u=u, xhat=xhat, aux=aux, status=status, n_steps=n_steps, dt=dt)


def controller_inputs(
    setup: LoopSetup, xhat: np.ndarray, u: np.ndarray, u0: float, target: float, n_pre: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (z, x_f) the MPTSC saw at each recorded sample of one run, rebuilt from the
    recording exactly as :func:`_run_lanes` forms them; for the float32 export check.

    Args: xhat (N, po) and u (N,) of one candidate and scenario (``BatchResult``), u0 the
    input before the first sample, target the reference in position units, n_pre the pre-roll
    samples (then the first sample is dropped: its previous input is not recorded).
    Returns (z (n, pc), x_f (n, pc), sample indices (n,)); only for observer-fed MPTSC loops
    without feed-forward. With local models, x_f is the scheduled model's target
    (:func:`scheduled_models`).
    """
    if setup.kind != "mptsc" or not setup.observer_on:
        raise ValueError("controller: the export check needs an MPTSC loop with an observer")
    if setup.ff_x.size:
        raise ValueError("controller.static_map_feedforward: the replay covers the loop without feed-forward")
    pc = setup.eq1.shape[0]
    pm = pc - 1 if setup.input_rate else pc
    n = u.shape[0]
    samples = np.arange(1 if n_pre > 0 else 0, n)
    z = np.zeros((samples.size, pc))
    z[:, :pm] = xhat[samples, :pm]
    if setup.input_rate:
        previous = np.concatenate([[u0], u[:-1]])[samples]
        z[:, pm] = previous - setup.u_op
        if xhat.shape[1] > pm:
            z[:, pm] += xhat[samples, pm]
    models = scheduled_models(setup, xhat[samples, 0], target)
    x_f = (target - setup.x_op) * setup.eq1_set[models]
    return z, x_f, samples


def scheduled_models(setup: LoopSetup, x1_hat: np.ndarray, target: float) -> np.ndarray:
    """The local model (int64 (n,)) that served each sample with observer estimate x̂1
    *x1_hat* (n,) [deviation from x_op, % stroke] and reference *target* [% stroke]: the rule
    of :func:`schedule_index` (all zeros for a single model)."""
    remaining = np.abs((target - setup.x_op) - np.asarray(x1_hat, float))
    return np.sum(remaining[:, None] >= setup.thresholds[None, :], axis=1).astype(np.int64)
