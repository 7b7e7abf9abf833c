"""The IDENT config hash carries every local model, the schedule and the static map (the model
file's content, not its path)."""

from __future__ import annotations

from hil.config.ident import BenchSettings, ident_config_hash
from plant_models.identification.model_set import load_model_set, save_model_set
from plant_models.identification.static_map import StaticMapConfig
from tests.hil.hil_helpers import REPO, short_config


def test_hash_sees_every_model_the_schedule_and_the_map(tmp_path):
    ms = load_model_set(REPO / "configs" / "valve_models.toml")
    variants = {
        "same": ms,
        "threshold": ms.model_copy(update={"schedule": ms.schedule.model_copy(update={"thresholds_percent": [30.0]})}),
        "second model": ms.model_copy(
            update={"models": [ms.models[0], ms.models[1].model_copy(update={"a2": 1700.0})]}),
        "map": ms.model_copy(update={"static_map": StaticMapConfig(x_percent=[-1.0, 1.0], u_percent=[0.0, 0.5])}),
    }
    hashes = {}
    for name, variant in variants.items():
        path = tmp_path / f"{name.replace(' ', '_')}.toml"
        save_model_set(variant, path)
        hashes[name] = ident_config_hash(short_config(**{"model.source": str(path)}), BenchSettings())
    original = ident_config_hash(short_config(**{"model.source": str(REPO / "configs" / "valve_models.toml")}),
                                 BenchSettings())
    assert hashes["same"] == original  # the content counts, not the path
    assert len({hashes[n] for n in ("same", "threshold", "second model", "map")}) == 4
