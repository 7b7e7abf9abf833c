"""The driver's warm-up: one tiny evaluation through the workers' evaluator, announced on the log
while it runs and its time reported when it is slower than the notice threshold."""

from __future__ import annotations

import logging

import pytest

from tests.tuning.tune_helpers import REPO
from tuning.search.config import load_config
from tuning.search.warm_up import warm_up

VALVE = REPO / "configs" / "valve_sim.toml"


def test_warm_up_announces_a_slow_compile_and_reports_its_time(caplog: pytest.LogCaptureFixture) -> None:
    cfg = load_config(VALVE)
    with caplog.at_level(logging.INFO, logger="mptsc.tuning.search.warm_up"):
        seconds = warm_up(cfg, notice_s=0.0)
    messages = [r.getMessage() for r in caplog.records]
    assert seconds > 0.0
    assert any(m.startswith("compiling the simulation with numba") for m in messages), messages
    assert f"compiled the simulation in {seconds:.0f} s" in messages

