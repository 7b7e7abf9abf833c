"""The emulator's engine on the identified linear model (hil.bench.linear_engine), no bus:
bit for bit the C bench's sim port (double build, through ctypes), limits and safe state, the
sensor noise, and the ``[bench] plant`` choice. The same comparison over vcan, through the
emulator's CAN endpoint and the host client, is in test_firmware_vcan.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.bench.emulator import ValveBenchEngine, make_engine
from hil.bench.linear_engine import LinearModelEngine
from hil.config.emulator import load_emulator_config
from hil.config.ident import BenchSettings
from hil.protocol.codec import Limit, Outcome
from hil.protocol.params import BenchParams
from hil.protocol.record import encode_record
from mptsc.errors import ConfigError
from plant_models.valve_params import P_NOISE_PCT
from tests.hil import protocol_vectors as pv
from tests.hil.bench.test_firmware_protocol import _decode, _take_and_arm, _upload
from tests.hil.firmware_lib import REPO, CBench, load

ONE_MODEL = REPO / "configs" / "valve_sim_one_model.toml"


def _bench_config(tmp_path: Path, *, noise: bool = False, more: str = "") -> Path:
    cfg = tmp_path / "bench.toml"
    cfg.write_text(f'extends = "{ONE_MODEL}"\n\n[bench]\n{more}\n'
                   f'[bench.settings]\nsensor_noise = {str(noise).lower()}\n', encoding="utf-8")
    return cfg


def _run(engine, params: tuple, slice_s: float = 0.005):
    engine.begin(BenchParams(*params).as_float32())
    while True:
        res = engine.advance(slice_s)
        if res.finished:
            return res, engine.record()


@pytest.fixture(scope="module")
def noise_free(tmp_path_factory) -> Path:
    return _bench_config(tmp_path_factory.mktemp("linear"))


@pytest.fixture(scope="module")
def linear(noise_free: Path) -> LinearModelEngine:
    ecfg, tcfg = load_emulator_config(noise_free)
    return make_engine(tcfg, ecfg.settings, plant="linear_model")


@pytest.mark.parametrize("scenario_id", [0, 3])
def test_linear_engine_records_the_c_bench_in_double_bit_for_bit(noise_free, linear, scenario_id) -> None:
    """Noise off: the engine's int16 record is the C bench's (STEP=double), cut into slices of
    another length than the C bench's one sample."""
    params = (*pv.GOOD[:5], scenario_id)
    c = CBench(load("pytest-linear-engine", "double", noise_free))
    _take_and_arm(c, params)
    c.handle(pv.start(pv.S1, 2, BenchParams(*params).as_float32().digest()))
    assert _decode(c.run())[0]["outcome"] == Outcome.COMPLETE
    rx = _upload(c)
    assert rx.done, rx.error
    res, rec = _run(linear, params, slice_s=0.0013)
    assert res.outcome is Outcome.COMPLETE and rec["x1"].size == linear.expected_samples(scenario_id)
    assert encode_record(rec) == rx.record()


def test_the_plant_is_the_linear_model_not_the_valve(noise_free, linear) -> None:
    """The same candidate on the valve engine records another trace (the equality above is
    not the valve's), and the linear plant has no coil."""
    ecfg, tcfg = load_emulator_config(noise_free)
    valve = make_engine(tcfg, ecfg.settings)
    assert isinstance(valve, ValveBenchEngine) and valve.plant == "valve" and linear.plant == "linear_model"
    params = (*pv.GOOD[:5], 0)
    _, lin = _run(linear, params)
    _, val = _run(valve, params)
    assert encode_record(lin) != encode_record(val)
    assert np.all(lin["i_coil"] == 0.0) and np.any(val["i_coil"] != 0.0)


