"""The run store: ``evaluations.sqlite`` (WAL mode, readable by other processes during a run).

Tables:
* ``evaluations``: one row per evaluation, id ``g<gen>-i<index>`` (primary key, so nothing is
  counted twice), the search-coordinate vector ``x`` (JSON, exact), the decision variables by
  name, objectives ``f_*``, constraints ``g_*``, aggregated metrics, status, wall time, worker.
  Rows of a chunk are committed together as the chunk finishes, before its generation is told,
  so the archive alone rebuilds the algorithm on ``--resume`` (:mod:`tuning.search.replay`).
* ``meta``: key/value as JSON: ``config_sha256``, ``reference_point``, ``seed_rows`` (the
  ``--seed-params`` rows of the first population, search coordinates, exact), ``versions`` (the
  versions that determine a replay, per generation they apply from: :mod:`tuning.search.replay`).
* ``generations``: per finished generation: evaluations so far, archive hypervolume, front size,
  wall time of the generation and of its evaluation.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tuning.errors import RunDirError
from tuning.sim.metrics import METRIC_NAMES, OBJECTIVE_NAMES

if TYPE_CHECKING:
    from tuning.search.evaluator import EvaluationResult

__all__ = ["Store", "set_wal_mode", "sqlite_errors_named"]

#: pause between attempts of :func:`set_wal_mode` [s]
_WAL_RETRY_S = 0.01


@contextmanager
def sqlite_errors_named(path: Path) -> Iterator[None]:
    """Turn an SQLite error (a damaged or foreign file, a locked database) into a
    :class:`RunDirError` naming *path*: ``runs/x/evaluations.sqlite: file is not a database``."""
    try:
        yield
    except sqlite3.DatabaseError as exc:
        raise RunDirError(f"{path}: {exc}") from exc


def set_wal_mode(con: sqlite3.Connection, timeout_s: float) -> None:
    """``PRAGMA journal_mode=WAL`` on *con*, retried for up to *timeout_s* seconds while the
    database is locked: connections that open a new file at the same time (one per bench
    thread) each need a moment of exclusive access to switch it, and SQLite reports "database
    is locked" at once instead of waiting when the switch would deadlock with another
    connection's shared lock. Other errors, and a lock that outlasts *timeout_s*, propagate."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            con.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or time.monotonic() >= deadline:
                raise
            time.sleep(_WAL_RETRY_S)


