"""The controller contract: hand-computed cases, ζ/λ effects, constraints, fallback, errors."""

from __future__ import annotations

import numpy as np
import pytest

from mptsc import TrajectorySetController, equidistant_inputs
from mptsc.prediction import prediction_matrices

INTEGRATOR = (np.array([[0.0]]), np.array([1.0]))
DOUBLE_INTEGRATOR = (np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0]))


def test_equidistant_inputs_has_both_ends_and_step():
    u = equidistant_inputs(-1.0, 1.0, 5)
    np.testing.assert_allclose(u, [-1.0, -0.5, 0.0, 0.5, 1.0])


def test_scalar_integrator_costs_by_hand():
    # x̂_l = x + u t_l; t_p = 1, n_p = 2: t = 0.5, 1.0; Δt_J = 0.5; Q = 2, r = 0.1, λ = 1.
    A, B = INTEGRATOR
    ctrl = TrajectorySetController(A, B, [-1.0, 0.0, 1.0], t_p=1.0, n_points=2, Q=[2.0], r=0.1)
    x, xf = np.array([0.0]), np.array([1.0])
    J = ctrl.costs(x, xf)
    by_hand = []
    for u in (-1.0, 0.0, 1.0):
        e1, e2 = 0.5 * u - 1.0, 1.0 * u - 1.0
        by_hand.append(0.5 * (2 * e1**2 + 0.1 * u**2) + 0.5 * (2 * e2**2 + 0.1 * u**2))
    np.testing.assert_allclose(J, by_hand, rtol=1e-12)
    assert ctrl.step(x, xf) == 1.0


def test_double_integrator_tables_and_cost_by_hand():
    A, B = DOUBLE_INTEGRATOR
    phi, gamma = prediction_matrices(A, B, 0.4, 2, "exact")
    for point, t in enumerate((0.2, 0.4)):
        np.testing.assert_allclose(phi[point], [[1.0, t], [0.0, 1.0]], atol=1e-14)
        np.testing.assert_allclose(gamma[point], [t * t / 2, t], atol=1e-14)
    ctrl = TrajectorySetController(A, B, [-2.0, 0.0, 2.0], t_p=0.4, n_points=2, Q=[1.0, 0.5])
    x, xf = np.array([0.1, -0.3]), np.array([0.5, 0.0])
    J = ctrl.costs(x, xf)
    for j, u in enumerate((-2.0, 0.0, 2.0)):
        total = 0.0
        for t in (0.2, 0.4):
            pos = 0.1 - 0.3 * t + u * t * t / 2
            vel = -0.3 + u * t
            total += 0.2 * ((pos - 0.5) ** 2 + 0.5 * vel**2)
        assert J[j] == pytest.approx(total, rel=1e-12)


def test_euler_tables_match_hand_rolled_euler():
    A, B = DOUBLE_INTEGRATOR
    phi, gamma = prediction_matrices(A, B, 0.3, 3, "euler")
    F = np.eye(2) + A * 0.1
    x, u = np.array([0.2, 0.5]), 1.5
    for point in range(3):
        x = F @ x + B * 0.1 * u
        np.testing.assert_allclose(phi[point] @ np.array([0.2, 0.5]) + gamma[point] * u, x, rtol=1e-13)


