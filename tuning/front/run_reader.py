"""Read-only access to a run directory (``mptsc tune`` output), also while the run goes on.

Reads only formats that load without executing code: ``config.toml``, ``evaluations.sqlite``
(opened read-only; WAL mode lets a second process read while the tuner writes), ``front.csv``
and ``traces/<id>.npz`` (``allow_pickle=False``); nothing is unpickled. A damaged or foreign
file is an error naming it (:class:`tuning.errors.RunDirError`).
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mptsc.config_io import read_toml
from tuning.pareto import archive_front
from tuning.search.store import sqlite_errors_named
from tuning.sim.metrics import OBJECTIVE_NAMES


@dataclass(frozen=True)
class Archive:
    """All evaluations of a run: ids (n,), P (n, n_var) natural units, F (n, 3), G (n, n_con),
    statuses (n,), with the variable and constraint names."""

    ids: list[str]
    P: np.ndarray
    F: np.ndarray
    G: np.ndarray
    statuses: list[str]
    var_names: tuple[str, ...]
    constraint_names: tuple[str, ...]

    def front_indices(self) -> np.ndarray:
        """Indices of the feasible non-dominated evaluations (as front.csv holds them)."""
        return archive_front(self.F, self.G)

    def row(self, index: int) -> dict[str, Any]:
        """One evaluation as a flat dict (id, variables, objectives, constraints, status)."""
        out: dict[str, Any] = {"id": self.ids[index]}
        out.update({n: float(v) for n, v in zip(self.var_names, self.P[index], strict=True)})
        out.update({n: float(v) for n, v in zip(OBJECTIVE_NAMES, self.F[index], strict=True)})
        out.update({f"g_{n}": float(v) for n, v in zip(self.constraint_names, self.G[index], strict=True)})
        out["status"] = self.statuses[index]
        return out

    def index_of(self, candidate_id: str) -> int:
        try:
            return self.ids.index(candidate_id)
        except ValueError:
            raise ValueError(f"--id: no evaluation {candidate_id!r} in this run") from None


class RunReader:
    """A run directory opened for reading. Raises ValueError naming the path if it is not one."""

    def __init__(self, run_dir: str | Path) -> None:
        self.path = Path(run_dir)
        self.db_path = self.path / "evaluations.sqlite"
        if not self.db_path.is_file():
            raise ValueError(f"RUN: {self.path} is not a run directory (no evaluations.sqlite)")

    @property
    def name(self) -> str:
        return self.path.name

    def config(self) -> dict:
        """The resolved config of the run (config.toml) as a dict."""
        path = self.path / "config.toml"
        if not path.is_file():
            raise ValueError(f"RUN: {self.path} has no config.toml")
        return read_toml(path, what="RUN")

    def config_sha256(self) -> str | None:
        """The hex config hash the run was started with (None: not recorded)."""
        path = self.path / "config.sha256"
        return path.read_text().strip() if path.is_file() else None

    @contextmanager
    def _db(self) -> Iterator[sqlite3.Connection]:
        """The archive opened read-only; SQLite errors name the file."""
        with sqlite_errors_named(self.db_path):
            con = sqlite3.connect(f"{self.db_path.resolve().as_uri()}?mode=ro", uri=True, timeout=30.0)
            try:
                yield con
            finally:
                con.close()

    def archive(self) -> Archive:
        """Every evaluation committed so far, in (generation, index) order."""
        with self._db() as con:
            columns = [r[1] for r in con.execute("PRAGMA table_info(evaluations)")]
            rows = con.execute("SELECT * FROM evaluations ORDER BY gen, idx").fetchall()
        if "x" not in columns or f"f_{OBJECTIVE_NAMES[0]}" not in columns:
            raise ValueError(f"{self.db_path}: not an archive of mptsc tune (no evaluations table)")
        start = columns.index("x") + 1
        first_f = columns.index(f"f_{OBJECTIVE_NAMES[0]}")
        var_names = tuple(columns[start:first_f])
        constraint_names = tuple(c[2:] for c in columns if c.startswith("g_"))
        col = {name: i for i, name in enumerate(columns)}

        def matrix(names: list[str]) -> np.ndarray:
            return np.array([[np.nan if r[col[n]] is None else r[col[n]] for n in names] for r in rows],
                            dtype=float).reshape(len(rows), len(names))

        return Archive(
            ids=[r[col["id"]] for r in rows],
            P=matrix(list(var_names)),
            F=matrix([f"f_{n}" for n in OBJECTIVE_NAMES]),
            G=matrix([f"g_{n}" for n in constraint_names]),
            statuses=[r[col["status"]] for r in rows],
            var_names=var_names,
            constraint_names=constraint_names,
        )

    def meta(self, key: str) -> object:
        with self._db() as con:
            row = con.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else json.loads(row[0])

    def reference_point(self) -> np.ndarray | None:
        """The hypervolume reference point fixed at the start of the run, shape (3,)."""
        ref = self.meta("reference_point")
        return None if ref is None else np.asarray(ref, dtype=float)

    def generations(self) -> np.ndarray:
        """Rows (gen, n_evals, hv, front_size, gen_wall_s, eval_wall_s) per finished generation."""
        with self._db() as con:
            rows = con.execute(
                "SELECT gen, n_evals, hv, front_size, gen_wall_s, eval_wall_s FROM generations ORDER BY gen"
            ).fetchall()
        return np.array(rows, dtype=float).reshape(len(rows), 6)

    def scenario_names(self) -> list[str]:
        """Names of the training scenarios, in the order traces index them."""
        return [s["name"] for s in self.config().get("scenarios", {}).get("train", [])]

    def trace(self, candidate_id: str) -> dict[str, dict[str, np.ndarray]] | None:
        """``{scenario: {"t", "x_ref", "x1", "y", "u"}}`` of a front member, or None if not stored.

        t in s, positions in % stroke, u in % (the position controller's output)."""
        path = self.path / "traces" / f"{candidate_id}.npz"
        if not path.is_file():
            return None
        with np.load(path, allow_pickle=False) as data:
            dt = float(np.asarray(data["dt"]).reshape(-1)[0])
            out = {}
            for s, name in enumerate(self.scenario_names()):
                if f"x_{s}" not in data:
                    break
                x = np.asarray(data[f"x_{s}"])
                x1 = x[:, 0] if x.ndim == 2 else x
                out[name] = {
                    "t": np.arange(x1.shape[0]) * dt,
                    "x_ref": np.asarray(data[f"ref_{s}"]),
                    "x1": x1,
                    "y": np.asarray(data[f"y_{s}"]),
                    "u": np.asarray(data[f"u_{s}"]),
                }
        return out

    def robustness(self) -> list[dict[str, str]]:
        """Rows of robustness.csv (empty if the run has none yet)."""
        import csv

        path = self.path / "robustness.csv"
        if not path.is_file():
            return []
        with open(path, newline="") as fh:
            return list(csv.DictReader(fh))


def open_run(path: str | Path) -> RunReader:
    """The run directory *path* (``mptsc tune`` / :func:`tuning.tune` output) opened read-only,
    also while the run goes on (published as ``tuning.open_run``).

    Raises:
        ValueError: *path* is not a run directory (named)."""
    return RunReader(path)
