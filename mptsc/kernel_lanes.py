"""The compiled MPTSC step for L controllers at once, lane index innermost (numba).

:func:`select_lanes` is :func:`mptsc.kernel.select_index` for ``L`` independent controllers
(lanes: candidates of a tuning run advanced in lockstep), each with its own tables, state and
target. Every array keeps the lane as its last, contiguous axis (structure of arrays:
:class:`LaneTables`, :class:`LaneWorkspace`), and every loop runs over the lanes innermost, so
LLVM vectorises each operation across the lanes, including the parts that are scalar work in
one controller's step (the predictions' free response, the feasible input interval with its
divisions, the choice).

Bit identity with :func:`mptsc.kernel.select_index`: each lane performs the operations of
:func:`mptsc.kernel.evaluate_candidates` and :func:`mptsc.kernel.choose_index` in their order
(a sum over k is accumulated in memory in the same order; no fastmath, no reassociation), so
it chooses the same index. The fast path covers the common step: predictions far from
overflow (``safe``), and with a state box a derived feasible interval without a candidate in
its rounding band and with a feasible candidate. A lane outside it is flagged in ``fallback``;
the caller then runs the one-controller step for it (:func:`mptsc.kernel.select_index`), which
is the reference path, so a flagged lane gets the very same index too.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from mptsc.kernel import _MARGIN, _SAFE_MAGNITUDE, _TINY

__all__ = ["LaneTables", "LaneWorkspace", "new_lane_tables", "load_lane", "new_lane_workspace",
           "select_lanes"]


class LaneTables(NamedTuple):
    """The :class:`mptsc.kernel.ControllerTables` of L lanes, lane last: phi (n_p, p, p, L),
    gamma (n_p, p, L), factor (m, p, L), gamma_f (n_p, m, L), inputs (n_u, L), weights (n_p, L),
    r (L,), zeta (L,), x_min, x_max (p, L), bounded (n_b,) int64 (shared: which states have a
    finite bound), reach (n_p, p, L)."""

    phi: np.ndarray
    gamma: np.ndarray
    factor: np.ndarray
    gamma_f: np.ndarray
    inputs: np.ndarray
    weights: np.ndarray
    r: np.ndarray
    zeta: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray
    bounded: np.ndarray
    reach: np.ndarray


class LaneWorkspace(NamedTuple):
    """Scratch of one lane step: b (n_p, p, L), z (n_p, m, L), a0 (n_p, L), costs, effort
    (n_u, L), square and the per-lane scalars (L,): side, safe, derived, lower, upper, spread,
    scale_max, scale_min, in_lo, in_hi, out_lo, out_hi, best_cost, band; best (L,) int64."""

    b: np.ndarray
    z: np.ndarray
    a0: np.ndarray
    costs: np.ndarray
    effort: np.ndarray
    square: np.ndarray
    side: np.ndarray
    safe: np.ndarray
    derived: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    spread: np.ndarray
    scale_max: np.ndarray
    scale_min: np.ndarray
    in_lo: np.ndarray
    in_hi: np.ndarray
    out_lo: np.ndarray
    out_hi: np.ndarray
    best_cost: np.ndarray
    band: np.ndarray
    best: np.ndarray


@njit(cache=True)
def new_lane_tables(template, n_lanes):  # pragma: no cover - compiled
    """Zeroed :class:`LaneTables` of the shapes of ``template`` (a ControllerTables) for
    ``n_lanes`` lanes; fill each lane with :func:`load_lane`."""
    n_p, p = template.gamma.shape
    m = template.factor.shape[0]
    n_u = template.inputs.shape[0]
    L = n_lanes
    return LaneTables(
        np.zeros((n_p, p, p, L)), np.zeros((n_p, p, L)), np.zeros((m, p, L)), np.zeros((n_p, m, L)),
        np.zeros((n_u, L)), np.zeros((n_p, L)), np.zeros(L), np.zeros(L), np.zeros((p, L)),
        np.zeros((p, L)), template.bounded.copy(), np.zeros((n_p, p, L)),
    )


@njit(cache=True)
def load_lane(lanes, c, tables):  # pragma: no cover - compiled
    """Copy one controller's tables (ControllerTables of the shapes of ``lanes``) into lane
    ``c``: every table, the input set and the bounds."""
    n_p, p = tables.gamma.shape
    m = tables.factor.shape[0]
    for point in range(n_p):
        for i in range(p):
            for k in range(p):
                lanes.phi[point, i, k, c] = tables.phi[point, i, k]
            lanes.gamma[point, i, c] = tables.gamma[point, i]
            lanes.reach[point, i, c] = tables.reach[point, i]
        for q in range(m):
            lanes.gamma_f[point, q, c] = tables.gamma_f[point, q]
        lanes.weights[point, c] = tables.weights[point]
    for q in range(m):
        for k in range(p):
            lanes.factor[q, k, c] = tables.factor[q, k]
    for j in range(tables.inputs.shape[0]):
        lanes.inputs[j, c] = tables.inputs[j]
    for i in range(p):
        lanes.x_min[i, c] = tables.x_min[i]
        lanes.x_max[i, c] = tables.x_max[i]
    lanes.r[c] = tables.r
    lanes.zeta[c] = tables.zeta


@njit(cache=True)
def new_lane_workspace(lanes):  # pragma: no cover - compiled
    """Allocate the scratch of :func:`select_lanes` for ``lanes`` (LaneTables)."""
    n_p, p, L = lanes.gamma.shape
    m = lanes.factor.shape[0]
    n_u = lanes.inputs.shape[0]
    return LaneWorkspace(
        np.zeros((n_p, p, L)), np.zeros((n_p, m, L)), np.zeros((n_p, L)), np.zeros((n_u, L)),
        np.zeros((n_u, L)), np.zeros(L), np.zeros(L), np.zeros(L, dtype=np.bool_),
        np.zeros(L, dtype=np.bool_), np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L),
        np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L, dtype=np.bool_),
        np.zeros(L, dtype=np.int64),
    )


@njit(cache=True, error_model="numpy")
def _free_response(lanes, x, x_f, work):  # pragma: no cover - compiled
    """b_l = Φ_l x and z_l = F (b_l − x_f) per lane (sums over k in memory, in k order), and
    ``work.safe`` (|b| + reach below 1e300 everywhere)."""
    phi = lanes.phi
    factor = lanes.factor
    reach = lanes.reach
    b = work.b
    z = work.z
    safe = work.safe
    n_p, p, n_l = lanes.gamma.shape
    m = factor.shape[0]
    for c in range(n_l):
        safe[c] = True
    for point in range(n_p):
        for i in range(p):
            bl = b[point, i]
            for c in range(n_l):
                bl[c] = 0.0
            for k in range(p):
                ph = phi[point, i, k]
                xk = x[k]
                for c in range(n_l):
                    bl[c] += ph[c] * xk[c]
            rl = reach[point, i]
            for c in range(n_l):
                safe[c] &= abs(bl[c]) + rl[c] < _SAFE_MAGNITUDE
        for q in range(m):
            zq = z[point, q]
            for c in range(n_l):
                zq[c] = 0.0
            for k in range(p):
                f = factor[q, k]
                bk = b[point, k]
                xf = x_f[k]
                for c in range(n_l):
                    zq[c] += f[c] * (bk[c] - xf[c])


@njit(cache=True, error_model="numpy")
def _feasible_intervals(lanes, work):  # pragma: no cover - compiled
    """:func:`mptsc.kernel._feasible_interval` of every lane (branch-free: a γ of 0 selects
    its own case instead of skipping the division), into work.in_lo .. out_hi; lanes whose
    interval is not derived are flagged in ``work.derived`` = False."""
    gamma = lanes.gamma
    x_min = lanes.x_min
    x_max = lanes.x_max
    bounded = lanes.bounded
    b = work.b
    lower = work.lower
    upper = work.upper
    spread = work.spread
    scale_max = work.scale_max
    scale_min = work.scale_min
    derived = work.derived
    n_p, p, n_l = gamma.shape
    inf = math.inf
    for c in range(n_l):
        lower[c] = -inf
        upper[c] = inf
        spread[c] = 0.0
        scale_max[c] = 0.0
        scale_min[c] = inf
        derived[c] = True
    for point in range(n_p):
        for n in range(bounded.shape[0]):
            i = bounded[n]
            los = x_min[i]
            his = x_max[i]
            bs = b[point, i]
            gs = gamma[point, i]
            for c in range(n_l):
                lo = los[c]
                hi = his[c]
                derived[c] &= lo <= hi
                bl = bs[c]
                g = gs[c]
                zero = g == 0.0
                inv = 1.0 / g
                scale = abs(inv)
                size = abs(bl) + (abs(lo) if lo > -inf else 0.0) + (abs(hi) if hi < inf else 0.0)
                sp = max(spread[c], size * scale)
                s_max = max(scale_max[c], scale)
                s_min = min(scale_min[c], scale)
                t_lo = (lo - bl) * inv
                t_hi = (hi - bl) * inv
                low = max(lower[c], min(t_lo, t_hi))
                up = min(upper[c], max(t_lo, t_hi))
                outside = not ((lo <= bl) & (bl <= hi))
                lower[c] = (inf if outside else lower[c]) if zero else low
                upper[c] = upper[c] if zero else up
                spread[c] = spread[c] if zero else sp
                scale_max[c] = scale_max[c] if zero else s_max
                scale_min[c] = scale_min[c] if zero else s_min
    in_lo = work.in_lo
    in_hi = work.in_hi
    out_lo = work.out_lo
    out_hi = work.out_hi
    for c in range(n_l):
        mm = _MARGIN * spread[c] + _TINY * scale_max[c] + _TINY
        derived[c] &= mm < 1e290
        cap = 1e300 * scale_min[c]
        in_lo[c] = max(lower[c] + mm, -cap)
        in_hi[c] = min(upper[c] - mm, cap)
        out_lo[c] = lower[c] - mm
        out_hi[c] = upper[c] + mm


@njit(cache=True, inline="always")
def _term(u, effort, side, zeta, z0, z1, h0, h1, a0, g0, weight):  # pragma: no cover - compiled
    """One point's m = 2 cost term of input u in one lane, the kernel's fused form:
    weight (w (e0² + e1²) + effort) with e = z + u h and w = zeta where the prediction of x1
    (a0 + u g0, from the target) lies on the other side of the target than ``side``."""
    e0 = z0 + u * h0
    e1 = z1 + u * h1
    w = zeta if (a0 + u * g0) * side < 0.0 else 1.0
    return weight * (w * (e0 * e0 + e1 * e1) + effort)


@njit(cache=True, error_model="numpy")
def _five_points(lanes, work, first):  # pragma: no cover - compiled
    """Add the m = 2 cost terms of the points first .. first + 4 to work.costs (the pass of
    first = 0 starts the sums at 0), point after point as the one-point passes of
    :func:`_costs` add them (the same sums in the same order), in one pass over inputs and
    lanes: a lane's coefficients of the five points are loaded once an input instead of once
    an input and point (the cost pass is bound by its loads)."""
    gamma = lanes.gamma
    gamma_f = lanes.gamma_f
    weights = lanes.weights
    zeta = lanes.zeta
    r = lanes.r
    inputs = lanes.inputs
    z = work.z
    a0 = work.a0
    costs = work.costs
    side = work.side
    n_u, n_l = inputs.shape
    l0, l1, l2, l3, l4 = first, first + 1, first + 2, first + 3, first + 4
    a_0, a_1, a_2, a_3, a_4 = a0[l0], a0[l1], a0[l2], a0[l3], a0[l4]
    g_0, g_1, g_2, g_3, g_4 = gamma[l0, 0], gamma[l1, 0], gamma[l2, 0], gamma[l3, 0], gamma[l4, 0]
    w_0, w_1, w_2, w_3, w_4 = weights[l0], weights[l1], weights[l2], weights[l3], weights[l4]
    y_0, y_1, y_2, y_3, y_4 = z[l0, 0], z[l1, 0], z[l2, 0], z[l3, 0], z[l4, 0]
    v_0, v_1, v_2, v_3, v_4 = z[l0, 1], z[l1, 1], z[l2, 1], z[l3, 1], z[l4, 1]
    h_0, h_1, h_2, h_3, h_4 = gamma_f[l0, 0], gamma_f[l1, 0], gamma_f[l2, 0], gamma_f[l3, 0], gamma_f[l4, 0]
    k_0, k_1, k_2, k_3, k_4 = gamma_f[l0, 1], gamma_f[l1, 1], gamma_f[l2, 1], gamma_f[l3, 1], gamma_f[l4, 1]
    for j in range(n_u):
        uj = inputs[j]
        cj = costs[j]
        for c in range(n_l):
            u = uj[c]
            ej = r[c] * u * u
            sc = side[c]
            zc = zeta[c]
            acc = 0.0 if first == 0 else cj[c]  # the first pass starts the sums
            acc += _term(u, ej, sc, zc, y_0[c], v_0[c], h_0[c], k_0[c], a_0[c], g_0[c], w_0[c])
            acc += _term(u, ej, sc, zc, y_1[c], v_1[c], h_1[c], k_1[c], a_1[c], g_1[c], w_1[c])
            acc += _term(u, ej, sc, zc, y_2[c], v_2[c], h_2[c], k_2[c], a_2[c], g_2[c], w_2[c])
            acc += _term(u, ej, sc, zc, y_3[c], v_3[c], h_3[c], k_3[c], a_3[c], g_3[c], w_3[c])
            acc += _term(u, ej, sc, zc, y_4[c], v_4[c], h_4[c], k_4[c], a_4[c], g_4[c], w_4[c])
            cj[c] = acc


@njit(cache=True, error_model="numpy")
def _costs(lanes, x, x_f, work):  # pragma: no cover - compiled
    """J_j of every candidate and lane into work.costs (n_u, L): the kernel's cost pass, its
    operations in its order (the fused form for the tuner's m = 2, five points a pass
    (:func:`_five_points`) and the rest one by one; else the general sum of squares, which
    for m = 1 is the kernel's fused form too: 0 + e0² is e0² exactly)."""
    gamma = lanes.gamma
    gamma_f = lanes.gamma_f
    inputs = lanes.inputs
    weights = lanes.weights
    zeta = lanes.zeta
    r = lanes.r
    b = work.b
    z = work.z
    a0 = work.a0
    costs = work.costs
    effort = work.effort
    square = work.square
    side = work.side
    n_p, p, n_l = gamma.shape
    m = lanes.factor.shape[0]
    n_u = inputs.shape[0]
    x0 = x[0]
    xr = x_f[0]
    for c in range(n_l):
        side[c] = x0[c] - xr[c]
    for point in range(n_p):
        bl = b[point, 0]
        al = a0[point]
        for c in range(n_l):
            al[c] = bl[c] - xr[c]
    n_five = n_p // 5 if m == 2 else 0  # five points a pass: their coefficients stay in registers
    for q in range(n_five):  # (a range index, not a counter from 0: one int64 compile of _five_points)
        _five_points(lanes, work, 5 * q)
    first = 5 * n_five
    if first < n_p:  # the points one by one: the effort of each input once
        for j in range(n_u):
            uj = inputs[j]
            ej = effort[j]
            cj = costs[j]
            for c in range(n_l):
                u = uj[c]
                ej[c] = r[c] * u * u
                if first == 0:
                    cj[c] = 0.0
    for point in range(first, n_p):
        al = a0[point]
        g0 = gamma[point, 0]
        wl = weights[point]
        if m == 2:
            z0 = z[point, 0]
            h0 = gamma_f[point, 0]
            z1 = z[point, 1]
            h1 = gamma_f[point, 1]
            for j in range(n_u):
                uj = inputs[j]
                ej = effort[j]
                cj = costs[j]
                for c in range(n_l):
                    cj[c] += _term(uj[c], ej[c], side[c], zeta[c], z0[c], z1[c], h0[c], h1[c], al[c],
                                   g0[c], wl[c])
        else:
            for j in range(n_u):
                uj = inputs[j]
                ej = effort[j]
                cj = costs[j]
                for c in range(n_l):
                    square[c] = 0.0
                for q in range(m):
                    zq = z[point, q]
                    hq = gamma_f[point, q]
                    for c in range(n_l):
                        e = zq[c] + uj[c] * hq[c]
                        square[c] += e * e
                for c in range(n_l):
                    u = uj[c]
                    w = zeta[c] if (al[c] + u * g0[c]) * side[c] < 0.0 else 1.0
                    cj[c] += wl[c] * (w * square[c] + ej[c])


@njit(cache=True, error_model="numpy")
def _choose(lanes, work, boxed):  # pragma: no cover - compiled
    """Per lane the lowest index of the least finite cost among the candidates inside the
    feasible interval (all candidates without a box) into work.best (-1: none), and
    work.band: a candidate lies within rounding of an end of the interval."""
    inputs = lanes.inputs
    costs = work.costs
    best = work.best
    best_cost = work.best_cost
    band = work.band
    in_lo = work.in_lo
    in_hi = work.in_hi
    out_lo = work.out_lo
    out_hi = work.out_hi
    n_u, n_l = inputs.shape
    for c in range(n_l):
        best[c] = -1
        best_cost[c] = math.inf
        band[c] = False
    for j in range(n_u):
        uj = inputs[j]
        cj = costs[j]
        if boxed:
            for c in range(n_l):
                u = uj[c]
                co = cj[c]
                inner = (u > in_lo[c]) & (u < in_hi[c])
                beyond = ((u < out_lo[c]) | (u > out_hi[c])) & (abs(u) < math.inf)
                win = inner & (co < best_cost[c])
                best_cost[c] = co if win else best_cost[c]
                best[c] = j if win else best[c]
                band[c] |= not (inner | beyond)
        else:
            for c in range(n_l):
                co = cj[c]
                win = co < best_cost[c]
                best_cost[c] = co if win else best_cost[c]
                best[c] = j if win else best[c]


@njit(cache=True, error_model="numpy")
def select_lanes(lanes, x, x_f, work, index, fallback):  # pragma: no cover - compiled
    """One MPTSC step of every lane: index (L,) int64 into each lane's column of
    ``lanes.inputs`` (n_u, L) of the input to apply at state ``x`` (p, L) with target ``x_f``
    (p, L); ``fallback`` (L,) bool: the lane's step is outside the fast path (module doc) and
    its index must come from :func:`mptsc.kernel.select_index` (its ``index`` is then -1).
    Lanes are independent: a lane with non-finite numbers only flags itself."""
    _free_response(lanes, x, x_f, work)
    n_l = x.shape[1]
    boxed = lanes.bounded.shape[0] > 0
    if boxed:
        _feasible_intervals(lanes, work)
    _costs(lanes, x, x_f, work)
    _choose(lanes, work, boxed)
    safe = work.safe
    derived = work.derived
    band = work.band
    best = work.best
    for c in range(n_l):
        out = (not safe[c]) | (boxed & ((not derived[c]) | band[c])) | (best[c] < 0)
        fallback[c] = out
        index[c] = -1 if out else best[c]
