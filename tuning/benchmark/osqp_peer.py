"""The OSQP peer of ``mptsc benchmark controller``: the linear MPC QP of
:class:`mptsc.peer_mpc.MpcQp` solved by OSQP once per sample, warm-started from the previous one.

Solver settings (fixed, :data:`OSQP_SETTINGS`): warm start on, OSQP's default tolerances
(eps_abs = eps_rel = 1e-3), polishing off, no verbosity; per step exactly one ``update()``
(q and the bounds that depend on x and x_f) and one ``solve()``. Requires osqp >= 1.0
(settings names ``warm_starting``/``polishing``, ``solve(raise_error=...)``, ``SolverStatus``).
``osqp`` is imported only when an instance is made (extra ``bench``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from mptsc.peer_mpc import MpcProblem, MpcQp

__all__ = ["OSQP_SETTINGS", "OsqpMpc"]

#: The fixed OSQP settings of every peer (everything else at OSQP's defaults).
OSQP_SETTINGS: Mapping[str, object] = {
    "warm_starting": True,
    "polishing": False,
    "verbose": False,
}


class OsqpMpc:
    """The OSQP peer of *problem*; *settings*: extra OSQP settings over :data:`OSQP_SETTINGS`
    (the benchmark passes none; tests tighten the tolerances)."""

    def __init__(self, problem: MpcProblem, settings: Mapping[str, object] | None = None) -> None:
        import osqp
        from scipy import sparse

        self.qp = MpcQp(problem)
        self.failures = 0
        self._last_status = ""
        self._status_ok = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        P, q, A, lo, hi = self.qp.qp_data()
        options = dict(OSQP_SETTINGS)
        if settings:
            options.update(settings)
        self._solver = osqp.OSQP()
        self._solver.setup(
            P=sparse.triu(sparse.csc_matrix(P), format="csc"),
            q=q,
            A=sparse.csc_matrix(A),
            l=np.maximum(lo, -1e30),
            u=np.minimum(hi, 1e30),
            **options,
        )

    @property
    def n_variables(self) -> int:
        """Number of decision variables of the QP."""
        return self.qp.n_variables

    @property
    def n_constraints(self) -> int:
        """Number of constraint rows of the QP."""
        return self.qp.n_constraints

    @property
    def last_status(self) -> str:
        """OSQP's status string of the last solve."""
        return self._last_status

    def solve(self, x: np.ndarray, x_f: np.ndarray) -> np.ndarray:
        """One ``update()`` and one ``solve()`` at state ``x`` (p,) for target ``x_f`` (p,);
        returns OSQP's primal solution (n_variables,) (NaN where OSQP has none). A status other
        than solved / solved inaccurate is counted in :attr:`failures`."""
        q, lo, hi = self.qp.update(x, x_f)
        self._solver.update(q=q, l=lo, u=hi)  # osqp clips ±inf to OSQP_INFTY
        result = self._solver.solve(raise_error=False)
        self._last_status = str(result.info.status)
        if result.info.status_val not in self._status_ok:
            self.failures += 1
        return np.asarray(result.x, dtype=np.float64)

    def inputs(self, solution: np.ndarray) -> np.ndarray:
        """The input sequence u_0..u_{N−1} (N,) of a solution vector."""
        return self.qp.inputs(solution)

    def slacks(self, solution: np.ndarray) -> np.ndarray:
        """The slacks (N, n_bounded) inside a solution vector (empty unless ``state_soft``)."""
        return self.qp.slacks(solution)

    def step(self, x: np.ndarray, x_f: np.ndarray) -> float:
        """Solve at ``x`` for ``x_f``; returns the first input, clipped to the input bounds, or
        NaN if OSQP returned no finite solution."""
        return self.qp.first_input(self.solve(x, x_f))
