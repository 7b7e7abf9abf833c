"""The one MPTSC loop over its option space: one lane, 24 lanes and random slices give the same bits.

Hypothesis draws a point of the shipped loop's options (input-rate or direct form, Luenberger or
Kalman observer with or without the disturbance state, fixed or adaptive input set, bounds on
the applied input, static-map feed-forward, one or two local models, ramp points) and checks, on
the valve with sensor noise and a pre-roll:

* 26 candidates run one by one equal the same candidates run 24 at a time (the lane kernels) in
  every recorded field and in what the controller saw;
* one candidate run through :func:`tuning.sim.mptsc_loop.run_mptsc` in slices of random lengths
  (as the bench emulators run it) equals the one-call simulation.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numba.typed import List

from tests.tuning.tune_helpers import REPO
from tuning.search.config import load_config
from tuning.search.evaluator import Candidate, SimulationEvaluator
from tuning.search.problem import TuningProblem
from tuning.sim.closed_loop import loop_constants
from tuning.sim.loop_state import RunSlot, new_record, start_state
from tuning.sim.mptsc_loop import run_mptsc
from tuning.sim.plant_steps import PLANT_VALVE
from tuning.sim.sim_model import SimModel

SCENARIOS = [
    {"start": 0.0, "target": 60.0, "duration_s": 0.006, "seed": 1},
    {"start": 30.0, "target": -70.0, "duration_s": 0.005, "seed": 2},
]
RECORDED = ("y", "x", "u", "xhat", "aux", "status")
SEEN = ("z", "x_f", "model", "v_prev")


@pytest.fixture(scope="module")
def model_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The model files of the draw: one model, two models, two models with a static map."""
    from plant_models.identification.model_set import load_model_set, save_model_set
    from plant_models.identification.static_map import StaticMapConfig

    path = tmp_path_factory.mktemp("models") / "with_map.toml"
    two = load_model_set(REPO / "configs" / "valve_models.toml")
    save_model_set(two.model_copy(update={"static_map": StaticMapConfig(x_percent=[-90.0, 0.0, 90.0],
                                                                         u_percent=[-45.0, 1.0, 25.0])}), path)
    return {"one": REPO / "configs" / "valve_model_small.toml", "two": REPO / "configs" / "valve_models.toml",
            "two+map": path}


@st.composite
def loop_options(draw: st.DrawFn) -> dict[str, object]:
    """Overrides of valve_sim.toml: one point of the loop's option space."""
    input_rate = draw(st.booleans())
    disturbance = input_rate and draw(st.booleans())
    feedforward = input_rate and draw(st.booleans())
    models = "two+map" if feedforward else draw(st.sampled_from(["one", "two"]))
    n_points = 10
    ramp = draw(st.sampled_from([0, 1, 3, n_points])) if input_rate else 0  # a ramp of the rate
    return {
        "controller.input_rate": input_rate,
        "controller.input_set": draw(st.sampled_from(["equidistant", "adaptive"])),
        "controller.bound_applied_input": disturbance and draw(st.booleans()),
        "controller.static_map_feedforward": feedforward,
        "controller.n_points": n_points,
        "controller.ramp_points": ramp,
        "observer.kind": draw(st.sampled_from(["luenberger", "kalman"])),
        "observer.disturbance": disturbance,
        "model.source": models,
    }


def _config(options: dict[str, object], files: dict[str, Path]):
    overrides = {**options, "model.source": str(files[str(options["model.source"])]),
                 "scenarios.train": SCENARIOS, "scenarios.pre_roll_s": 0.0007}
    return load_config(REPO / "configs" / "valve_sim.toml", overrides)


def _candidates(cfg, n: int, seed: int) -> list[Candidate]:
    problem = TuningProblem(cfg)
    rng = np.random.default_rng(seed)
    X = problem.xl + rng.random((n, problem.n_var)) * (problem.xu - problem.xl)
    return [Candidate(f"h{i}", p) for i, p in enumerate(problem.decode(X))]


@pytest.mark.slow  # about 100 s: the suite runs it, make check does not
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(options=loop_options(), seed=st.integers(0, 2**16), cuts=st.lists(st.integers(1, 40), min_size=1, max_size=6))
def test_lanes_and_slices_give_the_bits_of_one_call(model_files, options, seed, cuts) -> None:
    cfg = _config(options, model_files)
    cands = _candidates(cfg, 26, seed)
    scenarios = cfg.scenarios.train
    one, _ = SimulationEvaluator(cfg, lanes=1).simulate(cands, scenarios, controller_record=True)
    many, _ = SimulationEvaluator(cfg, lanes=24).simulate(cands, scenarios, controller_record=True)
    assert one.record is not None and many.record is not None
    for f in RECORDED:
        assert np.array_equal(getattr(one, f), getattr(many, f), equal_nan=True), f
    for f in SEEN:
        assert np.array_equal(getattr(one.record, f), getattr(many.record, f), equal_nan=True), f
    assert np.ptp(one.u[np.isfinite(one.u)]) > 0  # the controllers acted

    # one candidate in slices of random lengths against the one-call simulation
    sim = SimModel(cfg, sensor_noise=True, run_seed=cfg.algorithm.seed)
    scenario = scenarios[seed % len(scenarios)]
    params = cands[seed % len(cands)].params
    want = sim.simulate(params, scenario, seed=seed)
    prep = sim.prepare(params, scenario, seed)
    const = loop_constants(sim.setup)
    run = RunSlot(0, 0, float(prep.start), float(prep.target), float(prep.ff_start), float(prep.ff_target),
                  int(prep.n_pre), int(prep.n_steps))
    state = start_state(PLANT_VALVE, prep.plant_params, prep.state[None, :], const, run, np.array([prep.u0]))
    rec = new_record(1, 1, prep.n_steps, sim.setup.obs_Phi.shape[0], sim.setup.eq1.shape[0])
    k, total, i = 0, prep.n_pre + prep.n_steps, 0
    while k < total and state.alive[0]:
        k1 = min(k + cuts[i % len(cuts)], total)
        run_mptsc(PLANT_VALVE, prep.plant_params, np.zeros((1, 0)), const, List([prep.tables]), prep.work, state,
                  run, rec, k, k1)
        k, i = int(state.k[0]), i + 1
    assert np.array_equal(rec.x[0, 0], want["x1"], equal_nan=True)
    assert np.array_equal(rec.u[0, 0], want["u"], equal_nan=True)
    assert np.array_equal(rec.aux[0, 0], want["i_coil"], equal_nan=True)
    assert int(rec.status[0, 0]) == want["status"]


def test_the_comparison_is_sharp(model_files) -> None:
    """Another option point gives other bits (the equalities above are not vacuous)."""
    base = {"controller.input_rate": True, "controller.input_set": "adaptive", "controller.bound_applied_input": True,
            "controller.static_map_feedforward": False, "controller.n_points": 10, "controller.ramp_points": 0,
            "observer.kind": "kalman", "observer.disturbance": True, "model.source": "two"}
    cands = _candidates(_config(base, model_files), 3, 1)
    runs = []
    for change in ({}, {"controller.input_set": "equidistant"}, {"controller.bound_applied_input": False},
                   {"model.source": "one"}, {"controller.ramp_points": 3}):
        cfg = _config({**base, **change}, model_files)
        batch, _ = SimulationEvaluator(cfg, lanes=1).simulate(cands, cfg.scenarios.train)
        runs.append(batch.u)
    for other in runs[1:]:
        assert not np.array_equal(runs[0], other, equal_nan=True)
