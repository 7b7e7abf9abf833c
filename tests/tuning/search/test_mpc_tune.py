"""``mptsc tune configs/valve_mpc.toml`` on a tiny budget and short steps: the MPC runs through the
same archive (with its qp_fallbacks column), resume by replay, front and report as the others."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import pytest

import tuning
from mptsc.cli import main
from tests.tuning.tune_helpers import tiny_valve_config

pytestmark = pytest.mark.slow  # about 13 s (tune, resume, report; more on a cold numba cache)


def _rows(run: Path) -> list[tuple]:
    con = sqlite3.connect(run / "evaluations.sqlite")
    try:
        return con.execute("SELECT id, x, f_rise_time_s, f_settling_time_s, f_overshoot_pct, status, qp_fallbacks "
                           "FROM evaluations ORDER BY gen, idx").fetchall()
    finally:
        con.close()


def test_the_mpc_tunes_resumes_and_reports(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    full = tmp_path / "full"
    tuning.tune(tiny_valve_config(tmp_path, 2), full)
    rows = _rows(full)
    assert len(rows) == 8 and all(r[6] is not None and r[6] >= 0 for r in rows)  # the fallbacks archived
    part = tmp_path / "part"  # the run killed after the first generation, then resumed
    shutil.copytree(full, part)
    con = sqlite3.connect(part / "evaluations.sqlite")
    with con:
        con.execute("DELETE FROM evaluations WHERE gen > 0")
        con.execute("DELETE FROM generations WHERE gen > 0")
    con.close()
    cfg = str(tiny_valve_config(tmp_path, 2))
    assert main(["tune", cfg, "--out", str(part), "--resume", "--serial", "--quiet"]) == 0
    assert _rows(part) == rows
    assert main(["front", "show", str(part), "--json"]) == 0
    assert '"knee"' in capsys.readouterr().out
    assert main(["front", "report", str(part)]) == 0
    assert (part / "report.html").stat().st_size > 0
