"""The exported float32 controller cross-compiled for Cortex-M7 and Cortex-M4F and run on QEMU's
MPS2 boards (hil/firmware/cortex_m, hil.bench.target_run): fed the default job's closed loop
sample by sample (what the float64 Python loop measured on the simulated valve, from the
float32 reference's state), every sample's candidate, local model, input and next estimate
equal the host's float32 reference (mptsc.c_mirror.LoopMirror, EXPORT) bit for bit.

Needs arm-none-eabi-gcc with newlib and qemu-system-arm (tests/run installs them): a missing
tool fails the test, it never skips."""

from __future__ import annotations

import numpy as np
import pytest

from hil.bench import target_replay, target_run
from tests.hil.firmware_lib import REPO

#: the default job (two local models, adaptive set, moved bounds, observer)
CONFIG = REPO / "configs" / "valve_sim.toml"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def case() -> target_replay.ReplayCase:
    return target_replay.replay_case(CONFIG, n_scenarios=2)


@pytest.fixture(scope="module")
def gen(case, tmp_path_factory):
    out = tmp_path_factory.mktemp("cortex-m-gen")
    target_replay.write_sources(case, out)
    return out


@pytest.mark.parametrize("target", list(target_run.TARGETS))
def test_target_chooses_as_the_float32_reference(case, gen, tmp_path, target) -> None:
    try:
        target_run.require_tools()
    except target_run.TargetToolMissing as exc:
        pytest.fail(str(exc))  # never a skip: the suite must run the replay
    elf = target_run.build_image(target, gen, tmp_path / target)
    checked, timed = target_run.parse_report(target_run.run_image(target, elf, timeout_s=300), case.po)
    assert sorted(checked) == list(range(case.rows.shape[0])) and not timed
    assert target_replay.compare(case, checked) == []
    # the replay exercises the controller: both local models, many candidates
    assert set(case.model.tolist()) == {0, 1}
    assert len(set(case.index.tolist())) > 10


def test_compare_reports_a_difference(case) -> None:
    """compare() is not vacuous: one flipped bit of one sample's estimate is reported."""
    want = np.ascontiguousarray(case.after.astype(np.float32)).view(np.uint32)
    reported = {k: (int(case.index[k]), int(case.model[k]), want[k].copy()) for k in range(5)}
    assert target_replay.compare(case, reported) == []
    reported[3][2][1] ^= 1
    bad = target_replay.compare(case, reported)
    assert len(bad) == 1 and bad[0].startswith("sample 3:")
