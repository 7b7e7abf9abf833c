"""The closed loop of :mod:`tuning.sim.closed_loop` cut into slices, for the bench emulator.

``tuning.sim.closed_loop._run_lanes`` runs a whole scenario in one compiled call, so a bench could
not react to ABORT or its watchdog while it runs. :func:`run_slice` runs the same per-sample
steps (``tuning.sim.closed_loop.mptsc_decision`` and ``observer_update``, then the plant step)
for samples ``k0 .. k1-1`` and keeps the loop state between calls
in small arrays (``xhat``, ``carry = [u, y, v_prev]``), so a run cut into slices is bit-identical to
the one-call simulation. It also checks the bench's position and coil-current limits on
every sample (``tests/hil/bench/test_emulator_equivalence.py`` checks the bit identity).

The plant is the valve, called directly (``plant_models.valve.valve_step``, ``valve_position``,
``valve_coil_current`` - the functions tuning's valve plant wraps); passing the plant as
first-class functions, as tuning does, breaks numba's on-disk cache once the cache index holds
more than one specialisation ("underlying object has vanished").

Units: positions and u in % (stroke / command), coil current in A, dt in s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from plant_models.valve import valve_coil_current, valve_position, valve_step
from tuning.sim.closed_loop import (  # the shared per-sample pieces
    mptsc_decision,
    observer_update,
)

#: |y| above which the run counts as diverged (same as tuning.sim.closed_loop.DIVERGED)
DIVERGED = 1e6

SLICE_RUNNING = 0  # slice done, experiment continues (or finished when k1 == n_pre + n_steps)
SLICE_DIVERGED = 1
SLICE_POSITION_LIMIT = 2
SLICE_CURRENT_LIMIT = 3


@njit(cache=True, inline="always")
def record_and_check(j, ref, x_now, u_plant, a_now, xref_out, x_out, u_out, aux_out, pos_limit,
                     cur_limit):  # pragma: no cover - compiled
    """Record sample ``j`` (if j >= 0: x_ref, position, applied input, coil current) and check
    the bench's limits on it: ``SLICE_RUNNING``, or the limit it hit (position first)."""
    if j >= 0:
        xref_out[j] = ref
        x_out[j] = x_now
        u_out[j] = u_plant
        aux_out[j] = a_now
    if not (abs(x_now) <= pos_limit):
        return SLICE_POSITION_LIMIT
    if not (abs(a_now) <= cur_limit):
        return SLICE_CURRENT_LIMIT
    return SLICE_RUNNING


@njit(cache=True, inline="always")
def end_slice(carry, info, u, y, k_next, n_pre, code):  # pragma: no cover - compiled
    """Keep the loop state for the next slice (``carry = [u, y, v_prev]``; v_prev is updated in
    place), ``info = [k_next, recorded samples]``, and return ``code``."""
    carry[0] = u
    carry[1] = y
    info[0] = k_next
    info[1] = max(k_next - n_pre, 0)
    return code


@njit(cache=True)
def run_slice(
    plant_params, state, tables, work,
    obs_Phi, obs_Gamma, obs_L, observer_on, input_rate, eq1_set, thresholds,
    u_min, u_max, dt, start, target, n_pre, k0, k1, x_op, u_op, pattern, shift_bounds,
    ff_start, ff_target, xhat, carry, xref_out, x_out, u_out, aux_out, pos_limit, cur_limit, info,
):  # pragma: no cover - compiled
    """Samples k0..k1-1 of one MPTSC experiment (see module doc); ``tables``: the typed list of
    the local models' tables, ``eq1_set`` (M, pc) and ``thresholds`` (M - 1,) their schedule;
    ``ff_start``/``ff_target`` the static-map feed-forward (``carry[0]`` is the controller's u,
    the valve gets and the record holds u + ff).

    Recorded sample ``j = k - n_pre`` (j >= 0) gets x_ref, true x1, u and the coil current.
    Returns a ``SLICE_*`` code; ``info[0]`` = number of loop samples done (k of the next one),
    ``info[1]`` = number of recorded samples. A limit hit ends the slice after recording the
    offending sample.
    """
    po = obs_Phi.shape[0]  # observer states (model states, + input disturbance if any)
    pc = eq1_set.shape[1]  # controller states
    z = np.zeros(pc)
    x_f = np.zeros(pc)
    new = np.zeros(po)
    v_prev = carry[2:3]  # a view: mptsc_decision updates carry[2] in place
    u = carry[0]
    y = carry[1]
    for k in range(k0, k1):
        ref = start if k < n_pre else target
        ff = ff_start if k < n_pre else ff_target
        u = mptsc_decision(tables, work, z, x_f, xhat, state, u, ref, eq1_set, thresholds, x_op, u_op,
                           observer_on, input_rate, u_min, u_max, dt, pattern, v_prev,
                           shift_bounds, ff)
        u_plant = u + ff
        j = k - n_pre
        code = record_and_check(j, ref, valve_position(state), u_plant, valve_coil_current(state),
                                xref_out, x_out, u_out, aux_out, pos_limit, cur_limit)
        if code != SLICE_RUNNING:
            return end_slice(carry, info, u, y, k + 1, n_pre, code)
        observer_update(xhat, new, obs_Phi, obs_Gamma, obs_L, y, u, x_op, u_op)
        y = valve_step(plant_params, state, u_plant)
        if not (abs(y) < DIVERGED) or not math.isfinite(xhat[0]) or not (abs(xhat[0]) < 1e12):
            return end_slice(carry, info, u, y, k + 1, n_pre, SLICE_DIVERGED)
    return end_slice(carry, info, u, y, k1, n_pre, SLICE_RUNNING)


@njit(cache=True)
def run_safe(plant_params, state, n, x_out, aux_out):  # pragma: no cover
    """n samples of the plant with the safe state already commanded (u irrelevant: 0).
    Fills x_out/aux_out (n,) with true x1 [%] and coil current [A]."""
    for k in range(n):
        valve_step(plant_params, state, 0.0)
        x_out[k] = valve_position(state)
        aux_out[k] = valve_coil_current(state)
