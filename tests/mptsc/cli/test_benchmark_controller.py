"""`mptsc benchmark controller --json`: one row per MPTSC configuration with every OSQP peer."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("osqp")
pytest.importorskip("daqp")

from mptsc.cli import main
from tuning.benchmark.controller import DAQP_HORIZONS, PEER_CONSTRAINTS, PEER_FORMULATIONS


@pytest.mark.slow
def test_json_rows_carry_mptsc_and_every_peer(capsys):
    assert main(["benchmark", "controller", "--json", "--no-startup", "--seconds", "0.01",
                 "--horizon", "5"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert len(rows) == 8
    assert {(r["n_inputs"], r["n_points"], r["state_box"]) for r in rows} == {
        (n_u, n_p, box) for n_u in (21, 71) for n_p in (5, 50) for box in (False, True)}
    for row in rows:
        assert row["in_loop_us"] > 0.0
        assert 0.0 < row["step_median_us"] <= row["step_p99_us"] <= row["step_max_us"]
        for formulation in PEER_FORMULATIONS:
            for constraints in PEER_CONSTRAINTS:
                stem = f"osqp_{formulation}_{constraints}_n5"
                assert 0.0 < row[f"{stem}_us"] <= row[f"{stem}_p99_us"] <= row[f"{stem}_max_us"]
        for n in DAQP_HORIZONS:  # the DAQP peers: Python call and DAQP's own solve time
            stem = f"daqp_condensed_state_hard_n{n}"
            assert 0.0 < row[f"{stem}_us"] <= row[f"{stem}_p99_us"] <= row[f"{stem}_max_us"]
            assert 0.0 < row[f"{stem}_solver_us"] <= row[f"{stem}_solver_p99_us"] <= row[f"{stem}_solver_max_us"]
            assert row[f"{stem}_solver_us"] < row[f"{stem}_us"]  # the call includes the solve
            assert row[f"{stem}_failures"] == 0 and row[f"{stem}_box_excess"] <= 1e-5
        assert row["osqp_condensed_state_hard_vs_in_loop"] == pytest.approx(
            row["osqp_condensed_state_hard_n5_us"] / row["in_loop_us"])
