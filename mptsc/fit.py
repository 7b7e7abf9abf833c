"""The fit criterion of the paper's eq. (13)."""

from __future__ import annotations

import numpy as np

from mptsc.checks import finite_array


def fit_percent(x1_reference: object, x1: object) -> float:
    """``100 (1 − ‖x1_ref − x1‖ / ‖x1_ref − mean(x1_ref)‖)`` in %; both of shape (n,).

    ``x1_reference`` is the optimal (LQR) trajectory; 100 % means identical trajectories.
    """
    ref = finite_array("x1_reference", x1_reference)
    traj = finite_array("x1", x1)
    if ref.ndim != 1 or ref.shape != traj.shape or ref.size < 2:
        raise ValueError(
            f"x1: expected two 1-D arrays of equal length >= 2, got {ref.shape} and {traj.shape}"
        )
    spread = np.linalg.norm(ref - ref.mean())
    if spread == 0.0:
        raise ValueError("x1_reference: constant trajectory, the fit is undefined")
    return float(100.0 * (1.0 - np.linalg.norm(ref - traj) / spread))
