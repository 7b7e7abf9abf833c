"""Input-rate form, observer, LQR and the fit criterion."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from mptsc import (
    LqrController,
    LuenbergerObserver,
    fit_percent,
    input_rate_form,
    lqr_gain,
)
from mptsc.discretize import zoh

# The paper's valve-type model x1''' = −a2 x1'' − a1 x1' − a0 x1 + b0 u, with poles of a fast
# valve: (s + 800)(s² + 2·0.6·600 s + 600²), unit static gain.
A0, A1, A2 = 800.0 * 600.0**2, 600.0**2 + 800.0 * 720.0, 800.0 + 720.0
A3 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-A0, -A1, -A2]])
B3 = np.array([0.0, 0.0, A0])


def test_input_rate_form_augments_with_the_input_state():
    model = input_rate_form(A3, B3)
    assert model.A.shape == (4, 4) and model.B.tolist() == [0, 0, 0, 1.0]
    np.testing.assert_array_equal(model.A[:3, :3], A3)
    np.testing.assert_array_equal(model.A[:3, 3], B3)
    np.testing.assert_array_equal(model.A[3], 0.0)
    # integrating a constant rate v for T gives u = v T, and the plant sees that input
    Phi, Gamma = zoh(model.A, model.B, 1e-4)
    z = Phi @ np.zeros(4) + Gamma * 2.0
    assert z[3] == pytest.approx(2e-4, rel=1e-12)


def test_input_rate_target_is_an_equilibrium():
    model = input_rate_form(A3, B3)
    x_f = model.target(25.0)
    assert x_f[0] == pytest.approx(25.0)
    assert x_f[3] == pytest.approx(25.0)  # u_ss = a0 x_ref / b0
    # an equilibrium to rounding: the residual within a few ulps of the products' scale, normwise
    # (‖A‖ ~ 6e8 here, so a fixed atol of 1e-6 is about 1 ulp of the third row's terms and failed
    # by one ulp with some BLAS builds)
    scale = np.max(np.abs(model.A).sum(axis=1)) * np.max(np.abs(x_f))
    assert np.max(np.abs(model.A @ x_f)) <= 16 * np.finfo(float).eps * scale
    lo, hi = model.state_bounds(-100.0, 100.0)
    assert lo[-1] == -100.0 and hi[-1] == 100.0 and np.all(np.isinf(lo[:3]))


def test_input_rate_target_of_a_model_without_equilibrium_is_an_error():
    # x1' = u, x2' = x1: every equilibrium has x1 = 0
    model = input_rate_form(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match="^x_ref:"):
        model.target(1.0)


def test_observer_converges_on_noise_free_plant():
    dt = 1e-4
    obs = LuenbergerObserver(A3, B3, dt)
    assert np.all(np.abs(np.linalg.eigvals(obs.Phi - np.outer(obs.L, obs.C))) < 1.0)
    Phi, Gamma = zoh(A3, B3, dt)
    x = np.array([3.0, -500.0, 1e5])
    rng = np.random.default_rng(1)
    for _ in range(3000):
        u = rng.uniform(-10, 10)
        obs.update(x[0], u)
        x = Phi @ x + Gamma * u
    np.testing.assert_allclose(obs.x_hat, x, rtol=1e-6, atol=1e-6)


def test_observer_places_requested_poles():
    poles = [0.5, 0.6, 0.7]
    obs = LuenbergerObserver(A3, B3, 1e-4, poles=poles)
    eig = np.sort(np.linalg.eigvals(obs.Phi - np.outer(obs.L, obs.C)).real)
    np.testing.assert_allclose(eig, poles, atol=1e-6)
    with pytest.raises(ValueError, match="^poles:"):
        LuenbergerObserver(A3, B3, 1e-4, poles=[0.5, 1.2, 0.1])


def test_lqr_scalar_case_by_hand():
    # dx/dt = a x + b u, cost ∫ q x² + r u²: P = r (a + sqrt(a² + b² q / r)) / b², K = b P / r.
    a, b, q, r = 0.5, 2.0, 3.0, 0.25
    K, P = lqr_gain([[a]], [b], [q], r)
    P_hand = r * (a + np.sqrt(a * a + b * b * q / r)) / (b * b)
    assert P[0, 0] == pytest.approx(P_hand, rel=1e-12)
    assert K[0] == pytest.approx(b * P_hand / r, rel=1e-12)
    ctrl = LqrController([[a]], [b], [q], r, u_min=-1.0, u_max=1.0)
    assert ctrl.step([10.0], [0.0]) == -1.0
    assert ctrl.step([0.01], [0.0]) == pytest.approx(-K[0] * 0.01)


def test_lqr_gain_solves_riccati():
    from plant_models.linear_benchmark import benchmark_plant

    A, B = benchmark_plant()
    Q = np.diag([1.0, 0, 0, 0])
    K, P = lqr_gain(A, B, Q, 1e-4)
    residual = A.T @ P + P @ A - np.outer(P @ B, B @ P) / 1e-4 + Q
    assert np.max(np.abs(residual)) < 1e-6 * np.max(np.abs(P))
    np.testing.assert_allclose(P, solve_continuous_are(A, B[:, None], Q, [[1e-4]]))
    assert np.all(np.linalg.eigvals(A - np.outer(B, K)).real < 0)


def test_lqr_rejects_nonpositive_r():
    with pytest.raises(ValueError, match="^r:"):
        lqr_gain([[0.0]], [1.0], [1.0], 0.0)


def test_fit_criterion():
    t = np.linspace(0, 1, 101)
    ref = np.sin(2 * np.pi * t)
    assert fit_percent(ref, ref) == 100.0
    assert fit_percent(ref, np.full_like(ref, ref.mean())) == pytest.approx(0.0)
    off = ref + 0.1
    expected = 100 * (1 - np.linalg.norm(ref - off) / np.linalg.norm(ref - ref.mean()))
    assert fit_percent(ref, off) == pytest.approx(expected)
    with pytest.raises(ValueError, match="^x1:"):
        fit_percent(ref, ref[:-1])
    with pytest.raises(ValueError, match="^x1_reference:"):
        fit_percent(np.ones(5), np.ones(5))


def test_import_mptsc_loads_no_other_package():
    code = (
        "import sys, mptsc, mptsc.cli\n"
        "from mptsc import TrajectorySetController, equidistant_inputs\n"
        "bad = [m for m in ('tuning', 'hil', 'plant_models', 'ray', 'can', 'pymoo')\n"
        "       if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
