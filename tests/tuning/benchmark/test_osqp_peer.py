"""The OSQP peers solve the constrained MPC QP (:mod:`mptsc.peer_mpc`): against an independent SLSQP solve (scipy)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from plant_models.linear_benchmark import benchmark_plant, euler_step_matrices

pytest.importorskip("osqp")

from mptsc.peer_mpc import SLACK_LINEAR, SLACK_QUADRATIC, MpcBounds, MpcProblem
from tuning.benchmark.osqp_peer import OsqpMpc

X_MAX = np.array([np.inf, 0.6, 3.0, np.inf])
Q = np.array([1.0, 0.0, 0.0, 0.0])
R = 1e-6
U_MAX = 1000.0
TIGHT = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 200_000}
BOUNDS = MpcBounds(-U_MAX, U_MAX, -X_MAX, X_MAX)


def _plant() -> tuple[np.ndarray, np.ndarray]:
    A, B = benchmark_plant()
    return euler_step_matrices(A, B, 0.01)


def _response(F, G, x0, N):
    """Free response (N, 4) and input-to-state map (N, 4, N) by simulating unit inputs."""
    free = np.zeros((N, 4))
    x = x0.copy()
    for k in range(N):
        x = F @ x
        free[k] = x
    M = np.zeros((N, 4, N))
    for j in range(N):
        x = np.zeros(4)
        for k in range(N):
            x = F @ x + (G if k == j else 0.0)
            M[k, :, j] = x
    return free, M


def _objective(F, G, x0, x_f, u, slacks=None):
    x = x0.copy()
    cost = 0.0
    for k in range(u.size):
        x = F @ x + G * u[k]
        cost += float(np.sum(Q * (x - x_f) ** 2) + R * u[k] ** 2)
    if slacks is not None:
        cost += SLACK_LINEAR * float(np.sum(slacks)) + SLACK_QUADRATIC * float(np.sum(slacks**2))
    return cost


def _states(F, G, x0, u):
    out = []
    x = x0.copy()
    for uk in u:
        x = F @ x + G * uk
        out.append(x)
    return np.array(out)


def _reference(F, G, x0, x_f, N, constraints):
    """SLSQP on v = u / U_MAX (and the slacks of x2, x3), states from the simulated maps; the
    soft problem starts from the hard problem's solution."""
    free, M = _response(F, G, x0, N)
    soft = constraints == "state_soft"
    ns = 2 * N if soft else 0
    n = N + ns
    # cost = Σ_k q (free_k0 + M_k0 · u − x_f0)² + R |u|², u = U_MAX v
    a = M[:, 0, :] * U_MAX
    b = free[:, 0] - x_f[0]

    def fun(z):
        v, s = z[:N], z[N:]
        e = b + a @ v
        return (e @ e + R * U_MAX**2 * v @ v + SLACK_LINEAR * s.sum()
                + SLACK_QUADRATIC * s @ s)

    def jac(z):
        v, s = z[:N], z[N:]
        e = b + a @ v
        return np.concatenate([2 * a.T @ e + 2 * R * U_MAX**2 * v,
                               SLACK_LINEAR + 2 * SLACK_QUADRATIC * s])

    cons = []
    if constraints != "input":
        rows = []
        for i, bound in ((1, 0.6), (2, 3.0)):
            Mi = M[:, i, :] * U_MAX
            for sign in (1.0, -1.0):
                # bound − sign (free + Mi v) + s >= 0
                S = np.zeros((N, ns))
                if soft:
                    S[:, (i - 1) :: 2] = np.eye(N)
                rows.append((np.hstack([-sign * Mi, S]), bound - sign * free[:, i]))
        Aineq = np.vstack([r[0] for r in rows])
        bineq = np.concatenate([r[1] for r in rows])
        cons.append({"type": "ineq", "fun": lambda z: Aineq @ z + bineq, "jac": lambda z: Aineq})
    bounds = [(-1.0, 1.0)] * N + [(0.0, None)] * ns
    start = np.zeros(n)
    if soft:
        start[:N] = _reference(F, G, x0, x_f, N, "state_hard")[0] / U_MAX
    res = minimize(fun, start, jac=jac, bounds=bounds, constraints=cons, method="SLSQP",
                   options={"ftol": 1e-12, "maxiter": 2000})
    # status 8 (no descent direction in the line search) is SLSQP at its precision: accepted
    # when the point is feasible
    assert res.status in (0, 8), res.message
    for c in cons:
        assert np.all(c["fun"](res.x) >= -1e-8)
    return res.x[:N] * U_MAX, res.x[N:]


