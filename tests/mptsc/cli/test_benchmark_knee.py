"""``mptsc benchmark knee``: an MPTSC run's and an MPC run's knees timed per sample (the MPC's
DAQP inside its own closed loop: one solve per sample), the JSON keys, the PID refused by name."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("daqp")

import tuning
from mptsc.cli import main
from tests.tuning.tune_helpers import tiny_valve_config, write_config
from tuning.search.config import load_config

pytestmark = pytest.mark.slow  # two tiny tuning runs and the timing, about 4 s on a warm numba cache


def test_knees_of_an_mptsc_and_an_mpc_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mptsc_run, mpc_run = tmp_path / "mptsc", tmp_path / "mpc"
    tuning.tune(write_config(tmp_path / "lin.toml", **{"algorithm.pop_size": 4, "algorithm.n_gen": 1,
                                                      "parallel.backend": "serial", "robustness.enabled": False}),
                mptsc_run)
    tuning.tune(tiny_valve_config(tmp_path, 1), mpc_run)
    assert main(["benchmark", "knee", str(mptsc_run), str(mpc_run), "--json", "--seconds", "0.01"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert [r["kind"] for r in rows] == ["mptsc", "mpc"]
    mptsc_row, mpc_row = rows
    for key in ("step", "python_call"):
        assert 0.0 < mptsc_row[f"{key}_median_us"] <= mptsc_row[f"{key}_p99_us"] <= mptsc_row[f"{key}_max_us"]
    assert mptsc_row["in_loop_median_us"] > 0.0
    for key in ("solve", "python_call"):
        assert 0.0 < mpc_row[f"{key}_median_us"] <= mpc_row[f"{key}_p99_us"] <= mpc_row[f"{key}_max_us"]
    assert mpc_row["solve_median_us"] < mpc_row["python_call_median_us"]  # the call holds the solve
    n_scen = len(load_config(tiny_valve_config(tmp_path, 1)).scenarios.train)
    assert mpc_row["samples"] == n_scen * 200  # one DAQP solve per sample of every training scenario
    assert main(["benchmark", "knee", str(mptsc_run)]) == 0
    assert "step" in capsys.readouterr().out


def test_a_pid_run_is_refused_by_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "pid"
    tuning.tune(tiny_valve_config(tmp_path, 1, "valve_pid"), run)
    assert main(["benchmark", "knee", str(run)]) != 0
    assert "controller.kind = 'pid'" in capsys.readouterr().err
