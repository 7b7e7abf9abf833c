"""The paper's linear benchmark plant, eq. (6)/(7): ``x'''' = −a2 x''' − a1 x'' − a0 x' + b0 u``."""

from __future__ import annotations

import numpy as np

#: Parameters of the paper's section II-B.
PAPER_PARAMETERS = {"b0": 1.0, "a2": 1.75, "a1": 1.5, "a0": 1.0}


def benchmark_plant(
    b0: float = 1.0, a2: float = 1.75, a1: float = 1.5, a0: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A (4, 4), B (4,)) with state ``[x, x', x'', x''']`` (no self-regulation)."""
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, -a0, -a1, -a2],
        ]
    )
    B = np.array([0.0, 0.0, 0.0, b0])
    return A, B


def euler_step_matrices(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Explicit Euler, eq. (1): ``x⁺ = (I + A dt) x + B dt u``; returns (F (p, p), G (p,))."""
    return np.eye(A.shape[0]) + A * dt, B * dt
