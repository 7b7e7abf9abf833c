"""Local linear models: the schedule picks the documented model, and the closed loop with a
model set replays with the plain NumPy reference using the scheduled model's predictions."""

from __future__ import annotations

import numpy as np
import pytest

from mptsc.loop import schedule_index
from plant_models.identification.model_set import scheduled_model
from tests.mptsc.reference import reference_choice, reference_costs
from tests.tuning.tune_helpers import REPO

PARAMS = {"q11": 16.0, "q22": 3e-6, "zeta": 8.0, "lambda": 0.95, "t_p": 0.0006}
MODELS = REPO / "configs" / "valve_models.toml"


@pytest.mark.parametrize(("x_ref", "x1_hat", "expected"), [
    (0.0, 0.0, 0), (10.0, 0.01, 0),  # remaining step 9.99 % < 10: model 0
    (10.0, 0.0, 1), (-10.0, 0.0, 1),  # exactly at the first threshold, either direction: model 1
    (60.0, 20.5, 1),  # 39.5 % to go
    (-20.0, 20.0, 2), (80.0, -80.0, 2),  # 40 % and beyond: the last model
])
def test_schedule_picks_the_documented_model(x_ref, x1_hat, expected):
    thresholds = [10.0, 40.0]
    assert scheduled_model(thresholds, x_ref, x1_hat) == expected
    assert schedule_index(np.array(thresholds), x_ref, x1_hat) == expected  # the compiled rule


def test_no_thresholds_is_the_single_model():
    assert schedule_index(np.zeros(0), 90.0, -90.0) == 0
    assert scheduled_model([], 90.0, -90.0) == 0


@pytest.mark.parametrize("ramps", [[0, 0], [0, 1], [2, 0]])
def test_model_set_loop_replays_with_the_numpy_reference(ramps):
    """The scheduled loop's choices against the reference on the scheduled model's own tables,
    with ``controller.ramp_points`` per model (the rate acts for that model's first points)."""
    from tuning.search.config import load_config
    from tuning.search.evaluator import Candidate, SimulationEvaluator

    target = 60.0
    cfg = load_config(REPO / "configs" / "valve_sim.toml", {
        "model.source": str(MODELS), "controller.ramp_points": ramps,
        "scenarios.train": [{"start": 0.0, "target": target, "duration_s": 0.006, "seed": 1}]})
    ev = SimulationEvaluator(cfg)
    s = ev.setup
    assert s.n_models == 2 and s.thresholds.size == 1 and s.ramp_points == tuple(ramps)
    batch, arrays = ev.simulate([Candidate("c", dict(PARAMS))], cfg.scenarios.train)
    n = int(batch.n_steps[0])
    xhat, u = batch.xhat[0, 0, :n], batch.u[0, 0, :n]
    from mptsc.adaptive_inputs import adaptive_inputs

    pm = s.model_A.shape[0]
    Q = np.zeros(pm + 1)
    Q[0], Q[1] = PARAMS["q11"], PARAMS["q22"]
    v_prev, u_prev = 0.0, float(arrays.u0[0])
    used = set()
    for j in range(n):
        m = scheduled_model(s.thresholds.tolist(), target - s.x_op, xhat[j, 0])
        used.add(m)
        A_m, B_m = s.ctrl_models[m]
        inputs = adaptive_inputs(s.pattern, v_prev, cfg.controller.n_u)
        x_min, x_max = s.x_min.copy(), s.x_max.copy()
        # the bounds of z[pm] = u - u_op + d that bound the applied u to [u_min, u_max]
        x_min[pm] = s.u_min - 0.0 - s.u_op + xhat[j, pm]
        x_max[pm] = s.u_max - 0.0 - s.u_op + xhat[j, pm]
        z = np.append(xhat[j, :pm], u_prev - s.u_op + xhat[j, pm])
        x_f = (target - s.x_op) * s.eq1_set[m]
        J, V = reference_costs(A_m, B_m, inputs, z, x_f, t_p=PARAMS["t_p"], n_points=s.n_points, Q=Q, r=s.r,
                               zeta=PARAMS["zeta"], lam=PARAMS["lambda"], x_min=x_min, x_max=x_max, mode="exact",
                               ramp_points=ramps[m])
        v = inputs[reference_choice(J, V)]
        expected = min(max(u_prev + v * s.dt, s.u_min), s.u_max)
        assert u[j] == pytest.approx(expected, abs=1e-9), f"sample {j} (model {m})"
        v_prev, u_prev = v, u[j]
    assert used == {0, 1}  # the step crossed the threshold: both models served


def test_model_set_changes_the_loop():
    """With the large model beyond 40 % the trace differs from the single small model's (on the
    60 % step down of the emulator test, tests/hil/bench/test_emulator_equivalence.py)."""
    from tuning.search.config import load_config
    from tuning.search.evaluator import Candidate, SimulationEvaluator

    sc = {"scenarios.train": [{"start": 60.0, "target": 0.0, "duration_s": 0.03, "seed": 2, "pressure_bar": 200.0}]}
    runs = []
    small = {"model.source": str(REPO / "configs" / "valve_model_small.toml"), "controller.ramp_points": 0}
    for extra in (small, {"model.source": str(MODELS), "controller.ramp_points": 0}):
        cfg = load_config(REPO / "configs" / "valve_sim.toml", {**sc, **extra})
        ev = SimulationEvaluator(cfg)
        cand = Candidate("c", {"q11": 3.0, "q22": 1e-5, "zeta": 20.0, "lambda": 0.8, "t_p": 0.002})
        runs.append(ev.simulate([cand], cfg.scenarios.train)[0].u[0, 0])
    assert not np.array_equal(runs[0], runs[1])
