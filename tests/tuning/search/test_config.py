"""Config validation: every error names the field and nothing is written before it."""

from __future__ import annotations

import pytest

from mptsc.errors import ConfigError
from tests.tuning.tune_helpers import REPO, mptsc, write_config
from tuning.search.config import load_config


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"controller.bogus": 1}, "controller.bogus"),
        ({"decision.t_p.lower": float("nan")}, "decision.t_p.lower"),
        ({"plant.a0": float("inf")}, "plant.a0"),
        ({"decision.q11.lower": 200.0}, "decision.q11"),
        ({"decision.t_p.lower": -1.0}, "decision.t_p"),
        ({"decision.zeta.log": True, "decision.zeta.lower": 0.0}, "decision.zeta"),
        ({"model.source": "no/such/model.toml"}, "model.source"),
        ({"algorithm.pop_size": 1}, "algorithm.pop_size"),
        ({"decision.kp": {"lower": 0.0, "upper": 1.0}}, "decision.kp"),
        ({"scenarios.train": []}, "scenarios.train"),
    ],
)
def test_config_errors_name_the_field(tmp_path, overrides, field):
    finite = "nan" not in repr(overrides) and "inf" not in repr(overrides)
    path = write_config(tmp_path / "bad.toml", **overrides) if finite else None
    if path is None:  # TOML writer: nan/inf literals
        from tests.tuning.tune_helpers import LINEAR

        text = LINEAR.read_text()
        key, value = next(iter(overrides.items()))
        section, name = key.rsplit(".", 1)
        lit = "nan" if value != value else "inf"
        text = text.replace(f"[{section}]\n", f"[{section}]\n{name} = {lit}\n", 1)
        lines = [ln for ln in text.splitlines()]
        # drop the original definition that follows (keep the first = the injected one)
        seen = False
        out = []
        in_section = False
        for ln in lines:
            if ln.startswith("["):
                in_section = ln.strip() == f"[{section}]"
            if in_section and ln.split("=")[0].strip() == name:
                if seen:
                    continue
                seen = True
            out.append(ln)
        path = tmp_path / "bad.toml"
        path.write_text("\n".join(out) + "\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert field in str(info.value)
    out_dir = tmp_path / "run"
    result = mptsc("tune", path, "--out", out_dir, "--serial", "--quiet")
    assert result.returncode != 0
    assert field in result.stderr
    assert not out_dir.exists()


def test_existing_run_dir_is_not_overwritten(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    cfg = write_config(tmp_path / "c.toml", **{"algorithm.n_gen": 1, "algorithm.pop_size": 4})
    result = mptsc("tune", cfg, "--out", out, "--serial", "--quiet")
    assert result.returncode == 1 and "--resume" in result.stderr
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_sweep_value_parsing_and_resolved_config(tmp_path):
    import tomllib

    from mptsc.config_io import parse_value
    from tuning.search.config import config_sha256, resolved_toml, validate_config

    assert parse_value("3") == 3 and parse_value("0.5") == 0.5 and parse_value("true") is True
    assert parse_value("abc") == "abc"
    cfg = load_config(write_config(tmp_path / "c.toml"))
    again = validate_config(tomllib.loads(resolved_toml(cfg)))
    assert config_sha256(again) == config_sha256(cfg)


def test_flat_config_and_its_extends_twin_have_one_hash(tmp_path):
    """valve_sim.toml extends valve_base.toml; written out flat, it resolves to the same hash."""
    from mptsc.config_io import read_toml, write_toml
    from tuning.search.config import config_sha256

    shipped = REPO / "configs" / "valve_sim.toml"
    flat = tmp_path / "flat.toml"
    data = read_toml(shipped)
    for key in ("valve_config",):
        data["plant"][key] = str(REPO / "configs" / data["plant"][key])
    data["model"]["source"] = str(REPO / "configs" / data["model"]["source"])
    write_toml(data, flat)
    assert "extends" not in flat.read_text()
    assert config_sha256(load_config(flat)) == config_sha256(load_config(shipped))
    changed = tmp_path / "changed.toml"
    write_toml({**data, "algorithm": {**data["algorithm"], "seed": 2}}, changed)
    assert config_sha256(load_config(changed)) != config_sha256(load_config(shipped))


def test_mptsc_and_pid_are_tuned_on_one_scenario_set():
    sim = load_config(REPO / "configs" / "valve_sim.toml")
    pid = load_config(REPO / "configs" / "valve_pid.toml")
    for section in ("plant", "model", "scenarios", "metrics", "constraints", "objectives", "algorithm"):
        assert getattr(sim, section) == getattr(pid, section), section
    assert (sim.controller.kind, pid.controller.kind) == ("mptsc", "pid")


def test_config_cli_shows_resolved_config_and_schemas(tmp_path):
    import json
    import tomllib

    shown = mptsc("config", "show", "configs/hil_vcan.toml")
    assert shown.returncode == 0, shown.stderr
    data = tomllib.loads(shown.stdout)
    assert data["hil"]["benches"][1]["channel"] == "vcan1" and data["controller"]["n_u"] == 41
    assert data["run"]["name"] == "hil_vcan" and data["robustness"]["enabled"] is False
    schema = mptsc("config", "schema", "--kind", "campaign")
    props = json.loads(schema.stdout)["properties"]
    assert {"hil", "decision", "scenarios", "extends"} <= set(props)
    bad = tmp_path / "bad.toml"
    bad.write_text('extends = "nope.toml"\n')
    out = mptsc("config", "show", bad)
    assert out.returncode == 1 and "parent file not found" in out.stderr
