"""Non-dominated archive front and its hypervolume."""

from __future__ import annotations

import numpy as np


def feasible_mask(G: np.ndarray) -> np.ndarray:
    G = np.asarray(G, float)
    if G.ndim < 2 or G.shape[1] == 0:
        return np.ones(G.shape[0] if G.ndim else 0, dtype=bool)
    return np.all(G <= 0.0, axis=1)


def non_dominated(F: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated rows of F (minimisation); duplicates all kept."""
    F = np.asarray(F, float)
    n = F.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    keep = np.ones(n, dtype=bool)
    block = max(1, 2_000_000 // max(n * F.shape[1], 1))
    for start in range(0, n, block):
        rows = F[start : start + block, None, :]  # (b, 1, m)
        weakly = np.all(F[None, :, :] <= rows, axis=2)  # j weakly dominates i
        strictly = np.any(F[None, :, :] < rows, axis=2)
        keep[start : start + block] = ~np.any(weakly & strictly, axis=1)
    return np.flatnonzero(keep).astype(np.int64)


def archive_front(F: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Indices of the feasible non-dominated set of an archive."""
    feas = np.flatnonzero(feasible_mask(G))
    if feas.size == 0:
        return feas
    return feas[non_dominated(np.asarray(F)[feas])]


def hypervolume(F_front: np.ndarray, ref: np.ndarray) -> float:
    """Hypervolume (pymoo HV) of points strictly better than ``ref`` in every objective."""
    from pymoo.indicators.hv import HV

    F = np.asarray(F_front, float).reshape(-1, len(ref))
    F = F[np.all(F < np.asarray(ref), axis=1)]
    if F.shape[0] == 0:
        return 0.0
    return float(HV(ref_point=np.asarray(ref, float))(F))
