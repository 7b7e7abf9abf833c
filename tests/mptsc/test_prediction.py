"""Prediction tables of a rate that acts for the first points only (mptsc.prediction.ramp_then_hold)
against the trajectory simulated piece by piece."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from mptsc import input_rate_form
from mptsc.discretize import zoh
from mptsc.prediction import prediction_matrices, ramp_then_hold

A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-8000.0, -900.0, -60.0]])
B = np.array([0.0, 0.0, 8000.0])
T_P, N_P = 0.004, 5


@pytest.mark.parametrize("n_ramp", [1, 2, 4])
def test_exact_tables_predict_ramp_then_hold(n_ramp):
    aug = input_rate_form(A, B)
    rng = np.random.default_rng(n_ramp)
    z = rng.normal(size=aug.A.shape[0])
    v = 1234.5
    phi, gamma = prediction_matrices(aug.A, aug.B, T_P, N_P, "exact")
    ramped = ramp_then_hold(gamma, n_ramp)
    dt = T_P / N_P
    # the rate v over [0, t_n], then rate 0: two exact pieces
    phi_n, gamma_n = zoh(aug.A, aug.B, n_ramp * dt)
    at_n = phi_n @ z + gamma_n * v
    for point in range(N_P):
        t = (point + 1) * dt
        if point < n_ramp:
            want = expm(aug.A * t) @ z + zoh(aug.A, aug.B, t)[1] * v
        else:
            want = expm(aug.A * (t - n_ramp * dt)) @ at_n
        got = phi[point] @ z + ramped[point] * v
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
        # the input state stops at u + v t_n
        assert got[-1] == pytest.approx(z[-1] + v * min(t, n_ramp * dt), rel=1e-12)
    assert not np.allclose(ramped, gamma)  # not vacuous


def test_euler_tables_predict_ramp_then_hold():
    aug = input_rate_form(A, B)
    n_ramp = 2
    phi, gamma = prediction_matrices(aug.A, aug.B, T_P, N_P, "euler")
    ramped = ramp_then_hold(gamma, n_ramp)
    dt = T_P / N_P
    step = np.eye(aug.A.shape[0]) + aug.A * dt
    z = np.linspace(-1.0, 1.0, aug.A.shape[0])
    x = z.copy()
    for point in range(N_P):
        x = step @ x + aug.B * dt * (3.0 if point < n_ramp else 0.0)
        np.testing.assert_allclose(phi[point] @ z + ramped[point] * 3.0, x, rtol=1e-12, atol=1e-12)


def test_ramp_over_the_whole_horizon_is_the_held_rate():
    gamma = np.arange(15.0).reshape(5, 3)
    np.testing.assert_array_equal(ramp_then_hold(gamma, 0), gamma)
    np.testing.assert_array_equal(ramp_then_hold(gamma, 5), gamma)
    for bad in (-1, 6, 1.0, True):
        with pytest.raises(ValueError, match="ramp_points"):
            ramp_then_hold(gamma, bad)
