"""The DAQP peer of ``mptsc benchmark controller``: the condensed linear MPC QP of
:class:`mptsc.peer_mpc.MpcQp` (input box, optionally the hard state box) solved by DAQP, the dual
active-set solver for small dense QPs, once per sample, warm-started.

The input rows of the condensed QP (``l <= v <= u``, its first N rows) are DAQP's simple bounds,
the state-box rows its general constraints, except the rows no input can move (a predicted state
before the input reaches it: on the paper's plant x2 at steps 1-2 and x3 at step 1). Those rows are
fixed by the state alone; on the Euler plant a state riding its bound puts them 1e-9 beyond it,
which DAQP (primal tolerance 1e-6 scaled by its row norm, here 0) rightly calls infeasible in its
``update()`` while OSQP (eps 1e-3) solves it inaccurately; dropped, the peer applies the best
input for the steps it can still influence, which is what a controller does.

Settings: :data:`mptsc.daqp_qp.DAQP_SETTINGS`, the same fixed settings as the valve's
``kind = "mpc"`` (iteration limit, tolerances, no proximal term); DAQP keeps its working set
between solves (the warm start). Per step exactly one ``update()`` (the linear term and the
bounds that depend on x and x_f) and one ``solve()``. ``daqp`` is imported only when an instance
is made (extra ``mpc``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from mptsc.daqp_qp import DAQP_INF, DAQP_SETTINGS
from mptsc.peer_mpc import MpcProblem, MpcQp

__all__ = ["DaqpMpc"]


class DaqpMpc:
    """The DAQP peer of *problem* (formulation ``condensed``, constraints ``input`` or
    ``state_hard``); *settings*: DAQP settings over :data:`~mptsc.daqp_qp.DAQP_SETTINGS` (the
    benchmark passes none).

    Attributes:
        failures: solves without an optimal solution so far (DAQP exit flag <= 0).
        solve_seconds: DAQP's own time of every solve so far [s] (its ``info['solve_time']``; a
            sample whose ``update()`` already found the bounds infeasible has no solve).

    Raises:
        ValueError: another formulation or the soft box (not a DAQP peer), or DAQP's setup fails.
    """

    def __init__(self, problem: MpcProblem, settings: Mapping[str, float] | None = None) -> None:
        import daqp

        if problem.formulation != "condensed" or problem.constraints == "state_soft":
            raise ValueError(f"DAQP peer: condensed with constraints 'input' or 'state_hard', got "
                             f"{problem.formulation!r} / {problem.constraints!r}")
        self.qp = MpcQp(problem)
        P, q, A, lo, hi = self.qp.qp_data()
        N = problem.horizon
        self._N = N
        box = A[N:]  # rows N..: the state box (rows :N are v itself)
        moved = np.abs(box).max(axis=1, initial=0.0) > 1e-12 * max(float(np.abs(box).max(initial=0.0)), 1e-300)
        self._rows = np.concatenate([np.arange(N), N + np.flatnonzero(moved)])  # of the QP's l, u
        self._general = np.ascontiguousarray(box[moved])
        self._upper = np.minimum(hi[self._rows], DAQP_INF)
        self._lower = np.maximum(lo[self._rows], -DAQP_INF)
        self._model = daqp.Model()
        options = dict(DAQP_SETTINGS)
        options.update(settings or {})
        self._model.settings = options
        flag, _ = self._model.setup(np.ascontiguousarray(P), q, self._general, self._upper.copy(),
                                    self._lower.copy(), np.zeros(self._rows.size, dtype=np.int32))
        if flag < 0:
            raise ValueError(f"DAQP peer: setup failed (exit flag {flag})")
        self.failures = 0
        self.solve_seconds: list[float] = []

    @property
    def n_variables(self) -> int:
        """Number of decision variables of the QP."""
        return self.qp.n_variables

    @property
    def n_constraints(self) -> int:
        """Number of constraint rows DAQP gets (the N simple bounds included, the rows no input
        moves left out)."""
        return int(self._rows.size)

    def solve(self, x: np.ndarray, x_f: np.ndarray) -> np.ndarray:
        """One ``update()`` and one ``solve()`` at state ``x`` (p,) for target ``x_f`` (p,); DAQP's
        primal solution (n_variables,), NaN (n_variables,) on a failure (counted)."""
        q, lo, hi = self.qp.update(x, x_f)
        np.minimum(hi[self._rows], DAQP_INF, out=self._upper)
        np.maximum(lo[self._rows], -DAQP_INF, out=self._lower)
        if self._model.update(f=q, bupper=self._upper, blower=self._lower) < 0:
            # DAQP's update found the bounds infeasible: it kept the previous data, whose solve
            # would look optimal (measured on daqp 0.11.0)
            self.failures += 1
            return np.full(self.qp.n_variables, np.nan)
        w, _, flag, info = self._model.solve()
        self.solve_seconds.append(float(info["solve_time"]))
        if flag <= 0:
            self.failures += 1
            return np.full(self.qp.n_variables, np.nan)
        return np.asarray(w, dtype=np.float64)

    def inputs(self, solution: np.ndarray) -> np.ndarray:
        """The input sequence u_0..u_{N−1} (N,) of a solution vector."""
        return self.qp.inputs(solution)

    def step(self, x: np.ndarray, x_f: np.ndarray) -> float:
        """Solve at ``x`` for ``x_f``; the first input, clipped to the input bounds, or NaN if
        DAQP found no solution."""
        return self.qp.first_input(self.solve(x, x_f))
