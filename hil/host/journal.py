"""The experiment journal: every physical experiment attempt with its ID and outcome.

``experiments.sqlite`` (WAL, several writers: one per bench actor) in the run directory; each
measurement kept as ``experiments/<exp_id>.npz`` (x_ref, x1, u [%], i_coil [A], t [s]) and / or
``experiments/<exp_id>.mf4`` (the same channels with units, the attempt's ids as metadata:
:mod:`tuning.sim.measurement_mf4`; ``[hil] measurement_format``). The ``npz`` column names the file
the journal reads back (the npz when both are written).

An attempt is inserted as ``STARTED`` *before* START is sent and updated with its outcome
(``COMPLETE``, ``RETRIED`` = complete after failed attempts, ``CANDIDATE_FAULT``, ``TIMEOUT``,
``INTERRUPTED``) when known, so a tuner killed
mid-experiment leaves a ``STARTED`` row; :meth:`Journal.close_stale` marks those
``INTERRUPTED`` on resume. A finished attempt (COMPLETE, RETRIED or CANDIDATE_FAULT) whose candidate,
scenario and float32 parameters match is reused on resume instead of being run again
(:meth:`Journal.reusable`) - experiments are neither lost nor silently repeated.

Screening decisions are journaled too, as rows with ``scenario_index = -1``, bench
``"screening"`` and status ``SCREENED_OUT`` (the reason in ``detail``; no physical experiment).
"""

from __future__ import annotations

import json
import sqlite3
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from tuning.errors import RunDirError
from tuning.search.store import set_wal_mode, sqlite_errors_named
from tuning.sim.measurement_mf4 import VALVE_UNITS, read_measurement, write_measurement

STARTED = "STARTED"
FINAL_OK = ("COMPLETE", "RETRIED", "CANDIDATE_FAULT")


@dataclass
class Attempt:
    """One journal row."""

    exp_id: str
    candidate_id: str
    scenario_index: int
    attempt: int
    bench: str
    params: str  # JSON of the float32 values sent (q11, q22, zeta, lambda, t_p, scenario_id)
    status: str
    detail: str
    npz: str | None
    started: float
    finished: float | None


