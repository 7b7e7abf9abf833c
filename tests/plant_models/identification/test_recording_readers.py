"""Reading MF4 and .mat recordings onto one raster (fast, synthetic channels): the sample-and-hold
of a slow u, parsing ``--signals``, and the error cases, each one line naming the file and the
channel: a wrong or missing channel name, a NaN gap, a time base that is not increasing, an
irregular x1 without ``--raster``, a v7.3 file without h5py."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.io import savemat

from mptsc.cli import main
from plant_models.errors import PlantModelError
from plant_models.identification import parse_signals, read_recording

T = np.arange(1, 301) * 1e-4  # 300 samples at 100 µs


def _mf4(path: Path, groups: list[list[tuple[str, np.ndarray, np.ndarray]]]) -> Path:
    asammdf = pytest.importorskip("asammdf")
    mdf = asammdf.MDF(version="4.10")
    for group in groups:
        mdf.append([asammdf.Signal(samples=v, timestamps=t, name=n, unit="%") for n, t, v in group])
    mdf.save(path, overwrite=True)
    mdf.close()
    return path


def _one_line_error(match: str, *args, **kwargs) -> str:
    with pytest.raises(PlantModelError, match=match) as info:
        read_recording(*args, **kwargs)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_a_slow_u_is_held_and_x1_kept(tmp_path):
    t_u = np.arange(0, 4) * 1e-2  # 10 ms
    x1 = np.sin(T * 1e3)
    path = _mf4(tmp_path / "slow.mf4", [[("u", t_u, np.arange(4.0))], [("x1", T, x1)]])
    recording = read_recording(path)
    expected = np.floor(recording.trace["t"] / 1e-2 + 1e-9)  # the last u sample at or before each time
    np.testing.assert_array_equal(recording.trace["u"], expected)
    np.testing.assert_array_equal(recording.trace["x1"], x1)
    assert recording.resampled == ("u",) and recording.sample_time_s == pytest.approx(1e-4)


def test_a_raster_interpolates_x1_linearly(tmp_path):
    path = _mf4(tmp_path / "lin.mf4", [[("u", T, np.ones(T.size)), ("x1", T, 2.0 * T)]])
    recording = read_recording(path, raster_s=0.75e-4)
    np.testing.assert_allclose(recording.trace["x1"], 2.0 * recording.trace["t"], rtol=1e-12)
    assert recording.trace["t"][0] == T[0] and recording.trace["t"][-1] <= T[-1]
    np.testing.assert_allclose(np.diff(recording.trace["t"]), 0.75e-4, rtol=1e-9)


def test_parse_signals():
    assert parse_signals(None) == {"u": "u", "x1": "x1"}
    assert parse_signals("x1=Pos") == {"u": "u", "x1": "Pos"}
    assert parse_signals(" u = a.b , x1=c=d") == {"u": "a.b", "x1": "c=d"}
    for bad, match in (("y=Pos", "unknown signal 'y'"), ("u", "has no '='"), ("u=", "empty channel name")):
        with pytest.raises(PlantModelError, match=match):
            parse_signals(bad)


def test_mf4_wrong_and_ambiguous_channel_names(tmp_path):
    path = _mf4(tmp_path / "rec.mf4", [[("Valve_cmd", T, np.ones(T.size)), ("Spool_pos", T, T)],
                                       [("Spool_pos", T, T)]])
    message = _one_line_error("no channel 'spool'", path, "u=Valve_cmd,x1=spool")
    assert str(path) in message and "x1" in message and "'Spool_pos'" in message  # the similar name is offered
    message = _one_line_error("several channel groups", path, "u=Valve_cmd,x1=Spool_pos")
    assert "'Spool_pos' (x1)" in message and str(path) in message
    _one_line_error("no channel 'u'", path)  # the default names


def test_mf4_nan_gap_and_time_going_backwards(tmp_path):
    x1 = T.copy()
    x1[120:130] = np.nan
    path = _mf4(tmp_path / "gap.mf4", [[("cmd", T, np.ones(T.size))], [("pos", T, x1)]])
    message = _one_line_error(r"channel 'pos' \(x1\): 10 NaN/inf samples \(gap\)", path, "u=cmd,x1=pos")
    assert str(path) in message and "sample 120" in message
    t_back = T.copy()
    t_back[50] = t_back[48]
    path = _mf4(tmp_path / "back.mf4", [[("cmd", t_back, np.ones(T.size))], [("pos", T, T)]])
    message = _one_line_error(r"channel 'cmd' \(u\): time base not strictly increasing at sample 50", path,
                              "u=cmd,x1=pos")
    assert str(path) in message


def test_irregular_x1_needs_a_raster_and_bad_rasters(tmp_path):
    t_jitter = T + np.random.default_rng(0).uniform(-1e-5, 1e-5, T.size)  # 10 % of a step
    path = _mf4(tmp_path / "jitter.mf4", [[("u", T, np.ones(T.size))], [("x1", t_jitter, T)]])
    _one_line_error(r"channel 'x1' \(x1\) is not uniformly sampled .*give --raster", path)
    assert read_recording(path, raster_s=1e-4).trace["t"].size > 250
    _one_line_error("--raster: must be a positive", path, raster_s=0.0)
    _one_line_error("longer than the recording", path, raster_s=1.0)


def test_mat_missing_variable_gap_and_bad_time(tmp_path):
    path = tmp_path / "rec.mat"
    savemat(path, {"t": T, "cmd": np.ones(T.size), "pos": T})
    message = _one_line_error("no variable 'position' for x1", path, "u=cmd,x1=position")
    assert str(path) in message and "cmd, pos, t" in message
    x1 = T.copy()
    x1[7] = np.nan
    savemat(path, {"t": T, "cmd": np.ones(T.size), "pos": x1})
    assert str(path) in _one_line_error(r"channel 'pos' \(x1\): 1 NaN/inf", path, "u=cmd,x1=pos")
    savemat(path, {"t": T[::-1], "cmd": np.ones(T.size), "pos": T})
    _one_line_error(r"channel 'cmd' \(u\): time base not strictly increasing", path, "u=cmd,x1=pos")
    savemat(path, {"cmd": np.ones(T.size), "pos": T})
    _one_line_error("needs a time vector t or time", path, "u=cmd,x1=pos")
    (tmp_path / "text.mat").write_text("not a mat file\n" * 20)
    _one_line_error("not a MATLAB .mat file", tmp_path / "text.mat")


def test_mat_v73_without_h5py_names_the_version(tmp_path, monkeypatch):
    h5py = pytest.importorskip("h5py")
    path = tmp_path / "v73.mat"
    with h5py.File(path, "w", userblock_size=512) as fh:
        fh.create_dataset("t", data=T[None, :])
    with open(path, "r+b") as fh:
        fh.write(b"MATLAB 7.3 MAT-file".ljust(116, b" ") + b"\0" * 8 + b"\x00\x02IM")
    monkeypatch.setitem(sys.modules, "h5py", None)
    message = _one_line_error(r"MATLAB v7\.3 \(HDF5\) MAT-file needs h5py", path)
    assert str(path) in message and "mptsc[mat73]" in message


def test_npz_refuses_signals_and_unknown_types(tmp_path):
    np.savez(tmp_path / "t.npz", t=T, u=np.ones(T.size), x1=T)
    assert read_recording(tmp_path / "t.npz").sample_time_s == pytest.approx(1e-4)
    _one_line_error("--signals and --raster are for .mf4 and .mat", tmp_path / "t.npz", "x1=pos")
    _one_line_error("unsupported trace file type '.blf'", tmp_path / "t.blf")


def test_cli_error_is_one_line_naming_file_and_channel(tmp_path, capsys):
    path = _mf4(tmp_path / "rec.mf4", [[("cmd", T, np.ones(T.size)), ("pos", T, T)]])
    code = main(["identify", "--trace", str(path), "--signals", "u=cmd,x1=Pos_x", "--out", str(tmp_path / "m.toml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1
    assert err[0].startswith("error: ") and str(path) in err[0] and "'Pos_x'" in err[0]
    assert main(["identify", "--valve", "valve_4wrpeh6", "--raster", "1e-4", "--out", str(tmp_path / "m.toml")]) == 1
    assert "--signals and --raster need --trace" in capsys.readouterr().err
