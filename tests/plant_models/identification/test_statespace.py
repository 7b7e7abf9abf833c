"""An identified model as a linear system: ``scipy.signal.StateSpace`` and python-control's
``StateSpace`` (continuous and ZOH-discrete), for one model and a model set; round trips
through transfer functions and the same step response as ``simulate_linear_model``."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from plant_models.identification import LinearModelConfig, load_linear_model, load_model_set, simulate_linear_model

ROOT = Path(__file__).resolve().parents[3]
SMALL = ROOT / "configs" / "valve_model_small.toml"
SET = ROOT / "configs" / "valve_models.toml"


@pytest.fixture(scope="module")
def model() -> LinearModelConfig:
    return load_linear_model(SMALL)


def _coefficients(num: np.ndarray, den: np.ndarray) -> dict[str, float]:
    """a2, a1, a0, b0 of a monic third-order denominator and a constant numerator."""
    num, den = np.atleast_2d(num)[0] / den[0], np.asarray(den, float) / den[0]
    np.testing.assert_allclose(num[:-1], 0.0, atol=1e-9 * abs(num[-1]))
    return {"a2": den[1], "a1": den[2], "a0": den[3], "b0": num[-1]}


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")  # ss2tf's numerator: zeros to 1e-9
def test_scipy_statespace_round_trips_to_the_coefficients(model):
    sys_c = model.to_statespace()
    assert isinstance(sys_c, signal.StateSpace) and sys_c.dt is None
    back = _coefficients(*signal.ss2tf(sys_c.A, sys_c.B, sys_c.C, sys_c.D))
    for key, value in back.items():
        assert value == pytest.approx(getattr(model, key), rel=1e-9), key
    np.testing.assert_allclose(np.sort_complex(sys_c.poles), np.sort_complex(model.poles()), rtol=1e-9)
    rebuilt = LinearModelConfig(**{**model.model_dump(), **back})
    np.testing.assert_allclose(rebuilt.to_statespace().A, sys_c.A, rtol=1e-9)


def test_discrete_statespace_is_scipys_zoh_and_steps_like_simulate(model):
    dt = model.sample_time_s
    sys_d = model.to_statespace(discrete=True)
    assert sys_d.dt == dt
    reference = model.to_statespace().to_discrete(dt, method="zoh")  # scipy's own discretisation
    np.testing.assert_allclose(sys_d.A, reference.A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sys_d.B, reference.B, rtol=1e-9, atol=1e-15)
    u = np.r_[np.zeros(5), np.ones(400), -0.5 * np.ones(200)]
    _, y, _ = signal.dlsim((sys_d.A, sys_d.B, sys_d.C, sys_d.D, dt), u)
    expected = simulate_linear_model(model.a2, model.a1, model.a0, model.b0, dt, u)
    # simulate_linear_model's y[k] is x1 after u[0..k]: the system's output one sample later
    np.testing.assert_allclose(y[1:, 0], expected[:-1], rtol=1e-9, atol=1e-9 * np.max(np.abs(expected)))


def test_python_control_systems_match_scipys_and_simulate(model):
    control = pytest.importorskip("control")
    dt = model.sample_time_s
    ctl = model.to_control()
    assert ctl.isctime() and ctl.name == f"valve_{model.area}"
    assert ctl.input_labels == ["u"] and ctl.output_labels == ["x1"]
    assert ctl.state_labels == ["x1", "x1_dot", "x1_ddot"]
    ref = model.to_statespace()
    for name in "ABCD":
        np.testing.assert_array_equal(getattr(ctl, name), getattr(ref, name))
    tf = control.ss2tf(ctl)
    back = _coefficients(np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float))
    for key, value in back.items():
        assert value == pytest.approx(getattr(model, key), rel=1e-6), key
    ctl_d = model.to_control(discrete=True)
    assert ctl_d.dt == dt
    sampled = control.sample_system(ctl, dt, method="zoh")
    np.testing.assert_allclose(ctl_d.A, sampled.A, rtol=1e-9, atol=1e-12)
    n = 500
    expected = simulate_linear_model(model.a2, model.a1, model.a0, model.b0, dt, np.ones(n))
    t = np.arange(n + 1) * dt
    y_c = control.step_response(ctl, T=t).outputs  # continuous: exact at the sample times for a step
    y_d = control.forced_response(ctl_d, T=t, U=np.ones(n + 1)).outputs
    scale = np.max(np.abs(expected))
    np.testing.assert_allclose(y_c[1:], expected, rtol=1e-6, atol=1e-6 * scale)
    np.testing.assert_allclose(y_d[1:], expected, rtol=1e-9, atol=1e-9 * scale)


def test_a_model_set_gives_one_system_per_model():
    model_set = load_model_set(SET)
    assert len(model_set.models) >= 2
    systems = model_set.to_statespace(discrete=True)
    assert len(systems) == len(model_set.models)
    for sys_d, m in zip(systems, model_set.models, strict=True):
        np.testing.assert_array_equal(sys_d.A, m.discrete_state_space()[0])
    pytest.importorskip("control")
    names = [s.name for s in model_set.to_control()]
    assert names == [f"valve_{m.area}" for m in model_set.models]
    assert all(s.dt == model_set.models[0].sample_time_s for s in model_set.to_control(discrete=True))


def test_to_control_without_python_control_names_the_extra(model, monkeypatch):
    monkeypatch.setitem(sys.modules, "control", None)  # import control -> ImportError
    with pytest.raises(ImportError, match=r"mptsc\[control\]"):
        model.to_control()
