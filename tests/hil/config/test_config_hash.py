"""Every controller and observer option of issue 12 reaches both configuration hashes: tuning's
``config_sha256`` (a run's identity, resume refuses a changed config) and the bench IDENT hash
(``hil.config.ident``, a campaign refuses a bench that runs another controller)."""

from __future__ import annotations

import pytest

from hil.config.ident import BenchSettings, ident_config_hash
from tests.tuning.tune_helpers import REPO
from tuning.search.config import config_sha256, load_config
from tuning.sim.config import ControllerConfig, ObserverConfig

SHIPPED = REPO / "configs" / "valve_sim.toml"

#: the options added by issue 12, each with a valid value that differs from the shipped default's
NEW_OPTIONS = {
    "controller.input_set": "equidistant",
    "controller.n_fine": 19,
    "controller.fine_step": 1234.5,
    "controller.fine_grid": "linear",
    "controller.fine_ratio": 2.0,
    "controller.ramp_points": 2,
    "controller.bound_applied_input": False,
    "controller.static_map_feedforward": True,
    "observer.kind": "luenberger",
    "observer.disturbance_speed": 7.0,
    "observer.measurement_std": 0.05,
    "observer.input_noise_std": 3.0,
    "observer.disturbance_noise_std": 0.5,
}


def _current(cfg, dotted: str):
    section, name = dotted.split(".")
    return getattr(getattr(cfg, section), name)


def test_the_table_covers_every_new_option():
    """A field added to the controller or observer schema must be added here too (the paper's
    options before issue 12 are listed so that a new one cannot hide)."""
    before = {"kind", "input_rate", "n_u", "n_points", "u_min", "u_max", "v_min", "v_max", "r", "q_diag",
              "prediction"}
    observer_before = {"enabled", "speed", "disturbance"}
    # [controller.mpc] is read by kind = "mpc" only, which the benches and the export refuse by
    # name (tests/hil/bench/test_mpc_refused.py); tuning's hash covers it as every other field
    before |= {"mpc"}
    new = {f"controller.{n}" for n in ControllerConfig.model_fields if n not in before}
    new |= {f"observer.{n}" for n in ObserverConfig.model_fields if n not in observer_before}
    assert new == set(NEW_OPTIONS)


@pytest.mark.parametrize("dotted", sorted(NEW_OPTIONS))
def test_each_new_option_changes_both_hashes(dotted):
    shipped = load_config(SHIPPED)
    changed = load_config(SHIPPED, {dotted: NEW_OPTIONS[dotted]})
    assert _current(changed, dotted) == NEW_OPTIONS[dotted] != _current(shipped, dotted)
    settings = BenchSettings()
    assert config_sha256(changed) != config_sha256(shipped)
    assert ident_config_hash(changed, settings) != ident_config_hash(shipped, settings)


def test_an_unchanged_override_keeps_both_hashes():
    """The comparison above is not vacuous: setting an option to its own value changes nothing."""
    shipped = load_config(SHIPPED)
    same = load_config(SHIPPED, {"controller.n_fine": shipped.controller.n_fine})
    settings = BenchSettings()
    assert config_sha256(same) == config_sha256(shipped)
    assert ident_config_hash(same, settings) == ident_config_hash(shipped, settings)
