"""DAQP (dual active-set QP solver, PyPI ``daqp`` >= 0.11, extra ``mpc``) on a
:class:`mptsc.condensed_mpc.CondensedQp`: set up once, per sample one ``update`` of the linear
term and the row bounds and one ``solve``, warm-started.

Fixed settings (:data:`DAQP_SETTINGS`, everything else at DAQP's defaults): ``iter_limit`` 1000
active-set iterations, ``primal_tol`` 1e-6 (constraint violation accepted, in the scaled
decision units of the row), ``dual_tol`` 1e-12, ``eps_prox`` 0 (no proximal regularisation: H
is positive definite by construction, r > 0 and ρ₂ > 0). DAQP keeps its working set in its
workspace between solves, so every solve starts from the previous sample's active set (the warm
start). A solve whose exit flag is not positive (infeasible, cycling, iteration limit, ...) is a
*failure*: :meth:`DaqpQp.solve` returns NaN and counts it; the loop then holds the previous input.
``daqp`` is imported only when a :class:`DaqpQp` is made.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from mptsc.condensed_mpc import CondensedQp

__all__ = ["DAQP_INF", "DAQP_SETTINGS", "DaqpQp"]

#: The fixed DAQP settings of every MPC solve (module doc).
DAQP_SETTINGS: Mapping[str, float] = {"iter_limit": 1000, "primal_tol": 1e-6, "dual_tol": 1e-12, "eps_prox": 0.0}

#: DAQP's infinity (bounds at or beyond it are unbounded)
DAQP_INF = 1e30


class DaqpQp:
    """One DAQP workspace for *qp*; *settings* overrides :data:`DAQP_SETTINGS` (tests only).
    Raises ValueError when DAQP's setup fails (H not positive definite to its tolerance).

    Attributes:
        failures: solves without an optimal solution so far.
        last_flag: DAQP's exit flag of the last solve (1 optimal, 2 soft optimal, < 0 failed).
        last_iterations: active-set iterations of the last solve.
        last_solve_s: DAQP's own solve time of the last solve [s] (its ``info['solve_time']``).
    """

    def __init__(self, qp: CondensedQp, settings: Mapping[str, float] | None = None) -> None:
        import daqp

        self.qp = qp
        n = qp.H.shape[0]
        m = qp.A.shape[0]
        self._n = n
        self._f = qp.f_const.copy()
        self._upper = np.concatenate([np.minimum(qp.var_hi, DAQP_INF), np.full(m, DAQP_INF)])
        self._lower = np.concatenate([np.maximum(qp.var_lo, -DAQP_INF), np.full(m, -DAQP_INF)])
        self._has_upper = qp.row_sign >= 0.0
        self._has_lower = qp.row_sign <= 0.0
        self._model = daqp.Model()
        options = dict(DAQP_SETTINGS)
        options.update(settings or {})
        self._model.settings = options
        A = qp.A if m else np.zeros((0, n))
        flag, _ = self._model.setup(np.ascontiguousarray(qp.H), self._f.copy(), np.ascontiguousarray(A),
                                    self._upper.copy(), self._lower.copy(), np.zeros(n + m, dtype=np.int32))
        if flag < 0:
            raise ValueError(f"DAQP setup failed (exit flag {flag}): H not positive definite to DAQP's "
                             f"tolerance (a move weight too small for the move scale?)")
        self.failures = 0
        self.last_flag = 0
        self.last_iterations = 0
        self.last_solve_s = 0.0

    def vectors(self, z: np.ndarray, x_f: np.ndarray, x_min: np.ndarray,
                x_max: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f (n,), upper (n + m,), lower (n + m,)) of state z (pc,), target x_f (pc,) and the
        box of this sample x_min, x_max (pc,) (the simple bounds first, as DAQP takes them)."""
        qp = self.qp
        f = qp.f_const + qp.f_z @ z + qp.f_f @ x_f
        n = self._n
        if qp.A.shape[0]:
            offset = qp.row_z @ z
            self._upper[n:] = np.where(self._has_upper, np.minimum(x_max[qp.row_state] - offset, DAQP_INF), DAQP_INF)
            self._lower[n:] = np.where(self._has_lower, np.maximum(x_min[qp.row_state] - offset, -DAQP_INF),
                                       -DAQP_INF)
        return f, self._upper, self._lower

    def solve(self, z: np.ndarray, x_f: np.ndarray, x_min: np.ndarray, x_max: np.ndarray) -> np.ndarray:
        """The QP's solution w (n,) at z, x_f with the box x_min, x_max (all (pc,)); NaN (n,) on
        a failure (counted in :attr:`failures`)."""
        return self.solve_vectors(*self.vectors(z, x_f, x_min, x_max))

    def solve_vectors(self, f: np.ndarray, upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
        """One ``update`` and one ``solve`` with the linear term f (n,) and the bounds upper,
        lower (n + m,) of :meth:`vectors` (or the loop's compiled twin); the solution w (n,), NaN
        (n,) on a failure (counted in :attr:`failures`)."""
        if self._model.update(f=f, bupper=upper, blower=lower) < 0:
            # DAQP's update found the bounds infeasible and kept the previous data, whose solve
            # would look optimal (daqp 0.11.0): a failure without a solve
            self.last_flag = -1
            self.last_iterations = 0
            self.last_solve_s = 0.0
            self.failures += 1
            return np.full(self._n, np.nan)
        w, _, flag, info = self._model.solve()
        self.last_flag = int(flag)
        self.last_iterations = int(info["iterations"])
        self.last_solve_s = float(info["solve_time"])
        if flag <= 0:
            self.failures += 1
            return np.full(self._n, np.nan)
        return w

    def first_move(self, w: np.ndarray) -> float:
        """The first move v_0 of a solution w [move units] (NaN if w is not finite)."""
        v = float(w[0]) * self.qp.scale
        return v if np.isfinite(v) else float("nan")
