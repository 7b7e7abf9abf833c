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


def tiny_valve_config(tmp_path: Path, n_gen: int, name: str = "valve_mpc") -> Path:
    """``configs/<name>.toml`` (a valve config extending valve_base.toml) on a tiny budget
    (4 x *n_gen*, serial) and 20 ms steps, no robustness check, written into *tmp_path*."""
    from mptsc.config_io import read_toml, write_toml

    data = read_toml(REPO / "configs" / f"{name}.toml")
    for sc in data["scenarios"]["train"] + data["scenarios"]["validation"]:
        sc["duration_s"] = 0.02  # 200 samples
    data["algorithm"].update(pop_size=4, n_gen=n_gen)
    data["parallel"].update(backend="serial", chunk_size=4)
    data["robustness"]["enabled"] = False
    data["model"]["source"] = str(REPO / "configs" / data["model"]["source"])
    data["plant"]["valve_config"] = str(REPO / "configs" / data["plant"]["valve_config"])
    data.pop("extends", None)
    path = tmp_path / f"{name}_{n_gen}.toml"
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
