"""A run's archive as MATLAB .mat (``tuning.front.export_mat``), read back with scipy: every
evaluation, the front (1-based rows) and its knee, the front members' traces as a struct array
and as fields named by the MATLAB name rule, the ids kept as strings."""

from __future__ import annotations

import numpy as np
from scipy.io import loadmat

from tests.tuning.front.test_plots import _archive, _Reader, _trace
from tuning.front import export_mat
from tuning.pareto import knee_index


def _reader():
    archive = _archive()
    front = archive.front_indices()
    traces = {archive.ids[i]: _trace(int(i)) for i in front[1:]}  # the first front member has no traces
    reader = _Reader(traces, np.zeros((0, 3)))
    reader.archive = lambda: archive  # type: ignore[attr-defined]
    return reader, archive, front


def test_archive_front_and_knee_read_back(tmp_path):
    reader, archive, front = _reader()
    back = loadmat(export_mat(reader, tmp_path / "run.mat"), simplify_cells=True)  # type: ignore[arg-type]
    assert list(back["ids"]) == archive.ids and list(back["statuses"]) == archive.statuses
    assert list(back["names"]) == [i.replace("-", "_") for i in archive.ids]
    np.testing.assert_array_equal(back["F"], archive.F)
    np.testing.assert_array_equal(back["P"], archive.P)
    np.testing.assert_array_equal(np.ravel(back["G"]), np.ravel(archive.G))
    assert list(back["var_names"]) == list(archive.var_names)
    np.testing.assert_array_equal(np.ravel(back["front"]), front + 1)  # MATLAB rows
    knee = front[knee_index(archive.F[front])]
    assert back["knee"] == knee + 1 and back["knee_id"] == archive.ids[knee]
    assert back["units"]["F"].startswith("rise_time_s [s]") and back["units"]["traces"]["t"] == "s"


def test_front_traces_as_struct_array_and_named_fields(tmp_path):
    reader, archive, front = _reader()
    path = export_mat(reader, tmp_path / "run.mat")  # type: ignore[arg-type]
    back = loadmat(path, simplify_cells=True)
    with_traces = [archive.ids[i] for i in front[1:]]
    assert [m["id"] for m in back["traces"]] == with_traces
    first = back["traces"][0]
    expected = reader.trace(first["id"])
    assert first["name"] == first["id"].replace("-", "_")
    assert [s["name"] for s in first["scenarios"]] == list(expected)
    np.testing.assert_array_equal(first["scenarios"][1]["x1"], expected["down"]["x1"])
    member = back["members"][first["name"]]
    assert member["id"] == first["id"]
    np.testing.assert_array_equal(member["scenarios"][0]["u"], expected["up"]["u"])
    raw = loadmat(path)
    assert raw["traces"].shape == (1, len(with_traces))  # a struct array in MATLAB
