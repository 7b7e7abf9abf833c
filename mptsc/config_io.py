"""The one config loader and writer of the project (TOML files, pydantic schemas).

* :class:`StrictModel` - the base of every config schema: unknown keys and NaN/inf are errors,
  defaults are validated too.
* :func:`read_toml` - a TOML file as a dict, with ``extends`` inheritance resolved:
  ``extends = "base.toml"`` (relative to the file that says it) names a parent; the child's
  tables merge into the parent's key by key, any other value (scalars, arrays, arrays of tables)
  replaces the parent's. Chains are allowed; a cycle or a missing parent is a
  :class:`~mptsc.errors.ConfigError` naming the chain. A relative file name *inside* a config
  (e.g. a model file) resolves against the folders of the chain (:func:`config_folders`), the
  loaded file's first, then its parents', then the working directory. A bare file name found
  nowhere there (and an ``extends`` parent not beside the file) is the shipped config of that
  name (:mod:`mptsc.shipped_configs`), so a config anywhere can say ``extends = "valve_sim.toml"``.
* :func:`validate` / :func:`load_toml` - a dict or file validated against a schema; every error
  is reported with its dotted field path in one format (``a.b: msg; c: msg``), prefixed with the
  table the schema covers.
* :func:`write_toml` - the one TOML writer (tomli-w): configs, resolved configs, parameter files.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import tomli_w
from pydantic import BaseModel, ConfigDict, ValidationError

from mptsc.errors import ConfigError
from mptsc.shipped_configs import shipped_file

__all__ = [
    "EXTENDS",
    "StrictModel", "config_folders", "load_toml", "merge_tables", "parse_value", "read_toml", "reject_non_finite",
    "resolve_path", "set_dotted", "validate", "write_toml",
]

M = TypeVar("M", bound=BaseModel)

#: the key that names a config's parent file
EXTENDS = "extends"


class StrictModel(BaseModel):
    """Base of every config schema: unknown keys, NaN and inf are validation errors."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True)


def merge_tables(base: Mapping[str, Any], child: Mapping[str, Any]) -> dict[str, Any]:
    """*child* over *base*: tables (dicts) merge recursively, every other value replaces."""
    out = dict(base)
    for key, value in child.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge_tables(out[key], value)
        else:
            out[key] = value
    return out


