"""What ``mptsc front show|pick|compare`` compute from run directories (no printing here)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tuning.front.run_reader import Archive, RunReader
from tuning.params_file import params_file_text
from tuning.pareto import dominated_share, hypervolume, knee_index, weighted_index
from tuning.sim.metrics import OBJECTIVE_NAMES


@dataclass(frozen=True)
class FrontView:
    """The current front of a run: rows sorted by ``sort_by``, the knee's id, the hypervolume
    against the run's reference point, the robustness rows of front members by id."""

    run: str
    rows: list[dict[str, Any]]
    knee_id: str | None
    hypervolume: float | None
    reference_point: list[float] | None
    n_evaluations: int
    robustness: dict[str, list[dict[str, str]]]


def front_view(reader: RunReader, sort_by: str = "rise_time_s") -> FrontView:
    """The feasible non-dominated set of every archived evaluation, with knee and hypervolume."""
    if sort_by not in OBJECTIVE_NAMES:
        raise ValueError(f"--sort: expected one of {', '.join(OBJECTIVE_NAMES)}, got {sort_by!r}")
    archive = reader.archive()
    idx = archive.front_indices()
    rows = [archive.row(i) for i in idx]
    knee_id = None
    if len(idx):
        knee_id = archive.ids[idx[knee_index(archive.F[idx])]]
        for row in rows:
            row["knee"] = row["id"] == knee_id
    rows.sort(key=lambda r: (r[sort_by], r["id"]))
    ref = reader.reference_point()
    hv = hypervolume(archive.F[idx], ref) if ref is not None else None
    robust: dict[str, list[dict[str, str]]] = {}
    for entry in reader.robustness():
        robust.setdefault(entry.get("id", ""), []).append(entry)
    for row in rows:  # robustness columns: worst case over validation and perturbed plants
        cases = robust.get(str(row["id"]))
        if cases:
            for name in OBJECTIVE_NAMES:
                row[f"worst_{name}"] = max(float(c[name]) for c in cases)
            row["robust_feasible"] = all(c.get("feasible") in ("1", "True", "true") for c in cases)
    return FrontView(reader.name, rows, knee_id, hv, None if ref is None else ref.tolist(),
                     len(archive.ids), robust)


def pick_index(archive: Archive, *, knee: bool = False, weights: list[float] | None = None,
               candidate_id: str | None = None) -> int:
    """Archive index chosen by exactly one rule: the knee, pseudo-weights over the three
    objectives (rise, settling, overshoot), or an id (which need not be on the front)."""
    rules = sum([knee, weights is not None, candidate_id is not None])
    if rules != 1:
        raise ValueError("pick: give exactly one of --knee, --weights, --id")
    if candidate_id is not None:
        return archive.index_of(candidate_id)
    idx = archive.front_indices()
    if idx.size == 0:
        raise ValueError("pick: the run has no feasible evaluation yet")
    F = archive.F[idx]
    return int(idx[knee_index(F) if knee else weighted_index(F, weights)])


def params_toml(archive: Archive, index: int, run_dir: Path, config_sha256: str | None,
                rule: str) -> str:
    """The parameter file of a picked candidate (:mod:`tuning.params_file`): ``[params]`` and
    ``[provenance]`` (run, id, rule, config hash, status, objectives)."""
    row = archive.row(index)
    params = {name: float(row[name]) for name in archive.var_names}
    provenance: dict[str, object] = {"run": str(Path(run_dir).resolve()), "id": row["id"], "rule": rule,
                                     "config_sha256": config_sha256 or "", "status": row["status"]}
    provenance.update({name: float(row[name]) for name in OBJECTIVE_NAMES})
    return params_file_text(params, provenance, header="Picked by mptsc front pick")


@dataclass(frozen=True)
class Comparison:
    """Two or more fronts on a common reference point (the worse of the runs' points, per
    objective): names and fronts (K,), their hypervolumes (K,), and ``dominance`` (K, K), entry
    [i, j] the share of front i dominated by front j (0 on the diagonal)."""

    names: tuple[str, ...]
    fronts: tuple[np.ndarray, ...]
    reference_point: np.ndarray
    hypervolumes: tuple[float, ...]
    dominance: np.ndarray

    @property
    def dominated_share(self) -> tuple[float, float]:
        """Of the first two fronts: (share of A dominated by B, share of B dominated by A)."""
        return float(self.dominance[0, 1]), float(self.dominance[1, 0])


def compare_many(names: Sequence[str], fronts: Sequence[np.ndarray], reference: np.ndarray | None = None) -> Comparison:
    """Hypervolumes of K >= 2 fronts (each (n_k, 3)) on a common reference point (default: 1.1 x
    the component-wise maximum of all of them) and the dominated share of every ordered pair."""
    if len(names) != len(fronts) or len(fronts) < 2:
        raise ValueError(f"compare: needs two or more fronts with one name each, got {len(fronts)}")
    both = np.vstack(list(fronts))
    if reference is None:
        reference = both.max(axis=0) * 1.1 + 1e-12
    k = len(fronts)
    share = np.zeros((k, k))
    for i in range(k):
        for j in range(k):
            if i != j and len(fronts[i]) and len(fronts[j]):
                share[i, j] = dominated_share(fronts[i], fronts[j])
    return Comparison(tuple(names), tuple(fronts), np.asarray(reference, float),
                      tuple(hypervolume(F, reference) for F in fronts), share)


def compare_fronts(name_a: str, F_a: np.ndarray, name_b: str, F_b: np.ndarray,
                   reference: np.ndarray | None = None) -> Comparison:
    """Hypervolumes on a common reference point and the mutually dominated shares of two fronts."""
    return compare_many((name_a, name_b), (F_a, F_b), reference)


def distinct_names(names: Sequence[str]) -> list[str]:
    """Run names made distinct for a table: a name that occurs more than once gets its position's
    letter (``valve_sim (A)``, ``valve_sim (C)``)."""
    return [f"{n} ({chr(ord('A') + i)})" if list(names).count(n) > 1 else n for i, n in enumerate(names)]


def compare_runs(*readers: RunReader) -> Comparison:
    """:func:`compare_many` of two or more runs' current fronts; the reference point is the
    component-wise maximum of the runs' stored reference points (or 1.1 x of the fronts' if a
    run has none)."""
    if len(readers) < 2:
        raise ValueError(f"compare: needs two or more runs, got {len(readers)}")
    fronts, refs = [], []
    for reader in readers:
        archive = reader.archive()
        fronts.append(archive.F[archive.front_indices()])
        ref = reader.reference_point()
        if ref is not None:
            refs.append(ref)
    reference = np.max(np.vstack(refs), axis=0) if len(refs) == len(readers) else None
    return compare_many(distinct_names([r.name for r in readers]), fronts, reference)
