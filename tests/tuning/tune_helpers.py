"""Shared helpers of the tuning tests (tiny linear-benchmark jobs)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
LINEAR = REPO / "configs" / "linear_benchmark.toml"


def small_config(**overrides):
    from tuning.search.config import load_config

    base = {"parallel.backend": "serial", "algorithm.pop_size": 8, "algorithm.n_gen": 3,
            "parallel.chunk_size": 4, "robustness.enabled": False}
    base.update(overrides)
    return load_config(LINEAR, base)


def write_config(path: Path, **overrides) -> Path:
    """The linear benchmark config with dotted overrides, written as TOML."""
    from mptsc.config_io import read_toml, set_dotted, write_toml

    data = read_toml(LINEAR)
    for k, v in overrides.items():
        set_dotted(data, k, v)
    write_toml(data, path)
    return path


def env() -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(REPO) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    e["OPENBLAS_NUM_THREADS"] = "1"
    return e


def mptsc(*args, extra_env=None, **kw) -> subprocess.CompletedProcess:
    e = env()
    e.update(extra_env or {})
    return subprocess.run([sys.executable, "-m", "mptsc", *map(str, args)], cwd=REPO, env=e,
                          capture_output=True, text=True, **kw)


def front_of(run_dir: Path):
    from tuning.search.front_csv import read_front_csv

    return read_front_csv(Path(run_dir) / "front.csv")


def rows_of(run_dir: Path):
    import sqlite3

    con = sqlite3.connect(Path(run_dir) / "evaluations.sqlite")
    rows = con.execute("SELECT id, x, f_rise_time_s, f_settling_time_s, f_overshoot_pct, status "
                       "FROM evaluations ORDER BY id").fetchall()
    con.close()
    return rows