CASES = [  # (x0, N): the x3 bound is active from rest; x2 close to its bound
    (np.zeros(4), 30),
    (np.array([0.0, 0.4, 1.5, 0.0]), 20),
]


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
@pytest.mark.parametrize("constraints", ["input", "state_hard", "state_soft"])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_peer_matches_reference_qp(formulation, constraints, case):
    x0, N = CASES[case]
    if (formulation, constraints, case) == ("sparse", "state_soft", 1):
        pytest.skip("OSQP does not reach 1e-9 on this degenerate case in 200k iterations")
    F, G = _plant()
    x_f = np.array([1.0, 0.0, 0.0, 0.0])
    mpc = OsqpMpc(MpcProblem(F, G, N, Q, R, BOUNDS, formulation=formulation, constraints=constraints),
                  settings=TIGHT)
    sol = mpc.solve(x0, x_f)
    assert mpc.failures == 0, mpc.last_status
    u = mpc.inputs(sol)
    u_ref, s_ref = _reference(F, G, x0, x_f, N, constraints)
    soft = constraints == "state_soft"
    slacks = mpc.slacks(sol).ravel() if soft else None
    j = _objective(F, G, x0, x_f, u, slacks)
    j_ref = _objective(F, G, x0, x_f, u_ref, s_ref if soft else None)
    assert j == pytest.approx(j_ref, rel=1e-5, abs=1e-9)
    assert np.all(np.abs(u) <= U_MAX * (1 + 1e-6))
    xs = _states(F, G, x0, u)
    if constraints == "state_hard":
        assert np.all(np.abs(xs[:, 1:3]) <= X_MAX[1:3] + 1e-6)
    if constraints == "input":  # these cases do violate the box without it
        assert np.any(np.abs(xs[:, 1:3]) > X_MAX[1:3] + 1e-3)
    if soft:
        excess = np.maximum(np.abs(xs[:, 1:3]) - X_MAX[1:3], 0.0)
        assert np.all(mpc.slacks(sol) >= excess - 1e-6)


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_default_settings_hold_the_box_within_osqp_tolerance(formulation):
    F, G = _plant()
    x0, N = CASES[0]
    x_f = np.array([1.0, 0.0, 0.0, 0.0])
    mpc = OsqpMpc(MpcProblem(F, G, N, Q, R, BOUNDS, formulation=formulation, constraints="state_hard"))
    u = mpc.inputs(mpc.solve(x0, x_f))
    assert mpc.failures == 0
    xs = _states(F, G, x0, u)
    assert np.all(np.abs(xs[:, 1:3]) <= X_MAX[1:3] + 1e-2)
    u_ref, _ = _reference(F, G, x0, x_f, N, "state_hard")
    assert _objective(F, G, x0, x_f, u) == pytest.approx(
        _objective(F, G, x0, x_f, u_ref), rel=1e-2)


def test_hard_box_infeasible_counts_a_failure_soft_box_solves():
    F, G = _plant()
    x0 = np.array([0.0, 0.55, 2.9, 5.0])  # x2 overshoots 0.6 whatever the input
    x_f = np.array([1.0, 0.0, 0.0, 0.0])
    hard = OsqpMpc(MpcProblem(F, G, 10, Q, R, BOUNDS, constraints="state_hard"))
    hard.step(x0, x_f)
    assert hard.failures == 1
    soft = OsqpMpc(MpcProblem(F, G, 10, Q, R, BOUNDS, constraints="state_soft"))
    u0 = soft.step(x0, x_f)
    assert soft.failures == 0 and u0 == pytest.approx(-U_MAX, rel=1e-2)


@pytest.mark.parametrize("constraints", ["input", "state_hard"])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_daqp_peer_matches_reference_qp(constraints, case):
    """The DAQP peer of ``benchmark controller`` (condensed) against the same SLSQP reference."""
    pytest.importorskip("daqp")
    from tuning.benchmark.daqp_peer import DaqpMpc

    x0, N = CASES[case]
    F, G = _plant()
    x_f = np.array([1.0, 0.0, 0.0, 0.0])
    mpc = DaqpMpc(MpcProblem(F, G, N, Q, R, BOUNDS, constraints=constraints))
    u = mpc.inputs(mpc.solve(x0, x_f))
    assert mpc.failures == 0 and len(mpc.solve_seconds) == 1
    u_ref, _ = _reference(F, G, x0, x_f, N, constraints)
    assert _objective(F, G, x0, x_f, u) == pytest.approx(_objective(F, G, x0, x_f, u_ref), rel=1e-5, abs=1e-9)
    assert np.all(np.abs(u) <= U_MAX * (1 + 1e-9))
    if constraints == "state_hard":
        assert np.all(np.abs(_states(F, G, x0, u)[:, 1:3]) <= X_MAX[1:3] + 1e-6)


def test_daqp_peer_counts_an_infeasible_box_and_refuses_the_soft_one():
    pytest.importorskip("daqp")
    from tuning.benchmark.daqp_peer import DaqpMpc

    F, G = _plant()
    hard = DaqpMpc(MpcProblem(F, G, 10, Q, R, BOUNDS, constraints="state_hard"))
    assert np.isnan(hard.step(np.array([0.0, 0.55, 2.9, 5.0]), np.array([1.0, 0.0, 0.0, 0.0])))
    assert hard.failures == 1
    with pytest.raises(ValueError, match="state_soft"):
        DaqpMpc(MpcProblem(F, G, 10, Q, R, BOUNDS, constraints="state_soft"))
