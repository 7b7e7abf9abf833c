"""Prediction tables ``x̂_l = Φ_l x + Γ_l u`` for an input held constant over the horizon (or,
with :func:`ramp_then_hold`, an input rate that acts for the first points only)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from mptsc.discretize import zoh

PredictionMode = Literal["exact", "euler"]


def prediction_matrices(
    A: np.ndarray, b: np.ndarray, t_p: float, n_points: int, mode: PredictionMode = "exact"
) -> tuple[np.ndarray, np.ndarray]:
    """Return (Φ, Γ) of shapes (n_points, p, p) and (n_points, p) for ``t_l = l t_p / n_points``.

    ``A`` (p, p) and ``b`` (p,) are a continuous-time model ``dx/dt = A x + b u`` (time in s).
    ``mode="exact"``: ``Φ_l = expm(A t_l)``, ``Γ_l = ∫_0^{t_l} expm(A s) ds b`` (augmented expm).
    ``mode="euler"``: explicit Euler with ``Δt_J = t_p / n_points``: ``Φ_l = (I + A Δt_J)^l``,
    ``Γ_l = Σ_{m<l} (I + A Δt_J)^m b Δt_J`` (the paper's section II).
    """
    p = A.shape[0]
    dt = t_p / n_points
    phi = np.empty((n_points, p, p))
    gamma = np.empty((n_points, p))
    if mode == "exact":
        # Each point directly (repeated products of the one-interval map accumulate rounding).
        for point in range(n_points):
            phi[point], gamma[point] = zoh(A, b, dt * (point + 1))
    elif mode == "euler":
        # Powers of [[I + A Δt, b Δt], [0, 1]] hold (Φ_l, Γ_l) in their blocks.
        step = np.eye(p + 1)
        step[:p, :p] += A * dt
        step[:p, p] = b * dt
        power = np.eye(p + 1)
        for point in range(n_points):
            power = step @ power
            phi[point] = power[:p, :p]
            gamma[point] = power[:p, p]
    else:
        raise ValueError(f"prediction: expected 'exact' or 'euler', got {mode!r}")
    return phi, gamma


def ramp_then_hold(gamma: np.ndarray, n_ramp: int) -> np.ndarray:
    """Γ (n_points, p) of an input that acts for the first ``n_ramp`` prediction points only.

    For the input-rate form: the candidate rate v ramps the input for ``t_{n_ramp}``, then the
    input is held (rate 0), so ``x̂_l = Φ_l x + (Γ_l − Γ_{l − n_ramp}) v`` for l > n_ramp (the
    response to the rate over [t_l − t_{n_ramp}, t_l]; points equispaced, so t_l − t_{n_ramp} is
    the point t_{l − n_ramp}), and Γ_l for l <= n_ramp. Exact for both prediction modes;
    ``n_ramp`` = 0 or ``n_points``: Γ unchanged (the rate held over the whole horizon). A new
    array; float64 subtraction, as the C bench does it.
    """
    n_points = gamma.shape[0]
    if isinstance(n_ramp, bool) or not isinstance(n_ramp, (int, np.integer)) or not 0 <= n_ramp <= n_points:
        raise ValueError(f"ramp_points: must be an integer in 0..{n_points}, got {n_ramp!r}")
    out = np.array(gamma, dtype=np.float64)
    if n_ramp == 0:
        return out
    for point in range(n_ramp, n_points):
        out[point] = gamma[point] - gamma[point - n_ramp]
    return out
