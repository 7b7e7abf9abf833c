"""The shipped MPTSC loop's constants, the options it carries and its per-sample pieces.

The controller that is tuned, exported and run on the benches is more than the trajectory-set
step of :mod:`mptsc.kernel`: around the step, per sample k (dt = one control sample)::

    m   = schedule_index(thresholds, x_ref − x_op, x̂₁)         the local model that serves
    x_f = (x_ref − x_op) target[m]                            its target (pc,)
    z   = [x̂ (or x), u − u_op + d̂]  (input-rate) or x̂         the controller state (pc,)
    [lo, hi] of z's input entry = [u_min, u_max] − ff − u_op + d̂   (moved bounds, if on)
    v   = inputs[select_index(tables[m], z, x_f)]              (adaptive set: placed at v_prev)
    u   = clip(u + v dt, u_min − ff, u_max − ff)  (input-rate; direct form: u = v)
    x̂  ← Φ x̂ + Γ (u − u_op) + L ((y − x_op) − x̂₁)             observer, predictor form

(ff: the static-map feed-forward of this sample's reference; the plant gets u + ff.)

This module holds what every implementation of that loop shares: :class:`LoopConstants` (the
numba-passable named tuple of everything fixed for a job), :data:`LOOP_OPTIONS` (the config
options the loop carries: the simulation runs them, the export and the C bench carry them), and
the per-sample pieces as small inlined numba functions (scalars in, scalars out), so the one
compiled loop (:mod:`tuning.sim.mptsc_loop`) and any other user perform the same operations in
the same order. The loop over the plant lives in ``tuning.sim`` (this core knows no plant).

Units: positions in % stroke, inputs in %, dt in s.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = [
    "LOOP_OPTIONS",
    "LoopConstants",
    "bounds_moved",
    "input_entry",
    "integrate",
    "model_states",
    "observe_lanes",
    "observer_start",
    "schedule_index",
    "start_estimate",
    "state_entry",
    "target_entry",
]

#: the config options of each section whose every value the shipped loop carries: the simulation
#: runs them, the C-header export and the C bench carry them (any other option of these
#: sections must keep its default to be exported or built into a C bench)
LOOP_OPTIONS: MappingProxyType[str, frozenset[str]] = MappingProxyType({
    "controller": frozenset({"kind", "input_rate", "n_u", "n_points", "u_min", "u_max", "v_min", "v_max", "r",
                             "q_diag", "prediction", "input_set", "n_fine", "fine_step", "fine_grid",
                             "fine_ratio", "ramp_points", "bound_applied_input"}),
    # the observer gain is computed on the host (Luenberger or Kalman): any of its options
    "observer": frozenset({"enabled", "speed", "disturbance", "kind", "disturbance_speed", "measurement_std",
                           "input_noise_std", "disturbance_noise_std"}),
    "model": frozenset({"source"}),
})


class LoopConstants(NamedTuple):
    """Everything fixed for one job of the loop (float64 arrays, C-contiguous).

    Attributes:
        obs_phi (po, po), obs_gamma (po,), obs_L (po,): predictor-form observer (Luenberger or
            steady-state Kalman gain); po = the model's states, + 1 with a disturbance state.
        target (M, pc): the unit-step target direction of each local model (x_f = (x_ref −
            x_op) target[m]); pc = controller states (model states, + the input if input-rate).
        thresholds (M − 1,): ascending schedule thresholds of |x_ref − x̂₁| [% stroke].
        pattern (5,): the adaptive input set ``[n_coarse, δ, lo, hi, ρ]``
            (:mod:`mptsc.adaptive_inputs`); pattern[0] = 0: the fixed set.
        x_op [%], u_op [%]: the operating point of the models (deviation form).
        u_min, u_max [%]: bounds of the applied input; dt [s]: the sample time.
        input_rate: the step chooses v = du/dt; observer_on: the controller sees x̂ (else the
            plant state); shift_bounds: the input entry's bounds move with the disturbance
            estimate, so they bound the applied input.
        position_limit [% stroke], current_limit [A]: a bench's limits, checked on every
            sample (inf: none, as in simulation).
    """

    obs_phi: np.ndarray
    obs_gamma: np.ndarray
    obs_L: np.ndarray
    target: np.ndarray
    thresholds: np.ndarray
    pattern: np.ndarray
    x_op: float
    u_op: float
    u_min: float
    u_max: float
    dt: float
    input_rate: bool
    observer_on: bool
    shift_bounds: bool
    position_limit: float
    current_limit: float


@njit(cache=True, inline="always")
def model_states(const):  # pragma: no cover - compiled
    """pm: the model's states among the controller's pc (pc − 1 in input-rate form)."""
    pc = const.target.shape[1]
    return pc - 1 if const.input_rate else pc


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


# The per-sample pieces take scalars (and the loop's arrays), not the constants tuple: a hot
# loop hoists the tuple's array fields once, as each access of one counts a reference that
# numba's pruning does not always remove (measured: 3x the reference counting in the loop).


@njit(cache=True, inline="always")
def target_entry(ref, x_op, direction):  # pragma: no cover - compiled
    """One entry of the target x_f for the reference *ref* [% stroke]: (ref − x_op) times the
    scheduled model's target direction entry."""
    return (ref - x_op) * direction


