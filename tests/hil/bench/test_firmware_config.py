"""The generated C bench configuration (hil.bench.firmware_config): the loop part is the constants
tuple the simulation runs (loop_constants with the bench's limits), a model set's local models and
schedule are carried exactly, the static-map feed-forward of each scenario too, and what the C
bench lacks is refused by name."""

from __future__ import annotations

import re

import numpy as np
import pytest

from hil.bench.firmware_config import (
    UnsupportedConfig,
    bench_c_sources,
    load_bench_config,
)
from hil.config.ident import BenchSettings, ident_config_hash
from mptsc.c_unit import loop_initializer
from mptsc.loop import LoopConstants
from tests.hil.firmware_lib import REPO, TWO_MODEL_CONFIG
from tuning.sim.closed_loop import feedforward, loop_constants
from tuning.sim.sim_model import SimModel


def _field(text: str, field: str) -> str:
    """The initializer text of ``.field = ...`` (balanced braces), in a line or a nested one."""
    at = text.index(f".{field} = ") + len(field) + 4
    if text[at] != "{":
        return text[at:].split(",")[0].split("}")[0]
    depth = 0
    for end in range(at, len(text)):
        depth += {"{": 1, "}": -1}.get(text[end], 0)
        if depth == 0:
            return text[at:end + 1]
    raise ValueError(f"unbalanced braces after .{field}")


def _hex_values(text: str, field: str) -> np.ndarray:
    return np.array([float.fromhex(v) for v in re.findall(r"-?0x[0-9a-fA-Fp.+-]+", _field(text, field))])


def _setup(config):
    ecfg, tcfg = load_bench_config(config)
    return ecfg, SimModel(tcfg, sensor_noise=ecfg.settings.sensor_noise, run_seed=tcfg.algorithm.seed).setup


def test_loop_part_is_the_constants_tuple_with_the_bench_limits() -> None:
    """``.loop`` is mptsc.c_unit.loop_initializer of loop_constants(setup, limits): every field of
    the tuple by name, the limits the bench's (not the simulation's inf)."""
    ecfg, s = _setup(REPO / "configs" / "bench_emulator.toml")
    data = bench_c_sources(REPO / "configs" / "bench_emulator.toml")["bench_config_data.h"]
    const = loop_constants(s, ecfg.settings.position_limit_percent, ecfg.settings.current_limit_A)
    loop = _field(data, "loop")
    assert loop == loop_initializer(const)
    assert [f for f in LoopConstants._fields if f".{f} = " not in loop] == []
    assert float.fromhex(_field(loop, "position_limit")) == ecfg.settings.position_limit_percent < np.inf
    np.testing.assert_array_equal(_hex_values(loop, "obs_L"), s.obs_L)
    assert _field(loop, "shift_bounds") == str(int(s.shift_bounds))


def test_two_model_config_carries_every_model_and_the_schedule() -> None:
    src = bench_c_sources(TWO_MODEL_CONFIG)
    ecfg, tcfg = load_bench_config(TWO_MODEL_CONFIG)
    s = SimModel(tcfg, sensor_noise=ecfg.settings.sensor_noise, run_seed=tcfg.algorithm.seed).setup
    assert s.n_models == 2 and "#define BCFG_N_MODELS 2\n" in src["bench_config.h"]
    data = src["bench_config_data.h"]
    np.testing.assert_array_equal(_hex_values(data, "ctrl_A"), np.array([A for A, _ in s.ctrl_models]).ravel())
    np.testing.assert_array_equal(_hex_values(data, "ctrl_B"), np.array([B for _, B in s.ctrl_models]).ravel())
    np.testing.assert_array_equal(_hex_values(data, "target"), s.eq1_set.ravel())
    np.testing.assert_array_equal(_hex_values(data, "thresholds"), s.thresholds)
    assert not np.array_equal(s.ctrl_models[0][0], s.ctrl_models[1][0])  # two different models
    # a plain tuning config gets the default [bench]: its IDENT hash is a default-settings campaign's
    assert f"0x{ident_config_hash(tcfg, BenchSettings()):08X}u" in src["bench_config.h"]


def test_model_count_follows_the_config() -> None:
    """The shipped emulator config runs the two-model default; the one-model variant one model."""
    assert "#define BCFG_N_MODELS 2\n" in bench_c_sources(REPO / "configs" / "bench_emulator.toml")["bench_config.h"]
    one = bench_c_sources(REPO / "configs" / "valve_sim_one_model.toml")
    assert "#define BCFG_N_MODELS 1\n" in one["bench_config.h"]


def test_carries_the_static_map_feedforward_of_each_scenario(tmp_path) -> None:
    """controller.static_map_feedforward: the scenario table holds ff at each start and target
    (tuning.sim.closed_loop.feedforward, what the Python loop adds); without it zeros."""
    from plant_models.identification.model_file import load_linear_model
    from plant_models.identification.model_set import ModelSet, save_model_set
    from plant_models.identification.static_map import StaticMapConfig

    models = tmp_path / "models.toml"
    save_model_set(ModelSet(models=[load_linear_model(REPO / "configs" / "valve_model_small.toml")],
                            static_map=StaticMapConfig(x_percent=[-90.0, 0.0, 90.0], u_percent=[-45.0, 1.0, 25.0])),
                   models)
    cfg = tmp_path / "ff.toml"
    cfg.write_text(f'extends = "{TWO_MODEL_CONFIG}"\n[model]\nsource = "{models}"\n'
                   "[controller]\nstatic_map_feedforward = true\nramp_points = 0\n", encoding="utf-8")
    _, s = _setup(cfg)
    data = bench_c_sources(cfg)["bench_config_data.h"]
    starts, targets = _hex_values(data, "sc_start"), _hex_values(data, "sc_target")
    ff0, ff1 = _hex_values(data, "sc_ff_start"), _hex_values(data, "sc_ff_target")
    np.testing.assert_array_equal(ff0, feedforward(s, starts))
    np.testing.assert_array_equal(ff1, feedforward(s, targets))
    assert np.max(np.abs(ff1)) > 1.0
    plain = bench_c_sources(TWO_MODEL_CONFIG)["bench_config_data.h"]
    assert np.all(_hex_values(plain, "sc_ff_target") == 0.0)


def test_refuses_what_it_lacks_by_name() -> None:
    """A controller the C bench does not run stops the generation, named (here the PID)."""
    with pytest.raises(UnsupportedConfig, match="controller.kind = 'pid'"):
        bench_c_sources(REPO / "configs" / "valve_pid.toml")
