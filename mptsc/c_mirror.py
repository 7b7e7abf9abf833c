"""The shared C controller unit (``mptsc/c/mptsc_ctrl.c``) mirrored in NumPy, in its precision.

The host's one reference of the C controller, whatever its build: the step
(``mptsc_select``), the schedule (``mptsc_schedule_index``), the adaptive set and the loop sample (``mptsc_loop_step``)
with the C code's operation order, each operation in the type the C build gives it
(:class:`Precision`: the loop's ``mptsc_lreal_t``, the step's ``mptsc_real_t``). NumPy's
float32 and float64 operations are IEEE-rounded one by one, as C99 without contraction
(``-ffp-contract=off``) is, so the mirror and a C build agree bit for bit; tests hold them to
that (the C bench in both step precisions, the exported header). Three builds are named:

* :data:`BENCH` - the C bench: loop double, step float32;
* :data:`BENCH_DOUBLE` - the C bench with ``STEP=double``: double both, which is the Python
  loop's (:mod:`tuning.sim.mptsc_loop`) arithmetic, so its choices are the kernel's;
* :data:`EXPORT` - ``mptsc export --format c-header``: float32 both.

Speed: about 0.2 ms per loop sample (NumPy over the candidates) - a reference, not a controller.
Units: positions and u in %, v in %/s (rate form), dt in s.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from mptsc.kernel import ControllerTables
from mptsc.loop import LoopConstants

__all__ = ["BENCH", "BENCH_DOUBLE", "EXPORT", "Candidates", "LoopMirror", "Precision", "StepTables",
           "candidates", "fill_adaptive", "schedule", "select", "step_tables"]


class Precision(NamedTuple):
    """The types of one C build: ``loop`` (``mptsc_lreal_t``) and ``step`` (``mptsc_real_t``),
    each ``np.float64`` or ``np.float32``."""

    loop: type[np.floating]
    step: type[np.floating]

    @property
    def name(self) -> str:
        def bits(t: type[np.floating]) -> str:
            return "double" if t is np.float64 else "float32"
        return f"loop {bits(self.loop)}, step {bits(self.step)}"


BENCH = Precision(np.float64, np.float32)
BENCH_DOUBLE = Precision(np.float64, np.float64)
EXPORT = Precision(np.float32, np.float32)

#: |prediction| below which the step skips its finiteness checks (MPTSC_SAFE_MAGNITUDE)
_SAFE = {np.float64: np.float64(1e300), np.float32: np.float32(1e30)}


class StepTables(NamedTuple):
    """One local model's ``mptsc_tables_t``: the :class:`mptsc.kernel.ControllerTables` arrays
    rounded to the step type (phi (n_p, pc, pc), gamma (n_p, pc), factor (m, pc), gamma_f
    (n_p, m), weights (n_p,), reach (n_p, pc), r, zeta)."""

    phi: np.ndarray
    gamma: np.ndarray
    factor: np.ndarray
    gamma_f: np.ndarray
    weights: np.ndarray
    reach: np.ndarray
    r: np.floating
    zeta: np.floating


class Candidates(NamedTuple):
    """One sample's ``mptsc_candidates_t``: candidates (n_u,), box x_min, x_max (pc,) in the
    step type, the states with a finite bound (ascending)."""

    inputs: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray
    bounded: tuple[int, ...]


def step_tables(tables: ControllerTables, step: type[np.floating]) -> StepTables:
    """*tables* as ``mptsc_tables_load`` rounds them into the step type *step*."""
    def cast(a: np.ndarray) -> np.ndarray:
        return np.asarray(a, dtype=np.float64).astype(step)
    return StepTables(cast(tables.phi), cast(tables.gamma), cast(tables.factor), cast(tables.gamma_f),
                      cast(tables.weights), cast(tables.reach), step(tables.r), step(tables.zeta))


def candidates(inputs: np.ndarray, x_min: np.ndarray, x_max: np.ndarray, step: type[np.floating]) -> Candidates:
    """``mptsc_candidates_init``: the set's candidates and box rounded to *step*, the bounded
    states (a finite lower or upper bound)."""
    lo, hi = np.asarray(x_min, dtype=np.float64), np.asarray(x_max, dtype=np.float64)
    bounded = tuple(int(i) for i in np.flatnonzero(np.isfinite(lo) | np.isfinite(hi)))
    return Candidates(np.asarray(inputs, dtype=np.float64).astype(step), lo.astype(step), hi.astype(step), bounded)


def _choose(costs: np.ndarray, violation: np.ndarray) -> int:
    """``mptsc_choose_index``: the first cheapest feasible candidate, else the least violation,
    then the least cost (costs not below inf count as inf)."""
    feasible = (violation == 0) & (costs < np.inf)
    if feasible.any():
        return int(np.argmin(np.where(feasible, costs, np.inf)))
    inf = costs.dtype.type(np.inf)
    best, best_v = 0, violation[0]
    best_c = costs[0] if costs[0] < inf else inf
    for j in range(1, costs.shape[0]):
        v = violation[j]
        c = costs[j] if costs[j] < inf else inf
        if v < best_v or (v == best_v and c < best_c):
            best, best_v, best_c = j, v, c
    return best


def select(t: StepTables, cand: Candidates, x: np.ndarray, x_f: np.ndarray) -> int:
    """``mptsc_select``: the index into ``cand.inputs`` chosen at controller state *x* (pc,)
    for the target *x_f* (pc,), both already in the step type (the loop rounds them)."""
    R = t.phi.dtype.type
    n_p, pc, _ = t.phi.shape
    inputs = cand.inputs
    x = np.asarray(x, dtype=R)
    x_f = np.asarray(x_f, dtype=R)
    b = np.zeros((n_p, pc), dtype=R)
    for k in range(pc):  # s += phi[l][i][k] x[k], k in order
        b = b + t.phi[:, :, k] * x[k]
    safe = bool(np.all(np.abs(b) + t.reach < _SAFE[R]))
    zq = np.zeros((n_p, t.factor.shape[0]), dtype=R)
    for k in range(pc):
        zq = zq + t.factor[None, :, k] * (b[:, k] - x_f[k])[:, None]
    side = x[0] - x_f[0]
    costs = np.zeros(inputs.shape, dtype=R)
    violation = np.zeros(inputs.shape, dtype=R)
    zero, one, inf = R(0), R(1), R(np.inf)
    for point in range(n_p):
        square = np.zeros(inputs.shape, dtype=R)
        for q in range(t.factor.shape[0]):
            e = zq[point, q] + inputs * t.gamma_f[point, q]
            square = square + e * e
        wt = np.where((b[point, 0] - x_f[0] + inputs * t.gamma[point, 0]) * side < zero, t.zeta, one).astype(R)
        costs = costs + t.weights[point] * (wt * square + t.r * inputs * inputs)
        if safe:
            for i in cand.bounded:
                xh = b[point, i] + inputs * t.gamma[point, i]
                a, d = xh - cand.x_max[i], cand.x_min[i] - xh
                v = np.where(a > zero, a, zero)
                v = np.where(d > v, d, v)
                violation = violation + v
        else:
            for i in range(pc):
                xh = b[point, i] + inputs * t.gamma[point, i]
                over = np.where(xh > cand.x_max[i], violation + (xh - cand.x_max[i]), violation)
                under = np.where(xh < cand.x_min[i], violation + (cand.x_min[i] - xh), violation)
                violation = np.where(~np.isfinite(xh), inf, np.where(xh > cand.x_max[i], over, under))
    return _choose(costs, violation)


def schedule(thresholds: np.ndarray, ref_dev: np.floating, x1_dev: np.floating) -> int:
    """``mptsc_schedule_index``: how many *thresholds* (ascending, in the loop type) the remaining
    step |ref_dev − x1_dev| reaches (both in the loop type)."""
    e = abs(ref_dev - x1_dev)
    return int(sum(1 for t in thresholds if e >= t))


def fill_adaptive(pattern: np.ndarray, v_prev: np.floating, n_u: int) -> np.ndarray:
    """``mptsc_fill_adaptive``: the adaptive set of *pattern* (5,) placed around *v_prev*,
    (n_u,), in the type of *pattern* (the loop type)."""
    L = pattern.dtype.type
    n_coarse = int(pattern[0])
    last = n_coarse - 1
    m = (n_u - n_coarse - 1) // 2
    step, lo, hi, ratio = pattern[1], pattern[2], pattern[3], pattern[4]
    spacing = (hi - lo) / L(last)
    out = np.zeros(n_u, dtype=L)
    for i in range(last):
        out[i] = L(i) * spacing + lo

    def clip(c: np.floating) -> np.floating:
        return lo if c < lo else (hi if c > hi else c)

    out[last] = hi
    if ratio == 0:
        for i in range(n_u - n_coarse):
            out[n_coarse + i] = clip(v_prev + L(i - m) * step)
    else:
        d = step
        out[n_coarse + m] = clip(v_prev)
        for i in range(1, m + 1):
            out[n_coarse + m + i] = clip(v_prev + d)
            out[n_coarse + m - i] = clip(v_prev - d)
            d = d * ratio
    return out


class LoopMirror:
    """``mptsc_loop_begin`` / ``mptsc_loop_step`` of one loop in the precision *prec*.

    Args:
        const: the loop constants (rounded to the loop type, as the generated initializer is).
        tables: one :class:`mptsc.kernel.ControllerTables` per local model (rounded to the step
            type); model 0's inputs, x_min, x_max are the shared set at rest.
        prec: the build's :class:`Precision`.

    Attributes (after :meth:`begin`, updated by every :meth:`step` / :meth:`decide`): xhat
    (po,), u, v_prev, model, index, inputs (n_u,) the last sample's candidates, all in the loop
    type.
    """

    def __init__(self, const: LoopConstants, tables: Sequence[ControllerTables], prec: Precision) -> None:
        L = prec.loop
        self.prec = prec
        self.obs_phi = np.asarray(const.obs_phi, dtype=np.float64).astype(L)
        self.obs_gamma = np.asarray(const.obs_gamma, dtype=np.float64).astype(L)
        self.obs_L = np.asarray(const.obs_L, dtype=np.float64).astype(L)
        self.target = np.asarray(const.target, dtype=np.float64).astype(L)
        self.thresholds = np.asarray(const.thresholds, dtype=np.float64).astype(L)
        self.pattern = np.asarray(const.pattern, dtype=np.float64).astype(L)
        self.x_op, self.u_op, self.u_min, self.u_max, self.dt = (L(getattr(const, n))
                                                                 for n in ("x_op", "u_op", "u_min", "u_max", "dt"))
        self.input_rate, self.shift_bounds = bool(const.input_rate), bool(const.shift_bounds)
        if not const.observer_on:
            raise ValueError("const.observer_on: the C loop runs on the observer's estimate")
        if len(tables) != self.target.shape[0]:
            raise ValueError(f"tables: need one per local model ({self.target.shape[0]}), got {len(tables)}")
        self.tables = [step_tables(t, prec.step) for t in tables]
        first = tables[0]
        self.rest_inputs = np.asarray(first.inputs, dtype=np.float64).astype(L)
        self.rest_x_min = np.asarray(first.x_min, dtype=np.float64).astype(L)
        self.rest_x_max = np.asarray(first.x_max, dtype=np.float64).astype(L)
        self.pc = self.target.shape[1]
        self.pm = self.pc - 1 if self.input_rate else self.pc
        self.po = self.obs_phi.shape[0]
        self.begin(float(self.x_op), float(self.u_op))

    def begin(self, start: float, u_hold: float, ff: float = 0.0) -> None:
        """``mptsc_loop_begin``: the loop at x1 = *start* held by the applied *u_hold* [%]."""
        L = self.prec.loop
        self.u = L(u_hold) - L(ff)
        dstart = L(start) - self.x_op
        self.xhat = np.zeros(self.po, dtype=L)
        for i in range(self.pm):
            self.xhat[i] = dstart * self.target[0, i]
        if self.po > self.pm and self.input_rate:
            self.xhat[self.po - 1] = dstart * self.target[0, self.pm] - (self.u - self.u_op)
        self.v_prev, self.model, self.index = L(0), 0, 0
        self.inputs = self.rest_inputs.copy()
        self.cand = candidates(self.rest_inputs, self.rest_x_min, self.rest_x_max, self.prec.step)

    def load_state(self, xhat: np.ndarray, u: float, v_prev: float) -> None:
        """Put the loop in a given state (rounded to the loop type): estimate *xhat* (po,), the
        controller's input *u* and the previous choice *v_prev*; the box at rest."""
        L = self.prec.loop
        self.xhat = np.asarray(xhat, dtype=np.float64).astype(L)
        self.u, self.v_prev = L(u), L(v_prev)
        self.cand = candidates(self.rest_inputs, self.rest_x_min, self.rest_x_max, self.prec.step)

    def decide(self, ref: float, ff: float = 0.0) -> np.floating:
        """Steps 1-5 of ``mptsc_loop_step`` at reference *ref* [%] with feed-forward *ff*:
        schedule, target, controller state, moved bounds, adaptive set and the step; sets
        model, index, inputs and v_prev and returns the chosen v (loop type)."""
        L, R = self.prec
        ref_dev = L(ref) - self.x_op
        lff = L(ff)
        self.model = schedule(self.thresholds, ref_dev, self.xhat[0])
        x_f = (ref_dev * self.target[self.model]).astype(R)
        z = np.zeros(self.pc, dtype=R)
        z[: self.pm] = self.xhat[: self.pm].astype(R)
        x_min, x_max, inputs = self.cand.x_min, self.cand.x_max, self.cand.inputs
        if self.input_rate:
            zu = self.u - self.u_op
            if self.po > self.pm:
                d = self.xhat[self.po - 1]
                zu = zu + d
                if self.shift_bounds:
                    x_min, x_max = x_min.copy(), x_max.copy()
                    x_min[self.pm] = R(self.u_min - lff - self.u_op + d)
                    x_max[self.pm] = R(self.u_max - lff - self.u_op + d)
            z[self.pm] = R(zu)
        if self.pattern[0] > 0:
            self.inputs = fill_adaptive(self.pattern, self.v_prev, self.rest_inputs.shape[0])
            inputs = self.inputs.astype(R)
        self.cand = self.cand._replace(inputs=inputs, x_min=x_min, x_max=x_max)
        self.index = select(self.tables[self.model], self.cand, z, x_f)
        self.v_prev = self.inputs[self.index]
        return self.v_prev

    def step(self, y: float, ref: float, ff: float = 0.0) -> np.floating:
        """``mptsc_loop_step``: one sample with the measured *y* [%]; returns u + ff (loop type)."""
        L = self.prec.loop
        lff = L(ff)
        v = self.decide(ref, ff)
        if self.input_rate:
            lo, hi = self.u_min - lff, self.u_max - lff
            un = self.u + v * self.dt
            if lo > un:
                un = lo
            if un > hi:
                un = hi
            self.u = un
        else:
            self.u = v
        innovation = (L(y) - self.x_op) - self.xhat[0]
        new = np.zeros(self.po, dtype=L)
        for i in range(self.po):
            s = self.obs_gamma[i] * (self.u - self.u_op) + self.obs_L[i] * innovation
            for k in range(self.po):
                s = s + self.obs_phi[i, k] * self.xhat[k]
            new[i] = s
        self.xhat = new
        return self.u + lff
