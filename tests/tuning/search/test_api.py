"""The Python API: ``tuning.tune`` is what ``mptsc tune`` runs, its TuneResult is the archive,
a callback stops a run resumably, ``tuning.simulate`` is what ``mptsc simulate`` runs, and no
test hook is left in the library."""

from __future__ import annotations

import csv
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tuning
from tests.tuning.tune_helpers import (
    LINEAR,
    REPO,
    env,
    front_of,
    mptsc,
    rows_of,
    write_config,
)
from tuning.pareto import archive_front
from tuning.search.callback import Callback
from tuning.search.config import load_config

SMALL = {"algorithm.pop_size": 8, "algorithm.n_gen": 4, "parallel.chunk_size": 3,
         "parallel.backend": "serial", "robustness.enabled": False}


def _archive(run_dir):
    con = sqlite3.connect(run_dir / "evaluations.sqlite")
    rows = con.execute("SELECT id, q11, q22, zeta, lambda, t_p, f_rise_time_s, f_settling_time_s, "
                       "f_overshoot_pct, g_overshoot_pct, g_sse, status FROM evaluations ORDER BY gen, idx").fetchall()
    con.close()
    return rows


def test_tune_and_the_cli_give_the_same_archive_and_the_result_is_the_archive(tmp_path):
    cfg = write_config(tmp_path / "c.toml", **SMALL)
    r = mptsc("tune", cfg, "--out", tmp_path / "cli", "--quiet")
    assert r.returncode == 0, r.stderr
    res = tuning.tune(cfg, tmp_path / "py")
    assert rows_of(tmp_path / "py") == rows_of(tmp_path / "cli")
    assert sorted(front_of(tmp_path / "py")[0]) == sorted(front_of(tmp_path / "cli")[0])
    assert (tmp_path / "py" / "summary.json").is_file() and res.stopped is None
    # every archived evaluation, in archive order (not only the front as pymoo's Result.X)
    rows = _archive(tmp_path / "py")
    assert len(rows) == 4 * 8 and res.ids == [row[0] for row in rows]
    np.testing.assert_array_equal(res.X, np.array([row[1:6] for row in rows]))
    np.testing.assert_array_equal(res.F, np.array([row[6:9] for row in rows]))
    np.testing.assert_array_equal(res.G, np.array([row[9:11] for row in rows]))
    assert res.statuses == [row[11] for row in rows]
    assert res.var_names == ("q11", "q22", "zeta", "lambda", "t_p")
    np.testing.assert_array_equal(res.front, archive_front(res.F, res.G))
    assert sorted(res.ids[i] for i in res.front) == sorted(front_of(tmp_path / "py")[0])
    assert res.knee in set(res.front.tolist()) and res.ids[res.knee] == res.summary.knee["id"]
    assert res.run_dir == tmp_path / "py" and res.summary.n_evals == len(rows)
    assert res.params(res.knee)["q11"] == res.X[res.knee, 0]
    reader = tuning.open_run(res.run_dir)
    assert reader.archive().ids == res.ids


def test_out_defaults_to_runs_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = load_config(LINEAR, {**SMALL, "algorithm.n_gen": 1})
    res = tuning.tune(cfg)
    assert res.run_dir == Path("runs") / cfg.run.name
    assert (tmp_path / "runs" / cfg.run.name / "evaluations.sqlite").is_file() and len(res.ids) == 8


class StopAfter(Callback):
    """Stops after *n* generations (on_generation) or after the first chunk of generation *n*."""

    def __init__(self, n: int, where: str) -> None:
        super().__init__()
        self.n, self.where, self.calls = n, where, []

    def on_chunk(self, gen, ids, result):
        self.calls.append(("chunk", gen, tuple(ids), result.F.shape))
        if self.where == "chunk" and gen == self.n:
            self.stop()

    def on_generation(self, gen, n_evals, hypervolume, front_size):
        self.calls.append(("gen", gen, n_evals, front_size))
        return self.where == "generation" and gen + 1 == self.n


