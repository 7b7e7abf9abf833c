"""Discrete-time Luenberger observer (predictor form) for the state from the measured x1."""

from __future__ import annotations

import numpy as np
from scipy.signal import place_poles

from mptsc.checks import finite_array, finite_scalar, state_space
from mptsc.discretize import zoh


def default_observer_poles(
    A: np.ndarray, dt: float, speed: float = 3.0, min_damping: float = 0.7
) -> np.ndarray:
    """Discrete observer poles ``exp(s'_i dt)``, shape (p,): each continuous model pole s_i moved
    to ``speed |s_i|`` with a damping ratio of at least ``min_damping``; poles at the origin
    (integrators) get the slowest non-zero speed. Poles are made distinct (one output allows
    each pole once)."""
    model = np.linalg.eigvals(A).astype(complex)
    magnitudes = np.abs(model)
    floor = float(np.min(magnitudes[magnitudes > 0], initial=1.0 / (100.0 * dt)))
    poles: list[complex] = []
    for s in model:
        omega = speed * max(abs(s), floor)
        damping = max(-s.real / abs(s) if abs(s) > 0 else 1.0, min_damping)
        imag = np.sqrt(max(0.0, 1.0 - damping**2)) * np.sign(s.imag)
        candidate = omega * complex(-damping, imag)
        while any(abs(candidate - other) < 1e-6 * omega for other in poles):
            candidate = complex(candidate.real * 1.05, candidate.imag)
        poles.append(candidate)
    return np.exp(np.array(poles) * dt)


class LuenbergerObserver:
    """``x̂⁺ = Φ x̂ + Γ u + L (y − C x̂)`` with C = e_1ᵀ (x1 measured).

    Args:
        A: (p, p) continuous-time model; B: (p,) input vector.
        dt: sample time in s.
        poles: (p,) desired discrete-time poles of Φ − L C (inside the unit circle, complex
            pairs conjugate); default: :func:`default_observer_poles` (3x the model's speed).
    Attributes: Phi (p, p), Gamma (p,), L (p,) gain, C (p,).
    """

    def __init__(self, A: object, B: object, dt: float, poles: object = None) -> None:
        A_arr, b = state_space(A, B)
        self.dt = finite_scalar("dt", dt)
        if self.dt <= 0:
            raise ValueError(f"dt: must be > 0, got {self.dt}")
        p = A_arr.shape[0]
        self.Phi, self.Gamma = zoh(A_arr, b, self.dt)
        self.C = np.zeros(p)
        self.C[0] = 1.0
        if poles is None:
            wanted = default_observer_poles(A_arr, self.dt)
        else:
            wanted = np.asarray(poles, dtype=complex).reshape(-1)
            if wanted.shape != (p,) or not np.all(np.isfinite(wanted)):
                raise ValueError(f"poles: expected {p} finite values, got {poles!r}")
            if np.any(np.abs(wanted) >= 1.0):
                raise ValueError("poles: discrete observer poles must lie inside the unit circle")
        result = place_poles(self.Phi.T, self.C.reshape(p, 1), wanted)
        self.L = np.ascontiguousarray(result.gain_matrix.reshape(p).real)
        self.poles = wanted
        self.x_hat = np.zeros(p)

    def reset(self, x0: object) -> None:
        """Set the estimate to ``x0`` (p,)."""
        self.x_hat = finite_array("x0", x0, (self.Phi.shape[0],))

    def update(self, y: float, u: float) -> np.ndarray:
        """Advance one sample with measurement ``y`` (x1 at this sample) and applied input ``u``;
        returns the estimate for the next sample, shape (p,)."""
        innovation = float(y) - float(self.C @ self.x_hat)
        self.x_hat = self.Phi @ self.x_hat + self.Gamma * float(u) + self.L * innovation
        return self.x_hat
