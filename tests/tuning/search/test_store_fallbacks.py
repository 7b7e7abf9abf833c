"""The archive's ``qp_fallbacks`` column (the linear MPC's held samples per evaluation): written
for kind = "mpc", NULL otherwise, and added to an archive written before it existed, whose rows
stay readable and whose run goes on."""

from __future__ import annotations

import sqlite3

import numpy as np

from tuning.search.evaluator import EvaluationResult, Status
from tuning.search.store import Store
from tuning.sim.metrics import METRIC_NAMES, OBJECTIVE_NAMES

VARS = ("q11", "q22")
CONSTRAINTS = ("overshoot_pct",)


def _result(n: int, fallbacks: np.ndarray | None) -> EvaluationResult:
    return EvaluationResult(F=np.ones((n, 3)), G=-np.ones((n, 1)), statuses=[Status.COMPLETE] * n,
                            trace_refs=[None] * n, metrics=np.zeros((n, len(METRIC_NAMES))),
                            wall_time=np.full(n, 0.5), worker=["w"] * n, qp_fallbacks=fallbacks)


def _add(store: Store, gen: int, fallbacks: np.ndarray | None) -> None:
    store.add(gen, [0, 1], np.zeros((2, 2)), [{"q11": 1.0, "q22": 2.0}] * 2, _result(2, fallbacks))


def _fallbacks(path) -> list:
    con = sqlite3.connect(path)
    try:
        return [r[0] for r in con.execute("SELECT qp_fallbacks FROM evaluations ORDER BY gen, idx")]
    finally:
        con.close()


def test_fallbacks_are_archived_per_evaluation(tmp_path) -> None:
    store = Store(tmp_path / "evaluations.sqlite", VARS, CONSTRAINTS)
    _add(store, 0, np.array([0, 17]))
    _add(store, 1, None)  # another controller kind: NULL
    store.close()
    assert _fallbacks(tmp_path / "evaluations.sqlite") == [0, 17, None, None]


def test_an_archive_from_before_the_column_gets_it_and_stays_readable(tmp_path) -> None:
    path = tmp_path / "evaluations.sqlite"
    cols = ", ".join([f'"{n}" REAL' for n in VARS] + [f'"f_{n}" REAL' for n in OBJECTIVE_NAMES]
                     + [f'"g_{n}" REAL' for n in CONSTRAINTS] + [f'"m_{n}" REAL' for n in METRIC_NAMES])
    con = sqlite3.connect(path)
    con.execute(f"CREATE TABLE evaluations (id TEXT PRIMARY KEY, gen INTEGER, idx INTEGER, x TEXT, {cols}, "
                "status TEXT, wall_time REAL, worker TEXT, created REAL)")
    n_values = 4 + len(VARS) + 3 + len(CONSTRAINTS) + len(METRIC_NAMES) + 4
    con.execute(f"INSERT INTO evaluations VALUES ({','.join('?' * n_values)})",
                ["g0-i0", 0, 0, "[0.0, 0.0]", 1.0, 2.0, 1.0, 1.0, 1.0, -1.0, *[0.0] * len(METRIC_NAMES),
                 "COMPLETE", 0.5, "w", 0.0])
    con.commit()
    con.close()
    store = Store(path, VARS, CONSTRAINTS)  # as --resume opens it
    _add(store, 1, np.array([3, 4]))
    ids, P, F, G, statuses = store.all()
    store.close()
    assert ids == ["g0-i0", "g1-i0", "g1-i1"] and statuses == ["COMPLETE"] * 3
    np.testing.assert_array_equal(P[0], [1.0, 2.0])
    assert _fallbacks(path) == [None, 3, 4]
