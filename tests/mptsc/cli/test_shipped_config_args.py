"""The CLI's config arguments: ``mptsc config list``, the default job of ``mptsc tune``, a shipped
name or an unknown one, and what needs a source checkout (``benchmark firmware``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mptsc.errors import ConfigError
from mptsc.shipped_configs import shipped_folder, shipped_names


def test_config_list_names_every_shipped_config(capsys: pytest.CaptureFixture[str]) -> None:
    from mptsc.cli import main

    assert main(["config", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == shipped_names()
    assert any(line.startswith("valve_sim ") and "MPTSC on the simulated valve" in line for line in lines)
    assert main(["config", "list", "--folder"]) == 0
    assert Path(capsys.readouterr().out.strip()) == shipped_folder()


def test_tune_without_a_config_plans_the_shipped_default_into_runs(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    from mptsc.cli import build_parser
    from mptsc.cli.tune import plan_jobs

    monkeypatch.chdir(tmp_path)
    [(cfg, out)] = plan_jobs(build_parser().parse_args(["tune", "--override", "algorithm.n_gen=2"]))
    assert cfg.run.name == "valve_sim" and out == Path("runs") / "valve_sim"
    assert cfg.algorithm.n_gen == 2 and Path(cfg.model.source).parent == shipped_folder()
    [(named, _)] = plan_jobs(build_parser().parse_args(["tune", "valve_pid"]))
    assert named.controller.kind == "pid"
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        plan_jobs(build_parser().parse_args(["tune", "--override", "algorithm.n_gen"]))


def test_cli_names_an_unknown_config_in_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from mptsc.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "no_such_job"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: config: file not found: no_such_job") and "valve_sim" in err
    assert len(err.strip().splitlines()) == 1


def test_benchmark_firmware_without_the_c_sources_says_it_needs_a_checkout(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from mptsc.cli import main
    from mptsc.cli.benchmark import firmware

    monkeypatch.setattr(firmware, "FIRMWARE", tmp_path / "site-packages" / "hil" / "firmware")
    assert main(["benchmark", "firmware"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: benchmark firmware needs a source checkout") and "\n" not in err
