"""The plants of the compiled loops, chosen by an integer kind (numba).

* :data:`PLANT_LINEAR` - exact ZOH of a linear model x' = A x + B (u − u_off), measured
  position y = x_off + x₁ (+ the sensor noise the loop adds from a pre-drawn stream,
  :func:`draw_noise`); parameter vector :func:`linear_params`.
* :data:`PLANT_VALVE` - ``plant_models.valve.valve_step``: one call = one 10 kHz sample with its
  RK4 substeps (its sensor noise is part of its state).

Every function takes (kind, params, state, ...): ``params`` the plant's parameter vector,
``state`` its state vector (changed in place by a step). Units: positions and inputs in %.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mptsc.discretize import zoh
from plant_models.valve import valve_coil_current, valve_position, valve_step

__all__ = ["LINEAR_NOISE_INDEX", "PLANT_LINEAR", "PLANT_VALVE", "draw_noise", "linear_params", "linear_step",
           "plant_aux", "plant_hold", "plant_position", "plant_step"]

PLANT_LINEAR = 0
PLANT_VALVE = 1

#: index of the sensor-noise standard deviation in :func:`linear_params`' vector
LINEAR_NOISE_INDEX = 1


def linear_params(A: np.ndarray, B: np.ndarray, dt: float, noise_std: float, x_off: float = 0.0,
                  u_off: float = 0.0) -> np.ndarray:
    """Parameter vector [p, noise_std, Φ (p·p, row-major), Γ (p), x_off, u_off] of
    :func:`linear_step` for the ZOH of x' = A x + B (u − u_off) at sample time *dt* [s]; the
    measured position is x_off + x₁ (the loop adds the sensor noise of std *noise_std*)."""
    Phi, Gamma = zoh(np.asarray(A, float), np.asarray(B, float).reshape(-1), dt)
    p = Phi.shape[0]
    return np.concatenate([[float(p), float(noise_std)], Phi.reshape(-1), Gamma, [float(x_off), float(u_off)]])


@njit(cache=True)
def linear_step(params, state, u):  # pragma: no cover - compiled
    """One sample of the linear plant with input *u* held: state (p,) in place; returns the
    noise-free measured position x_off + x₁."""
    p = int(params[0])
    u_off = params[3 + p * p + p]
    new = np.empty(p)
    for i in range(p):
        s = params[2 + p * p + i] * (u - u_off)
        for k in range(p):
            s += params[2 + i * p + k] * state[k]
        new[i] = s
    for i in range(p):
        state[i] = new[i]
    return params[2 + p * p + p] + state[0]


@njit(cache=True)
def plant_step(kind, params, state, u):  # pragma: no cover - compiled
    """One sample with input *u* [%]: the position measured after it (without the pre-drawn
    noise of the linear plant)."""
    if kind == PLANT_VALVE:
        return valve_step(params, state, u)
    return linear_step(params, state, u)


@njit(cache=True)
def plant_position(kind, params, state):  # pragma: no cover - compiled
    """The true position [% stroke] of *state*."""
    if kind == PLANT_VALVE:
        return valve_position(state)
    p = int(params[0])
    return params[2 + p * p + p] + state[0]


@njit(cache=True)
def plant_aux(kind, params, state):  # pragma: no cover - compiled
    """The plant's extra recorded signal: the valve's coil current [A] (0 for the linear plant)."""
    if kind == PLANT_VALVE:
        return valve_coil_current(state)
    return 0.0


@njit(cache=True)
def draw_noise(seed, std, out):  # pragma: no cover - compiled
    """Fill *out* (n,) with the linear plant's sensor noise of one run [%]: std times numba's
    standard normal stream seeded with *seed* (one draw per sample, in sample order)."""
    np.random.seed(seed)
    for k in range(out.shape[0]):
        out[k] = std * np.random.standard_normal()


@njit(cache=True)
def plant_hold(kind, params, state, u, x_out, aux_out):  # pragma: no cover - compiled
    """x_out.shape[0] samples with the input *u* [%] held (e.g. a bench's safe state): the true
    position [% stroke] and the extra signal (coil current [A]) after each, into x_out, aux_out."""
    for k in range(x_out.shape[0]):
        plant_step(kind, params, state, u)
        x_out[k] = plant_position(kind, params, state)
        aux_out[k] = plant_aux(kind, params, state)