class Store:
    """The archive of one run (see module doc); SQLite errors name the file (:class:`RunDirError`)."""

    def __init__(self, path: Path, var_names: Iterable[str], constraint_names: Iterable[str]) -> None:
        self.path = Path(path)
        self.var_names = tuple(var_names)
        self.constraint_names = tuple(constraint_names)
        with sqlite_errors_named(self.path):
            self._open()

    def _open(self) -> None:
        self.con = sqlite3.connect(self.path, timeout=30.0)
        set_wal_mode(self.con, 30.0)
        self.con.execute("PRAGMA synchronous=NORMAL")
        cols = ", ".join(
            [f'"{n}" REAL' for n in self.var_names]
            + [f'"f_{n}" REAL' for n in OBJECTIVE_NAMES]
            + [f'"g_{n}" REAL' for n in self.constraint_names]
            + [f'"m_{n}" REAL' for n in METRIC_NAMES]
        )
        self.con.execute(
            "CREATE TABLE IF NOT EXISTS evaluations (id TEXT PRIMARY KEY, gen INTEGER, idx INTEGER, "
            f"x TEXT, {cols}, status TEXT, wall_time REAL, worker TEXT, created REAL, qp_fallbacks INTEGER)"
        )
        have = {row[1] for row in self.con.execute("PRAGMA table_info(evaluations)")}
        if "qp_fallbacks" not in have:  # an archive from before the column: rows keep NULL
            self.con.execute("ALTER TABLE evaluations ADD COLUMN qp_fallbacks INTEGER")
        self.con.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
        self.con.execute(
            "CREATE TABLE IF NOT EXISTS generations (gen INTEGER PRIMARY KEY, n_evals INTEGER, "
            "hv REAL, front_size INTEGER, gen_wall_s REAL, eval_wall_s REAL, created REAL)"
        )
        self.con.commit()

    def close(self) -> None:
        self.con.close()

    # meta
    def get_meta(self, key: str) -> Any:
        """The JSON value stored under *key* (None: not stored)."""
        with sqlite_errors_named(self.path):
            row = self.con.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        if row is None:
            return None
        try:
            return json.loads(row[0])
        except (TypeError, ValueError) as exc:
            raise RunDirError(f"{self.path}: meta {key!r} is not JSON ({exc})") from None

    def set_meta(self, key: str, value: object) -> None:
        """Store *value* (JSON-serialisable) under *key*."""
        self.set_meta_items({key: value})

    def set_meta_items(self, items: Mapping[str, object]) -> None:
        """Store several key/value pairs in one transaction (all or none)."""
        with sqlite_errors_named(self.path), self.con:
            self.con.executemany("INSERT OR REPLACE INTO meta VALUES (?, ?)",
                                 [(k, json.dumps(v)) for k, v in items.items()])

    # evaluations
    def lookup(self, ids: list[str]) -> dict[str, dict[str, Any]]:
        """Archived rows (column name -> value) of those *ids* that are archived."""
        out: dict[str, dict[str, Any]] = {}
        with sqlite_errors_named(self.path):
            for i in range(0, len(ids), 500):
                part = ids[i : i + 500]
                q = f"SELECT * FROM evaluations WHERE id IN ({','.join('?' * len(part))})"
                cur = self.con.execute(q, part)
                names = [d[0] for d in cur.description]
                for row in cur.fetchall():
                    out[row[0]] = dict(zip(names, row, strict=True))
        return out

    def ids_of_generation(self, gen: int) -> list[str]:
        """Ids of the archived evaluations of generation *gen*, in index order."""
        with sqlite_errors_named(self.path):
            rows = self.con.execute("SELECT id FROM evaluations WHERE gen = ? ORDER BY idx", (gen,)).fetchall()
        return [r[0] for r in rows]

    def row_fg(self, row: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        F = np.array([row[f"f_{n}"] for n in OBJECTIVE_NAMES], float)
        G = np.array([row[f"g_{n}"] for n in self.constraint_names], float)
        return F, G

    def add(self, gen: int, idx: list[int], X: np.ndarray, params: list[dict[str, float]],
            result: EvaluationResult) -> None:
        """Insert one chunk's rows and commit (one transaction)."""
        if result.wall_time is None:
            raise ValueError("add: the result has no wall_time (every evaluator sets it)")
        now = time.time()
        rows = []
        for k in range(len(idx)):
            m = result.metrics[k] if result.metrics is not None else np.full(len(METRIC_NAMES), np.nan)
            rows.append(
                (f"g{gen}-i{idx[k]}", gen, idx[k], json.dumps([float(v) for v in X[k]]))
                + tuple(float(params[k][n]) for n in self.var_names)
                + tuple(float(v) for v in result.F[k])
                + tuple(float(v) for v in result.G[k])
                + tuple(float(v) for v in m)
                + (result.statuses[k].value, float(result.wall_time[k]), result.worker[k], now)
                + (None if result.qp_fallbacks is None else int(result.qp_fallbacks[k]),)
            )
        columns = ", ".join(f'"{c}"' for c in self._columns())
        n_cols = len(rows[0]) if rows else 0
        with sqlite_errors_named(self.path), self.con:
            self.con.executemany(f"INSERT INTO evaluations ({columns}) VALUES ({','.join('?' * n_cols)})", rows)

    def _columns(self) -> list[str]:
        """The evaluation columns in the order :meth:`add` writes them (by name: an archive
        whose ``qp_fallbacks`` column was added later has it last, as a new one)."""
        return (["id", "gen", "idx", "x", *self.var_names, *[f"f_{n}" for n in OBJECTIVE_NAMES],
                 *[f"g_{n}" for n in self.constraint_names], *[f"m_{n}" for n in METRIC_NAMES],
                 "status", "wall_time", "worker", "created", "qp_fallbacks"])

    def all(self) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray, list[str]]:
        """(ids, params (n, n_var) natural units, F, G, statuses) in insertion order."""
        with sqlite_errors_named(self.path):
            cur = self.con.execute("SELECT * FROM evaluations ORDER BY gen, idx")
            names = [d[0] for d in cur.description]
            rows = [dict(zip(names, r, strict=True)) for r in cur.fetchall()]
        ids = [r["id"] for r in rows]
        P = np.array([[r[n] for n in self.var_names] for r in rows], float).reshape(len(rows), len(self.var_names))
        F = np.array([[r[f"f_{n}"] for n in OBJECTIVE_NAMES] for r in rows], float).reshape(len(rows), 3)
        G = np.array([[r[f"g_{n}"] for n in self.constraint_names] for r in rows], float).reshape(
            len(rows), len(self.constraint_names)
        )
        return ids, P, F, G, [r["status"] for r in rows]

    def count(self) -> int:
        with sqlite_errors_named(self.path):
            return int(self.con.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0])

    def add_generation(self, gen: int, n_evals: int, hv: float, front_size: int, gen_wall: float,
                       eval_wall: float) -> None:
        with sqlite_errors_named(self.path), self.con:
            self.con.execute(
                "INSERT OR REPLACE INTO generations VALUES (?, ?, ?, ?, ?, ?, ?)",
                (gen, n_evals, hv, front_size, gen_wall, eval_wall, time.time()),
            )

    def generations(self) -> list[tuple[Any, ...]]:
        """(gen, n_evals, hv, front_size, gen_wall_s, eval_wall_s) per finished generation."""
        with sqlite_errors_named(self.path):
            return self.con.execute(
                "SELECT gen, n_evals, hv, front_size, gen_wall_s, eval_wall_s FROM generations ORDER BY gen"
            ).fetchall()
