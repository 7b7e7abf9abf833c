import math
import tomllib

import numpy as np
import pytest
from pydantic import ValidationError

from mptsc.errors import ConfigError
from plant_models.valve_config import ValveConfig, load_valve_config
from plant_models.valve_params import (
    N_PARAMS,
    P_F_COULOMB,
    P_F_STATIC,
    P_K_SPRING,
    P_PRESSURE,
    valve_param_vector,
)

from .conftest import CONFIG


def _raw() -> dict:
    return tomllib.loads(CONFIG.read_text())


def test_default_config_loads(cfg):
    assert cfg.simulation.sample_time_us == 100.0
    assert cfg.sensor.adc_bits == 12
    p = valve_param_vector(cfg)
    assert p.shape == (N_PARAMS,) and p.dtype == np.float64 and np.all(np.isfinite(p))


def test_frozen(cfg):
    with pytest.raises(ValidationError):
        cfg.mechanics.mass_kg = 1.0


@pytest.mark.parametrize(
    "section,key,value",
    [("mechanics", "mass_kg", math.nan), ("coil", "inductance_mH", math.inf),
     ("sensor", "noise_std_percent", -math.inf)],
)
def test_non_finite_rejected_and_named(section, key, value):
    raw = _raw()
    raw[section][key] = value
    with pytest.raises(ValidationError) as ei:
        ValveConfig.model_validate(raw)
    assert any(err["loc"] == (section, key) for err in ei.value.errors())


def test_unknown_key_rejected_and_named():
    raw = _raw()
    raw["friction"]["colomb_N"] = 0.1
    with pytest.raises(ValidationError) as ei:
        ValveConfig.model_validate(raw)
    assert any(err["loc"] == ("friction", "colomb_N") and err["type"] == "extra_forbidden" for err in ei.value.errors())


def test_unknown_top_level_section():
    raw = _raw()
    raw["turbo"] = {"x": 1}
    with pytest.raises(ValidationError, match="turbo"):
        ValveConfig.model_validate(raw)


def test_nan_in_toml_file(tmp_path):
    text = CONFIG.read_text().replace("mass_kg = 0.05", "mass_kg = nan")
    assert "mass_kg = nan" in text
    f = tmp_path / "v.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=r"v\.toml: mechanics\.mass_kg: must be finite"):
        load_valve_config(f)


def test_static_below_coulomb_rejected():
    raw = _raw()
    raw["friction"]["static_N"] = raw["friction"]["coulomb_N"] / 2
    with pytest.raises(ValidationError, match="static_N"):
        ValveConfig.model_validate(raw)


def test_invalid_toml_is_a_config_error_naming_the_file(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[geometry\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        load_valve_config(f)
    with pytest.raises(ConfigError, match="valve config: file not found"):
        load_valve_config(tmp_path / "none.toml")


def test_scale_and_pressure(cfg):
    p0 = valve_param_vector(cfg)
    p1 = valve_param_vector(cfg, pressure_bar=250.0, scale={"friction": 1.1, "spring": 0.9})
    assert p1[P_PRESSURE] == pytest.approx(250e5)
    assert p1[P_K_SPRING] == pytest.approx(0.9 * p0[P_K_SPRING])
    assert p1[P_F_COULOMB] == pytest.approx(1.1 * p0[P_F_COULOMB])
    assert p1[P_F_STATIC] == pytest.approx(1.1 * p0[P_F_STATIC])
    changed = np.flatnonzero(p1 != p0)
    assert set(changed) == {P_PRESSURE, P_K_SPRING, P_F_COULOMB, P_F_STATIC}


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"scale": {"frction": 1.0}}, "unknown"),
        ({"scale": {"friction": math.nan}}, "friction"),
        ({"scale": {"mass": 0.0}}, "mass"),
        ({"pressure_bar": -1.0}, "pressure_bar"),
        ({"pressure_bar": math.inf}, "pressure_bar"),
    ],
)
def test_param_vector_errors(cfg, kwargs, match):
    with pytest.raises(ValueError, match=match):
        valve_param_vector(cfg, **kwargs)
