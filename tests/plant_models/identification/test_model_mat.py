"""Model files as MATLAB .mat (``save_model_mat``, ``mptsc identify ... --mat FILE``), read back
with scipy: A, B, C, D, Ad, Bd, Ts, the operating point, the schedule, the units."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import linalg
from scipy.io import loadmat

from mptsc.cli import main
from plant_models.identification import load_linear_model, load_model_set, save_model_mat

ROOT = Path(__file__).resolve().parents[3]
SET = ROOT / "configs" / "valve_models.toml"
SMALL = ROOT / "configs" / "valve_model_small.toml"


def test_a_model_set_reads_back_as_a_struct_array(tmp_path):
    model_set = load_model_set(SET)
    back = loadmat(save_model_mat(model_set, tmp_path / "set.mat"), simplify_cells=True)
    models = back["models"]
    assert len(models) == len(model_set.models)
    for mat, m in zip(models, model_set.models, strict=True):
        a, b = m.continuous_state_space()
        np.testing.assert_array_equal(mat["A"], a)
        np.testing.assert_array_equal(np.atleast_2d(mat["B"]).reshape(3, 1), b)
        np.testing.assert_array_equal(mat["C"], [1.0, 0.0, 0.0])
        assert mat["Ts"] == m.sample_time_s and mat["area"] == m.area
        assert (mat["x1_op"], mat["u_op"]) == (m.operating_point_percent, m.u_operating_point_percent)
        # Ad, Bd: the ZOH of (A, B) at Ts, checked with scipy's expm of the augmented matrix
        blk = np.zeros((4, 4))
        blk[:3, :3], blk[:3, 3:] = a * m.sample_time_s, b * m.sample_time_s
        e = linalg.expm(blk)
        np.testing.assert_allclose(mat["Ad"], e[:3, :3], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(np.ravel(mat["Bd"]), e[:3, 3], rtol=1e-9, atol=1e-15)
    assert np.ravel(back["schedule"]["thresholds"]).tolist() == model_set.schedule.thresholds_percent
    assert back["schedule"]["variable"] == "remaining_step"
    assert back["units"]["models"]["Ts"] == "s" and back["units"]["schedule"]["thresholds"] == "% stroke"
    assert set(back["units"]["models"]) <= set(models[0])


def test_a_single_model_is_a_set_of_one(tmp_path):
    model = load_linear_model(SMALL)
    raw = loadmat(save_model_mat(model, tmp_path / "one.mat"))
    assert raw["models"].shape == (1, 1) and raw["schedule"]["thresholds"][0, 0].size == 0
    assert float(raw["models"][0, 0]["b0"][0, 0]) == model.b0


def test_cli_writes_the_mat_beside_the_toml(tmp_path, capsys):
    out, mat = tmp_path / "set.toml", tmp_path / "set.mat"
    code = main(["identify", "--models", f"{ROOT / 'configs/valve_model_small.toml'},"
                 f"{ROOT / 'configs/valve_model_large.toml'}", "--thresholds", "40", "--out", str(out),
                 "--mat", str(mat)])
    assert code == 0, capsys.readouterr().err
    back = loadmat(mat, simplify_cells=True)
    assert [m["area"] for m in back["models"]] == [m.area for m in load_model_set(out).models]
    assert back["models"][1]["a0"] == pytest.approx(load_model_set(out).models[1].a0, rel=0)
