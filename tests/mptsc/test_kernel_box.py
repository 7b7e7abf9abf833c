"""The state box in the compiled kernel against a plain NumPy reference of its definition.

The kernel decides feasibility of most candidates from one input interval per step (see
:func:`mptsc.kernel._feasible_interval`); the definition is the violation sum
Σ_l Σ_i max(0, x̂_li − hi_i, lo_i − x̂_li) with x̂_li = fl(b_li + fl(u γ_li)). The reference here
computes those sums directly, in the kernel's operation order (b by sequential sums, as the
kernel does, so the predictions are the same doubles), and the choice from them: the chosen
index and ``feasible_costs`` must be identical, also for predictions exactly on a bound, γ = 0,
no feasible candidate and non-finite states.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mptsc.kernel import (
    assemble_tables,
    feasible_costs,
    make_workspace,
    select_index,
)
from tests.mptsc.reference import reference_choice

_SAFE_MAGNITUDE = 1e300


@np.errstate(over="ignore", invalid="ignore")
def _predictions(tables, x):
    """b (n_p, p) = Φ_l x summed in the kernel's order."""
    n_p, p = tables.gamma.shape
    b = np.zeros((n_p, p))
    for point in range(n_p):
        for i in range(p):
            s = 0.0
            for k in range(p):
                s += float(tables.phi[point, i, k]) * float(x[k])
            b[point, i] = s
    return b


@np.errstate(over="ignore", invalid="ignore")
def _reference_costs(tables, b, x, x_f):
    """J (n_u,) with the kernel's operations in its order (see the module docstring of
    mptsc.kernel): e_q = z_q + u h_q, ((e_0² + e_1²) + ...), weight (w Σ + (r u) u)."""
    n_p, p = tables.gamma.shape
    m = tables.factor.shape[0]
    u = tables.inputs
    side = x[0] - x_f[0]
    effort = tables.r * u * u
    J = np.zeros(u.shape)
    for point in range(n_p):
        z = np.zeros(m)
        for q in range(m):
            s = 0.0
            for k in range(p):
                s += tables.factor[q, k] * (b[point, k] - x_f[k])
            z[q] = s
        square = np.zeros(u.shape)
        for q in range(m):
            e = z[q] + u * tables.gamma_f[point, q]
            square = e * e if q == 0 else square + e * e
        a0 = b[point, 0] - x_f[0]
        w = np.where((a0 + u * tables.gamma[point, 0]) * side < 0.0, tables.zeta, 1.0)
        J = J + tables.weights[point] * (w * square + effort)
    return J


@np.errstate(over="ignore", invalid="ignore")
def _reference_violation(tables, b):
    """The violation sums of the definition (+inf for a non-finite prediction where the step is
    not safe, i.e. some |b_li| + reach_li >= 1e300)."""
    n_p, p = tables.gamma.shape
    u = tables.inputs
    V = np.zeros(u.shape)
    safe = all(abs(b[point, i]) + tables.reach[point, i] < _SAFE_MAGNITUDE
               for point in range(n_p) for i in range(p))
    for point in range(n_p):
        if safe:
            for i in tables.bounded:
                xh = b[point, i] + u * tables.gamma[point, i]
                lo, hi = tables.x_min[i], tables.x_max[i]
                V = V + np.array([max(0.0, v - hi, lo - v) for v in xh])
        else:
            for i in range(p):
                xh = b[point, i] + u * tables.gamma[point, i]
                lo, hi = tables.x_min[i], tables.x_max[i]
                for j, v in enumerate(xh):
                    if not math.isfinite(v):
                        V[j] = math.inf
                    elif v > hi:
                        V[j] += v - hi
                    elif v < lo:
                        V[j] += lo - v
    return V


def _check(tables, x, x_f, work=None):
    x = np.asarray(x, dtype=np.float64)
    x_f = np.asarray(x_f, dtype=np.float64)
    work = make_workspace(tables) if work is None else work
    b = _predictions(tables, x)
    J = _reference_costs(tables, b, x, x_f)
    V = _reference_violation(tables, b)
    chosen = select_index(tables, x, x_f, work)
    np.testing.assert_array_equal(work.b, b)
    np.testing.assert_array_equal(work.costs, J)
    assert chosen == reference_choice(J, V), (chosen, reference_choice(J, V), V)
    out = np.empty(J.shape)
    feasible_costs(tables, x, x_f, work, out)
    want = np.where((V == 0.0) & (J < np.inf), J, np.inf)
    np.testing.assert_array_equal(out, want)
    return V


