"""Zero-order-hold discretization of a single-input continuous-time model."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def zoh(A: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (Φ (p, p), Γ (p,)) of ``x[k+1] = Φ x[k] + Γ u[k]`` for sample time ``dt`` in s."""
    p = A.shape[0]
    augmented = np.zeros((p + 1, p + 1))
    augmented[:p, :p] = A
    augmented[:p, p] = b
    block = expm(augmented * dt)
    return np.ascontiguousarray(block[:p, :p]), np.ascontiguousarray(block[:p, p])