@pytest.mark.parametrize("where", ["generation", "chunk"])
def test_a_callback_stops_the_run_resumably_and_it_ends_like_an_uninterrupted_one(tmp_path, where):
    cfg = write_config(tmp_path / "c.toml", **SMALL)
    ref = tuning.tune(cfg, tmp_path / "ref")
    cb = StopAfter(2, where)
    stopped = tuning.tune(cfg, tmp_path / "run", callback=cb)
    if where == "generation":  # after generation 2 (gen index 1): two generations archived
        assert stopped.stopped == {"generation": 1, "after": "generation"}
        assert len(stopped.ids) == 2 * 8
        assert [c[1:3] for c in cb.calls if c[0] == "gen"] == [(0, 8), (1, 16)]
    else:  # after the first chunk (3 candidates) of generation index 2
        assert stopped.stopped == {"generation": 2, "after": "chunk"}
        assert len(stopped.ids) == 2 * 8 + 3
        assert cb.calls[-1][:2] == ("chunk", 2) and cb.calls[-1][3] == (3, 3)
    chunks = [c for c in cb.calls if c[0] == "chunk"]
    assert [i for c in chunks for i in c[2]] == stopped.ids  # every committed chunk was reported
    assert not (tmp_path / "run" / "summary.json").exists()  # not finalised: resumable
    with pytest.raises(tuning.errors.RunDirError, match="--resume"):
        tuning.tune(cfg, tmp_path / "run")
    done = tuning.tune(cfg, tmp_path / "run", resume=True)
    assert done.stopped is None and (tmp_path / "run" / "summary.json").is_file()
    assert rows_of(tmp_path / "run") == rows_of(tmp_path / "ref")
    assert done.ids == ref.ids and np.array_equal(done.F, ref.F) and np.array_equal(done.front, ref.front)
    assert done.summary.extra["replay"]["evaluations"] == len(stopped.ids)


def test_simulate_gives_the_metrics_and_files_of_the_cli(tmp_path):
    r = mptsc("simulate", LINEAR, "--out", tmp_path / "cli")
    assert r.returncode == 0, r.stderr
    res = tuning.simulate(LINEAR, out=tmp_path / "py")
    assert (tmp_path / "py" / "metrics.csv").read_bytes() == (tmp_path / "cli" / "metrics.csv").read_bytes()
    files = sorted(p.name for p in (tmp_path / "cli").iterdir())
    assert files == sorted(p.name for p in (tmp_path / "py").iterdir()) and len(files) > 1
    for name in files:
        if name.endswith(".npz"):
            a, b = np.load(tmp_path / "cli" / name), np.load(tmp_path / "py" / name)
            assert sorted(a.files) == sorted(b.files)
            for k in a.files:
                np.testing.assert_array_equal(a[k], b[k])
    with open(tmp_path / "cli" / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [row["scenario"] for row in rows] == res.scenarios
    assert [row["status"] for row in rows] == res.statuses
    for row, mine in zip(rows, res.rows(), strict=True):
        for key in ("rise_time_s", "settling_time_s", "overshoot_pct"):
            assert float(row[key]) == pytest.approx(mine[key], rel=1e-8)
    # params as a dict give what the same values in a file give; nothing written with out=None
    again = tuning.simulate(LINEAR, dict(res.params), out=None)
    np.testing.assert_array_equal(again.metrics, res.metrics)
    with pytest.raises(ValueError, match="params.nope"):
        tuning.simulate(LINEAR, {**res.params, "nope": 1.0}, out=None)


def test_no_environment_variable_test_hook_is_left():
    names = ["MPTSC_" + "TEST_HOLD", "MPTSC_" + "CRASH_FLAG"]
    r = subprocess.run(["git", "grep", "--untracked", "-n", "-I", "-e", names[0], "-e", names[1], "--", "."], cwd=REPO,
                       capture_output=True, text=True)
    assert r.returncode == 1 and r.stdout == "", r.stdout  # git grep: 1 = no match


def test_import_tuning_stays_light():
    code = ("import sys, tuning; heavy = [m for m in ('numpy', 'pymoo', 'ray', 'numba', 'tuning.search') "
            "if m in sys.modules]; print(heavy); assert callable(tuning.tune) and callable(tuning.open_run) "
            "and callable(tuning.simulate) and 'tune' in tuning.__all__")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env(), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
