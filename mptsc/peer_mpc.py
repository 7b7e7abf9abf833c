"""A conventional linear MPC solved by OSQP: the peer a user would otherwise pick.

Condensed formulation over N steps of the zero-order-hold model (inputs are the only decision
variables), warm-started between samples. Used by ``mptsc benchmark controller`` for speed
comparisons; ``osqp`` is imported only when an instance is made (extra ``bench``).
"""

from __future__ import annotations

import numpy as np

from mptsc.checks import psd_weight, state_space
from mptsc.discretize import zoh


class CondensedOsqpMpc:
    """``min Σ_k (x_k − x_f)ᵀ Q (x_k − x_f) + r u_k²``, k = 1..N, ``u_min <= u_k <= u_max``.

    Args: A (p, p), B (p,) continuous-time model; dt sample time in s; horizon N steps; Q (p,) or
    (p, p); r > 0 input weight; u_min, u_max input bounds.
    """

    def __init__(
        self,
        A: object,
        B: object,
        dt: float,
        horizon: int,
        Q: object,
        r: float,
        u_min: float,
        u_max: float,
    ) -> None:
        import osqp
        from scipy import sparse

        A_arr, b = state_space(A, B)
        p = A_arr.shape[0]
        weight = psd_weight("Q", Q, p)
        Phi, Gamma = zoh(A_arr, b, dt)
        powers = [np.linalg.matrix_power(Phi, k) for k in range(horizon + 1)]
        self._Sx = np.vstack([powers[k] for k in range(1, horizon + 1)])  # (N p, p)
        Su = np.zeros((horizon * p, horizon))
        for k in range(horizon):
            for j in range(k + 1):
                Su[k * p : (k + 1) * p, j] = powers[k - j] @ Gamma
        Qbar = np.kron(np.eye(horizon), weight)
        H = 2.0 * (Su.T @ Qbar @ Su + r * np.eye(horizon))
        self._G = 2.0 * Su.T @ Qbar  # q = G (Sx x − X_f)
        self.horizon = horizon
        self._p = p
        self._solver = osqp.OSQP()
        self._solver.setup(
            P=sparse.triu(sparse.csc_matrix(H), format="csc"),
            q=np.zeros(horizon),
            A=sparse.identity(horizon, format="csc"),
            l=np.full(horizon, float(u_min)),
            u=np.full(horizon, float(u_max)),
            verbose=False,
            warm_starting=True,
            eps_abs=1e-6,
            eps_rel=1e-6,
            polishing=False,
        )

    def step(self, x: np.ndarray, x_f: np.ndarray) -> float:
        """Solve the QP at state ``x`` (p,) for target ``x_f`` (p,); returns the first input."""
        q = self._G @ (self._Sx @ x - np.tile(x_f, self.horizon))
        self._solver.update(q=q)
        result = self._solver.solve()
        if result.x is None or not np.all(np.isfinite(result.x)):
            raise RuntimeError(f"OSQP failed: {result.info.status}")
        return float(result.x[0])
