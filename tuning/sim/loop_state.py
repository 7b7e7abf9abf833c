"""What the compiled closed loops carry between samples and between slices, and what they record.

A run is L lanes (candidates advanced in lockstep, 1 included) of one scenario. The loops of
:mod:`tuning.sim.mptsc_loop` and :mod:`tuning.sim.pid_loop` take

* :class:`RunSlot` - which run of a batch this is (its scenario row and first candidate row in
  the batch-shaped record) and the scenario's scalars;
* :class:`LoopState` - everything that changes from sample to sample (plant states, observer
  estimate, input, measured position, previous input (rate), current local model, which lanes
  still run, the next sample), so a run can be cut into slices (the bench emulators) with the
  same bits as one call over the whole scenario (the simulation);
* :class:`LoopRecord` - the batch-shaped outputs (candidate, scenario, sample), optionally with
  what the controller saw at every sample (z, x_f, the local model, the previous input (rate)).

The inlined pieces here (the bench's limits, divergence, the plants' step; the record of the PID
loop - the MPTSC loop writes its record from arrays it hoisted, see :mod:`mptsc.loop` on why) are
the parts the loops share. Units: positions and inputs in %, coil current in A.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from mptsc.loop import start_estimate
from plant_models.valve_lanes import valve_step_lanes
from tuning.sim.plant_steps import PLANT_VALVE, plant_position, plant_step

__all__ = ["DIVERGED", "STATUS_CURRENT_LIMIT", "STATUS_DIVERGED", "STATUS_OK", "STATUS_POSITION_LIMIT",
           "VALVE_LANES_MIN", "LoopRecord", "LoopState", "RunSlot", "limit_hit", "mark_diverged", "new_record",
           "record_samples", "start_state", "step_plants", "stop_diverged"]

#: |y| above which a run counts as diverged (position units)
DIVERGED = 1e6

STATUS_OK = 0
STATUS_DIVERGED = 1
#: a bench's limit hit (the sample that hit it is recorded, the lane stops there)
STATUS_POSITION_LIMIT = 2
STATUS_CURRENT_LIMIT = 3

#: fewest lanes for which the lane kernels (the controller step :func:`mptsc.kernel_lanes.select_lanes`,
#: the valve's :mod:`plant_models.valve_lanes`) are used; below it the lanes step one by one
#: (the vector loops do not pay for 1 to 3 lanes)
VALVE_LANES_MIN = 4


class RunSlot(NamedTuple):
    """One run of a batch: ``scenario`` (its row s in the plant parameters and the record),
    ``first`` (the record row of lane 0: lanes c are candidates first + c), the reference
    before (``start``) and after the step (``target``) [% stroke], the static-map
    feed-forward at each (``ff_start``, ``ff_target``, 0 without it) [%], the pre-roll samples
    ``n_pre`` (not recorded) and the recorded samples ``n_steps``."""

    scenario: int
    first: int
    start: float
    target: float
    ff_start: float
    ff_target: float
    n_pre: int
    n_steps: int


class LoopState(NamedTuple):
    """The state of L lanes between samples (all arrays changed in place).

    x (L, n): plant states; xhat (po, L): observer estimates, lane last; u (L,): the
    controller's input (the plant gets u + ff); y (L,): the position measured for the next
    sample; v_prev (L,): the previous input (rate), where an adaptive set is placed; model
    (L,) int64: each lane's current local model; alive (L,) bool: lanes still running; k (1,)
    int64: the next loop sample (pre-roll included).
    """

    x: np.ndarray
    xhat: np.ndarray
    u: np.ndarray
    y: np.ndarray
    v_prev: np.ndarray
    model: np.ndarray
    alive: np.ndarray
    k: np.ndarray


class LoopRecord(NamedTuple):
    """Batch-shaped outputs for C candidates x S scenarios x N samples (NaN where not run).

    y (C, S, N): measured position; x (C, S, N): true position; u (C, S, N): applied input;
    aux (C, S, N): the plant's extra signal (valve: coil current [A]); xhat (C, S, N, po);
    status (C, S) int64 (``STATUS_*``). What the controller saw (N_z = N to record it, 0 not):
    z, x_f (C, S, N_z, pc) its state and target, model (C, S, N_z) int64 the local model,
    v_prev (C, S, N_z) the previous input (rate) the adaptive set was placed at.
    """

    y: np.ndarray
    x: np.ndarray
    u: np.ndarray
    aux: np.ndarray
    xhat: np.ndarray
    status: np.ndarray
    z: np.ndarray
    x_f: np.ndarray
    model: np.ndarray
    v_prev: np.ndarray


def new_record(n_c: int, n_s: int, n_max: int, po: int, pc: int, controller: bool = False) -> LoopRecord:
    """A record for *n_c* candidates x *n_s* scenarios x *n_max* samples, observer states *po*,
    controller states *pc*; *controller*: also what the controller saw."""
    n_z = n_max if controller else 0
    return LoopRecord(
        y=np.full((n_c, n_s, n_max), np.nan), x=np.full((n_c, n_s, n_max), np.nan),
        u=np.full((n_c, n_s, n_max), np.nan), aux=np.full((n_c, n_s, n_max), np.nan),
        xhat=np.full((n_c, n_s, n_max, po), np.nan), status=np.zeros((n_c, n_s), dtype=np.int64),
        z=np.full((n_c, n_s, n_z, pc), np.nan), x_f=np.full((n_c, n_s, n_z, pc), np.nan),
        model=np.zeros((n_c, n_s, n_z), dtype=np.int64), v_prev=np.full((n_c, n_s, n_z), np.nan),
    )


@njit(cache=True)
def start_state(plant_kind, plant_params, x0, const, run, u0):  # pragma: no cover - compiled
    """The loop state at the start of a run: plant states x0 (L, n) C-contiguous (the state
    itself: the loop steps it in place), the start input u0 (L,) [%] (the controller's input
    is u0 − ff_start), the observer at the model equilibrium of the start
    (:func:`mptsc.loop.start_estimate`)."""
    n_l = x0.shape[0]
    po = const.obs_phi.shape[0]
    x = x0
    u = np.empty(n_l)
    y = np.empty(n_l)
    xhat = np.zeros((po, n_l))
    for c in range(n_l):
        u[c] = u0[c] - run.ff_start
        for i in range(po):
            xhat[i, c] = start_estimate(const, i, run.start, u[c])
        y[c] = plant_position(plant_kind, plant_params, x[c])
    return LoopState(x, xhat, u, y, np.zeros(n_l), np.zeros(n_l, dtype=np.int64), np.ones(n_l, dtype=np.bool_),
                     np.zeros(1, dtype=np.int64))


@njit(cache=True, inline="always")
def record_samples(rec, run, j, y, x_true, u_plant, aux, xhat, alive):  # pragma: no cover - compiled
    """Record sample j (if j >= 0) of every running lane c: measured and true position y[c],
    x_true[c], applied input u_plant[c], the plant's extra signal aux[c] and the observer
    estimate xhat[:, c] (po, L)."""
    if j < 0:
        return
    s = run.scenario
    r_y, r_x, r_u, r_aux, r_xhat = rec.y, rec.x, rec.u, rec.aux, rec.xhat
    for c in range(y.shape[0]):
        if not alive[c]:
            continue
        row = run.first + c
        r_y[row, s, j] = y[c]
        r_x[row, s, j] = x_true[c]
        r_u[row, s, j] = u_plant[c]
        r_aux[row, s, j] = aux[c]
        for i in range(xhat.shape[0]):
            r_xhat[row, s, j, i] = xhat[i, c]


@njit(cache=True, inline="always")
def limit_hit(position_limit, current_limit, plant_kind, x_true, y, aux):  # pragma: no cover - compiled
    """The bench limit this sample hits (``STATUS_OK``: none): the position it measures (valve:
    the true one; the linear model: the measured one, as the C bench's sim port), position first;
    a non-finite value hits a finite limit. An infinite limit (simulation) is never checked."""
    position = x_true if plant_kind == PLANT_VALVE else y
    if position_limit < math.inf and not (abs(position) <= position_limit):
        return STATUS_POSITION_LIMIT
    if current_limit < math.inf and not (abs(aux) <= current_limit):
        return STATUS_CURRENT_LIMIT
    return STATUS_OK


@njit(cache=True, inline="always")
def step_plants(plant_kind, plant_params, noise, x, y, alive, u_plant, k, lanes,
                valve_work):  # pragma: no cover - compiled
    """Step every running lane's plant x[c] (n,) with its applied input u_plant[c] and measure
    y[c]; *lanes*: all lanes at once with the valve's lane step (a stopped lane steps too: its
    numbers are never read); the linear plant's pre-drawn noise (L, K) is added to y."""
    if lanes:
        valve_step_lanes(plant_params, x, u_plant, y, valve_work)
    else:
        for c in range(y.shape[0]):
            if alive[c]:
                y[c] = plant_step(plant_kind, plant_params, x[c], u_plant[c])
    if noise.shape[1] > 0:
        for c in range(y.shape[0]):
            if alive[c]:
                y[c] += noise[c, k]


