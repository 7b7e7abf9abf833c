"""``mptsc simulate CONFIG --format mat``: a MATLAB .mat file beside each npz with t, x_ref, x1, u
(equal to the npz's arrays) and their units, read back with scipy."""

from __future__ import annotations

import numpy as np
from scipy.io import loadmat

import tuning
from tests.tuning.tune_helpers import LINEAR


def test_simulate_writes_mat_files_equal_to_the_npz(tmp_path):
    res = tuning.simulate(LINEAR, out=tmp_path, fmt="mat", plots=False)
    assert res.scenarios
    for name in res.scenarios:
        back = loadmat(tmp_path / f"{name}.mat")
        with np.load(tmp_path / f"{name}.npz") as npz:
            for mat_name, npz_name in (("t", "t"), ("x_ref", "reference"), ("x1", "x1"), ("u", "u")):
                assert back[mat_name].shape == (npz[npz_name].size, 1), mat_name  # column vectors
                np.testing.assert_array_equal(back[mat_name][:, 0], npz[npz_name])
        units = loadmat(tmp_path / f"{name}.mat", simplify_cells=True)["units"]
        assert units["t"] == "s" and set(units) == {"t", "x_ref", "x1", "u"}