@njit(cache=True, inline="always")
def state_entry(observer_on, xhat_i, plant_i):  # pragma: no cover - compiled
    """Model-state entry of z: the estimate x̂_i, or the plant's state x_i without observer."""
    return xhat_i if observer_on else plant_i


@njit(cache=True, inline="always")
def input_entry(u, u_op, d, disturbance):  # pragma: no cover - compiled
    """The input entry of the input-rate state z: u − u_op (+ the disturbance estimate d)."""
    z = u - u_op
    if disturbance:
        z += d
    return z


@njit(cache=True, inline="always")
def bounds_moved(u_min, u_max, u_op, ff, d):  # pragma: no cover - compiled
    """(lower, upper) of z's input entry when the bounds bound the applied input: the input
    bounds less the feed-forward ff and u_op, moved by the disturbance estimate d."""
    return u_min - ff - u_op + d, u_max - ff - u_op + d


@njit(cache=True, inline="always")
def integrate(input_rate, u, v, dt, u_min, u_max, ff):  # pragma: no cover - compiled
    """The controller's new input from the chosen v: input-rate u + v dt clipped to the bounds
    less ff (the plant gets u + ff); direct form: v."""
    if input_rate:
        return min(max(u + v * dt, u_min - ff), u_max - ff)
    return v


@njit(cache=True, inline="always")
def observer_start(gamma_i, gain_i, u, u_op, innovation):  # pragma: no cover - compiled
    """Row i of the observer update before its Φ x̂ terms: Γ_i (u − u_op) + L_i innovation
    (innovation = (y − x_op) − x̂₁); the caller adds Φ_im x̂_m for m = 0 .. po − 1 in order."""
    return gamma_i * (u - u_op) + gain_i * innovation


@njit(cache=True, inline="always")
def start_estimate(const, i, start, u0):  # pragma: no cover - compiled
    """Entry i of the observer's start state: the model equilibrium at position *start* (and,
    with an input-disturbance state, the disturbance that explains the start input *u0*)."""
    pm = model_states(const)
    if i < pm:
        return (start - const.x_op) * const.target[0, i]
    if const.input_rate:
        return (start - const.x_op) * const.target[0, pm] - (u0 - const.u_op)
    return 0.0


@njit(cache=True, inline="always")
def observe_lanes(phi, gamma, gain, x_op, u_op, xhat, new, innovation, y, u):  # pragma: no cover - compiled
    """The observer update of L lanes at once, lane last: x̂ (po, L) ← Φ x̂ + Γ (u − u_op) +
    L ((y − x_op) − x̂₁) with Φ = *phi* (po, po), Γ = *gamma*, L = *gain* (po,) (the loop
    constants' ``obs_*``), y, u (L,) the measured position and the controller's input;
    *new* (po, L) and *innovation* (L,) are scratch. Each lane's row is
    :func:`observer_start` plus Φ_im x̂_m for m in order (the same operations for 1 lane)."""
    po = xhat.shape[0]
    n_l = xhat.shape[1]
    for c in range(n_l):
        innovation[c] = (y[c] - x_op) - xhat[0, c]
    for i in range(po):
        for c in range(n_l):
            new[i, c] = observer_start(gamma[i], gain[i], u[c], u_op, innovation[c])
        for m in range(po):
            a = phi[i, m]
            for c in range(n_l):
                new[i, c] += a * xhat[m, c]
    for i in range(po):
        for c in range(n_l):
            xhat[i, c] = new[i, c]
