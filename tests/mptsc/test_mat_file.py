"""MATLAB .mat files of mptsc (:mod:`mptsc.mat_file`): the documented name rule, struct arrays and
the ``units`` struct, read back with scipy."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.io import loadmat

from mptsc.mat_file import NAME_MAX, matlab_name, matlab_names, save_mat, struct_array

VALID = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def test_the_documented_examples():
    assert matlab_name("g0-i8") == "g0_i8"
    assert matlab_name("0.5") == "x0_5"
    assert matlab_name("_private") == "x_private"
    assert matlab_name("") == "x"
    assert matlab_name("ä-b") == "x__b"
    assert matlab_names(["g0-i8", "g0_i8", "g0.i8"]) == ["g0_i8", "g0_i8_2", "g0_i8_3"]
    long = "a" * 80
    assert matlab_names([long, long]) == ["a" * NAME_MAX, "a" * (NAME_MAX - 2) + "_2"]


@given(st.lists(st.text(max_size=90), max_size=30))
def test_names_are_valid_matlab_and_distinct(texts):
    names = matlab_names(texts)
    assert len(names) == len(texts) and len(set(names)) == len(names)
    assert all(VALID.match(n) and len(n) <= NAME_MAX for n in names)


def test_save_mat_reads_back_with_units_and_struct_arrays(tmp_path):
    records = struct_array([{"id": "g0-i1", "x": np.arange(3.0)}, {"id": "g1-i0", "x": np.ones(2)}])
    path = save_mat(tmp_path / "sub" / "a.mat", {"t": np.arange(4.0), "s": records, "label": "text"},
                    units={"t": "s", "s": {"x": "%"}})
    back = loadmat(path, simplify_cells=True)
    np.testing.assert_array_equal(back["t"], np.arange(4.0))
    assert back["units"] == {"t": "s", "s": {"x": "%"}} and back["label"] == "text"
    assert [r["id"] for r in back["s"]] == ["g0-i1", "g1-i0"]
    np.testing.assert_array_equal(back["s"][0]["x"], np.arange(3.0))
    raw = loadmat(path)
    assert raw["s"].shape == (1, 2) and raw["t"].shape == (4, 1)  # a struct array; column vectors


def test_save_mat_refuses_invalid_names_and_stray_units(tmp_path):
    with pytest.raises(ValueError, match="valid MATLAB names"):
        save_mat(tmp_path / "a.mat", {"g0-i1": 1.0})
    with pytest.raises(ValueError, match="units for variables not written"):
        save_mat(tmp_path / "a.mat", {"t": 1.0}, units={"x": "s"})
    with pytest.raises(ValueError, match="'units' is the units struct"):
        save_mat(tmp_path / "a.mat", {"units": 1.0})
    with pytest.raises(ValueError, match="every record needs the fields"):
        struct_array([{"a": 1}, {"b": 2}])