class Journal:
    """SQLite journal of experiment attempts (see module doc).

    Args:
        run_dir: the run directory (created if missing).
        measurement_formats: "npz" and / or "mf4" (needs asammdf), each written per measurement.
    """

    def __init__(self, run_dir: str | Path, *, measurement_formats: tuple[str, ...] = ("npz",)) -> None:
        fmts = tuple(measurement_formats)
        if not fmts or set(fmts) - {"npz", "mf4"} or len(set(fmts)) != len(fmts):
            raise ValueError(f"measurement formats must be distinct ones of npz, mf4; got {list(fmts)}")
        self.measurement_formats = fmts
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / "experiments").mkdir(exist_ok=True)
        self.path = self.run_dir / "experiments.sqlite"
        with sqlite_errors_named(self.path):  # a damaged or foreign file: RunDirError naming it
            self.con = sqlite3.connect(self.path, timeout=60.0, isolation_level=None, check_same_thread=False)
            set_wal_mode(self.con, 60.0)
            self.con.execute("PRAGMA busy_timeout=60000")
            self.con.execute(
                "CREATE TABLE IF NOT EXISTS attempts (exp_id TEXT PRIMARY KEY, candidate_id TEXT, "
                "scenario_index INTEGER, attempt INTEGER, bench TEXT, params TEXT, status TEXT, "
                "detail TEXT, npz TEXT, started REAL, finished REAL)"
            )
            self.con.execute("CREATE INDEX IF NOT EXISTS by_cand ON attempts (candidate_id, scenario_index)")

    def close(self) -> None:
        """Close the database connection."""
        self.con.close()

    def _rows(self, sql: str, args: tuple = ()) -> list[Attempt]:
        with sqlite_errors_named(self.path):
            return [Attempt(*r) for r in self.con.execute(sql, args).fetchall()]

    def attempts(self, candidate_id: str | None = None) -> list[Attempt]:
        """All attempts (of one candidate), in start order."""
        if candidate_id is None:
            return self._rows("SELECT * FROM attempts ORDER BY started, exp_id")
        return self._rows("SELECT * FROM attempts WHERE candidate_id = ? ORDER BY started, exp_id", (candidate_id,))

    def begin(self, candidate_id: str, scenario_index: int, bench: str, params: tuple) -> str:
        """Insert a STARTED attempt; returns its experiment ID ``<cand>/s<i>/a<n>``."""
        with sqlite_errors_named(self.path), self.con:
            self.con.execute("BEGIN IMMEDIATE")
            n = self.con.execute(
                "SELECT COALESCE(MAX(attempt), 0) FROM attempts WHERE candidate_id = ? AND scenario_index = ?",
                (candidate_id, scenario_index),
            ).fetchone()[0] + 1
            exp_id = f"{candidate_id}/s{scenario_index}/a{n}"
            self.con.execute(
                "INSERT INTO attempts VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (exp_id, candidate_id, scenario_index, n, bench, json.dumps(list(params)), STARTED, "", None,
                 time.time(), None),
            )
        return exp_id

    def finish(self, exp_id: str, status: str, detail: str = "", channels: dict[str, np.ndarray] | None = None,
               dt: float = 1e-4) -> None:
        """Record the outcome of *exp_id* (and its measurement, *dt* [s] per sample, in the
        journal's measurement formats)."""
        npz = None
        if channels is not None:
            stem = exp_id.replace("/", "_")
            written = []
            if "npz" in self.measurement_formats:
                path = self.run_dir / "experiments" / f"{stem}.npz"
                n = len(channels["x1"])
                tmp = path.with_suffix(".tmp.npz")
                arrays: dict[str, Any] = {k: np.asarray(v) for k, v in channels.items()}
                np.savez(tmp, t=np.arange(n) * dt, **arrays)
                tmp.replace(path)
                written.append(f"experiments/{stem}.npz")
            if "mf4" in self.measurement_formats:
                self._write_mf4(self.run_dir / "experiments" / f"{stem}.mf4", exp_id, status, channels, dt)
                written.append(f"experiments/{stem}.mf4")
            npz = written[0]
        with sqlite_errors_named(self.path), self.con:
            self.con.execute(
                "UPDATE attempts SET status = ?, detail = ?, npz = ?, finished = ? WHERE exp_id = ?",
                (status, detail[:2000], npz, time.time(), exp_id),
            )

    def _write_mf4(self, path: Path, exp_id: str, status: str, channels: dict[str, np.ndarray], dt: float) -> None:
        row = self.con.execute("SELECT candidate_id, scenario_index, attempt, bench, params, started "
                               "FROM attempts WHERE exp_id = ?", (exp_id,)).fetchone()
        meta = {"exp_id": exp_id, "status": status}
        start = None
        if row is not None:
            cand, scen, att, bench, params, started = row
            meta.update(candidate_id=cand, scenario_index=str(scen), attempt=str(att), bench=bench, params=params)
            start = datetime.fromtimestamp(started, tz=UTC)
        write_measurement(path, {k: np.asarray(channels[k]) for k in VALVE_UNITS}, dt, units=VALVE_UNITS,
                          metadata=meta,
                          title=f"MPTSC bench measurement {exp_id}", start_time=start)

    def close_stale(self, detail: str = "tuner stopped during the experiment") -> int:
        """Mark STARTED attempts INTERRUPTED (on resume); returns how many."""
        with sqlite_errors_named(self.path), self.con:
            cur = self.con.execute(
                "UPDATE attempts SET status = 'INTERRUPTED', detail = ?, finished = ? WHERE status = ?",
                (detail, time.time(), STARTED),
            )
        return cur.rowcount

    def reusable(self, candidate_id: str, scenario_index: int, params: tuple) -> Attempt | None:
        """A finished (COMPLETE / RETRIED / CANDIDATE_FAULT) attempt with exactly these parameters."""
        want = json.dumps(list(params))
        for a in self._rows(
            "SELECT * FROM attempts WHERE candidate_id = ? AND scenario_index = ? AND status IN (?, ?, ?) "
            "ORDER BY attempt DESC", (candidate_id, scenario_index, *FINAL_OK),
        ):
            if a.params == want:
                return a
        return None

    def load(self, attempt: Attempt) -> dict[str, np.ndarray] | None:
        """The measurement of *attempt* (None if it has none); arrays only, never a pickle.

        Raises:
            RunDirError: naming the npz file if it is missing, damaged or not of this journal.
        """
        if attempt.npz is None:
            return None
        path = self.run_dir / attempt.npz
        if not path.resolve().is_relative_to(self.run_dir.resolve()):
            raise RunDirError(f"{self.path}: {attempt.exp_id}: measurement {attempt.npz!r} outside the run directory")
        try:
            if path.suffix == ".mf4":
                chans = read_measurement(path)[0]
                return {k: chans[k] for k in ("x_ref", "x1", "u", "i_coil")}
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k].copy() for k in ("x_ref", "x1", "u", "i_coil")}
        except (OSError, ValueError, KeyError, EOFError) as exc:
            raise RunDirError(f"{path}: not a measurement of this journal ({exc})") from None
