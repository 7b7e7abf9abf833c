"""What a wheel holds: ``pyproject.toml`` lists its packages (``mptsc.configs`` is the top-level
``configs/`` folder, which ``packages.find`` cannot map), so every package of the tree must be on
that list, and the shipped configs must be package data. (``tests/floors/run_floors.sh`` installs a
real wheel and runs the default job from an empty folder.)"""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mptsc", "plant_models", "tuning", "hil")


def _setuptools() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]


def test_every_package_of_the_tree_is_listed() -> None:
    found = {".".join(p.parent.relative_to(ROOT).parts) for pkg in PACKAGES for p in (ROOT / pkg).rglob("__init__.py")}
    listed = set(_setuptools()["packages"])
    assert listed - {"mptsc.configs"} == found, (f"not listed in pyproject.toml: {sorted(found - listed)}; "
                                                 f"listed but absent: {sorted(listed - found - {'mptsc.configs'})}")


def test_the_configs_folder_is_the_package_data_of_mptsc_configs() -> None:
    tool = _setuptools()
    assert "mptsc.configs" in tool["packages"]
    assert tool["package-dir"] == {"mptsc.configs": "configs"}
    assert tool["package-data"]["mptsc.configs"] == ["*.toml"]
    # a regular package: setuptools' editable finder cannot map a remapped namespace package
    assert (ROOT / "configs" / "__init__.py").is_file()
    assert tool["package-data"]["hil.protocol"] == ["*.dbc", "*.md"]