def _random_tables(rng, *, identity_phi=False):
    p = int(rng.integers(1, 6))
    n_p = int(rng.integers(1, 7))
    n_u = int(rng.integers(1, 30))
    if identity_phi:
        phi = np.broadcast_to(np.eye(p), (n_p, p, p)).copy()
    else:
        phi = rng.normal(size=(n_p, p, p))
    gamma = rng.normal(size=(n_p, p)) * 10.0 ** rng.integers(-4, 3, size=(n_p, p))
    gamma[rng.uniform(size=gamma.shape) < 0.15] = 0.0
    kind = rng.integers(0, 3)
    if kind == 0:
        inputs = np.sort(rng.uniform(-3, 3, n_u))
    elif kind == 1:  # unsorted with repeats, as an adaptive set can be
        inputs = rng.choice([-2.0, -1.0, -0.25, 0.0, 0.5, 1.0, 2.0], n_u)
    else:
        inputs = np.linspace(-1000.0, 1000.0, n_u)
    m = int(rng.integers(1, p + 1))
    factor = rng.normal(size=(m, p))
    x_min = np.where(rng.uniform(size=p) < 0.6, rng.uniform(-3, 0.5, p), -np.inf)
    x_max = np.where(rng.uniform(size=p) < 0.6, rng.uniform(-0.5, 3, p), np.inf)
    x_max = np.maximum(x_max, x_min)
    if rng.uniform() < 0.1:  # a point box
        i = int(rng.integers(0, p))
        x_min[i] = x_max[i] = rng.uniform(-1, 1)
    return assemble_tables(phi, gamma, factor, inputs, dt_j=0.1, lam=0.9,
                           r=float(rng.uniform(0, 0.1)), zeta=3.0, x_min=x_min, x_max=x_max)


def _on_bound_state(rng, tables):
    """A state putting some candidate's prediction exactly on a bound (identity Φ: b = x), with
    the other states random; None if no bounded state has γ != 0 at the first point."""
    p = tables.gamma.shape[1]
    x = rng.normal(size=p)
    choices = [i for i in tables.bounded if tables.gamma[0, i] != 0.0]
    if not choices:
        return None
    i = int(rng.choice(choices))
    j = int(rng.integers(0, tables.inputs.size))
    g = tables.gamma[0, i]
    y = tables.inputs[j] * g
    bound = tables.x_max[i] if np.isfinite(tables.x_max[i]) else tables.x_min[i]
    if rng.uniform() < 0.5 and np.isfinite(tables.x_min[i]):
        bound = tables.x_min[i]
    v = bound - y
    for _ in range(8):  # nudge until fl(v + y) == bound
        s = v + y
        if s == bound:
            break
        v = np.nextafter(v, np.inf if s < bound else -np.inf)
    v = np.nextafter(v, rng.choice([-np.inf, np.inf])) if rng.uniform() < 0.2 else v
    x[i] = v
    return x


@pytest.mark.parametrize("seed", range(6))
def test_choice_and_feasible_costs_match_the_definition(seed):
    rng = np.random.default_rng(seed)
    zeros = none_feasible = 0
    for _ in range(150):
        tables = _random_tables(rng)
        work = make_workspace(tables)
        p = tables.gamma.shape[1]
        for _ in range(20):
            x = rng.normal(size=p) * rng.choice([0.1, 1.0, 10.0])
            x_f = np.zeros(p)
            x_f[0] = rng.normal()
            V = _check(tables, x, x_f, work)
            zeros += int(np.any(V == 0))
            none_feasible += int(not np.any(V == 0))
    assert zeros > 0 and none_feasible > 0


@pytest.mark.parametrize("seed", range(6))
def test_predictions_exactly_on_a_bound(seed):
    rng = np.random.default_rng(100 + seed)
    hits = 0
    for _ in range(300):
        tables = _random_tables(rng, identity_phi=True)
        x = _on_bound_state(rng, tables)
        if x is None:
            continue
        x_f = np.zeros(x.size)
        V = _check(tables, x, x_f)
        b = _predictions(tables, x)
        on = b[0][:, None] + tables.inputs[None, :] * tables.gamma[0][:, None]
        hits += int(np.any((on == tables.x_max[:, None]) | (on == tables.x_min[:, None])))
        assert V.shape == tables.inputs.shape
    assert hits > 50


