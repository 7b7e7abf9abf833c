"""The MPC QP of mptsc.peer_mpc, without a solver: the problem is checked once, and the condensed and
sparse formulations are the same QP (their unconstrained optima agree, and match the inputs that
minimise the simulated cost). The OSQP peer that solves it is tested in
tests/tuning/benchmark/test_osqp_peer.py."""

from __future__ import annotations

import numpy as np
import pytest

from mptsc.peer_mpc import MpcBounds, MpcProblem, MpcQp
from plant_models.linear_benchmark import benchmark_plant, euler_step_matrices

Q = np.array([1.0, 0.0, 0.0, 0.0])
R = 1e-6
BOUNDS = MpcBounds(-1000.0, 1000.0)


def _plant() -> tuple[np.ndarray, np.ndarray]:
    A, B = benchmark_plant()
    return euler_step_matrices(A, B, 0.01)


def _unconstrained_inputs(qp: MpcQp, x0: np.ndarray, x_f: np.ndarray) -> np.ndarray:
    """The QP's optimum without the input bounds: with the dynamics rows (sparse) as equalities."""
    P, _, A, _, _ = qp.qp_data()
    q, lo, hi = qp.update(x0, x_f)
    eq = np.flatnonzero(lo == hi)
    n, m = P.shape[0], eq.size
    kkt = np.block([[P, A[eq].T], [A[eq], np.zeros((m, m))]])
    sol = np.linalg.solve(kkt, np.concatenate([-q, lo[eq]]))
    return qp.inputs(sol[:n])


def _cost(F, G, x0, x_f, u):
    x, cost = x0.copy(), 0.0
    for uk in u:
        x = F @ x + G * uk
        cost += float(np.sum(Q * (x - x_f) ** 2) + R * uk**2)
    return cost


def test_condensed_and_sparse_are_the_same_qp():
    F, G = _plant()
    x0, x_f = np.array([0.0, 0.1, 0.2, 0.0]), np.array([1.0, 0.0, 0.0, 0.0])
    u = {f: _unconstrained_inputs(MpcQp(MpcProblem(F, G, 12, Q, R, BOUNDS, formulation=f)), x0, x_f)
         for f in ("condensed", "sparse")}
    np.testing.assert_allclose(u["sparse"], u["condensed"], rtol=1e-7, atol=1e-6)
    best = _cost(F, G, x0, x_f, u["condensed"])
    for k in range(u["condensed"].size):  # a first-order optimum of the simulated cost
        for du in (-1e-3, 1e-3):
            moved = u["condensed"].copy()
            moved[k] += du
            assert _cost(F, G, x0, x_f, moved) >= best - 1e-12


def test_the_soft_box_adds_one_slack_per_bounded_state_and_step():
    F, G = _plant()
    x_max = np.array([np.inf, 0.6, 3.0, np.inf])
    for formulation in ("condensed", "sparse"):
        qp = MpcQp(MpcProblem(F, G, 7, Q, R, MpcBounds(-1000.0, 1000.0, -x_max, x_max),
                              formulation=formulation, constraints="state_soft"))
        hard = MpcQp(MpcProblem(F, G, 7, Q, R, MpcBounds(-1000.0, 1000.0, -x_max, x_max),
                                formulation=formulation, constraints="state_hard"))
        assert qp.n_variables == hard.n_variables + 7 * 2
        assert qp.slacks(np.zeros(qp.n_variables)).shape == (7, 2)
        assert qp.first_input(np.full(qp.n_variables, 2.0)) == 1000.0  # clipped to u_max


@pytest.mark.parametrize("kwargs", [{"formulation": "dense"}, {"constraints": "box"}, {"horizon": 0},
                                    {"r": 0.0}, {"bounds": MpcBounds(1.0, -1.0)},
                                    {"bounds": MpcBounds(-1.0, 1.0, [1.0] * 4, [0.0] * 4)},
                                    {"phi": np.zeros((4, 3))}, {"gamma": np.zeros(3)}])
def test_rejects_bad_arguments(kwargs):
    F, G = _plant()
    args = {"phi": F, "gamma": G, "horizon": 5, "Q": Q, "r": R, "bounds": BOUNDS, **kwargs}
    with pytest.raises(ValueError):
        MpcProblem(**args)
