"""The parameter file: one picked candidate (``[params]``, ``[provenance]``), the hand-over
format between ``mptsc front pick`` and ``tune --seed-params``, ``simulate --params``,
``front verify`` and ``export``. One reader, one writer (:func:`mptsc.config_io.write_toml`).

A seed file may also hold several candidates as ``[[params]]`` (:func:`read_params_tables`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from mptsc.config_io import read_toml, write_toml
from mptsc.errors import ConfigError

__all__ = ["params_file_text", "read_params_file", "read_params_tables"]


def read_params_tables(path: str | Path) -> list[dict[str, float]]:
    """Every ``[params]`` table (one) or ``[[params]]`` entry of a parameter file.

    Raises:
        ConfigError: missing file, bad TOML, no ``[params]``, a non-numeric value (named).
    """
    p = Path(path)
    data = read_toml(p, what="params")
    raw = data.get("params")
    if raw is None:
        raise ConfigError(f"params: {p} has no [params] table")
    tables = raw if isinstance(raw, list) else [raw]
    if not all(isinstance(t, dict) for t in tables):
        raise ConfigError(f"params: {p} has no [params] table")
    out = []
    for t in tables:
        row = {}
        for k, v in t.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{p}: params.{k}: expected a number, got {v!r}")
            row[k] = float(v)
        out.append(row)
    return out


def read_params_file(path: str | Path) -> tuple[dict[str, float], dict[str, object]]:
    """(params, provenance) of a file with one ``[params]`` table (as :func:`params_file_text`
    writes it)."""
    tables = read_params_tables(path)
    if len(tables) != 1:
        raise ConfigError(f"params: {path} holds {len(tables)} candidates, expected one [params] table")
    return tables[0], dict(read_toml(path, what="params").get("provenance", {}))


def params_file_text(params: Mapping[str, float], provenance: Mapping[str, object], header: str = "") -> str:
    """The text of a parameter file: ``[params]`` then ``[provenance]``."""
    return write_toml({"params": {k: float(v) for k, v in params.items()}, "provenance": dict(provenance)},
                      header=header)