def test_bound_hit_by_the_only_feasible_candidates():
    """Predictions of several candidates exactly on both bounds of a point box and one ulp off:
    only those on it are feasible."""
    inputs = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
    gamma = np.array([[0.0, 0.1]])
    tables = assemble_tables(np.eye(2)[None], gamma, np.eye(2)[:1], inputs, dt_j=1.0, lam=1.0,
                             r=0.0, zeta=1.0, x_min=np.array([-np.inf, 0.3]),
                             x_max=np.array([np.inf, 0.3]))
    for j in range(inputs.size):
        x = np.array([0.0, 0.3 - inputs[j] * 0.1])
        for dx in (0.0, 1.0, -1.0):
            xx = x.copy()
            if dx:
                xx[1] = np.nextafter(xx[1], dx * np.inf)
            _check(tables, xx, np.zeros(2))


def test_gamma_zero_no_feasible_candidate_and_non_finite_states():
    rng = np.random.default_rng(7)
    phi = rng.normal(size=(3, 3, 3))
    gamma = rng.normal(size=(3, 3))
    gamma[:, 1] = 0.0  # the bounded state 1 does not move with u
    inputs = np.linspace(-2.0, 2.0, 9)
    tables = assemble_tables(phi, gamma, rng.normal(size=(2, 3)), inputs, dt_j=0.1, lam=0.9,
                             r=0.01, zeta=2.0, x_min=np.array([-np.inf, -0.5, -1.0]),
                             x_max=np.array([np.inf, 0.5, 1.0]))
    work = make_workspace(tables)
    seen_none = False
    for scale in (0.01, 0.1, 1.0, 10.0, 1e3, 1e150, 1e299, 1e301):
        for _ in range(30):
            x = rng.normal(size=3) * scale
            V = _check(tables, x, np.array([0.3, 0.0, 0.0]), work)
            seen_none |= not np.any(V == 0)
    assert seen_none
    for bad in (np.inf, -np.inf, np.nan):
        for k in range(3):
            x = rng.normal(size=3)
            x[k] = bad
            _check(tables, x, np.zeros(3), work)
            _check(tables, np.zeros(3), np.where(np.arange(3) == k, bad, 0.0), work)


def test_a_single_feasible_candidate_among_many():
    """The paper's box on a benchmark-like case: feasible sets of a candidate or two."""
    rng = np.random.default_rng(3)
    A = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [-1, -4, -6, -4.0]])
    phi = np.array([np.linalg.matrix_power(np.eye(4) + 0.1 * A, point) for point in range(1, 6)])
    gamma = np.array([sum(np.linalg.matrix_power(np.eye(4) + 0.1 * A, k)[:, 3] * 0.1
                          for k in range(point)) for point in range(1, 6)])
    inputs = np.linspace(-1000.0, 1000.0, 71)
    box = np.array([np.inf, 0.6, 3.0, np.inf])
    tables = assemble_tables(phi, gamma, np.eye(4)[:1], inputs, dt_j=0.1, lam=0.95, r=0.0,
                             zeta=5.0, x_min=-box, x_max=box)
    work = make_workspace(tables)
    for _ in range(500):
        x = rng.normal(size=4) * np.array([1.0, 0.3, 1.5, 20.0])
        _check(tables, x, np.array([rng.normal(), 0, 0, 0]), work)


def test_a_compiled_loop_keeps_no_reference_counting_per_step():
    """Performance guard: numba's reference-count pruning leaves no NRT_incref in a compiled
    loop that calls select_index with a state box (it did leave ~40 per step, +0.2 µs, when
    the kernel's step was shaped differently; see the note in mptsc/kernel.py)."""
    from numba import njit

    @njit
    def replay(tables, work, states, targets):
        total = 0
        for k in range(states.shape[0]):
            total += select_index(tables, states[k], targets[k], work)
        return total

    box = np.array([np.inf, 0.6, 3.0, np.inf])
    rng = np.random.default_rng(0)
    tables = assemble_tables(rng.normal(size=(5, 4, 4)), rng.normal(size=(5, 4)),
                             np.eye(4)[:1], np.linspace(-1.0, 1.0, 71), dt_j=0.1, lam=0.95,
                             r=0.0, zeta=5.0, x_min=-box, x_max=box)
    states = rng.normal(size=(4, 4))
    replay(tables, make_workspace(tables), states, states)
    (ir,) = replay.inspect_llvm().values()
    assert ir.count("call void @NRT_incref") == 0
