"""The C bench (hil/bench/firmware_config.py) and the C-header / JSON export
(tuning/front/export_check.py) refuse ``controller.kind = "mpc"`` (configs/valve_mpc.toml) by
its kind: neither carries a QP solver."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.bench.firmware_config import unsupported_options
from tuning.front.export_check import export_support
from tuning.search.config import load_config

VALVE_MPC = Path(__file__).resolve().parents[3] / "configs" / "valve_mpc.toml"


def test_c_bench_refuses_the_mpc_by_kind() -> None:
    why = unsupported_options(load_config(VALVE_MPC))
    assert why and why[0].startswith("controller.kind = 'mpc'")


def test_export_refuses_the_mpc_by_kind() -> None:
    with pytest.raises(ValueError, match=r"^controller\.kind: export needs an MPTSC config, got 'mpc'"):
        export_support(load_config(VALVE_MPC))
