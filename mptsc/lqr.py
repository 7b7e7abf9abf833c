"""Continuous-time infinite-horizon LQR: the optimal reference of the paper's section II."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_continuous_are

from mptsc.checks import finite_array, finite_scalar, psd_weight, state_space


def lqr_gain(A: object, B: object, Q: object, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (K (p,), P (p, p)) with ``K = r⁻¹ bᵀ P`` and P solving the CARE, eq. (11)-(12)."""
    A_arr, b = state_space(A, B)
    weight = psd_weight("Q", Q, A_arr.shape[0])
    r_val = finite_scalar("r", r)
    if r_val <= 0:
        raise ValueError(f"r: must be > 0 for the LQR, got {r_val}")
    P = solve_continuous_are(A_arr, b.reshape(-1, 1), weight, np.array([[r_val]]))
    K = (b @ P) / r_val
    return K, P


class LqrController:
    """``u = −K (x − x_f)``, optionally saturated to [u_min, u_max]; eq. (10)."""

    def __init__(
        self,
        A: object,
        B: object,
        Q: object,
        r: float,
        u_min: float = -np.inf,
        u_max: float = np.inf,
    ) -> None:
        self.K, self.P = lqr_gain(A, B, Q, r)
        self.u_min = float(u_min)
        self.u_max = float(u_max)
        if not self.u_min < self.u_max:
            raise ValueError(f"u_min: must be < u_max, got {self.u_min} >= {self.u_max}")

    def step(self, x: object, x_f: object) -> float:
        """The LQR input at state ``x`` (p,) for target ``x_f`` (p,)."""
        p = self.K.shape[0]
        error = finite_array("x", x, (p,)) - finite_array("x_f", x_f, (p,))
        return float(np.clip(-self.K @ error, self.u_min, self.u_max))
