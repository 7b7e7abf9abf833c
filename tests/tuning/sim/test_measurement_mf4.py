"""Measurements as MF4 (tuning.sim.measurement_mf4): the file layout, and ``mptsc simulate --format
mf4`` writing one ``<scenario>.mf4`` per scenario equal to its npz."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.tuning.tune_helpers import REPO, mptsc
from tuning.sim.measurement_mf4 import (  # imports asammdf only when a file is written or read
    CHANNELS,
    VALVE_UNITS,
    read_measurement,
    write_measurement,
)

asammdf = pytest.importorskip("asammdf")


def test_round_trip_channels_units_metadata(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    ch = {c: rng.normal(size=321) for c in CHANNELS}
    p = write_measurement(tmp_path / "a" / "m.mf4", ch, 2e-4, units=VALVE_UNITS,
                          metadata={"scenario": "up", "candidate_id": "g1-i3"})
    got, units, meta = read_measurement(p)
    for c in CHANNELS:
        assert got[c].dtype == np.float64
        np.testing.assert_array_equal(got[c], ch[c])
    np.testing.assert_allclose(got["t"], np.arange(321) * 2e-4, rtol=0, atol=1e-15)
    assert units == VALVE_UNITS and meta == {"scenario": "up", "candidate_id": "g1-i3"}
    with asammdf.MDF(str(p)) as mdf:  # what asammdf users see: one group, time + four channels
        assert len(mdf.groups) == 1
        assert sorted(n for n in mdf.channels_db if n != "time" and n != "t") == sorted(CHANNELS)


def test_bad_input(tmp_path: Path) -> None:
    ch = {c: np.zeros(4) for c in CHANNELS}
    with pytest.raises(ValueError, match="needs channels"):
        write_measurement(tmp_path / "x.mf4", {**ch, "y": np.zeros(4)}, 1e-4, units=VALVE_UNITS)
    with pytest.raises(ValueError, match="shape"):
        write_measurement(tmp_path / "x.mf4", {**ch, "u": np.zeros(5)}, 1e-4, units=VALVE_UNITS)
    with pytest.raises(ValueError, match="no unit"):
        write_measurement(tmp_path / "x.mf4", ch, 1e-4, units={"x1": "%"})
    with pytest.raises(ValueError, match="sample time"):
        write_measurement(tmp_path / "x.mf4", ch, 0.0, units=VALVE_UNITS)
    assert not (tmp_path / "x.mf4").exists()


def test_simulate_format_mf4_equals_npz(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    r = mptsc("simulate", REPO / "configs" / "valve_sim.toml", "--set", "train", "--format", "mf4", "--out", out)
    assert r.returncode == 0, r.stderr
    npzs = sorted(out.glob("*.npz"))
    assert npzs and sorted(p.stem for p in out.glob("*.mf4")) == [p.stem for p in npzs]
    for p in npzs:
        chans, units, meta = read_measurement(p.with_suffix(".mf4"))
        with np.load(p) as z:
            want = {"x_ref": z["reference"], "x1": z["x1"], "u": z["u"], "i_coil": z["aux"]}
            t = z["t"]
        for c in CHANNELS:
            assert chans[c].dtype == np.float64 and chans[c].shape == want[c].shape
            np.testing.assert_array_equal(chans[c], want[c])
        np.testing.assert_allclose(chans["t"], t, rtol=0, atol=1e-12)
        assert units == VALVE_UNITS
        assert meta["scenario"] == p.stem and meta["candidate_id"] == "simulate"
    # a plant without a coil current: refused with the reason
    r = mptsc("simulate", REPO / "configs" / "linear_benchmark.toml", "--format", "mf4", "--out", tmp_path / "lin")
    assert r.returncode == 1 and "plant.kind" in r.stderr