def test_position_limit_aborts_to_the_safe_input(tmp_path) -> None:
    """A 50 % position limit: the 0 -> 80 % step hits it at the sample that exceeds it, then the
    input holds u_op and the model returns towards x_op."""
    ecfg, tcfg = load_emulator_config(_bench_config(tmp_path))
    eng = make_engine(tcfg, BenchSettings(sensor_noise=False, position_limit_percent=50.0), plant="linear_model")
    res, rec = _run(eng, (*pv.GOOD[:5], 2))
    assert res.outcome is Outcome.LIMIT_ABORT and res.limit is Limit.POSITION
    assert 0 < rec["x1"].size < eng.expected_samples(2)
    assert rec["x1"][-1] > 50.0 and np.all(rec["x1"][:-1] <= 50.0)
    x_op = float(eng.model.setup.x_op)
    safe = eng.safe_trace["x1"]
    assert safe.size == 500 and abs(safe[-1] - x_op) < 0.5 * abs(rec["x1"][-1] - x_op)


def test_sensor_noise_on(tmp_path, linear) -> None:
    """Noise on: the measured x1 scatters around the noise-free trace by the valve sensor's
    standard deviation, and a new stream per experiment."""
    ecfg, tcfg = load_emulator_config(_bench_config(tmp_path, noise=True))
    noisy = make_engine(tcfg, ecfg.settings, plant="linear_model")
    std = float(noisy.model.plant_params(noisy.table[4])[P_NOISE_PCT])
    params = (*pv.GOOD[:5], 4)
    _, clean = _run(linear, params)
    _, a = _run(noisy, params)
    _, b = _run(noisy, params)
    assert std > 0.0 and not np.array_equal(a["x1"], b["x1"])
    early = slice(0, 50)  # before the trajectories part: the scatter is the sensor's
    assert 0.5 * std < np.std(a["x1"][early] - clean["x1"][early]) < 2.0 * std


def test_plant_choice_in_the_emulator_config(tmp_path) -> None:
    ecfg, _ = load_emulator_config(_bench_config(tmp_path, more='plant = "linear_model"'))
    assert ecfg.plant == "linear_model"
    with pytest.raises(ConfigError, match="plant"):
        load_emulator_config(_bench_config(tmp_path, more='plant = "linear"'))
    ecfg, tcfg = load_emulator_config(_bench_config(tmp_path))
    assert ecfg.plant == "valve"
    with pytest.raises(ValueError, match="plant"):
        make_engine(tcfg, ecfg.settings, plant="linear")


def test_c_bench_carries_the_static_map_feedforward(tmp_path) -> None:
    """controller.static_map_feedforward: the C runner hands each reference's feed-forward to
    the loop step as the emulator's loop adds it - the records are the same bits (C bench in
    double), and not those of the same bench without feed-forward."""
    from plant_models.identification.model_file import load_linear_model
    from plant_models.identification.model_set import ModelSet, save_model_set
    from plant_models.identification.static_map import StaticMapConfig

    models = tmp_path / "models.toml"
    save_model_set(ModelSet(models=[load_linear_model(REPO / "configs" / "valve_model_small.toml")],
                            static_map=StaticMapConfig(x_percent=[-90.0, 0.0, 90.0], u_percent=[-45.0, 1.0, 25.0])),
                   models)
    records = {}
    for ff in (True, False):
        folder = tmp_path / ("ff" if ff else "plain")
        folder.mkdir()
        cfg = _bench_config(folder)
        text = cfg.read_text(encoding="utf-8").replace(
            "\n[bench]\n", f'\n[model]\nsource = "{models}"\n[controller]\nstatic_map_feedforward = {str(ff).lower()}\n'
            "\n[bench]\n")
        cfg.write_text(text, encoding="utf-8")
        ecfg, tcfg = load_emulator_config(cfg)
        engine = make_engine(tcfg, ecfg.settings, plant="linear_model")
        params = (*pv.GOOD[:5], 2)
        c = CBench(load(f"pytest-linear-engine-ff-{str(ff).lower()}", "double", cfg))
        _take_and_arm(c, params)
        c.handle(pv.start(pv.S1, 2, BenchParams(*params).as_float32().digest()))
        assert _decode(c.run())[0]["outcome"] == Outcome.COMPLETE
        rx = _upload(c)
        assert rx.done, rx.error
        res, rec = _run(engine, params, slice_s=0.0013)
        assert res.outcome is Outcome.COMPLETE
        assert encode_record(rec) == rx.record()
        records[ff] = rx.record()
    assert records[True] != records[False]
