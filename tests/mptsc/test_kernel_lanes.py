"""The MPTSC step in lanes (:mod:`mptsc.kernel_lanes`) against the one-controller step.

Every lane must get the index :func:`mptsc.kernel.select_index` gives its controller alone:
either from the lane kernel's fast path or, for a flagged lane, from ``select_index`` itself;
lanes beside a non-finite or overflowing one are unaffected. The cases mirror
tests/mptsc/test_kernel_box.py: random tables, predictions exactly on a bound, γ = 0, no
feasible candidate, crossed bounds and states near overflow.
"""

from __future__ import annotations

import numpy as np
import pytest

from mptsc.adaptive_inputs import adaptive_pattern, fill_adaptive_inputs, fill_adaptive_lanes
from mptsc.kernel import assemble_tables, evaluate_candidates, make_workspace, select_index
from mptsc.kernel_lanes import load_lane, new_lane_tables, new_lane_workspace, select_lanes


def _batch(rng, n_lanes, shape=None):
    """n_lanes random ControllerTables of one shape (random, or ``shape`` = (p, n_p, n_u, m))
    and one set of bounded states (as the lanes of one loop have), each with its own tables,
    weights, bounds and input set."""
    if shape is None:
        p = int(rng.integers(1, 6))
        n_p = int(rng.integers(1, 7))
        n_u = int(rng.integers(1, 30))
        m = int(rng.integers(1, p + 1))
    else:
        p, n_p, n_u, m = shape
    has_lo = rng.uniform(size=p) < 0.6
    has_hi = rng.uniform(size=p) < 0.6
    out = []
    for _ in range(n_lanes):
        phi = rng.normal(size=(n_p, p, p))
        gamma = rng.normal(size=(n_p, p)) * 10.0 ** rng.integers(-4, 3, size=(n_p, p))
        gamma[rng.uniform(size=gamma.shape) < 0.15] = 0.0
        if rng.uniform() < 0.5:
            inputs = np.sort(rng.uniform(-3, 3, n_u))
        else:  # with repeats, as an adaptive set can have
            inputs = rng.choice([-2.0, -1.0, -0.25, 0.0, 0.5, 1.0, 2.0], n_u)
        x_min = np.where(has_lo, rng.uniform(-3, 0.5, p), -np.inf)
        x_max = np.where(has_hi, rng.uniform(-0.5, 3, p), np.inf)
        if rng.uniform() < 0.8:
            x_max = np.maximum(x_max, x_min)  # else possibly crossed: no interval is derived
        out.append(assemble_tables(phi, gamma, rng.normal(size=(m, p)), inputs, dt_j=0.1,
                                   lam=float(rng.uniform(0.5, 1.0)), r=float(rng.uniform(0, 0.1)),
                                   zeta=float(rng.uniform(1, 5)), x_min=x_min, x_max=x_max))
    return out


def _lanes_of(tables):
    lanes = new_lane_tables(tables[0], len(tables))
    for c, t in enumerate(tables):
        load_lane(lanes, c, t)
    return lanes


def _check_lanes(tables, X, XF):
    """The lane step's index of every lane (fallback lanes through select_index) against
    select_index of each controller alone; returns the number of fallback lanes."""
    n_l = len(tables)
    lanes = _lanes_of(tables)
    work = new_lane_workspace(lanes)
    index = np.zeros(n_l, dtype=np.int64)
    fallback = np.zeros(n_l, dtype=bool)
    select_lanes(lanes, np.ascontiguousarray(X), np.ascontiguousarray(XF), work, index, fallback)
    for c, t in enumerate(tables):
        alone = select_index(t, X[:, c].copy(), XF[:, c].copy(), make_workspace(t))
        if fallback[c]:
            assert index[c] == -1
        else:
            assert index[c] == alone, (c, index[c], alone)
    return int(fallback.sum())


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("n_lanes", [1, 5, 12])
def test_every_lane_gets_the_index_of_its_controller_alone(seed, n_lanes):
    rng = np.random.default_rng(seed * 31 + n_lanes)
    fast = flagged = 0
    for _ in range(60):
        tables = _batch(rng, n_lanes)
        p = tables[0].gamma.shape[1]
        for _ in range(6):
            X = rng.normal(size=(p, n_lanes)) * rng.choice([0.1, 1.0, 10.0], size=n_lanes)
            XF = np.zeros((p, n_lanes))
            XF[0] = rng.normal(size=n_lanes)
            n = _check_lanes(tables, X, XF)
            flagged += n
            fast += n_lanes - n
    assert fast > 0 and flagged > 0


