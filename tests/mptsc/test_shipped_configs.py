"""The shipped configs (package data ``mptsc.configs``) and the rule for a config argument: an
existing file as given, else a bare name of a shipped config, else an error listing them; files
named inside a shipped config resolve beside it, also when the package is not on the file system."""

from __future__ import annotations

import shutil
import zipfile
from importlib import resources
from pathlib import Path

import pytest

from mptsc import shipped_configs
from mptsc.config_io import read_toml, write_toml
from mptsc.errors import ConfigError
from mptsc.shipped_configs import (
    describe,
    is_bare_name,
    resolve_config,
    shipped_file,
    shipped_folder,
    shipped_names,
)

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def fresh_cache():
    """:func:`shipped_folder` computed anew in the test and again after it."""
    shipped_folder.cache_clear()
    yield
    shipped_folder.cache_clear()


def test_the_shipped_configs_are_the_source_trees_configs_folder() -> None:
    assert shipped_names() == sorted(p.stem for p in (REPO / "configs").glob("*.toml"))
    folder = shipped_folder()
    assert folder == Path(str(resources.files("mptsc.configs")))
    assert folder.is_dir() and (folder / "valve_sim.toml").is_file()


def test_a_bare_name_with_or_without_suffix_is_the_shipped_config(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # nothing of the source tree under the working directory
    expected = shipped_folder() / "valve_sim.toml"
    assert resolve_config("valve_sim") == expected
    assert resolve_config("valve_sim.toml") == expected
    assert shipped_file("bench_emulator") == shipped_folder() / "bench_emulator.toml"
    assert shipped_file("configs/valve_sim.toml") is None and shipped_file("nope") is None


def test_an_existing_file_wins_over_a_shipped_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "valve_sim.toml").write_text("[run]\nname = 'mine'\n", encoding="utf-8")
    assert resolve_config("valve_sim.toml") == Path("valve_sim.toml")  # the file, as given
    assert resolve_config(tmp_path / "valve_sim.toml") == tmp_path / "valve_sim.toml"
    assert resolve_config("valve_sim") == shipped_folder() / "valve_sim.toml"  # no file named valve_sim
    (tmp_path / "valve_pid.toml").mkdir()  # a folder of that name is no file
    assert resolve_config("valve_pid.toml") == shipped_folder() / "valve_pid.toml"


def test_an_unknown_name_is_an_error_naming_it_and_the_shipped_configs(tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"file not found: valve_simm\b") as err:
        resolve_config("valve_simm")
    for name in ("valve_sim", "bench_emulator", "hil_vcan", "mptsc config list"):
        assert name in str(err.value)
    with pytest.raises(ConfigError, match=r"file not found: configs/valve_sim\.toml .*name it without a folder"):
        resolve_config("configs/valve_sim.toml")  # a checkout's path from elsewhere: names the shipped one
    with pytest.raises(ConfigError, match=r"file not found: some/where\.toml$"):
        resolve_config("some/where.toml")
    with pytest.raises(ConfigError, match="empty"):
        resolve_config("")
    with pytest.raises(ConfigError, match=r"^--replay: file not found: x/y\.toml$"):  # the option, when given
        resolve_config("x/y.toml", what="--replay")


@pytest.mark.parametrize("value,bare", [("valve_sim", True), ("valve_sim.toml", True), ("a/b.toml", False),
                                        ("./valve_sim.toml", False), ("/abs.toml", False), ("..", False),
                                        ("", False)])
def test_bare_names(value: str, bare: bool) -> None:
    assert is_bare_name(value) is bare


def test_files_named_inside_a_shipped_config_resolve_beside_it(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    from tuning.search.config import load_config

    monkeypatch.chdir(tmp_path)
    cfg = load_config(resolve_config("valve_sim"))  # extends valve_base.toml, which names two files
    folder = shipped_folder()
    assert Path(cfg.model.source) == folder / "valve_models.toml"
    assert Path(cfg.plant.valve_config) == folder / "valve_4wrpeh6.toml"
    assert cfg.run.name == "valve_sim"


def test_a_config_anywhere_may_extend_a_shipped_one_and_a_file_beside_it_wins(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from tuning.search.config import load_config

    monkeypatch.chdir(tmp_path)
    mine = tmp_path / "sub" / "mine.toml"
    mine.parent.mkdir()
    mine.write_text('extends = "valve_sim.toml"\n\n[run]\nname = "mine"\n', encoding="utf-8")
    cfg = load_config(mine)
    assert cfg.run.name == "mine" and Path(cfg.model.source) == shipped_folder() / "valve_models.toml"
    # a file of that name beside the config is the parent, not the shipped one
    shutil.copyfile(REPO / "configs" / "linear_benchmark.toml", mine.parent / "valve_sim.toml")
    assert read_toml(mine)["plant"]["kind"] == "linear"
    # the default valve file of a valve plant that names none is the shipped one
    data = read_toml(resolve_config("valve_sim"))
    del data["plant"]["valve_config"]
    write_toml(data, tmp_path / "nv.toml")
    assert Path(load_config(tmp_path / "nv.toml").plant.valve_config) == shipped_folder() / "valve_4wrpeh6.toml"
    bare = tmp_path / "bare.toml"
    bare.write_text('extends = "nope.toml"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match="parent file not found"):
        read_toml(bare)


def test_configs_off_the_file_system_are_copied_with_their_siblings(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fresh_cache: None) -> None:
    from tuning.search.config import load_config

    archive = tmp_path / "pkg.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        for p in sorted((REPO / "configs").glob("*.toml")):
            zf.write(p, f"mptsc/configs/{p.name}")
    monkeypatch.setattr(shipped_configs.resources, "files",
                        lambda package: zipfile.Path(archive, "mptsc/configs/"))
    folder = shipped_folder()
    assert folder.is_dir() and not folder.is_relative_to(REPO)
    assert sorted(p.stem for p in folder.glob("*.toml")) == sorted(p.stem for p in (REPO / "configs").glob("*.toml"))
    cfg = load_config(resolve_config("valve_sim"))
    assert Path(cfg.model.source) == folder / "valve_models.toml"
    assert Path(cfg.plant.valve_config) == folder / "valve_4wrpeh6.toml"


def test_not_installed_is_an_error_saying_so(monkeypatch: pytest.MonkeyPatch, fresh_cache: None,
                                             tmp_path: Path) -> None:
    def missing(package: str):
        raise ModuleNotFoundError(package)

    monkeypatch.setattr(shipped_configs.resources, "files", missing)
    monkeypatch.setattr(shipped_configs, "__file__", str(tmp_path / "mptsc" / "shipped_configs.py"))
    with pytest.raises(ConfigError, match=r"shipped configs \(package mptsc\.configs\) are not installed"):
        shipped_folder()
    assert shipped_file("valve_sim") is None  # a config's own missing file stays its own error


def test_descriptions_are_one_line_from_the_leading_comment() -> None:
    assert describe("valve_sim").startswith("MPTSC on the simulated valve")
    assert describe("hil_vcan") == ("HIL tuning campaign on SocketCAN vcan (emulated benches), two benches on "
                                    "vcan0 and vcan1")
    assert describe("bench_emulator") == "The emulated test bench of `mptsc bench serve`"
    for name in shipped_names():
        text = describe(name)
        assert text and "\n" not in text and len(text) <= 100, name
    with pytest.raises(ConfigError, match="no shipped config"):
        describe("nope")
