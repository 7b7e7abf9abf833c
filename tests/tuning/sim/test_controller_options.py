"""The closed loop's controller options (adaptive input set, bounds on the applied input, Kalman
observer) replayed against the plain NumPy reference of the controller contract."""

from __future__ import annotations

import numpy as np
import pytest

from mptsc.adaptive_inputs import adaptive_inputs
from tests.mptsc.reference import reference_choice, reference_costs
from tests.tuning.tune_helpers import REPO

PARAMS = {"q11": 16.0, "q22": 3e-6, "zeta": 8.0, "lambda": 0.95, "t_p": 0.0006}


def _loop(overrides):
    from tuning.search.config import load_config
    from tuning.search.evaluator import Candidate, SimulationEvaluator

    # one model (the small-area one): the reference replays with model 0's tables; the scheduled
    # models are replayed in tests/tuning/sim/test_model_schedule.py
    base = {"scenarios.train": [{"start": 0.0, "target": 60.0, "duration_s": 0.004, "seed": 1}],
            "model.source": str(REPO / "configs" / "valve_model_small.toml")}
    cfg = load_config(REPO / "configs" / "valve_sim.toml", {**base, **overrides})
    ev = SimulationEvaluator(cfg)
    batch, arrays = ev.simulate([Candidate("c", dict(PARAMS))], cfg.scenarios.train)
    return cfg, ev.setup, batch, arrays


@pytest.mark.parametrize(("shift", "ramp"), [(False, 0), (True, 0), (True, 2)])
def test_adaptive_loop_replays_with_the_numpy_reference(shift, ramp):
    """The loop's choices along a trace (the default's geometric fine grid; with ``ramp`` the
    rate acts for the first points only) against the reference's costs on its own tables."""
    cfg, s, batch, arrays = _loop({
        "controller.input_set": "adaptive", "controller.v_min": -6e5, "controller.v_max": 6e5,
        "controller.bound_applied_input": shift, "observer.kind": "kalman", "controller.ramp_points": ramp})
    assert s.n_models == 1 and s.ramp_points == (ramp,) and s.pattern[4] > 1.0
    n = int(batch.n_steps[0])
    xhat, u = batch.xhat[0, 0, :n], batch.u[0, 0, :n]
    pm = s.model_A.shape[0]
    Q = np.zeros(pm + 1)
    Q[0], Q[1] = PARAMS["q11"], PARAMS["q22"]
    x_f = (60.0 - s.x_op) * s.eq1
    v_prev, u_prev, moved = 0.0, float(arrays.u0[0]), 0
    for j in range(n):
        inputs = adaptive_inputs(s.pattern, v_prev, cfg.controller.n_u)
        x_min, x_max = s.x_min.copy(), s.x_max.copy()
        if shift:
            # the bounds of z[pm] = u - u_op + d that bound the applied u to [u_min, u_max]
            x_min[pm] = s.u_min - 0.0 - s.u_op + xhat[j, pm]
            x_max[pm] = s.u_max - 0.0 - s.u_op + xhat[j, pm]
        z = np.append(xhat[j, :pm], u_prev - s.u_op + xhat[j, pm])
        J, V = reference_costs(s.ctrl_A, s.ctrl_B, inputs, z, x_f, t_p=PARAMS["t_p"], n_points=s.n_points,
                               Q=Q, r=s.r, zeta=PARAMS["zeta"], lam=PARAMS["lambda"], x_min=x_min,
                               x_max=x_max, mode="exact", ramp_points=ramp)
        v = inputs[reference_choice(J, V)]
        expected = min(max(u_prev + v * s.dt, s.u_min), s.u_max)
        assert u[j] == pytest.approx(expected, abs=1e-9), f"sample {j}"
        moved += inputs[reference_choice(J, V)] != 0.0
        v_prev, u_prev = v, u[j]
    assert moved > n // 4  # the replay exercised the set, not only v = 0



@pytest.mark.parametrize(("overrides", "message"), [
    ({"controller.ramp_points": 6}, r"ramp_points: every value must be within 0 \.\. n_points = 5"),
    ({"controller.ramp_points": -1}, "ramp_points"),
    ({"controller.ramp_points": [0, 6]}, r"ramp_points: every value must be within 0 \.\. n_points = 5"),
    ({"controller.ramp_points": []}, "ramp_points"),
    ({"controller.ramp_points": 1.5}, "ramp_points"),
    ({"controller.ramp_points": [0, 1, 1]}, "controller.ramp_points: 3 values for 2 local model"),
    ({"controller.ramp_points": 1, "controller.input_rate": False, "observer.disturbance": False},
     "ramp_points: needs input_rate = true"),
])
def test_ramp_points_bad_values_name_the_field(overrides, message):
    from mptsc.errors import ConfigError
    from tuning.search.config import load_config
    from tuning.search.evaluator import SimulationEvaluator

    with pytest.raises(ConfigError, match=message):
        cfg = load_config(REPO / "configs" / "valve_sim.toml", overrides)
        SimulationEvaluator(cfg)  # the per-model length is checked against the model set
