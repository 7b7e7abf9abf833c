"""The condensed QP of the valve's linear MPC (``controller.kind = "mpc"``), built once per candidate.

Over the controller model ``z_{k+1} = A z_k + B v_k`` (pc states; in the input-rate form the
last state is the input and v its rate, else v is the input itself) with the horizon of N
samples and the moves blocked into n_b blocks (``v`` constant over each block of the
``blocks`` lengths, Σ blocks = N), minimise

    Σ_{k=1..N−1} (z_k − x_f)ᵀ Q (z_k − x_f) + (z_N − x_f)ᵀ P (z_N − x_f) + r Σ_{k=0..N−1} v_k²

with Q = diag(q) (the position and velocity weights q11, q22 and ``controller.q_diag``), P the
DARE solution of (A, B, Q, r) (the infinite-horizon cost to go, :func:`dare_terminal`), r the
rate (input-rate form) or effort (direct form) weight, subject to the hard move bounds
``v_lo <= v <= v_hi`` and the state box ``x_min <= z_k <= x_max`` at every predicted sample
k = 1..N (the bounded entries only; in the input-rate form the input bounds are this box's
input entry). With ``soft`` one slack s >= 0 per bounded entry (the largest violation over the
horizon) relaxes the box, cost ``ρ₁ s + ρ₂ s²``.

MPTSC checks its box at its n_p prediction points of a held rate; this MPC checks it at all N
samples of its blocked sequence. The decision variables are the block moves scaled by
``scale = max(|v_lo|, |v_hi|)`` (w = v / scale, |w| <= 1) and the slacks.

Per sample only the linear term and the row bounds change::

    f  = f_z z + f_f x_f                    (n,)
    hi = x_max[row_state] − row_z z         (m,)   (soft: two rows per box row, see below)
    lo = x_min[row_state] − row_z z

:func:`condense` returns them as a :class:`CondensedQp` (pure NumPy and scipy; the solver is
:mod:`mptsc.daqp_qp`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import scipy.linalg

__all__ = ["CondensedQp", "SoftBox", "block_lengths", "box_samples", "condense", "dare_terminal"]


class SoftBox(NamedTuple):
    """The soft state box: ρ₁ (linear, >= 0) and ρ₂ (quadratic, > 0) per unit slack."""

    linear: float
    quadratic: float


class CondensedQp(NamedTuple):
    """One candidate's condensed QP ``min ½ wᵀ H w + fᵀ w`` s.t. ``var_lo <= w <= var_hi``,
    ``row_lo <= A w <= row_hi`` (module doc).

    H (n, n); f_z, f_f (n, pc); A (m, n); row_z (m, pc); row_state (m,) int64: the state each
    box row bounds; row_sign (m,): +1 a row with an upper bound, −1 with a lower bound, 0 both
    (hard box: every row has both; soft box: the two one-sided rows ``z_k + s >= x_min`` (−1)
    and ``z_k − s <= x_max`` (+1)); var_lo, var_hi (n,): the simple bounds (moves scaled, the
    slacks >= 0); f_const (n,): the constant part of f (the slacks' linear penalty); scale:
    move units per decision unit; n_moves: the block moves n_b (the first n_b variables);
    blocks (n_b,) int64 the block lengths in samples."""

    H: np.ndarray
    f_z: np.ndarray
    f_f: np.ndarray
    f_const: np.ndarray
    A: np.ndarray
    row_z: np.ndarray
    row_state: np.ndarray
    row_sign: np.ndarray
    var_lo: np.ndarray
    var_hi: np.ndarray
    scale: float
    n_moves: int
    blocks: np.ndarray


def block_lengths(horizon: int, n_blocks: int) -> tuple[int, ...]:
    """The move-blocking pattern of *n_blocks* blocks over *horizon* samples: the first block is
    one sample (the applied move is a move of its own), the other horizon − 1 samples are split
    into n_blocks − 1 blocks as evenly as possible, the longer blocks last. Deterministic, so a
    decision variable rounded to *n_blocks* gives the same QP on every replay.

    Raises:
        ValueError: horizon < 1, n_blocks < 1 or n_blocks > horizon.
    """
    if horizon < 1 or n_blocks < 1 or n_blocks > horizon:
        raise ValueError(f"blocks: need 1 <= n_blocks <= horizon, got n_blocks = {n_blocks}, horizon = {horizon}")
    if n_blocks == 1:
        return (horizon,)
    rest = horizon - 1
    base, extra = divmod(rest, n_blocks - 1)
    return (1, *[base + (1 if i >= n_blocks - 1 - extra else 0) for i in range(n_blocks - 1)])


def dare_terminal(A: np.ndarray, B: np.ndarray, q: np.ndarray, r: float) -> np.ndarray:
    """The terminal weight P (pc, pc): the stabilising solution of the discrete algebraic Riccati
    equation of A (pc, pc), B (pc,), Q = diag(q) (pc,), R = r > 0 (scipy).

    Raises:
        ValueError: no stabilising solution (e.g. an undetectable unstable mode).
    """
    try:
        P = scipy.linalg.solve_discrete_are(A, B.reshape(-1, 1), np.diag(q), np.array([[r]]))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"terminal cost: the DARE has no stabilising solution ({exc})") from None
    if not np.all(np.isfinite(P)):
        raise ValueError("terminal cost: the DARE solution is not finite")
    return 0.5 * (P + P.T)


def _prediction(A: np.ndarray, B: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Sx (N, pc, pc), Sw (N, pc, n_b)): z_k = Sx[k−1] z_0 + Sw[k−1] w_blocks, k = 1..N, for the
    block expansion T (N, n_b) (moves v = T w)."""
    N = T.shape[0]
    pc = A.shape[0]
    Sx = np.zeros((N, pc, pc))
    Sv = np.zeros((N, pc, N))
    Ak = np.eye(pc)
    for k in range(N):
        Ak = A @ Ak
        Sx[k] = Ak
        if k:
            Sv[k] = A @ Sv[k - 1]
        Sv[k, :, k] = B
    return Sx, Sv @ T


def box_samples(A: np.ndarray, i: int, blocks: np.ndarray) -> np.ndarray:
    """The predicted samples (0-based indices k − 1 of z_k, ascending) at which the box of state
    *i* is checked: every sample of the horizon, except for a pure integrator of the move (row i
    of A the unit row e_i within 1e-12, as the input entry of the input-rate form after its
    zero-order hold): its prediction is affine
    in k within each block of constant move, so its extremes lie at the block ends, and checking
    the ends of the blocks (n_b rows, not N) is the same constraint at every sample."""
    N = int(np.sum(blocks))
    unit = np.zeros(A.shape[0])
    unit[i] = 1.0
    if np.max(np.abs(A[i] - unit)) <= 1e-12:
        return np.cumsum(blocks) - 1
    return np.arange(N)


def condense(A: np.ndarray, B: np.ndarray, q: np.ndarray, r: float, blocks: Sequence[int],
             move_bounds: tuple[float, float], x_min: np.ndarray, x_max: np.ndarray,
             soft: SoftBox | None = None) -> CondensedQp:
    """The condensed QP (module doc) of the model A (pc, pc), B (pc,); state weights q (pc,)
    >= 0; move weight r > 0; the block lengths (each >= 1); the move bounds (v_lo < v_hi,
    finite); the state box x_min, x_max (pc,) (±inf: unbounded); *soft*: soften the box.

    Raises:
        ValueError: bad shapes or values (named), no DARE solution.
    """
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64).reshape(-1)
    pc = A.shape[0]
    q = np.asarray(q, dtype=np.float64).reshape(-1)
    if A.shape != (pc, pc) or B.shape != (pc,) or q.shape != (pc,):
        raise ValueError(f"A, B, q: expected ({pc}, {pc}), ({pc},), ({pc},)")
    if np.any(q < 0) or not np.all(np.isfinite(q)):
        raise ValueError("q: state weights must be finite and >= 0")
    if not (np.isfinite(r) and r > 0.0):
        raise ValueError(f"r: the move weight must be finite and > 0, got {r}")
    v_lo, v_hi = (float(b) for b in move_bounds)
    if not (np.isfinite(v_lo) and np.isfinite(v_hi) and v_lo < v_hi):
        raise ValueError(f"move bounds: need finite v_lo < v_hi, got {move_bounds}")
    lengths = np.asarray(blocks, dtype=np.int64)
    if lengths.ndim != 1 or lengths.size == 0 or np.any(lengths < 1):
        raise ValueError(f"blocks: block lengths must be >= 1, got {list(blocks)}")
    scale = max(abs(v_lo), abs(v_hi))
    Bs = B * scale
    rs = r * scale * scale
    N = int(lengths.sum())
    n_b = lengths.size
    T = np.zeros((N, n_b))
    T[np.arange(N), np.repeat(np.arange(n_b), lengths)] = 1.0
    Sx, Sw = _prediction(A, Bs, T)
    W = np.repeat(np.diag(q)[None], N, axis=0)
    W[-1] = dare_terminal(A, Bs, q, rs)
    H = 2.0 * (np.einsum("kib,kij,kjc->bc", Sw, W, Sw) + rs * (T.T @ T))
    f_z = 2.0 * np.einsum("kib,kij,kjc->bc", Sw, W, Sx)
    f_f = -2.0 * np.einsum("kib,kij->bj", Sw, W)
    bounded = np.flatnonzero(np.isfinite(x_min) | np.isfinite(x_max))
    n_bd = bounded.size
    samples = [box_samples(A, int(i), lengths) for i in bounded]  # predicted samples k - 1 checked per state
    rows_w = np.vstack([Sw[ks, i, :] for i, ks in zip(bounded, samples, strict=True)]) if n_bd else np.zeros((0, n_b))
    rows_z = np.vstack([Sx[ks, i, :] for i, ks in zip(bounded, samples, strict=True)]) if n_bd else np.zeros((0, pc))
    states = np.concatenate([np.full(ks.size, i, dtype=np.int64) for i, ks in zip(bounded, samples, strict=True)]
                            ) if n_bd else np.zeros(0, dtype=np.int64)
    n_rows = states.size
    n_s = n_bd if soft is not None and n_bd else 0
    n = n_b + n_s
    var_lo = np.concatenate([np.full(n_b, v_lo / scale), np.zeros(n_s)])
    var_hi = np.concatenate([np.full(n_b, v_hi / scale), np.full(n_s, np.inf)])
    f_const = np.zeros(n)
    Hf = np.zeros((n, n))
    Hf[:n_b, :n_b] = 0.5 * (H + H.T)
    if soft is not None and n_s:
        if not (soft.linear >= 0.0 and soft.quadratic > 0.0):
            raise ValueError("soft: slack_linear must be >= 0 and slack_quadratic > 0")
        Hf[n_b:, n_b:] = 2.0 * soft.quadratic * np.eye(n_s)
        f_const[n_b:] = soft.linear
        sel = np.zeros((n_rows, n_s))
        sel[np.arange(n_rows), np.searchsorted(bounded, states)] = 1.0
        A_rows = np.vstack([np.hstack([rows_w, sel]), np.hstack([rows_w, -sel])])
        row_z = np.vstack([rows_z, rows_z])
        row_state = np.concatenate([states, states])
        row_sign = np.concatenate([np.full(n_rows, -1.0), np.full(n_rows, 1.0)])
    else:
        A_rows, row_z, row_state, row_sign = rows_w, rows_z, states, np.zeros(n_rows)
    return CondensedQp(H=Hf, f_z=np.vstack([f_z, np.zeros((n_s, pc))]), f_f=np.vstack([f_f, np.zeros((n_s, pc))]),
                       f_const=f_const, A=np.ascontiguousarray(A_rows), row_z=np.ascontiguousarray(row_z),
                       row_state=row_state, row_sign=row_sign, var_lo=var_lo, var_hi=var_hi, scale=float(scale),
                       n_moves=int(n_b), blocks=lengths)
