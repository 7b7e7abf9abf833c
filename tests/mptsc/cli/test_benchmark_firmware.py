"""`mptsc benchmark firmware --target ... --json`: one object per line with the issue's keys, every
choice checked against the float32 reference (the figures themselves are printed, never asserted)."""

from __future__ import annotations

import json

import pytest

from mptsc.cli import main

KEYS = {"config", "target", "clock_mhz", "instructions_per_step_median", "instructions_per_step_max",
        "cycles_per_step_model", "share_of_sample_high", "choices_checked", "choices_equal"}


@pytest.mark.slow
def test_target_json_line(capsys) -> None:
    assert main(["benchmark", "firmware", "--target", "cortex-m4", "--every", "1000", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert len(rows) == 1 and set(rows[0]) == KEYS
    row = rows[0]
    assert (row["config"], row["target"], row["clock_mhz"]) == ("valve_sim", "cortex-m4", 168.0)
    assert row["choices_checked"] == row["choices_equal"] == 4000
    assert 0 < row["instructions_per_step_median"] <= row["instructions_per_step_max"] <= row["cycles_per_step_model"]
    assert row["share_of_sample_high"] == pytest.approx(row["cycles_per_step_model"] / 16800, abs=1e-4)
