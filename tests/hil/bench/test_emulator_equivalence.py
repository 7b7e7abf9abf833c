"""The emulator's sliced loop against tuning's one-call compiled loop: bit-identical traces.

Also: limits end the run at the offending sample and leave the valve in the safe state.
"""

from __future__ import annotations

import numpy as np
import pytest

from hil.bench.emulator import ValveBenchEngine
from hil.config.ident import BenchSettings
from hil.protocol.codec import Limit, Outcome
from hil.protocol.record import encode_record
from tests.hil.hil_helpers import (
    BAD,
    GOOD,
    STRICT,
    VALVE_SIM_PAPER,
    params_of,
    short_config,
)
from tuning.sim.sim_model import SimModel

CHANNELS = ("x_ref", "x1", "u", "i_coil")


@pytest.fixture(scope="module")
def model() -> SimModel:
    return SimModel(short_config(), sensor_noise=False, run_seed=1)


def _run(engine: ValveBenchEngine, bp, slice_s: float):
    engine.begin(bp)
    while True:
        res = engine.advance(slice_s)
        if res.finished:
            return res, engine.record()


@pytest.mark.parametrize("slice_s", [1e-4, 0.0013, 0.005, 1.0])
@pytest.mark.parametrize("scenario_id", [0, 1])
def test_sliced_equals_one_call_simulation(model: SimModel, slice_s: float, scenario_id: int) -> None:
    engine = ValveBenchEngine(model, BenchSettings(sensor_noise=False))
    bp = params_of(GOOD, scenario_id).as_float32()
    res, rec = _run(engine, bp, slice_s)
    p32 = {"q11": bp.q11, "q22": bp.q22, "zeta": bp.zeta, "lambda": bp.lam, "t_p": bp.t_p}
    sim = model.simulate(p32, model.scenario_table()[scenario_id])
    assert res.outcome is Outcome.COMPLETE
    for ch in CHANNELS:
        assert np.array_equal(rec[ch], sim[ch]), ch  # bit-identical, not just close
    assert encode_record(rec) == encode_record({k: sim[k] for k in CHANNELS})


def test_comparison_is_sharp(model: SimModel) -> None:
    """Another candidate gives another trace (the equality above is not vacuous)."""
    engine = ValveBenchEngine(model, BenchSettings(sensor_noise=False))
    _, rec = _run(engine, params_of(dict(GOOD, q11=30.0), 0).as_float32(), 0.005)
    bp = params_of(GOOD, 0).as_float32()
    sim = model.simulate({"q11": bp.q11, "q22": bp.q22, "zeta": bp.zeta, "lambda": bp.lam, "t_p": bp.t_p},
                         model.scenario_table()[0])
    assert not np.array_equal(rec["x1"], sim["x1"])


def test_current_limit_aborts_to_safe_state(model: SimModel) -> None:
    engine = ValveBenchEngine(model, STRICT, safe_settle_s=0.06)
    res, rec = _run(engine, params_of(BAD, 0).as_float32(), 0.005)
    assert res.outcome is Outcome.LIMIT_ABORT and res.limit is Limit.CURRENT
    n = len(rec["x1"])
    assert 0 < n < model.n_steps(model.scenario_table()[0])
    assert abs(rec["i_coil"][-1]) > STRICT.current_limit_A  # the offending sample is recorded
    assert np.all(np.abs(rec["i_coil"][:-1]) <= STRICT.current_limit_A)
    safe = engine.safe_trace
    assert abs(safe["i_coil"][-1]) < 0.01  # coil current 0
    assert safe["x1"][-1] < -110.0  # spring drove the spool to the fail-safe end stop (-120 %)


def test_position_limit() -> None:
    # BAD overshoots past 10 % with the paper-faithful controller (the default one stays inside)
    paper = SimModel(short_config(VALVE_SIM_PAPER), sensor_noise=False, run_seed=1)
    engine = ValveBenchEngine(paper, BenchSettings(sensor_noise=False, position_limit_percent=10.0))
    res, rec = _run(engine, params_of(BAD, 0).as_float32(), 0.005)
    assert res.outcome is Outcome.LIMIT_ABORT and res.limit is Limit.POSITION
    assert abs(rec["x1"][-1]) > 10.0 and np.all(np.abs(rec["x1"][:-1]) <= 10.0)


def test_noise_on_differs_per_experiment(model: SimModel) -> None:
    noisy = ValveBenchEngine(SimModel(short_config(), sensor_noise=True, run_seed=1), BenchSettings(sensor_noise=True))
    bp = params_of(GOOD, 0).as_float32()
    _, a = _run(noisy, bp, 0.005)
    _, b = _run(noisy, bp, 0.005)
    assert not np.array_equal(a["u"], b["u"])


@pytest.mark.parametrize("slice_s", [0.0013, 1.0])
def test_model_set_sliced_equals_one_call_simulation(slice_s: float) -> None:
    """With local models (configs/valve_models.toml, switch at 20 %) on the 60 % step the
    emulator's slices stay bit-identical to the one-call loop, and the schedule matters."""
    from tests.hil.hil_helpers import REPO

    multi = SimModel(short_config(**{"model.source": str(REPO / "configs" / "valve_models.toml")}),
                     sensor_noise=False, run_seed=1)
    assert multi.setup.n_models == 2
    engine = ValveBenchEngine(multi, BenchSettings(sensor_noise=False))
    bp = params_of(GOOD, 1).as_float32()
    res, rec = _run(engine, bp, slice_s)
    p32 = {"q11": bp.q11, "q22": bp.q22, "zeta": bp.zeta, "lambda": bp.lam, "t_p": bp.t_p}
    sim = multi.simulate(p32, multi.scenario_table()[1])
    assert res.outcome is Outcome.COMPLETE
    for ch in CHANNELS:
        assert np.array_equal(rec[ch], sim[ch]), ch
    small = str(REPO / "configs" / "valve_model_small.toml")
    single = SimModel(short_config(**{"model.source": small, "controller.ramp_points": 0}), sensor_noise=False,
                      run_seed=1).simulate(p32, multi.scenario_table()[1])
    assert not np.array_equal(single["u"], sim["u"])


def test_feedforward_sliced_equals_one_call_simulation(tmp_path) -> None:
    """Local models plus the static-map feed-forward: still bit-identical in slices."""
    from plant_models.identification.model_set import load_model_set, save_model_set
    from plant_models.identification.static_map import StaticMapConfig
    from tests.hil.hil_helpers import REPO

    ms = load_model_set(REPO / "configs" / "valve_models.toml")
    path = tmp_path / "models.toml"
    save_model_set(ms.model_copy(update={"static_map": StaticMapConfig(x_percent=[-90.0, 0.0, 90.0],
                                                                        u_percent=[-45.0, 1.0, 25.0])}), path)
    ffm = SimModel(short_config(**{"model.source": str(path), "controller.static_map_feedforward": True}),
                   sensor_noise=False, run_seed=1)
    assert ffm.setup.ff_x.size == 3
    engine = ValveBenchEngine(ffm, BenchSettings(sensor_noise=False))
    bp = params_of(GOOD, 1).as_float32()
    res, rec = _run(engine, bp, 0.0013)
    p32 = {"q11": bp.q11, "q22": bp.q22, "zeta": bp.zeta, "lambda": bp.lam, "t_p": bp.t_p}
    sim = ffm.simulate(p32, ffm.scenario_table()[1])
    assert res.outcome is Outcome.COMPLETE
    for ch in CHANNELS:
        assert np.array_equal(rec[ch], sim[ch]), ch
