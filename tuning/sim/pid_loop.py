"""The compiled closed loop of the PID baseline (:mod:`tuning.sim.pid`) for L lanes.

The same run, state and record as the MPTSC loop (:mod:`tuning.sim.loop_state`): per sample,
each running lane's PID output from its measured position, the record, then the observer
(estimates recorded for comparison, not used by the PID), the plants and divergence.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mptsc.loop import observe_lanes
from plant_models.valve_lanes import valve_lane_workspace
from tuning.sim.loop_state import VALVE_LANES_MIN, record_samples, step_plants, stop_diverged
from tuning.sim.pid import pid_step
from tuning.sim.plant_steps import PLANT_VALVE, plant_aux, plant_position

__all__ = ["run_pid"]


@njit(cache=True)
def run_pid(plant_kind, plant_params, noise, const, gains, pid_state, state, run, rec):  # pragma: no cover
    """The whole run (pre-roll and steps) of L PID lanes: gains (L, 5), pid_state (L, 4) (both
    per lane, :func:`tuning.sim.pid.pid_step`); other arguments as
    :func:`tuning.sim.mptsc_loop.run_mptsc`."""
    n_l = state.x.shape[0]
    po = const.obs_phi.shape[0]
    x, u, y, alive, xhat = state.x, state.u, state.y, state.alive, state.xhat
    dt, u_min, u_max = const.dt, const.u_min, const.u_max
    new = np.zeros((po, n_l))
    innovation = np.zeros(n_l)
    u_plant = np.zeros(n_l)
    x_now = np.zeros(n_l)
    aux_now = np.zeros(n_l)
    lanes_plant = plant_kind == PLANT_VALVE and n_l >= VALVE_LANES_MIN
    valve_work = valve_lane_workspace(n_l if lanes_plant else 0)
    n_alive = n_l
    for k in range(run.n_pre + run.n_steps):
        ref = run.start if k < run.n_pre else run.target
        ff = run.ff_start if k < run.n_pre else run.ff_target
        j = k - run.n_pre
        for c in range(n_l):
            if not alive[c]:
                continue
            u[c] = pid_step(gains[c], pid_state[c], ref, y[c], dt, u_min, u_max)
            u_plant[c] = u[c] + ff
            x_now[c] = plant_position(plant_kind, plant_params, x[c])
            aux_now[c] = plant_aux(plant_kind, plant_params, x[c])
        record_samples(rec, run, j, y, x_now, u_plant, aux_now, xhat, alive)
        observe_lanes(const.obs_phi, const.obs_gamma, const.obs_L, const.x_op, const.u_op, xhat, new, innovation, y,
                      u)
        step_plants(plant_kind, plant_params, noise, x, y, alive, u_plant, k, lanes_plant, valve_work)
        n_alive -= stop_diverged(rec, run, xhat, y, alive, j)
        if n_alive == 0:
            break
    state.k[0] = run.n_pre + run.n_steps