def test_predictions_on_a_bound_gamma_zero_and_overflow_in_single_lanes():
    """Lanes holding the kernel's hard cases (a prediction exactly on a bound, γ = 0, states up
    to overflow, non-finite states and targets) beside ordinary ones."""
    rng = np.random.default_rng(11)
    cases = 0
    for _ in range(200):
        tables = _batch(rng, 6)
        p = tables[0].gamma.shape[1]
        X = rng.normal(size=(p, 6))
        XF = np.zeros((p, 6))
        t = tables[1]
        bounded = [i for i in t.bounded if t.gamma[0, i] != 0.0]
        if bounded:  # lane 1: candidate j's first prediction exactly on a bound (Φ_0 = I)
            t.phi[0] = np.eye(p)
            i = int(rng.choice(bounded))
            j = int(rng.integers(0, t.inputs.size))
            bound = t.x_max[i] if np.isfinite(t.x_max[i]) else t.x_min[i]
            v = bound - t.inputs[j] * t.gamma[0, i]
            for _ in range(8):
                s = v + t.inputs[j] * t.gamma[0, i]
                if s == bound:
                    break
                v = np.nextafter(v, np.inf if s < bound else -np.inf)
            X[:, 1] = 0.0
            X[i, 1] = v
            cases += 1
        tables[2].gamma[:] = 0.0  # lane 2: no input moves a prediction
        X[:, 3] *= rng.choice([1e150, 1e299, 1e301])  # lane 3: near or past overflow
        X[int(rng.integers(0, p)), 4] = rng.choice([np.inf, -np.inf, np.nan])  # lane 4
        XF[0, 5] = rng.choice([np.inf, np.nan])  # lane 5: a non-finite target
        _check_lanes(tables, X, XF)
    assert cases > 50


@pytest.mark.parametrize("m", [1, 2, 3])
@pytest.mark.parametrize("n_p", [4, 5, 7, 10, 11])
def test_every_lane_gets_the_costs_of_its_controller_alone(n_p, m):
    """The cost of every candidate, bit for bit, against evaluate_candidates of each controller
    alone (an index hides most last-bit changes): for m = 2 the cost pass takes five points a
    pass and the rest one by one, so these horizons cover no, one and two five-point passes,
    with and without a remainder."""
    rng = np.random.default_rng(100 * n_p + m)
    for _ in range(8):
        tables = _batch(rng, 7, shape=(4, n_p, 23, m))
        lanes = _lanes_of(tables)
        work = new_lane_workspace(lanes)
        X = rng.normal(size=(4, 7)) * rng.choice([0.1, 1.0, 10.0], size=7)
        XF = np.zeros((4, 7))
        XF[0] = rng.normal(size=7)
        select_lanes(lanes, X, XF, work, np.zeros(7, dtype=np.int64), np.zeros(7, dtype=bool))
        for c, t in enumerate(tables):
            alone = make_workspace(t)
            evaluate_candidates(t, X[:, c].copy(), XF[:, c].copy(), alone)
            assert np.array_equal(work.costs[:, c], alone.costs), c


@pytest.mark.parametrize("ratio", [None, 1.6])
def test_the_adaptive_set_in_lanes_is_the_one_of_each_lane(ratio):
    pattern = adaptive_pattern(-50.0, 50.0, 41, 15, 0.5, ratio)
    rng = np.random.default_rng(5)
    v_prev = np.concatenate([rng.uniform(-60, 60, 9), [-0.0, 0.0, 50.0, -50.0]])
    out = np.zeros((41, v_prev.size))
    fill_adaptive_lanes(out, pattern, v_prev)
    for c, v in enumerate(v_prev):
        alone = np.zeros(41)
        fill_adaptive_inputs(alone, pattern, v)
        assert np.array_equal(out[:, c], alone)
        assert np.array_equal(np.signbit(out[:, c]), np.signbit(alone))


def test_the_lane_step_is_vectorised_across_lanes():
    """LLVM turns the cost pass and the feasible intervals (their divisions) into vector
    instructions across the lanes (any width). A call or a branch left in a lane loop makes it
    scalar again and this test fail; the speed is measured by ``mptsc benchmark sim``.
    Compiled afresh: numba does not show cached code's IR."""
    import re

    from numba import njit

    from mptsc import kernel_lanes

    tables = _batch(np.random.default_rng(2), 8)
    lanes = _lanes_of(tables)
    work = new_lane_workspace(lanes)
    p = tables[0].gamma.shape[1]
    x = np.ones((p, 8))
    costs = njit(error_model="numpy")(kernel_lanes._costs.py_func)
    intervals = njit(error_model="numpy")(kernel_lanes._feasible_intervals.py_func)
    costs(lanes, x, x, work)
    intervals(lanes, work)
    assert re.search(r"fmul <\d+ x double>", next(iter(costs.inspect_llvm().values()))), "cost pass"
    five = njit(error_model="numpy")(kernel_lanes._five_points.py_func)
    tables = _batch(np.random.default_rng(3), 8, shape=(4, 5, 23, 2))
    lanes = _lanes_of(tables)
    five(lanes, new_lane_workspace(lanes), 0)
    assert re.search(r"fmul <\d+ x double>", next(iter(five.inspect_llvm().values()))), "five points"
    assert re.search(r"fdiv <\d+ x double>", next(iter(intervals.inspect_llvm().values()))), "intervals"