def test_exact_tables_match_cont2discrete():
    from scipy.signal import cont2discrete

    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-2.0, -3.0, -1.5]])
    B = np.array([0.0, 0.0, 2.0])
    phi, gamma = prediction_matrices(A, B, 0.6, 4, "exact")
    for point in range(4):
        Ad, Bd, *_ = cont2discrete((A, B.reshape(3, 1), np.eye(3), np.zeros((3, 1))), 0.15 * (point + 1))
        np.testing.assert_allclose(phi[point], Ad, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(gamma[point], Bd.ravel(), rtol=1e-10, atol=1e-12)


def test_zeta_penalizes_crossing_points_only():
    A, B = INTEGRATOR
    common = dict(t_p=1.0, n_points=2, Q=[1.0])
    plain = TrajectorySetController(A, B, [0.5, 1.5], zeta=1.0, **common)
    heavy = TrajectorySetController(A, B, [0.5, 1.5], zeta=10.0, **common)
    x, xf = np.array([0.0]), np.array([1.0])
    # u = 0.5 never crosses x_ref = 1 (x̂ = 0.25, 0.5); u = 1.5 crosses at the second point only
    # (x̂ = 0.75, 1.5), so only that point's error is multiplied by ζ.
    assert heavy.costs(x, xf)[0] == pytest.approx(plain.costs(x, xf)[0], rel=1e-14)
    assert heavy.costs(x, xf)[1] == pytest.approx(0.5 * (0.25**2 + 10.0 * 0.5**2), rel=1e-12)
    assert plain.step(x, xf) == 1.5 and heavy.step(x, xf) == 0.5


def test_lambda_decays_distant_points():
    A, B = INTEGRATOR
    ctrl = TrajectorySetController(A, B, [0.0], t_p=1.0, n_points=2, Q=[1.0], lam=0.5)
    J = ctrl.costs(np.array([0.0]), np.array([1.0]))
    assert J[0] == pytest.approx(0.5 * (0.5 * 1.0 + 0.25 * 1.0), rel=1e-14)


def test_state_box_makes_candidates_infeasible():
    A, B = INTEGRATOR
    ctrl = TrajectorySetController(
        A, B, [-1.0, 0.0, 1.0, 2.0], t_p=1.0, n_points=2, Q=[1.0], x_max=[1.2]
    )
    J = ctrl.costs(np.array([0.0]), np.array([5.0]))
    assert np.isinf(J[3]) and np.all(np.isfinite(J[:3]))
    assert ctrl.step(np.array([0.0]), np.array([5.0])) == 1.0


def test_no_feasible_candidate_picks_least_violation_then_cost():
    A, B = INTEGRATOR
    ctrl = TrajectorySetController(A, B, [-1.0, 1.0, 2.0], t_p=1.0, n_points=1, Q=[1.0], x_max=[-5.0])
    J = ctrl.costs(np.array([0.0]), np.array([0.0]))
    assert np.all(np.isinf(J))
    assert ctrl.step(np.array([0.0]), np.array([0.0])) == -1.0  # violation 4 < 6 < 7


def test_equal_violation_breaks_tie_on_cost():
    A, B = DOUBLE_INTEGRATOR
    # x2 is bounded far away from every prediction: all violate x2 equally only if Γ[1] u equal;
    # use a bound on x1 of an input-independent state instead: x2 of a zero-input model.
    ctrl = TrajectorySetController(
        np.zeros((2, 2)), np.array([1.0, 0.0]), [-1.0, 0.5, 2.0], t_p=1.0, n_points=1,
        Q=[1.0, 0.0], x_min=[-np.inf, 1.0],
    )
    x, xf = np.array([0.0, 0.0]), np.array([0.6, 0.0])
    # every candidate violates x2 >= 1 by exactly 1; least cost is u = 0.5 (x̂1 = 0.5).
    assert ctrl.step(x, xf) == 0.5


def test_ties_go_to_lower_index():
    A, B = INTEGRATOR
    ctrl = TrajectorySetController(A, B, [-1.0, 1.0], t_p=1.0, n_points=1, Q=[1.0])
    assert ctrl.step(np.array([0.0]), np.array([0.0])) == -1.0


def test_full_and_diagonal_q_agree():
    A = np.array([[0.0, 1.0], [-1.0, -0.4]])
    B = np.array([0.0, 1.0])
    u = equidistant_inputs(-3, 3, 13)
    diag = TrajectorySetController(A, B, u, t_p=0.8, n_points=4, Q=[2.0, 0.3], r=0.01)
    full = TrajectorySetController(A, B, u, t_p=0.8, n_points=4, Q=np.diag([2.0, 0.3]) + 0.0, r=0.01)
    rotated_q = np.array([[2.0, 0.4], [0.4, 0.5]])
    rot = TrajectorySetController(A, B, u, t_p=0.8, n_points=4, Q=rotated_q, r=0.01)
    x, xf = np.array([0.3, -0.2]), np.array([1.0, 0.0])
    np.testing.assert_allclose(diag.costs(x, xf), full.costs(x, xf), rtol=1e-13)
    from tests.mptsc.reference import reference_costs

    J, _ = reference_costs(
        A, B, u, x, xf, t_p=0.8, n_points=4, Q=rotated_q, r=0.01, zeta=1.0, lam=1.0,
        x_min=np.full(2, -np.inf), x_max=np.full(2, np.inf), mode="exact",
    )
    np.testing.assert_allclose(rot.costs(x, xf), J, rtol=1e-10)


def test_nonfinite_prediction_counts_as_infinite_violation():
    # Strongly unstable model over a long horizon: predictions overflow to inf.
    A, B = np.array([[800.0]]), np.array([1.0])
    ctrl = TrajectorySetController(A, B, [-1.0, 0.0, 1.0], t_p=1.0, n_points=2, Q=[0.0])
    J = ctrl.costs(np.array([1.0]), np.array([0.0]))
    assert np.all(np.isinf(J))


GOOD = dict(t_p=1.0, n_points=2, Q=[1.0])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(A=[[np.nan]]), "A"),
        (dict(A=[[0.0, 1.0]]), "A"),
        (dict(B=[1.0, 2.0]), "B"),
        (dict(inputs=[1.0, np.inf]), "inputs"),
        (dict(inputs=[1.0, 0.0]), "inputs"),
        (dict(t_p=0.0), "t_p"),
        (dict(t_p=-1.0), "t_p"),
        (dict(t_p=np.nan), "t_p"),
        (dict(n_points=0), "n_points"),
        (dict(Q=[-1.0]), "Q"),
        (dict(Q=[[1.0, 2.0], [2.0, 1.0]], A=np.zeros((2, 2)), B=[0.0, 1.0]), "Q"),
        (dict(Q=[[1.0, 0.5], [0.0, 1.0]], A=np.zeros((2, 2)), B=[0.0, 1.0]), "Q"),
        (dict(Q=[1.0, 2.0]), "Q"),
        (dict(r=-0.1), "r"),
        (dict(zeta=-1.0), "zeta"),
        (dict(lam=0.0), "lam"),
        (dict(lam=np.inf), "lam"),
        (dict(x_min=[np.nan]), "x_min"),
        (dict(x_max=[1.0, 2.0]), "x_max"),
        (dict(prediction="rk4"), "prediction"),
    ],
)
def test_invalid_arguments_name_the_argument(kwargs, name):
    args = dict(A=[[0.0]], B=[1.0], inputs=[-1.0, 1.0], **GOOD)
    args.update(kwargs)
    A, B, inputs = args.pop("A"), args.pop("B"), args.pop("inputs")
    with pytest.raises(ValueError, match=rf"^{name}:"):
        TrajectorySetController(A, B, inputs, **args)


@pytest.mark.parametrize(
    ("args", "name"), [((0.0, 0.0, 3), "u_min"), ((1.0, 0.0, 3), "u_min"), ((0.0, 1.0, 1), "n_u"),
                       ((np.nan, 1.0, 3), "u_min")]
)
def test_equidistant_inputs_errors(args, name):
    with pytest.raises(ValueError, match=rf"^{name}:"):
        equidistant_inputs(*args)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_step_and_costs_reject_nonfinite_state(bad):
    ctrl = TrajectorySetController([[0.0]], [1.0], [-1.0, 1.0], **GOOD)
    with pytest.raises(ValueError, match=r"^x:"):
        ctrl.step(np.array([bad]), np.array([0.0]))
    with pytest.raises(ValueError, match=r"^x_f:"):
        ctrl.costs(np.array([0.0]), np.array([bad]))
    with pytest.raises(ValueError, match=r"^x:"):
        ctrl.step(np.array([0.0, 1.0]), np.array([0.0]))
