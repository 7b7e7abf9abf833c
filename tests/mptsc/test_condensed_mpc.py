"""The condensed MPC QP (mptsc/condensed_mpc.py) solved by DAQP (mptsc/daqp_qp.py) against an
independent solve: the cost and the box written out by simulating the model sample by sample
(no condensed matrices, every sample of the horizon checked) and minimised by scipy's SLSQP."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from mptsc.condensed_mpc import SoftBox, block_lengths, box_samples, condense, dare_terminal
from mptsc.daqp_qp import DaqpQp
from mptsc.discretize import zoh
from mptsc.input_rate import input_rate_form

DT = 1e-3
BLOCKS = block_lengths(30, 5)


def _model() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A third-order positioning model in input-rate form (4 states, the input last), ZOH at DT;
    the box bounds the input entry to [-1, 1]."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -400.0, -30.0]])
    B = np.array([0.0, 0.0, 400.0])
    aug = input_rate_form(A, B)
    Phi, Gam = zoh(aug.A, aug.B, DT)
    x_min, x_max = aug.state_bounds(-1.0, 1.0)
    return Phi, Gam, np.asarray(x_min, float), np.asarray(x_max, float)


def _reference(Phi, Gam, q, r, blocks, v_max, x_min, x_max, z, x_f, soft=None):
    """The QP solved independently: the moves per block (scaled by v_max) and the slacks."""
    n_b = len(blocks)
    bounded = np.flatnonzero(np.isfinite(x_min) | np.isfinite(x_max))
    n_s = bounded.size if soft else 0
    P = dare_terminal(Phi, Gam, q, r)
    moves = np.repeat(np.arange(n_b), blocks)

    def states(w):
        zk, out = z.copy(), []
        for b in moves:
            zk = Phi @ zk + Gam * (w[b] * v_max)
            out.append(zk)
        return np.array(out)

    def cost(w):
        X = states(w) - x_f
        J = sum(e @ (q * e) for e in X[:-1]) + X[-1] @ P @ X[-1] + r * np.sum((w[moves] * v_max) ** 2)
        if n_s:
            J += soft.linear * np.sum(w[n_b:]) + soft.quadratic * np.sum(w[n_b:] ** 2)
        return J

    def box(w):
        X = states(w)[:, bounded]
        s = w[n_b:] if n_s else 0.0
        return np.concatenate([(X - x_min[bounded] + s).ravel(), (x_max[bounded] + s - X).ravel()])

    res = minimize(cost, np.zeros(n_b + n_s), method="SLSQP", bounds=[(-1.0, 1.0)] * n_b + [(0.0, None)] * n_s,
                   constraints=[{"type": "ineq", "fun": box}], options={"ftol": 1e-14, "maxiter": 500})
    return res.x, cost(res.x)


def _objective(qp, w, z, x_f):
    return 0.5 * w @ qp.H @ w + (qp.f_const + qp.f_z @ z + qp.f_f @ x_f) @ w


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("box", ["none", "hard", "soft"])
def test_daqp_solution_matches_an_independent_solve(seed: int, box: str) -> None:
    Phi, Gam, x_min, x_max = _model()
    if box == "none":
        x_min, x_max = np.full(4, -np.inf), np.full(4, np.inf)
    rng = np.random.default_rng(seed)
    q = np.array([10.0, 1e-3, 0.0, 0.0])
    r, v_max = 1e-5, 200.0
    soft = SoftBox(10.0, 100.0) if box == "soft" else None
    qp = condense(Phi, Gam, q, r, BLOCKS, (-v_max, v_max), x_min, x_max, soft)
    solver = DaqpQp(qp)
    z = np.concatenate([rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.9, 0.9, 1)])
    x_f = rng.uniform(-1.0, 1.0) * np.array([1.0, 0.0, 0.0, 1.0])  # unit-step direction: u_ss = x
    w = solver.solve(z, x_f, x_min, x_max)
    assert solver.failures == 0
    w_ref, _ = _reference(Phi, Gam, q, r, BLOCKS, v_max, x_min, x_max, z, x_f, soft)
    # same optimum: the DAQP objective no worse than SLSQP's (within its tolerance), the same point
    assert _objective(qp, w, z, x_f) <= _objective(qp, w_ref, z, x_f) + 1e-7 * (1.0 + abs(_objective(qp, w_ref, z,
                                                                                                        x_f)))
    np.testing.assert_allclose(w, w_ref, atol=2e-4)


def test_a_large_step_makes_the_box_and_the_move_bounds_active() -> None:
    """The constrained case is exercised: on a large step both bounds bind at the optimum."""
    Phi, Gam, x_min, x_max = _model()
    qp = condense(Phi, Gam, np.array([10.0, 1e-3, 0.0, 0.0]), 1e-5, BLOCKS, (-200.0, 200.0), x_min, x_max)
    w = DaqpQp(qp).solve(np.zeros(4), 0.9 * np.array([1.0, 0.0, 0.0, 1.0]), x_min, x_max)
    assert np.isclose(w[0], 1.0)  # the rate at its bound
    u_end = np.cumsum(np.repeat(w, BLOCKS) * 200.0 * DT)
    assert np.max(u_end) == pytest.approx(1.0, abs=1e-6)  # the input at its box


def test_infeasible_hard_box_is_a_counted_failure() -> None:
    Phi, Gam, x_min, x_max = _model()
    qp = condense(Phi, Gam, np.array([1.0, 0.0, 0.0, 0.0]), 1e-5, BLOCKS, (-1.0, 1.0), x_min, x_max)
    solver = DaqpQp(qp)
    w = solver.solve(np.array([0.0, 0.0, 0.0, 5.0]), np.zeros(4), x_min, x_max)  # u far beyond its box
    assert np.all(np.isnan(w)) and solver.failures == 1 and solver.last_flag < 0


def test_bounds_refused_by_the_update_are_a_failure_and_the_next_sample_solves() -> None:
    """DAQP's update() refuses crossed row bounds (lower > upper) and keeps the previous data,
    whose solve would look optimal: that sample is a failure, and the next one solves as a
    fresh model does."""
    Phi, Gam, x_min, x_max = _model()
    qp = condense(Phi, Gam, np.array([1.0, 0.0, 0.0, 0.0]), 1e-5, BLOCKS, (-1.0, 1.0), x_min, x_max)
    solver = DaqpQp(qp)
    z, x_f = np.array([0.2, 0.0, 0.0, 0.3]), np.array([1.0, 0.0, 0.0, 0.0])
    assert np.all(np.isfinite(solver.solve(z, x_f, x_min, x_max)))
    w = solver.solve(z, x_f, x_max, x_min)  # the box crossed: lower > upper on every box row
    assert np.all(np.isnan(w)) and solver.failures == 1 and solver.last_flag < 0
    again = solver.solve(np.zeros(4), x_f, x_min, x_max)
    np.testing.assert_allclose(again, DaqpQp(qp).solve(np.zeros(4), x_f, x_min, x_max), atol=1e-9)
    assert solver.failures == 1


def test_block_lengths_and_box_samples() -> None:
    assert block_lengths(100, 1) == (100,)
    assert block_lengths(100, 4) == (1, 33, 33, 33)
    assert block_lengths(10, 4) == (1, 3, 3, 3)
    assert block_lengths(11, 4) == (1, 3, 3, 4)
    assert sum(block_lengths(257, 9)) == 257
    with pytest.raises(ValueError, match="n_blocks"):
        block_lengths(5, 6)
    Phi, _, _, _ = _model()
    np.testing.assert_array_equal(box_samples(Phi, 3, np.array([1, 3, 3])), [0, 3, 6])  # the input: block ends
    np.testing.assert_array_equal(box_samples(Phi, 0, np.array([1, 3, 3])), np.arange(7))  # a state: all


def test_bad_values_are_named() -> None:
    Phi, Gam, x_min, x_max = _model()
    with pytest.raises(ValueError, match="^r:"):
        condense(Phi, Gam, np.ones(4), 0.0, BLOCKS, (-1.0, 1.0), x_min, x_max)
    with pytest.raises(ValueError, match="^move bounds"):
        condense(Phi, Gam, np.ones(4), 1.0, BLOCKS, (1.0, -1.0), x_min, x_max)
    with pytest.raises(ValueError, match="^q:"):
        condense(Phi, Gam, -np.ones(4), 1.0, BLOCKS, (-1.0, 1.0), x_min, x_max)
