"""Static-map feed-forward: the documented ff(x_ref) against np.interp, and the closed loop
replayed with the plain NumPy reference (the controller decides on the linear model's input,
the valve gets it plus ff)."""

from __future__ import annotations

import numpy as np
import pytest

from mptsc.adaptive_inputs import adaptive_inputs
from plant_models.identification.model_file import load_linear_model
from plant_models.identification.model_set import ModelSet, save_model_set
from plant_models.identification.static_map import StaticMapConfig
from tests.mptsc.reference import reference_choice, reference_costs
from tests.tuning.tune_helpers import REPO
from tuning.sim.closed_loop import feedforward

PARAMS = {"q11": 16.0, "q22": 3e-6, "zeta": 8.0, "lambda": 0.95, "t_p": 0.0006}
MAP = StaticMapConfig(x_percent=[-90.0, 0.0, 90.0], u_percent=[-45.0, 1.0, 25.0])


def _evaluator(tmp_path, start, target, duration_s=0.004, ff=True):
    from tuning.search.config import load_config
    from tuning.search.evaluator import SimulationEvaluator

    path = tmp_path / "models.toml"
    save_model_set(ModelSet(models=[load_linear_model(REPO / "configs" / "valve_model_small.toml")],
                            static_map=MAP), path)
    cfg = load_config(REPO / "configs" / "valve_sim.toml", {
        "model.source": str(path), "controller.static_map_feedforward": ff, "controller.ramp_points": 0,
        "scenarios.train": [{"start": start, "target": target, "duration_s": duration_s, "seed": 1,
                             "pressure_bar": 100.0}]})
    return cfg, SimulationEvaluator(cfg)


def test_feedforward_is_the_map_minus_the_linear_holding_input(tmp_path):
    _, ev = _evaluator(tmp_path, 0.0, 60.0)
    s = ev.setup
    x = np.array([-120.0, -90.0, -30.0, 0.0, 45.0, 90.0, 100.0])
    lin = s.u_op + (np.clip(x, -90, 90) - s.x_op) * s.eq1[-1]
    expected = np.interp(x, MAP.x_percent, MAP.u_percent) - lin
    # np.interp of the residual at the nodes is the same piecewise-linear function inside the map
    np.testing.assert_allclose(feedforward(s, x), expected, atol=1e-12)
    _, off = _evaluator(tmp_path, 0.0, 60.0, ff=False)
    assert np.all(feedforward(off.setup, x) == 0.0)


def test_feedforward_loop_replays_with_the_numpy_reference(tmp_path):
    from tuning.search.evaluator import Candidate

    start, target = -20.0, 60.0
    cfg, ev = _evaluator(tmp_path, start, target)
    s = ev.setup
    batch, arrays = ev.simulate([Candidate("c", dict(PARAMS))], cfg.scenarios.train)
    n = int(batch.n_steps[0])
    xhat, u_plant = batch.xhat[0, 0, :n], batch.u[0, 0, :n]
    ff = float(feedforward(s, target))
    ff0 = float(feedforward(s, start))
    assert abs(ff) > 1.0 and abs(ff0) > 0.1
    pm = s.model_A.shape[0]
    Q = np.zeros(pm + 1)
    Q[0], Q[1] = PARAMS["q11"], PARAMS["q22"]
    v_prev, u_prev = 0.0, float(arrays.u0[0]) - ff0  # the controller's input before the step
    x_f = (target - s.x_op) * s.eq1
    for j in range(n):
        inputs = adaptive_inputs(s.pattern, v_prev, cfg.controller.n_u)
        x_min, x_max = s.x_min.copy(), s.x_max.copy()
        # the bounds of z[pm] = u - u_op + d that bound the applied u + ff to [u_min, u_max]
        x_min[pm] = s.u_min - ff - s.u_op + xhat[j, pm]
        x_max[pm] = s.u_max - ff - s.u_op + xhat[j, pm]
        z = np.append(xhat[j, :pm], u_prev - s.u_op + xhat[j, pm])
        J, V = reference_costs(s.ctrl_A, s.ctrl_B, inputs, z, x_f, t_p=PARAMS["t_p"], n_points=s.n_points, Q=Q,
                               r=s.r, zeta=PARAMS["zeta"], lam=PARAMS["lambda"], x_min=x_min, x_max=x_max,
                               mode="exact")
        v = inputs[reference_choice(J, V)]
        u_ctrl = min(max(u_prev + v * s.dt, s.u_min - ff), s.u_max - ff)
        assert u_plant[j] == pytest.approx(u_ctrl + ff, abs=1e-9), f"sample {j}"
        v_prev, u_prev = v, u_plant[j] - ff
