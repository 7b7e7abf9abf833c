"""Switching a new SQLite file to WAL from several connections at once (one per bench thread)."""

from __future__ import annotations

import sqlite3
import threading

from tuning.search.store import set_wal_mode


def _open_at_once(path, n_threads: int, switch) -> list[Exception]:
    """n_threads connections to *path* switch it to WAL at the same moment; their errors."""
    barrier = threading.Barrier(n_threads)
    errors: list[Exception] = []

    def open_one() -> None:
        con = sqlite3.connect(path, timeout=5.0, isolation_level=None, check_same_thread=False)
        barrier.wait()
        try:
            switch(con)
        except sqlite3.OperationalError as exc:
            errors.append(exc)
        finally:
            con.close()

    threads = [threading.Thread(target=open_one) for _ in range(n_threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return errors


def test_concurrent_switches_to_wal_all_succeed(tmp_path):
    """A plain PRAGMA fails here now and then with "database is locked" at once (SQLite does not
    wait when the switch would deadlock: ~1 in 10 rounds of 4 threads on this machine, the
    cause of a flaky campaign-log test); set_wal_mode retries it and every round succeeds."""
    for k in range(100):
        path = tmp_path / f"{k}.sqlite"
        assert _open_at_once(path, 4, lambda con: set_wal_mode(con, 5.0)) == [], f"round {k}"
        con = sqlite3.connect(path)
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        con.close()


def test_other_errors_are_not_retried(tmp_path):
    path = tmp_path / "not_a_db.sqlite"
    path.write_bytes(b"this is not an SQLite database file at all" * 10)
    con = sqlite3.connect(path)
    try:
        set_wal_mode(con, 5.0)
    except sqlite3.DatabaseError as exc:
        assert "not a database" in str(exc)
    else:
        raise AssertionError("a foreign file must raise")
    finally:
        con.close()
