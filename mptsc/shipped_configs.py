"""The configs shipped with the package, and how a config argument names a file or one of them.

The source tree's top-level ``configs/`` folder is installed as the package ``mptsc.configs``
(``pyproject.toml``: ``package-dir``), so a wheel installed anywhere has the default jobs and every
file they name (``extends`` parents, valve and model files: siblings in the same folder). They are
read through :mod:`importlib.resources`; nothing here points into a source checkout.

The rule for a config argument (:func:`resolve_config`; the CLI's CONFIG arguments and defaults):

1. a value that names an existing file (absolute, or relative to the working directory) is that
   file, as always;
2. otherwise a *bare name* - no folder part, with or without ``.toml`` (``valve_sim``,
   ``valve_sim.toml``) - is the shipped config of that name;
3. anything else is a :class:`~mptsc.errors.ConfigError` naming the value and listing the
   shipped configs.

The same rule holds for a file named inside a config (``extends``, ``model.source``,
``plant.valve_config`` ...; :mod:`mptsc.config_io`): after the folders of the config's chain and
the working directory, a bare name is looked up among the shipped configs.

* :func:`shipped_folder` - the folder of the shipped configs as a real path.
* :func:`shipped_names` - their names (file names without ``.toml``), sorted.
* :func:`shipped_file` - the shipped file of a bare name, or ``None``.
* :func:`describe` - a config's one-line description (from its leading comment).
* :func:`resolve_config` - a config argument as a file path (the rule above).
"""

from __future__ import annotations

import atexit
import functools
import os
import shutil
import tempfile
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from mptsc.errors import ConfigError

__all__ = ["PACKAGE", "describe", "is_bare_name", "resolve_config", "shipped_file", "shipped_folder",
           "shipped_names"]

#: the package whose data files are the shipped configs (the source tree's ``configs/``)
PACKAGE = "mptsc.configs"
_SUFFIX = ".toml"
#: longest description :func:`describe` returns (cut at a word, then `` ...``)
_DESCRIPTION_CHARS = 100


@functools.lru_cache(maxsize=1)
def shipped_folder() -> Path:
    """The folder of the shipped configs, a real path (files in it name their siblings).

    An installed package on the file system (a wheel, an editable install) is used in place; a
    package that is not (e.g. imported from a zip file) is copied once into a temporary folder,
    removed at exit. A source checkout run without installing (``PYTHONPATH``) uses its
    ``configs/`` folder.

    Raises:
        ConfigError: the package ``mptsc.configs`` is not installed and there is no source checkout.
    """
    try:
        root = resources.files(PACKAGE)
    except ModuleNotFoundError:
        checkout = Path(__file__).resolve().parents[1]
        if (checkout / "pyproject.toml").is_file() and (checkout / "configs" / "__init__.py").is_file():
            return checkout / "configs"
        raise ConfigError(f"the shipped configs (package {PACKAGE}) are not installed: reinstall mptsc "
                          "(pip install ., or pip install -e . in a source checkout)") from None
    if isinstance(root, Path):
        return root
    return _copied(root)


def _copied(root: Traversable) -> Path:
    """The ``.toml`` files of *root* copied into a new temporary folder (removed at exit)."""
    folder = Path(tempfile.mkdtemp(prefix="mptsc-configs-"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    for entry in root.iterdir():
        if entry.is_file() and entry.name.endswith(_SUFFIX):
            with resources.as_file(entry) as real:
                shutil.copyfile(real, folder / entry.name)
    return folder


def shipped_names() -> list[str]:
    """The names of the shipped configs (file names without ``.toml``), sorted."""
    return sorted(p.name.removesuffix(_SUFFIX) for p in shipped_folder().glob(f"*{_SUFFIX}") if p.is_file())


def is_bare_name(value: str | os.PathLike[str]) -> bool:
    """True if *value* is a file name without any folder part (``valve_sim``, ``valve_sim.toml``)."""
    text = os.fspath(value)
    return text not in ("", ".", "..") and Path(text).name == text


def shipped_file(name: str | os.PathLike[str]) -> Path | None:
    """The shipped config that the bare name *name* (with or without ``.toml``) names, else ``None``
    (also for a value with a folder part, and when the shipped configs are not installed)."""
    if not is_bare_name(name):
        return None
    text = os.fspath(name)
    try:
        folder = shipped_folder()
    except ConfigError:  # not installed: no shipped config names anything
        return None
    path = folder / (text if text.endswith(_SUFFIX) else text + _SUFFIX)
    return path if path.is_file() else None


def describe(name: str) -> str:
    """The one-line description of the shipped config *name*: the first clause of its leading
    comment (up to the first ``. ``, ``: `` or ``; `` outside brackets, at least 20 characters),
    at most 100 characters; empty if the file starts with no comment.

    Raises:
        ConfigError: *name* is not a shipped config.
    """
    path = shipped_file(name)
    if path is None:
        raise ConfigError(_unknown(name))
    lines: list[str] = []
    for line in path.read_text(encoding="utf-8").splitlines():
        text = line.strip()
        if not text.startswith("#"):
            break
        text = text.lstrip("#").strip()
        if not text:
            if lines:  # the first paragraph only
                break
            continue
        lines.append(text)
    return _first_clause(" ".join(lines))


def _first_clause(text: str) -> str:
    depth = 0
    for i, ch in enumerate(text):
        if ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth = max(depth - 1, 0)
        elif ch in ".:;" and depth == 0 and i >= 20 and (i + 1 == len(text) or text[i + 1] == " "):
            text = text[:i]
            break
    text = text.rstrip(".")
    if len(text) > _DESCRIPTION_CHARS:
        cut = text[: _DESCRIPTION_CHARS - 4]
        text = (cut.rsplit(" ", 1)[0] if " " in cut else cut) + " ..."
    return text


def _unknown(value: str | os.PathLike[str], what: str = "config") -> str:
    names = ", ".join(shipped_names())
    return (f"{what}: file not found: {os.fspath(value)}, and no shipped config has that name (shipped: {names}; "
            "mptsc config list describes them)")


def resolve_config(value: str | os.PathLike[str], *, what: str = "config") -> Path:
    """The config file that the argument *value* names (the module's rule): an existing file as
    given, else the shipped config of a bare name. *what* starts an error message (the option,
    e.g. ``--replay``).

    Raises:
        ConfigError: neither; the message names *value* and lists the shipped configs (for a path
            whose file name is a shipped config's, it names that config).
    """
    text = os.fspath(value)
    if not text:
        raise ConfigError(f"{what}: empty name (a config file, or a shipped config: mptsc config list)")
    path = Path(text)
    if path.is_file():
        return path
    shipped = shipped_file(text)
    if shipped is not None:
        return shipped
    if not is_bare_name(text):
        hint = shipped_file(path.name)
        if hint is not None:
            raise ConfigError(f"{what}: file not found: {text} (the shipped config of that file name is "
                              f"{path.name.removesuffix(_SUFFIX)}: name it without a folder)")
        raise ConfigError(f"{what}: file not found: {text}")
    raise ConfigError(_unknown(text, what))

