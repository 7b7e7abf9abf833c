"""The closed loop's lanes: candidates advanced in lockstep give each candidate the bits it gets
alone, whatever its lane, the lane count and its neighbours (diverging ones included)."""

from __future__ import annotations

import numpy as np
import pytest

from plant_models.identification.model_file import load_linear_model
from plant_models.identification.model_set import ModelSet, save_model_set
from plant_models.identification.static_map import StaticMapConfig
from tests.tuning.tune_helpers import REPO
from tuning.search.config import load_config
from tuning.search.evaluator import Candidate, SimulationEvaluator
from tuning.search.problem import TuningProblem
from tuning.sim.closed_loop import simulate
from tuning.sim.loop_state import STATUS_DIVERGED, STATUS_OK

FIELDS = ("y", "x", "u", "xhat", "aux", "status")
SCENARIOS = [
    {"start": 0.0, "target": 60.0, "duration_s": 0.01, "seed": 1},
    {"start": 30.0, "target": -70.0, "duration_s": 0.008, "seed": 2},
]


def _candidates(cfg, n, seed):
    """n random candidates over the config's decision space (its corners included)."""
    problem = TuningProblem(cfg)
    rng = np.random.default_rng(seed)
    X = problem.xl + rng.random((n, problem.n_var)) * (problem.xu - problem.xl)
    X[0], X[1] = problem.xl, problem.xu
    return [Candidate(f"m{i}", p) for i, p in enumerate(problem.decode(X))]


def _by_candidate(batch, order):
    """Each field of a batch, rows put back into candidate order (``order``: positions run)."""
    back = np.argsort(order)
    return {f: getattr(batch, f)[back] for f in FIELDS}


#: every loop variant the controller options make: the default (two local models, adaptive set,
#: Kalman filter with a disturbance state, bounds on the applied input), the paper's fixed set,
#: one model, the PID, and the estimation / feed-forward / direct-form options
VARIANTS = [
    ("valve_sim.toml", {}),
    ("valve_sim_paper.toml", {}),
    ("valve_sim_one_model.toml", {}),
    ("valve_pid.toml", {}),
    ("valve_sim.toml", {"model.source": "<one model with a static map>", "controller.ramp_points": 0,
                        "controller.static_map_feedforward": True}),
    ("valve_sim_one_model.toml", {"observer.kind": "luenberger", "observer.disturbance": False,
                                  "controller.bound_applied_input": False}),
    ("valve_sim_paper.toml", {"controller.input_rate": False, "observer.disturbance": False,
                              "controller.v_min": -100.0, "controller.v_max": 100.0}),
]


@pytest.mark.parametrize(("config", "overrides"), VARIANTS,
                         ids=[f"{c}-{'-'.join(o) or 'as-shipped'}" for c, o in VARIANTS])
def test_lanes_give_every_candidate_its_own_bits(config, overrides, tmp_path):
    """11 random candidates (not a multiple of the lane counts 4 and 16), run one by one, in
    lanes of 4 and in one pass of 16 lanes in a shuffled order (every candidate in another lane
    position): traces, estimates and statuses are identical bit for bit."""
    if overrides.get("model.source", "").startswith("<"):
        path = tmp_path / "models.toml"
        save_model_set(ModelSet(models=[load_linear_model(REPO / "configs" / "valve_model_small.toml")],
                                static_map=StaticMapConfig(x_percent=[-90.0, 0.0, 90.0],
                                                           u_percent=[-45.0, 1.0, 25.0])), path)
        overrides = {**overrides, "model.source": str(path)}
    cfg = load_config(REPO / "configs" / config, {"scenarios.train": SCENARIOS, **overrides})
    cands = _candidates(cfg, 11, seed=len(config))
    alone, _ = SimulationEvaluator(cfg, lanes=1).simulate(cands, cfg.scenarios.train)
    expected = {f: getattr(alone, f) for f in FIELDS}
    assert np.all(alone.status == STATUS_OK)
    assert np.ptp(alone.x[:, 0]) > 10.0  # the valves did move
    shuffled = np.random.default_rng(7).permutation(len(cands))
    for lanes, order in ((4, np.arange(len(cands))), (16, shuffled), (4, shuffled[::-1])):
        batch, _ = SimulationEvaluator(cfg, lanes=lanes).simulate([cands[i] for i in order], cfg.scenarios.train)
        got = _by_candidate(batch, order)
        for f in FIELDS:
            assert np.array_equal(got[f], expected[f], equal_nan=True), f"{config}: {f} with {lanes} lanes"


def test_a_diverging_lane_is_masked_and_leaves_its_neighbours_alone():
    """A candidate whose valve state is broken (NaN) diverges at once: its status says so, its
    outputs are NaN, and the candidates in the lanes beside it are exactly as without it."""
    cfg = load_config(REPO / "configs" / "valve_sim.toml", {"scenarios.train": SCENARIOS})
    ev = SimulationEvaluator(cfg)
    cands = _candidates(cfg, 6, seed=3)
    scen = cfg.scenarios.train
    _, arrays = ev.simulate(cands, scen)

    def run(states, lanes):
        return simulate(ev.setup, [c.params for c in cands], arrays.plant_params, states.copy(), arrays.seeds,
                        arrays.starts, arrays.targets, arrays.durations, cfg.scenarios.pre_roll_s, arrays.u0,
                        lanes)

    clean = run(arrays.states, 6)
    broken_states = arrays.states.copy()
    broken_states[2, 1, :7] = np.nan  # candidate 2, second scenario
    broken = run(broken_states, 6)
    assert broken.status[2, 1] == STATUS_DIVERGED and broken.status[2, 0] == STATUS_OK
    # diverged after its first sample: only that sample's input is a number
    assert np.all(np.isnan(broken.x[2, 1])) and np.all(np.isnan(broken.u[2, 1, 1:]))
    keep = np.ones(broken.x.shape[:2], dtype=bool)
    keep[2, 1] = False
    for f in FIELDS:
        assert np.array_equal(getattr(broken, f)[keep], getattr(clean, f)[keep], equal_nan=True), f
    alone = run(broken_states, 1)  # and the masked lane's outputs are those of the candidate alone
    for f in ("y", "x", "u", "aux", "status"):
        assert np.array_equal(getattr(broken, f), getattr(alone, f), equal_nan=True), f


def test_the_lane_count_is_checked():
    cfg = load_config(REPO / "configs" / "valve_sim.toml")
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="lanes"):
            SimulationEvaluator(cfg, lanes=bad)
