"""``front.csv`` of a run directory and the archive front it is made from."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tuning.pareto import archive_front
from tuning.search.problem import TuningProblem
from tuning.search.store import Store
from tuning.sim.metrics import OBJECTIVE_NAMES

__all__ = ["front_rows", "read_front_csv", "write_front_csv"]

#: (ids, P (n, n_var), F (n, 3), G (n, n_g)) of archived evaluations
Rows = tuple[list[str], np.ndarray, np.ndarray, np.ndarray]


def front_rows(store: Store, problem: TuningProblem) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray, Rows]:
    """(ids, P, F, G) of the archive front, and (ids, P, F, G) of the whole archive."""
    ids, P, F, G, _ = store.all()
    idx = archive_front(F, G)
    return [ids[i] for i in idx], P[idx], F[idx], G[idx], (ids, P, F, G)


def write_front_csv(path: Path, problem: TuningProblem, ids: Sequence[str], P: np.ndarray, F: np.ndarray,
                    G: np.ndarray) -> None:
    """Write the front (sorted by rise, settling, overshoot) atomically."""
    order: np.ndarray | list[int] = np.lexsort((F[:, 2], F[:, 1], F[:, 0])) if len(ids) else []
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", *problem.names, *OBJECTIVE_NAMES, *[f"g_{n}" for n in problem.constraint_names]])
        for i in order:
            w.writerow([ids[i], *[repr(float(v)) for v in P[i]], *[repr(float(v)) for v in F[i]],
                        *[repr(float(v)) for v in G[i]]])
    tmp.replace(path)


def read_front_csv(path: Path) -> tuple[list[str], dict[str, np.ndarray]]:
    """(ids, {column: values}) of a front.csv."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols = {k: np.array([float(r[k]) for r in rows]) for k in (rows[0].keys() if rows else []) if k != "id"}
    return [r["id"] for r in rows], cols
