"""The linear MPC in the closed loop (``controller.kind = "mpc"``, tuning/sim/mpc_loop.py): on the
paper's linear benchmark plant (configs/linear_benchmark.toml) with no constraint active it is
the discrete LQR of the same weights (its terminal cost is the LQR's cost to go); the fallback
count; config errors name the field (the C bench's and the export's refusal:
tests/hil/bench/test_mpc_refused.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mptsc.condensed_mpc import dare_terminal
from mptsc.config_io import read_toml
from mptsc.discretize import zoh
from mptsc.errors import ConfigError
from tuning.search.config import validate_config
from tuning.search.evaluator import Candidate, SimulationEvaluator

CONFIGS = Path(__file__).resolve().parents[3] / "configs"
MPC_DECISIONS = {"q11": {"lower": 0.1, "upper": 10.0}, "q22": {"lower": 0.1, "upper": 10.0},
                 "r_move": {"lower": 0.1, "upper": 10.0}, "horizon": {"lower": 40, "upper": 60},
                 "n_blocks": {"lower": 1, "upper": 40}}
#: |x1_MPC − x1_LQR| over the run, in plant units, for a step of 0.3 (DAQP's tolerances)
LQR_BOUND = 1e-6


def _linear_mpc(**controller: object) -> dict:
    data = read_toml(CONFIGS / "linear_benchmark.toml")
    data["controller"] = {"kind": "mpc", "input_rate": False, "u_min": -1.0, "u_max": 1.0,
                          "q_diag": [0.0, 0.0, 0.1, 0.01], **controller}
    data["decision"] = {k: dict(v) for k, v in MPC_DECISIONS.items()}
    return data


def _lqr_run(setup, params: dict, target: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(x1 (n,), u (n,)) of the discrete LQR u = −K (x − x_f) on the ZOH plant from rest."""
    Phi, Gam = zoh(setup.model_A, setup.model_B, setup.dt)
    q = setup.q_diag.copy()
    q[0], q[1] = params["q11"], params["q22"]
    r = params["r_move"]
    P = dare_terminal(Phi, Gam, q, r)
    K = (Gam @ P @ Phi) / (r + Gam @ P @ Gam)
    x, x_f = np.zeros(Phi.shape[0]), target * setup.eq1
    xs, us = np.zeros(n), np.zeros(n)
    for k in range(n):
        u = -K @ (x - x_f)
        xs[k], us[k] = x[0], u
        x = Phi @ x + Gam * u
    return xs, us


def test_unconstrained_mpc_tracks_as_the_lqr() -> None:
    cfg = validate_config(_linear_mpc(), CONFIGS)
    ev = SimulationEvaluator(cfg)
    params = {"q11": 1.0, "q22": 1.0, "r_move": 1.0, "horizon": 50.0, "n_blocks": 50.0}
    scenario = cfg.scenarios.validation[0]  # 0 -> 0.3: the input stays inside its bounds
    batch, _ = ev.simulate([Candidate("lqr", params)], [scenario])
    n = int(batch.n_steps[0])
    x_lqr, u_lqr = _lqr_run(ev.setup, params, scenario.target, n)
    assert np.max(np.abs(u_lqr)) < 0.9  # no constraint active
    assert batch.qp_fallbacks is not None and int(batch.qp_fallbacks[0, 0]) == 0
    assert np.max(np.abs(batch.x[0, 0, :n] - x_lqr)) < LQR_BOUND
    np.testing.assert_allclose(batch.u[0, 0, :n], u_lqr, atol=10 * LQR_BOUND)


def test_blocked_moves_stay_close_to_the_lqr() -> None:
    """With 10 blocks over 50 samples the moves are restricted: still within 5 % of the step."""
    cfg = validate_config(_linear_mpc(), CONFIGS)
    ev = SimulationEvaluator(cfg)
    params = {"q11": 1.0, "q22": 1.0, "r_move": 1.0, "horizon": 50.0, "n_blocks": 10.4}  # rounds to 10
    scenario = cfg.scenarios.validation[0]
    batch, _ = ev.simulate([Candidate("blocked", params)], [scenario])
    n = int(batch.n_steps[0])
    x_lqr, _ = _lqr_run(ev.setup, params, scenario.target, n)
    assert np.max(np.abs(batch.x[0, 0, :n] - x_lqr)) < 0.05 * scenario.target


def test_infeasible_samples_hold_the_input_and_are_counted() -> None:
    """A hard box the start violates makes every QP infeasible: the input-rate form's input
    entry starts at the plant's holding input 0 (the benchmark plant integrates), outside
    [u_min, u_max] = [0.5, 1], and the rate bound 1e-3 cannot bring it in within a sample."""
    data = _linear_mpc(input_rate=True, v_min=-1e-3, v_max=1e-3, u_min=0.5, u_max=1.0)
    cfg = validate_config(data, CONFIGS)
    ev = SimulationEvaluator(cfg)
    params = {"q11": 1.0, "q22": 1.0, "r_move": 1e3, "horizon": 50.0, "n_blocks": 5.0}
    batch, _ = ev.simulate([Candidate("held", params)], [cfg.scenarios.validation[0]])
    n = int(batch.n_steps[0])
    assert int(batch.qp_fallbacks[0, 0]) == n
    np.testing.assert_array_equal(batch.u[0, 0, :n], 0.0)  # the start input, held


@pytest.mark.parametrize(("change", "field"), [
    (("decision", "r_move", "lower", 0.0), "decision.r_move.lower"),
    (("decision", "n_blocks", "upper", 45.0), "decision.n_blocks.upper"),
    (("decision", "horizon", "lower", 0.2), "decision.horizon.lower"),
    (("controller", "mpc", "slack_quadratic", 0.0), "controller.mpc.slack_quadratic"),
    (("controller", "mpc", "penalty", 1.0), "controller.mpc.penalty"),
])
def test_config_errors_name_the_field(change: tuple, field: str) -> None:
    data = _linear_mpc(mpc={})
    *path, key, value = change
    node = data
    for part in path:
        node = node.setdefault(part, {})
    node[key] = value
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        validate_config(data, CONFIGS)


def test_mptsc_only_options_are_refused_with_the_mpc() -> None:
    with pytest.raises(ConfigError, match="ramp_points"):
        validate_config(_linear_mpc(ramp_points=1), CONFIGS)
