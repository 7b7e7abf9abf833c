import math
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError
from scipy import linalg

from plant_models.identification import (
    LinearModelConfig,
    identify_from_trace,
    load_linear_model,
    record_identification_trace,
    save_linear_model,
    simulate_linear_model,
)

ROOT = Path(__file__).resolve().parents[3]
VALVE = ROOT / "configs" / "valve_4wrpeh6.toml"
TRUE = dict(a2=2500.0, a1=3.0e6, a0=1.2e9 / 8.0, b0=4.0e8)  # poles ~ a few hundred Hz, stable


def _linear_trace(n=20000, dt=1e-4, seed=0):
    """Independent simulation (explicit state recursion) of the true linear plant."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.choice([-3.0, 3.0], size=n // 20), 20) + 10.0
    u[:200] = 10.0
    a = np.array([[0, 1, 0], [0, 0, 1], [-TRUE["a0"], -TRUE["a1"], -TRUE["a2"]]])
    b = np.array([0.0, 0.0, TRUE["b0"]])
    blk = np.zeros((4, 4))
    blk[:3, :3], blk[:3, 3] = a * dt, b * dt
    e = linalg.expm(blk)
    phi, gam = e[:3, :3], e[:3, 3]
    x_ss = np.array([TRUE["b0"] / TRUE["a0"] * 10.0, 0.0, 0.0])  # at rest for u = 10
    x = x_ss.copy()
    y = np.empty(n)
    for k in range(n):
        x = phi @ x + gam * u[k]
        y[k] = x[0]
    return {"t": (np.arange(n) + 1) * dt, "u": u, "x1": y}


def test_recovers_known_linear_plant():
    tr = _linear_trace()
    model, rep = identify_from_trace(tr, "linear-test")
    for k, v in TRUE.items():
        assert getattr(model, k) == pytest.approx(v, rel=0.01), k
    assert rep["nrmse_holdout_percent"] < 0.5
    assert model.sample_time_s == pytest.approx(1e-4)
    assert model.operating_point_percent == pytest.approx(TRUE["b0"] / TRUE["a0"] * 10.0)


def test_noisy_trace_still_recovers_dynamics():
    """Measurement noise raises the held-out NRMSE but barely biases the output-error fit."""
    tr = _linear_trace()
    tr["x1"] = tr["x1"] + np.random.default_rng(3).normal(0.0, 0.5, tr["x1"].size)
    model, rep = identify_from_trace(tr, "noisy")
    assert rep["nrmse_holdout_percent"] > 1.0  # noise cannot be explained
    assert model.a0 == pytest.approx(TRUE["a0"], rel=0.1)


def test_simulate_linear_model_matches_recursion():
    tr = _linear_trace(n=3000)
    du = tr["u"] - 10.0
    yh = simulate_linear_model(TRUE["a2"], TRUE["a1"], TRUE["a0"], TRUE["b0"], 1e-4, du) + tr["x1"][0]
    np.testing.assert_allclose(yh, tr["x1"], atol=1e-8)


def test_state_space_and_roundtrip(tmp_path):
    tr = _linear_trace(n=5000)
    model, _ = identify_from_trace(tr, "small", provenance='unit "test"')
    a, b = model.continuous_state_space()
    assert a.shape == (3, 3) and b.shape == (3, 1)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(a)), np.sort(model.poles()), rtol=1e-8)
    assert b[2, 0] == model.b0 and a[2, 0] == -model.a0 and a[0, 1] == 1.0
    phi, gam = model.discrete_state_space()
    assert phi.shape == (3, 3) and gam.shape == (3, 1)
    f = tmp_path / "m.toml"
    save_linear_model(model, f, header="test")
    back = load_linear_model(f)
    assert back == model


def test_linear_model_config_errors():
    good = dict(a2=1e3, a1=1e6, a0=1e8, b0=1e8, sample_time_s=1e-4, area="small", operating_point_percent=0.0,
                u_operating_point_percent=0.0, x1_range_percent=(-1.0, 1.0), nrmse_percent=1.0,
                nrmse_estimation_percent=1.0)
    LinearModelConfig(**good)
    for key, val in (("a0", math.nan), ("b0", math.inf), ("a2", -1.0)):
        with pytest.raises(ValidationError) as ei:
            LinearModelConfig(**{**good, key: val})
        assert any(e["loc"] == (key,) for e in ei.value.errors())
    with pytest.raises(ValidationError, match="extra"):
        LinearModelConfig(**good, a3=1.0)
    with pytest.raises(ValidationError, match="stable"):
        LinearModelConfig(**{**good, "a0": 1e10})


def test_trace_errors():
    with pytest.raises(ValueError, match="x1"):
        identify_from_trace({"t": np.arange(300.0), "u": np.zeros(300)}, "small")
    with pytest.raises(ValueError, match="area"):
        record_identification_trace(VALVE, "medium", 0)


def test_trace_from_files(tmp_path):
    tr = _linear_trace(n=4000)
    np.savez(tmp_path / "tr.npz", **tr)
    np.savetxt(tmp_path / "tr.csv", np.column_stack([tr["t"], tr["u"], tr["x1"]]), delimiter=",",
               header="t,u,x1", comments="", fmt="%.17g")
    m1, _ = identify_from_trace(tmp_path / "tr.npz", "small")
    m2, _ = identify_from_trace(str(tmp_path / "tr.csv"), "small")
    assert m1.a0 == pytest.approx(TRUE["a0"], rel=0.01)
    assert m2.a0 == pytest.approx(m1.a0, rel=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("area,limit", [("small", 10.0), ("large", 20.0)])
def test_identification_on_valve(area, limit):
    tr = record_identification_trace(VALVE, area, seed=11)
    x = tr["x1_true"]
    if area == "small":
        assert np.max(np.abs(x)) < 10.0  # excitation keeps the valve in the area
    else:
        assert np.ptp(x) > 100.0
    model, rep = identify_from_trace(tr, area)
    print(area, f"held-out NRMSE {rep['nrmse_holdout_percent']:.2f} %")
    assert rep["nrmse_holdout_percent"] < limit
    # dominant dynamics of the order of the closed-loop data-sheet figures (tens to hundreds of Hz)
    p = model.poles()
    assert np.all(p.real < 0)
    assert 2 * np.pi * 5 < np.min(np.abs(p)) and np.max(np.abs(p)) < 2 * np.pi * 5000


def test_shipped_models_load():
    for area in ("small", "large"):
        m = load_linear_model(ROOT / "configs" / f"valve_model_{area}.toml")
        assert m.area == area and m.sample_time_s == pytest.approx(1e-4)
        assert m.nrmse_percent < 25.0
        a, b = m.continuous_state_space()
        assert np.all(np.linalg.eigvals(a).real < 0)