def _parse_file(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a UTF-8 text file: {exc}") from None


def read_toml(path: str | Path, *, what: str = "config") -> dict[str, Any]:
    """The TOML file at *path* as a dict, ``extends`` resolved (see module doc).

    Raises:
        ConfigError: missing file or parent, bad TOML, an ``extends`` cycle (names the chain).
    """
    return _read_chain(path, what)[0]


def config_folders(path: str | Path) -> list[Path]:
    """The folders of *path*'s ``extends`` chain, the file's own first (where relative file
    names inside the configs are looked up, :func:`resolve_path`)."""
    folders: list[Path] = []
    for p in _read_chain(path, "config")[1]:
        if p.parent not in folders:
            folders.append(p.parent)
    return folders


def _read_chain(path: str | Path, what: str) -> tuple[dict[str, Any], list[Path]]:
    chain: list[Path] = []
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{what}: file not found: {p}")
    layers: list[dict[str, Any]] = []
    while True:
        resolved = p.resolve()
        if resolved in chain:
            names = " -> ".join(str(c) for c in [*chain, resolved])
            raise ConfigError(f"{EXTENDS}: cycle in the config chain {names}")
        chain.append(resolved)
        data = _parse_file(p)
        parent = data.pop(EXTENDS, None)
        layers.append(data)
        if parent is None:
            break
        if not isinstance(parent, str) or not parent:
            raise ConfigError(f"{p}: {EXTENDS}: expected a file name, got {parent!r}")
        nxt = Path(parent)
        if not nxt.is_absolute():
            nxt = p.parent / nxt
        if not nxt.is_file():
            nxt = shipped_file(parent) or nxt  # a bare name: the shipped config of that name
        if not nxt.is_file():
            names = " -> ".join(str(c) for c in chain)
            raise ConfigError(f"{p}: {EXTENDS}: parent file not found: {nxt} (chain {names})")
        p = nxt
    merged: dict[str, Any] = {}
    for layer in reversed(layers):
        merged = merge_tables(merged, layer)
    return merged, chain


def reject_non_finite(value: object, where: str = "") -> None:
    """Raise :class:`ConfigError` naming the first NaN/inf float in nested dicts/lists."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where or 'config'}: must be finite, got {value}")
    if isinstance(value, Mapping):
        for k, v in value.items():
            reject_non_finite(v, f"{where}.{k}" if where else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            reject_non_finite(v, f"{where}.{i}")


_PATH_FIRST = re.compile(r"^[A-Za-z_][\w.\[\]-]*: ")


def format_validation_error(exc: ValidationError, prefix: str = "") -> str:
    """Every error of *exc* as ``dotted.path: message``, joined by ``; `` (one format for all
    schemas). Messages of model validators that already start with a path are kept as they are."""
    parts = []
    pre = f"{prefix}." if prefix else ""
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"] if not str(p).startswith("function-"))
        msg = str(err["msg"]).removeprefix("Value error, ")
        if _PATH_FIRST.match(msg):
            parts.append(f"{pre}{msg}")
        elif loc:
            parts.append(f"{pre}{loc}: {msg}")
        else:
            parts.append(f"{prefix}: {msg}" if prefix else msg)
    return "; ".join(parts)


def validate(data: Mapping[str, Any], model: type[M], *, prefix: str = "") -> M:
    """*data* validated against *model*; raises :class:`ConfigError` naming every bad field
    (dotted paths, under *prefix* - the table *data* came from)."""
    reject_non_finite(dict(data), prefix)
    try:
        return model.model_validate(dict(data))
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, prefix)) from None


def load_toml(path: str | Path, model: type[M], *, table: str | None = None, what: str = "config") -> M:
    """The file at *path* (``extends`` resolved) validated against *model*; with *table*, only
    that top-level table of the file. Errors name the file and the field."""
    data = read_toml(path, what=what)
    if table is not None:
        if table not in data:
            raise ConfigError(f"{path}: [{table}] missing")
        data = data[table]
    try:
        return validate(data, model, prefix=table or "")
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def resolve_path(value: str, base: Path | Sequence[Path] | None) -> Path:
    """A path from a config: absolute, else relative to the first folder of *base* (the
    config's folder, or its chain's folders, :func:`config_folders`) where it exists, else
    relative to the working directory if it exists there, else - a bare name - the shipped
    config of that name (:func:`mptsc.shipped_configs.shipped_file`), else the path relative to the
    working directory (the caller reports it missing)."""
    p = Path(value)
    if p.is_absolute():
        return p
    folders = [] if base is None else [Path(base)] if isinstance(base, (str, Path)) else list(base)
    for folder in folders:
        if (folder / p).exists():
            return folder / p
    if p.exists():
        return p
    return shipped_file(value) or p


def set_dotted(data: dict[str, Any], key: str, value: object) -> None:
    """Set ``a.b.c = value`` in nested dicts (tables created as needed)."""
    parts = key.split(".")
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{key}: not a table")
    node[parts[-1]] = value


def parse_value(text: str) -> object:
    """A command-line value: a TOML scalar (number, bool, quoted string) or a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _drop_none(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) for v in value]
    return value


def write_toml(data: Mapping[str, Any], path: str | Path | None = None, *, header: str = "") -> str:
    """*data* (nested dicts; ``None`` values dropped) as TOML text, written to *path* if given.
    *header*: comment lines put first (each prefixed with ``# ``)."""
    text = tomli_w.dumps(_drop_none(dict(data)))
    if header:
        text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + "\n" + text
    if path is not None:
        Path(path).write_text(text, encoding="utf-8")
    return text
