"""Identification from MF4 and MATLAB .mat recordings: the trace of ``record_identification_trace``
written as MF4 (asammdf, one and two channel groups at two rates) and as .mat (v5 plain
variables, a Simulink struct with time, v7.3 / HDF5), identified again: the same coefficients as
the npz path; and the CLI line ``mptsc identify --trace rec.mf4 --signals ... --raster ...``.

Marked slow (a valve recording and seven fits, about 20 s); the readers' fast checks and error
cases are in test_recording_readers.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.io import savemat

from mptsc.cli import main
from plant_models.identification import identify_from_trace, load_linear_model, read_recording
from plant_models.identification import record_identification_trace as record

ROOT = Path(__file__).resolve().parents[3]
VALVE = ROOT / "configs" / "valve_4wrpeh6.toml"
N = 8000  # 0.8 s of the small area's excitation: a fit takes 1-2 s
#: what the npz path gives is the reference; another file format of the same samples must agree
REL = 1e-6

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trace() -> dict[str, np.ndarray]:
    full = record(VALVE, "small", seed=5)
    return {k: full[k][:N] for k in ("t", "u", "x1")}


@pytest.fixture(scope="module")
def npz_model(trace, tmp_path_factory):
    path = tmp_path_factory.mktemp("npz") / "rec.npz"
    np.savez(path, **trace)
    model, _ = identify_from_trace(path, "small")
    return model


def _same_model(model, reference) -> None:
    for key in ("a2", "a1", "a0", "b0", "sample_time_s", "operating_point_percent", "u_operating_point_percent"):
        assert getattr(model, key) == pytest.approx(getattr(reference, key), rel=REL), key


def _mf4(path: Path, groups: list[list[tuple[str, np.ndarray, np.ndarray, str]]]) -> Path:
    """An MF4 file with one channel group per list of (name, t, samples, unit)."""
    asammdf = pytest.importorskip("asammdf")
    mdf = asammdf.MDF(version="4.10")
    for group in groups:
        mdf.append([asammdf.Signal(samples=v, timestamps=t, name=n, unit=u) for n, t, v, u in group])
    mdf.save(path, overwrite=True)
    mdf.close()
    return path


def test_mf4_one_group_identifies_as_the_npz(trace, npz_model, tmp_path):
    t = trace["t"]
    path = _mf4(tmp_path / "rec.mf4", [[("Valve_cmd", t, trace["u"], "%"), ("Spool_pos", t, trace["x1"], "%"),
                                        ("Pressure", t, np.full(N, 210.0), "bar")]])
    recording = read_recording(path, "u=Valve_cmd,x1=Spool_pos")
    assert recording.sample_time_s == pytest.approx(1e-4) and recording.resampled == ()
    np.testing.assert_array_equal(recording.trace["u"], trace["u"])
    model, _ = identify_from_trace(recording.trace, "small")
    _same_model(model, npz_model)


def test_mf4_channels_at_two_rates_resample_onto_x1s_raster(trace, npz_model, tmp_path):
    """u logged twice as fast (each held value seen twice), x1 in its own group at 100 µs."""
    t, dt = trace["t"], 1e-4
    t_fast = np.repeat(t, 2) + np.tile([0.0, dt / 2], N)
    path = _mf4(tmp_path / "two.mf4", [[("u_cmd", t_fast, np.repeat(trace["u"], 2), "%")],
                                       [("x1_pos", t, trace["x1"], "%")]])
    recording = read_recording(path, {"u": "u_cmd", "x1": "x1_pos"})
    assert recording.resampled == ("u",)
    assert recording.rasters_s["u"] == pytest.approx(dt / 2) and recording.sample_time_s == pytest.approx(dt)
    assert "resampled from 50 µs" in recording.summary()
    np.testing.assert_array_equal(recording.trace["u"], trace["u"])
    model, _ = identify_from_trace(recording.trace, "small")
    _same_model(model, npz_model)
    # an explicit coarser raster: every second sample of x1 (interpolation hits them exactly)
    coarse = read_recording(path, {"u": "u_cmd", "x1": "x1_pos"}, raster_s=2 * dt)
    assert coarse.sample_time_s == 2 * dt and set(coarse.resampled) == {"u", "x1"}
    np.testing.assert_allclose(coarse.trace["x1"], trace["x1"][::2][: coarse.trace["t"].size], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(coarse.trace["u"], trace["u"][::2][: coarse.trace["t"].size])


def test_mat_v5_plain_and_simulink_struct_identify_as_the_npz(trace, npz_model, tmp_path):
    plain = tmp_path / "plain.mat"
    savemat(plain, {"t": trace["t"][:, None], "u": trace["u"][:, None], "x1": trace["x1"][:, None]})
    model, _ = identify_from_trace(read_recording(plain).trace, "small")
    _same_model(model, npz_model)
    # Simulink "Structure With Time" of two To Workspace blocks at two rates, inside a struct
    t, dt = trace["t"], 1e-4
    t_fast = np.repeat(t, 2) + np.tile([0.0, dt / 2], N)
    meas = {"cmd": {"time": t_fast[:, None], "signals": {"values": np.repeat(trace["u"], 2)[:, None]}},
            "pos": np.column_stack([t, trace["x1"]])}  # [time, value] rows
    nested = tmp_path / "nested.mat"
    savemat(nested, {"meas": meas})
    recording = read_recording(nested, "u=meas.cmd,x1=meas.pos")
    assert recording.resampled == ("u",)
    model, _ = identify_from_trace(recording.trace, "small")
    _same_model(model, npz_model)


def _mat73(path: Path, variables: dict[str, np.ndarray]) -> Path:
    """A MATLAB v7.3 file as MATLAB writes one: HDF5 with a 512-byte user block whose first 128
    bytes are the MAT header (version 0x0200), arrays stored transposed, MATLAB_class attributes."""
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w", userblock_size=512) as fh:
        for name, value in variables.items():
            ds = fh.create_dataset(name, data=np.atleast_2d(value))  # (1, n): MATLAB's (n, 1) column
            ds.attrs["MATLAB_class"] = np.bytes_("double")
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 ."
    header = header.ljust(116, b" ") + b"\0" * 8 + b"\x00\x02" + b"IM"
    with open(path, "r+b") as fh:
        fh.write(header)
    return path


def test_mat_v73_is_read_with_h5py(trace, npz_model, tmp_path):
    from plant_models.identification.trace_mat import mat_version

    path = _mat73(tmp_path / "v73.mat", {"time": trace["t"], "cmd": trace["u"], "pos": trace["x1"]})
    assert mat_version(path) == "7.3"
    recording = read_recording(path, "u=cmd,x1=pos")
    np.testing.assert_array_equal(recording.trace["x1"], trace["x1"])
    model, _ = identify_from_trace(recording.trace, "small")
    _same_model(model, npz_model)


def test_cli_identifies_an_mf4_recording_and_reports_the_sample_time(trace, npz_model, tmp_path, capsys):
    t = trace["t"]
    t_fast = np.repeat(t, 2) + np.tile([0.0, 5e-5], N)
    rec = _mf4(tmp_path / "bench.mf4", [[("Valve_cmd", t_fast, np.repeat(trace["u"], 2), "%")],
                                        [("Spool_pos", t, trace["x1"], "%")]])
    out = tmp_path / "model.toml"
    code = main(["identify", "--trace", str(rec), "--signals", "u=Valve_cmd,x1=Spool_pos", "--raster", "1e-4",
                 "--area", "small", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert f"{N} samples at 100 µs" in printed and "u = 'Valve_cmd' (resampled from 50 µs)" in printed
    _same_model(load_linear_model(out), npz_model)
    assert "Valve_cmd" in load_linear_model(out).provenance
