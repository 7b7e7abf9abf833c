"""The compiled MPTSC step: score every candidate input and pick the cheapest (numba).

The tables are computed once per controller (see :class:`mptsc.controller.TrajectorySetController`);
the step itself only does arithmetic on them. Other compiled code (closed-loop simulations, the
bench emulator) calls :func:`select_index` inside its own ``@njit`` loop with a
:class:`ControllerTables` and a :class:`Workspace`; nothing here allocates or validates.

Cost of candidate ``u_j`` (see the controller contract)::

    J_j = Σ_l Δt_J λ^l ( w_lj ‖F (x̂_l − x_f)‖² + r u_j² ),  x̂_l = Φ_l x + Γ_l u_j,  Q = Fᵀ F
    w_lj = ζ if (x̂_l[0] − x_ref)(x[0] − x_ref) < 0 else 1

Loops run over candidates innermost with one accumulator per candidate, so a candidate's result
does not depend on its position (no fastmath, no reassociation across candidates); LLVM
vectorises them across candidates. For m = 1..4 weighted rows the cost pass is one fused loop
per point with the general path's operations in the general path's order (the C firmware's
double build repeats that order for m = 2 and is compared bit for bit). The choice scans four
interleaved candidate lanes and merges them (same index as one scan, see
:func:`_least_feasible`): one scan's compare-and-select chain cost ~90 ns of a ~410 ns
step at n_u = 71, n_p = 5. A state box costs one classifying pass over the candidates (the
feasible inputs form one interval, see :func:`_feasible_interval`), not one pass per point and
bounded state: ~0.35 instead of ~0.47 µs at n_u = 71, n_p = 5 with the paper's box.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

#: |prediction| below which the fast path may skip the per-candidate finiteness check.
_SAFE_MAGNITUDE = 1e300


class ControllerTables(NamedTuple):
    """Precomputed data of one controller; all arrays float64 C-contiguous unless noted.

    phi (n_p, p, p), gamma (n_p, p): prediction tables; factor (m, p): Q = factorᵀ factor;
    gamma_f (n_p, m) = factor @ gamma_l; inputs (n_u,); weights (n_p,) = Δt_J λ^l;
    x_min, x_max (p,) (±inf where unbounded); bounded (n_b,) int64 indices with a finite bound;
    reach (n_p, p) = max|u| |Γ_l| (how far an input can move a prediction).
    """

    phi: np.ndarray
    gamma: np.ndarray
    factor: np.ndarray
    gamma_f: np.ndarray
    inputs: np.ndarray
    weights: np.ndarray
    r: float
    zeta: float
    x_min: np.ndarray
    x_max: np.ndarray
    bounded: np.ndarray
    reach: np.ndarray


def assemble_tables(
    phi: np.ndarray,
    gamma: np.ndarray,
    factor: np.ndarray,
    inputs: np.ndarray,
    *,
    dt_j: float,
    lam: float,
    r: float,
    zeta: float,
    x_min: np.ndarray,
    x_max: np.ndarray,
) -> ControllerTables:
    """The one place that derives the cost tables from prediction tables and weights.

    phi (n_p, p, p), gamma (n_p, p), factor (m, p) with Q = factorᵀ factor (zero rows allowed,
    so batches can share m), inputs (n_u,), dt_j = Δt_J in s, decay λ, bounds (p,). Arguments
    are trusted (checked by the caller, e.g. :class:`mptsc.TrajectorySetController`).
    """
    n_p = gamma.shape[0]
    return ControllerTables(
        phi=np.ascontiguousarray(phi, dtype=np.float64),
        gamma=np.ascontiguousarray(gamma, dtype=np.float64),
        factor=np.ascontiguousarray(factor, dtype=np.float64),
        gamma_f=np.ascontiguousarray(gamma @ factor.T),
        inputs=np.ascontiguousarray(inputs, dtype=np.float64),
        weights=dt_j * float(lam) ** np.arange(1, n_p + 1, dtype=np.float64),
        r=float(r),
        zeta=float(zeta),
        x_min=np.ascontiguousarray(x_min, dtype=np.float64),
        x_max=np.ascontiguousarray(x_max, dtype=np.float64),
        bounded=np.flatnonzero(np.isfinite(x_min) | np.isfinite(x_max)).astype(np.int64),
        reach=np.ascontiguousarray(np.max(np.abs(inputs)) * np.abs(gamma)),
    )


class Workspace(NamedTuple):
    """Scratch buffers of one step: b (n_p, p), z (n_p, m), square (n_u,), costs (n_u,),
    violation (n_u,), effort (n_u,) = r u_j² (computed once per step, used at every point)."""

    b: np.ndarray
    z: np.ndarray
    square: np.ndarray
    costs: np.ndarray
    violation: np.ndarray
    effort: np.ndarray


@njit(cache=True)
def new_workspace(tables):  # pragma: no cover - compiled
    """Allocate the scratch buffers for ``tables`` inside compiled code (one per loop)."""
    n_p, p = tables.gamma.shape
    m = tables.factor.shape[0]
    n_u = tables.inputs.shape[0]
    return Workspace(
        np.zeros((n_p, p)), np.zeros((n_p, m)), np.zeros(n_u), np.zeros(n_u), np.zeros(n_u),
        np.zeros(n_u),
    )


def make_workspace(tables: ControllerTables) -> Workspace:
    """Allocate the scratch buffers for ``tables`` (one per thread or loop that steps)."""
    return Workspace(*new_workspace(tables))


@njit(cache=True, inline="always")
def evaluate_candidates(tables, x, x_f, work):  # pragma: no cover - compiled
    """Fill ``work.costs`` (J_j) and ``work.violation``.

    ``violation[j]`` is 0.0 exactly where the box violation sum of candidate j,
    Σ_l Σ_(i bounded) max(0, x̂_li − x_max_i, x_min_i − x̂_li), is 0 (with +inf for a prediction
    that is not finite when the step is not ``safe``), and positive elsewhere: that sum, except
    in a ``safe`` step (predictions far from overflow) where some candidate has violation 0,
    where an infeasible candidate's entry is +inf instead of its sum. :func:`choose_index` and
    :func:`feasible_costs` give the same results either way (they test for 0, and a least-
    violation choice among candidates including a 0 picks among the zeros); a step without a
    zero always holds the sums.

    In a ``safe`` step with bounded states the feasible candidates are those inside one input
    interval (:func:`_feasible_interval`): one classifying pass over the candidates replaces a
    pass per point and bounded state; candidates within rounding of its ends get the sums.
    """
    phi = tables.phi
    gamma = tables.gamma
    factor = tables.factor
    gamma_f = tables.gamma_f
    inputs = tables.inputs
    n_p, p = gamma.shape
    m = factor.shape[0]
    n_u = inputs.shape[0]
    b = work.b
    z = work.z
    square = work.square
    costs = work.costs
    violation = work.violation
    x_ref = x_f[0]
    side = x[0] - x_ref
    r = tables.r
    zeta = tables.zeta

    safe = True
    for point in range(n_p):
        for i in range(p):
            s = 0.0
            for k in range(p):
                s += phi[point, i, k] * x[k]
            b[point, i] = s
            if not (abs(s) + tables.reach[point, i] < _SAFE_MAGNITUDE):
                safe = False
        for q in range(m):
            s = 0.0
            for k in range(p):
                s += factor[q, k] * (b[point, k] - x_f[k])
            z[point, q] = s

    n_b = tables.bounded.shape[0]
    boxed = safe and n_b > 0
    in_lo = -math.inf
    in_hi = math.inf
    out_lo = -math.inf
    out_hi = math.inf
    if boxed:
        in_lo, in_hi, out_lo, out_hi, derived = _feasible_interval(
            gamma, tables.x_min, tables.x_max, tables.bounded, b
        )
        if not derived:  # nothing claimed: every candidate is in the band
            in_lo = math.inf
            out_lo = -math.inf
            out_hi = math.inf
    effort = work.effort
    for j in range(n_u):
        costs[j] = 0.0
        violation[j] = 0.0
        u = inputs[j]
        effort[j] = r * u * u  # the same (r u) u as at every point: hoisted, not reordered
    for point in range(n_p):
        weight = tables.weights[point]
        a0 = b[point, 0] - x_ref
        g0 = gamma[point, 0]
        if m == 1:
            # One weighted state (the paper's Q = diag(q11, 0, ...)): one fused pass with the
            # operations, and their order, of the general path below (0 + e0² is e0² exactly,
            # e0² >= +0 or NaN).
            z0 = z[point, 0]
            h0 = gamma_f[point, 0]
            for j in range(n_u):
                u = inputs[j]
                e0 = z0 + u * h0
                w = zeta if (a0 + u * g0) * side < 0.0 else 1.0
                costs[j] += weight * (w * (e0 * e0) + effort[j])
        elif m == 2:
            # The tuner's case (q11, q22): one fused pass with the operations, and their
            # order, of the general path below (e0² + e1², then the weighting).
            z0 = z[point, 0]
            h0 = gamma_f[point, 0]
            z1 = z[point, 1]
            h1 = gamma_f[point, 1]
            for j in range(n_u):
                u = inputs[j]
                e0 = z0 + u * h0
                e1 = z1 + u * h1
                w = zeta if (a0 + u * g0) * side < 0.0 else 1.0
                costs[j] += weight * (w * (e0 * e0 + e1 * e1) + effort[j])
        elif m == 3:
            # Three weighted rows: fused, same operations and order as the general path.
            z0 = z[point, 0]
            h0 = gamma_f[point, 0]
            z1 = z[point, 1]
            h1 = gamma_f[point, 1]
            z2 = z[point, 2]
            h2 = gamma_f[point, 2]
            for j in range(n_u):
                u = inputs[j]
                e0 = z0 + u * h0
                e1 = z1 + u * h1
                e2 = z2 + u * h2
                w = zeta if (a0 + u * g0) * side < 0.0 else 1.0
                costs[j] += weight * (w * (e0 * e0 + e1 * e1 + e2 * e2) + effort[j])
        elif m == 4:
            # Four weighted rows (the paper study's diagonal Q): fused, same operations and
            # order as the general path (((e0² + e1²) + e2²) + e3²).
            z0 = z[point, 0]
            h0 = gamma_f[point, 0]
            z1 = z[point, 1]
            h1 = gamma_f[point, 1]
            z2 = z[point, 2]
            h2 = gamma_f[point, 2]
            z3 = z[point, 3]
            h3 = gamma_f[point, 3]
            for j in range(n_u):
                u = inputs[j]
                e0 = z0 + u * h0
                e1 = z1 + u * h1
                e2 = z2 + u * h2
                e3 = z3 + u * h3
                w = zeta if (a0 + u * g0) * side < 0.0 else 1.0
                costs[j] += weight * (w * (e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3) + effort[j])
        else:
            for j in range(n_u):
                square[j] = 0.0
            for q in range(m):
                zq = z[point, q]
                hq = gamma_f[point, q]
                for j in range(n_u):
                    e = zq + inputs[j] * hq
                    square[j] += e * e
            for j in range(n_u):
                u = inputs[j]
                w = zeta if (a0 + u * g0) * side < 0.0 else 1.0
                costs[j] += weight * (w * square[j] + effort[j])
        if boxed and point == n_p - 1:
            # Candidates inside the interval are feasible (0), finite ones beyond its outer
            # ends are not (+inf); the others (within rounding of an end, or not finite) are
            # in the band. counts = number inside + 2^32 number in the band.
            counts = 0
            for j in range(n_u):
                u = inputs[j]
                inner = (u > in_lo) & (u < in_hi)
                violation[j] = 0.0 if inner else math.inf
                beyond = ((u < out_lo) | (u > out_hi)) & (abs(u) < math.inf)
                counts += (1 if inner else 0) + (0 if (inner | beyond) else _BAND_COUNT)
            if counts >= _BAND_COUNT or counts == 0:
                # A candidate in the band, or none feasible (the least-violation choice then
                # compares the sums): the sums.
                _summed_violation(tables, b, violation)
    if not safe:
        _checked_violation(tables, b, violation)


# The rare paths below (and _feasible_interval) are separate functions, and the classifying
# pass sits in the last point's iteration, because numba's reference-count pruning is sensitive
# to the size and shape of the inlined step: with them inlined (or the pass after the loop, or
# _feasible_interval's loops nested the other way round) ~40 NRT incref/decref calls stayed in
# every step of a compiled loop calling select_index (~+0.2 µs; numba 0.68, seen by counting
# NRT_incref in the loop's LLVM IR, as tests/mptsc/test_kernel_box.py does).


@njit(cache=True)
def _checked_violation(tables, b, violation):  # pragma: no cover - compiled
    """Add the box violation sums to ``violation`` (zeroed), +inf where a prediction is not
    finite: the path of a step whose predictions might overflow (not ``safe``)."""
    gamma = tables.gamma
    inputs = tables.inputs
    n_p, p = gamma.shape
    n_u = inputs.shape[0]
    for point in range(n_p):
        for i in range(p):
            bl = b[point, i]
            g = gamma[point, i]
            lo = tables.x_min[i]
            hi = tables.x_max[i]
            for j in range(n_u):
                xh = bl + inputs[j] * g
                if not math.isfinite(xh):
                    violation[j] = math.inf
                elif xh > hi:
                    violation[j] += xh - hi
                elif xh < lo:
                    violation[j] += lo - xh


@njit(cache=True)
def _summed_violation(tables, b, violation):  # pragma: no cover - compiled
    """Set ``violation`` to Σ_l Σ_(i bounded) max(0, x̂_li − x_max_i, x_min_i − x̂_li) (added
    point by point, bounded state by bounded state): the sums of a ``safe`` step."""
    gamma = tables.gamma
    inputs = tables.inputs
    n_p = gamma.shape[0]
    n_u = inputs.shape[0]
    for j in range(n_u):
        violation[j] = 0.0
    for point in range(n_p):
        for n in range(tables.bounded.shape[0]):
            i = tables.bounded[n]
            bl = b[point, i]
            g = gamma[point, i]
            lo = tables.x_min[i]
            hi = tables.x_max[i]
            for j in range(n_u):
                xh = bl + inputs[j] * g
                violation[j] += max(0.0, xh - hi, lo - xh)


#: margin of the feasible input interval relative to the magnitudes in x̂ = b + u γ (~450 ulp;
#: the rounding of x̂ and of the interval's ends together stays below 10 ulp of them).
_MARGIN = 1e-13
#: absolute margin (in the prediction and in the input) covering underflow.
_TINY = 1e-300
#: weight of a band candidate in the classification's count (see evaluate_candidates).
_BAND_COUNT = 1 << 32


@njit(cache=True)
def _feasible_interval(gamma, x_min, x_max, bounded, b):  # pragma: no cover - compiled
    """(in_lo, in_hi, out_lo, out_hi, derived) of a step whose predictions are finite: every
    finite input u with in_lo < u < in_hi has all bounded predictions fl(b_li + fl(u γ_li))
    within [x_min_i, x_max_i], every finite u < out_lo or u > out_hi has one outside.
    derived = False (nothing claimed) for bounds NaN or crossed, or γ too small to invert.

    fl(b + fl(u γ)) is monotone in u (rounding is), so per (l, i) the inputs it keeps within
    [lo, hi] form an interval with ends (lo − b)/γ, (hi − b)/γ up to rounding. The margin
    m >= m_li = 1e-13 (|b| + |lo| + |hi|) / |γ| (finite bounds only, plus 1e-300 terms for
    underflow) exceeds that rounding and the rounding of x̂ at u' = end ± m (where
    |u' γ| <= |b| + |bound| + m |γ|), by ~100x: u' is on the claimed side, and monotonicity
    carries the claim to every u beyond u'. One m, the largest, serves every (l, i) (wider
    is still sound). The interval is capped where |u γ| reaches 1e300 for some (l, i), so an
    inner u cannot overflow a prediction even if ``reach`` was computed for other inputs.
    """
    n_p = gamma.shape[0]
    lower = -math.inf
    upper = math.inf
    spread = 0.0  # max (|b| + |lo| + |hi|) / |γ|
    scale_max = 0.0  # max 1/|γ|
    scale_min = math.inf  # min 1/|γ|
    derived = True
    for point in range(n_p):
        for n in range(bounded.shape[0]):
            i = bounded[n]
            lo = x_min[i]
            hi = x_max[i]
            derived &= lo <= hi
            bl = b[point, i]
            g = gamma[point, i]
            if g == 0.0:
                # x̂ = b + (±0) == b for every finite u: all inside or all outside.
                if not (lo <= bl and bl <= hi):
                    lower = math.inf
                continue
            inv = 1.0 / g
            scale = abs(inv)
            size = abs(bl) + (abs(lo) if lo > -math.inf else 0.0) + (abs(hi) if hi < math.inf else 0.0)
            spread = max(spread, size * scale)
            scale_max = max(scale_max, scale)
            scale_min = min(scale_min, scale)
            t_lo = (lo - bl) * inv
            t_hi = (hi - bl) * inv
            lower = max(lower, min(t_lo, t_hi))
            upper = min(upper, max(t_lo, t_hi))
    m = _MARGIN * spread + _TINY * scale_max + _TINY
    # m < 1e290 keeps every (|b| + |bound|) / |γ| below 1e303: the ends of finite bounds are
    # finite (not overflowed), those of infinite ones ±inf.
    derived &= m < 1e290
    cap = 1e300 * scale_min
    in_lo = max(lower + m, -cap)
    in_hi = min(upper - m, cap)
    return in_lo, in_hi, lower - m, upper + m, derived


@njit(cache=True, inline="always")
def _better(i, c, best, best_cost):  # pragma: no cover - compiled
    """Whether lane result (i, c) beats (best, best_cost): a lower cost, or the same cost at a
    lower index; i = -1 (no feasible candidate in the lane) never wins."""
    return i >= 0 and (best < 0 or c < best_cost or (c == best_cost and i < best))


@njit(cache=True, inline="always")
def _least_feasible(costs, violation):  # pragma: no cover - compiled
    """Lowest index of the least finite cost among zero-violation candidates, -1 if none.

    Four interleaved scans (j mod 4) with their own running minimum, merged at the end: the
    same index as one scan (strict ``<`` keeps the first minimum in every lane, the merge takes
    the lowest index among equal minima; NaN and +inf never win), without one scan's
    compare-and-select dependency from candidate to candidate (~4x the throughput).
    """
    n = costs.shape[0]
    i0 = -1
    i1 = -1
    i2 = -1
    i3 = -1
    c0 = math.inf
    c1 = math.inf
    c2 = math.inf
    c3 = math.inf
    j = 0
    while j + 4 <= n:
        c = costs[j]
        if violation[j] == 0.0 and c < c0:
            i0 = j
            c0 = c
        c = costs[j + 1]
        if violation[j + 1] == 0.0 and c < c1:
            i1 = j + 1
            c1 = c
        c = costs[j + 2]
        if violation[j + 2] == 0.0 and c < c2:
            i2 = j + 2
            c2 = c
        c = costs[j + 3]
        if violation[j + 3] == 0.0 and c < c3:
            i3 = j + 3
            c3 = c
        j += 4
    while j < n:  # the tail joins lane 0 (its indices are above every lane-0 index so far)
        c = costs[j]
        if violation[j] == 0.0 and c < c0:
            i0 = j
            c0 = c
        j += 1
    best = i0
    best_cost = c0
    if _better(i1, c1, best, best_cost):
        best = i1
        best_cost = c1
    if _better(i2, c2, best, best_cost):
        best = i2
        best_cost = c2
    if _better(i3, c3, best, best_cost):
        best = i3
    return best


@njit(cache=True, inline="always")
def choose_index(costs, violation):  # pragma: no cover - compiled
    """Index of the feasible candidate with the least cost (ties: lower index); if none is
    feasible (zero violation and finite cost), the least violation, then the least cost."""
    best = _least_feasible(costs, violation)
    if best >= 0:
        return best
    best = 0
    best_violation = violation[0]
    best_cost = costs[0] if costs[0] < math.inf else math.inf
    for j in range(1, costs.shape[0]):
        v = violation[j]
        c = costs[j] if costs[j] < math.inf else math.inf
        if v < best_violation or (v == best_violation and c < best_cost):
            best = j
            best_violation = v
            best_cost = c
    return best


@njit(cache=True, inline="always")
def select_index(tables, x, x_f, work):  # pragma: no cover - compiled
    """One MPTSC step: the index into ``tables.inputs`` of the input to apply at state ``x`` (p,)
    with target state ``x_f`` (p,). Call from compiled loops; ``work`` from :func:`make_workspace`."""
    evaluate_candidates(tables, x, x_f, work)
    return choose_index(work.costs, work.violation)


@njit(cache=True)
def feasible_costs(tables, x, x_f, work, out):  # pragma: no cover - compiled
    """Write J_j into ``out`` (n_u,), +inf where candidate j is infeasible."""
    evaluate_candidates(tables, x, x_f, work)
    for j in range(out.shape[0]):
        c = work.costs[j]
        out[j] = c if (work.violation[j] == 0.0 and c < math.inf) else math.inf


@njit(cache=True)
def _all_finite(x, x_f):  # pragma: no cover - compiled
    for k in range(x.shape[0]):
        if not (math.isfinite(x[k]) and math.isfinite(x_f[k])):
            return False
    return True


@njit(cache=True)
def checked_select_index(tables, x, x_f, work):  # pragma: no cover - compiled
    """:func:`select_index` for the Python entry: returns -1 if ``x`` or ``x_f`` is not finite."""
    if not _all_finite(x, x_f):
        return -1
    return select_index(tables, x, x_f, work)


@njit(cache=True)
def checked_feasible_costs(tables, x, x_f, work, out):  # pragma: no cover - compiled
    """:func:`feasible_costs` for the Python entry: returns False if ``x`` or ``x_f`` is not finite."""
    if not _all_finite(x, x_f):
        return False
    feasible_costs(tables, x, x_f, work, out)
    return True


def entry_point(dispatcher, *args):
    """The compiled entry of ``dispatcher`` for the types of ``args``, skipping per-call type
    dispatch (about 2 µs for a NamedTuple of arrays). Compiles, or loads from the disk cache."""
    from numba import typeof

    return dispatcher.compile(tuple(typeof(a) for a in args))