@njit(cache=True, inline="always")
def stop_diverged(rec, run, xhat, y, alive, j):  # pragma: no cover - compiled
    """Stop every running lane whose measured position y[c] or estimate x̂₁ left the finite
    range (:func:`mark_diverged`). Returns the lanes stopped."""
    stopped = 0
    for c in range(y.shape[0]):
        if not alive[c]:
            continue
        x1_hat = xhat[0, c]
        if abs(y[c]) < DIVERGED and math.isfinite(x1_hat) and abs(x1_hat) < 1e12:
            continue
        mark_diverged(rec, run, c, j)
        alive[c] = False
        stopped += 1
    return stopped


@njit(cache=True)
def mark_diverged(rec, run, c, j):  # pragma: no cover - compiled
    """Lane c diverged at sample j: its outputs from sample j + 1 on are NaN, its status
    ``STATUS_DIVERGED`` (a call of its own: the loop touches the record's arrays only here)."""
    row = run.first + c
    s = run.scenario
    for jj in range(j + 1 if j >= 0 else 0, run.n_steps):
        rec.y[row, s, jj] = np.nan
        rec.x[row, s, jj] = np.nan
        rec.u[row, s, jj] = np.nan
        rec.aux[row, s, jj] = np.nan
    rec.status[row, s] = STATUS_DIVERGED
