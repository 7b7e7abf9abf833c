"""Adaptive input discretisation at run time: a fixed pattern placed by the previous input.

The candidate set of step k (``n_u = n_coarse + n_fine`` values, ``n_fine = 2 m + 1``)::

    coarse_i = v_min + i (v_max − v_min) / (n_coarse − 1)                i = 0 .. n_coarse − 1
    fine_j   = clip(v_prev + (j − m) δ, v_min, v_max)                     j = 0 .. 2 m

i.e. the equidistant global grid plus a fine grid of spacing δ centred on the previous input
(``v_prev``: the rate v_{k−1} applied in input-rate form, 0 at the start). With a growth ratio
ρ > 1 the fine grid is geometric instead::

    fine_m = clip(v_prev, v_min, v_max),  fine_{m±k} = clip(v_prev ± δ ρ^(k−1), v_min, v_max)    k = 1 .. m

(δ ρ^(k−1) formed by repeated multiplication, d ← d ρ, in every implementation): steps as small
as δ next to v_prev, where the input settles or creeps to a bound, and as large as δ ρ^(m−1) for
the moves between.

The set depends only on ``v_prev`` and the bounds - never on the cost, the state or the
reference - and stays within [v_min, v_max]; the costs and constraints of every candidate are
evaluated exactly as for a fixed set (:mod:`mptsc.kernel`). Duplicates are allowed (a tie keeps
the lower index: the coarse one).

The pattern is packed in a float array ``pattern = [n_coarse, δ, v_min, v_max, ρ]``
(:func:`adaptive_pattern`; ρ = 0: the linear fine grid) so compiled loops take one argument;
``n_coarse = 0`` means "fixed set" (the loop leaves its inputs alone).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mptsc.checks import finite_scalar

#: the packed pattern of a fixed (not adaptive) input set
FIXED_SET = np.zeros(5)


def adaptive_pattern(v_min: float, v_max: float, n_u: int, n_fine: int, fine_step: float | None,
                     fine_ratio: float | None = None) -> np.ndarray:
    """The packed pattern ``[n_coarse, δ, v_min, v_max, ρ]`` (5,) for ``n_u`` candidates of
    which ``n_fine`` (odd, >= 1, <= n_u − 2) are fine; ``fine_step`` δ in input units (default:
    one coarse spacing divided by m + 1, so the linear fine grid spans one coarse cell each
    side); ``fine_ratio`` ρ (> 1) makes the fine grid geometric (module doc), None linear."""
    lo = finite_scalar("v_min", v_min)
    hi = finite_scalar("v_max", v_max)
    if lo >= hi:
        raise ValueError(f"v_min: must be < v_max, got {lo} >= {hi}")
    if n_fine < 1 or n_fine % 2 == 0 or n_fine > n_u - 2:
        raise ValueError(f"n_fine: must be odd, >= 1 and <= n_u - 2 = {n_u - 2}, got {n_fine}")
    n_coarse = n_u - n_fine
    m = (n_fine - 1) // 2
    step = (hi - lo) / (n_coarse - 1) / (m + 1) if fine_step is None else finite_scalar("fine_step", fine_step)
    if step <= 0:
        raise ValueError(f"fine_step: must be > 0, got {step}")
    ratio = 0.0
    if fine_ratio is not None:
        ratio = finite_scalar("fine_ratio", fine_ratio)
        if ratio <= 1.0:
            raise ValueError(f"fine_ratio: must be > 1, got {ratio}")
    return np.array([float(n_coarse), step, lo, hi, ratio])


def fine_offsets(pattern: np.ndarray, n_u: int) -> np.ndarray:
    """The offsets (n_fine,) of the fine values from ``v_prev``: (j − m) δ, or 0 and ±δ ρ^(k−1)
    (repeated multiplication) for a geometric pattern; float64 as the compiled loop forms them."""
    n_coarse = int(pattern[0])
    step, ratio = float(pattern[1]), float(pattern[4])
    m = (n_u - n_coarse - 1) // 2
    if ratio == 0.0:
        return np.arange(-m, m + 1) * step
    out = np.zeros(2 * m + 1)
    d = step
    for k in range(1, m + 1):
        out[m + k] = d
        out[m - k] = -d
        d = d * ratio
    return out


def adaptive_inputs(pattern: np.ndarray, v_prev: float, n_u: int) -> np.ndarray:
    """The candidate set (n_u,) of :func:`adaptive_pattern` placed at ``v_prev`` (plain NumPy:
    the definition that the compiled :func:`fill_adaptive_inputs` is tested against)."""
    n_coarse = int(pattern[0])
    lo, hi = float(pattern[2]), float(pattern[3])
    coarse = np.linspace(lo, hi, n_coarse)
    fine = np.clip(v_prev + fine_offsets(pattern, n_u), lo, hi)
    return np.concatenate([coarse, fine])


@njit(cache=True)
def fill_adaptive_inputs(out, pattern, v_prev):  # pragma: no cover - compiled
    """Write the candidate set of ``pattern`` at ``v_prev`` into ``out`` (n_u,) in place."""
    n_u = out.shape[0]
    n_coarse = int(pattern[0])
    step = pattern[1]
    lo = pattern[2]
    hi = pattern[3]
    last = n_coarse - 1
    spacing = (hi - lo) / last
    for i in range(last):
        out[i] = i * spacing + lo  # np.linspace's arithmetic
    out[last] = hi
    m = (n_u - n_coarse - 1) // 2
    ratio = pattern[4]
    if ratio == 0.0:
        for j in range(n_u - n_coarse):
            v = v_prev + (j - m) * step
            out[n_coarse + j] = min(max(v, lo), hi)
        return
    out[n_coarse + m] = min(max(v_prev, lo), hi)
    d = step
    for k in range(1, m + 1):
        out[n_coarse + m + k] = min(max(v_prev + d, lo), hi)
        out[n_coarse + m - k] = min(max(v_prev - d, lo), hi)
        d = d * ratio


@njit(cache=True)
def fill_adaptive_lanes(out, pattern, v_prev):  # pragma: no cover - compiled
    """:func:`fill_adaptive_inputs` for L lanes at once: ``out`` (n_u, L), the candidate set of
    lane c placed at ``v_prev[c]`` (L,) in column c, lane innermost; every value is formed by
    the operations of :func:`fill_adaptive_inputs` in their order (the same bits)."""
    n_u, n_l = out.shape
    n_coarse = int(pattern[0])
    step = pattern[1]
    lo = pattern[2]
    hi = pattern[3]
    last = n_coarse - 1
    spacing = (hi - lo) / last
    for i in range(last):
        value = i * spacing + lo
        row = out[i]
        for c in range(n_l):
            row[c] = value
    row = out[last]
    for c in range(n_l):
        row[c] = hi
    m = (n_u - n_coarse - 1) // 2
    ratio = pattern[4]
    if ratio == 0.0:
        for j in range(n_u - n_coarse):
            offset = (j - m) * step
            row = out[n_coarse + j]
            for c in range(n_l):
                row[c] = min(max(v_prev[c] + offset, lo), hi)
        return
    row = out[n_coarse + m]
    for c in range(n_l):
        row[c] = min(max(v_prev[c], lo), hi)
    d = step
    for k in range(1, m + 1):
        up = out[n_coarse + m + k]
        down = out[n_coarse + m - k]
        for c in range(n_l):
            up[c] = min(max(v_prev[c] + d, lo), hi)
            down[c] = min(max(v_prev[c] - d, lo), hi)
        d = d * ratio
