"""The ask/tell driver: determinism, the archive front, hypervolume, seeds, resume after SIGKILL
(held at a chosen point by a test-side callback, or killed at an arbitrary moment)."""

from __future__ import annotations

import os
import pathlib
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.tuning.tune_helpers import (
    REPO,
    env,
    front_of,
    rows_of,
    small_config,
    write_config,
)
from tuning.pareto import archive_front, hypervolume, non_dominated
from tuning.search.callback import Callback
from tuning.search.driver import run_tune


def _front_key(run_dir):
    ids, cols = front_of(run_dir)
    return sorted(ids), {k: np.sort(v) for k, v in cols.items()}


def test_same_seed_same_front_any_chunk_size(tmp_path):
    a = run_tune(small_config(), tmp_path / "a", finalize=False)
    b = run_tune(small_config(**{"parallel.chunk_size": 3}), tmp_path / "b", finalize=False)
    c = run_tune(small_config(**{"parallel.chunk_size": 8}), tmp_path / "c", finalize=False)
    ka, kb, kc = _front_key(a.out), _front_key(b.out), _front_key(c.out)
    assert ka[0] == kb[0] == kc[0] and len(ka[0]) > 0
    for k in ka[1]:
        assert np.array_equal(ka[1][k], kb[1][k]) and np.array_equal(ka[1][k], kc[1][k])
    assert rows_of(a.out) == [r for r in rows_of(b.out)]
    d = run_tune(small_config(**{"algorithm.seed": 2}), tmp_path / "d", finalize=False)
    assert [r[1] for r in rows_of(d.out)] != [r[1] for r in rows_of(a.out)]


def test_front_csv_is_the_archive_front_and_hv_never_decreases(tmp_path):
    s = run_tune(small_config(**{"algorithm.n_gen": 4}), tmp_path / "r", finalize=True)
    ids, cols = front_of(s.out)
    F = np.column_stack([cols["rise_time_s"], cols["settling_time_s"], cols["overshoot_pct"]])
    assert len(non_dominated(F)) == len(F)  # mutually non-dominated
    con = sqlite3.connect(s.out / "evaluations.sqlite")
    rows = con.execute("SELECT id, f_rise_time_s, f_settling_time_s, f_overshoot_pct, g_overshoot_pct, g_sse "
                       "FROM evaluations").fetchall()
    hv = [r[0] for r in con.execute("SELECT hv FROM generations ORDER BY gen")]
    ref = con.execute("SELECT value FROM meta WHERE key='reference_point'").fetchone()
    con.close()
    all_F = np.array([r[1:4] for r in rows])
    all_G = np.array([r[4:6] for r in rows])
    expect = sorted(rows[i][0] for i in archive_front(all_F, all_G))
    assert sorted(ids) == expect
    assert all(b >= a - 1e-12 for a, b in zip(hv, hv[1:], strict=False)) and len(hv) == 4
    assert s.hypervolume == pytest.approx(hypervolume(F, np.array(eval(ref[0]))))
    for name in ("pareto.png", "convergence.png", "summary.json"):
        assert (s.out / name).is_file()
    trace = np.load(s.out / "traces" / f"{ids[0]}.npz", allow_pickle=False)
    assert trace["x_0"].shape == trace["u_0"].shape


def test_seed_params_enter_the_first_population(tmp_path):
    seed = tmp_path / "seed.toml"
    seed.write_text("[params]\nq11 = 12.5\nq22 = 0.7\nzeta = 3.0\nlambda = 0.9\nt_p = 2.5\n")
    s = run_tune(small_config(), tmp_path / "r", seed_params=str(seed), finalize=False)
    con = sqlite3.connect(s.out / "evaluations.sqlite")
    row = con.execute("SELECT q11, q22, zeta, lambda, t_p FROM evaluations WHERE id='g0-i0'").fetchone()
    con.close()
    assert row == pytest.approx((12.5, 0.7, 3.0, 0.9, 2.5))
    bad = tmp_path / "bad.toml"
    bad.write_text("[params]\nq11 = 1e6\nq22 = 0.7\nzeta = 3.0\nlambda = 0.9\nt_p = 2.5\n")
    with pytest.raises(ValueError, match="params.q11"):
        run_tune(small_config(), tmp_path / "r2", seed_params=str(bad), finalize=False)
    assert not (tmp_path / "r2").exists()


class Hold(Callback):
    """Test-side callback: at *point* ``"chunk:G"`` (after the first committed chunk of
    generation G) or ``"gen:G"`` (after generation G is told and recorded) write *flag* and
    sleep, so the test can SIGKILL the process exactly there."""

    def __init__(self, point: str, flag: str) -> None:
        super().__init__()
        self.point, self.flag = point, flag

    def _hold(self, here: str) -> None:
        if here == self.point:
            pathlib.Path(self.flag).write_text(here)
            time.sleep(120)

    def on_chunk(self, gen, ids, result):
        self._hold(f"chunk:{gen}")

    def on_generation(self, gen, n_evals, hypervolume, front_size):
        self._hold(f"gen:{gen}")


#: a job in a Python process through tuning.tune (resumed if its directory exists), optionally
#: held by :class:`Hold`: no environment variable reaches the library
TUNE_SCRIPT = """
import pathlib, sys
import tuning
from tests.tuning.search.test_driver import Hold
cfg, out, point, flag = sys.argv[1:5]
hold = Hold(point, flag) if point else None
tuning.tune(cfg, out, resume=pathlib.Path(out).exists(), callback=hold)
"""


def _start(cfg_path, out, hold=None, hold_file=None):
    return subprocess.Popen([sys.executable, "-c", TUNE_SCRIPT, str(cfg_path), str(out), hold or "",
                             str(hold_file or "")],
                            cwd=REPO, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
@pytest.mark.parametrize("hold", ["chunk:1", "gen:1", "chunk:0"])
def test_sigkill_and_resume_gives_the_same_front(tmp_path, hold):
    overrides = {"algorithm.pop_size": 8, "algorithm.n_gen": 4, "parallel.chunk_size": 3,
                 "parallel.backend": "serial", "robustness.enabled": False}
    cfg = write_config(tmp_path / "c.toml", **overrides)
    ref = _start(cfg, tmp_path / "ref")
    assert ref.wait(timeout=300) == 0, ref.stderr.read()
    flag = tmp_path / "held"
    out = tmp_path / "killed"
    proc = _start(cfg, out, hold, flag)
    deadline = time.time() + 120
    while not flag.exists():
        assert proc.poll() is None, proc.stderr.read()
        assert time.time() < deadline
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    n_before = len(rows_of(out))
    resumed = _start(cfg, out)
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read()
    assert _front_key(out)[0] == _front_key(tmp_path / "ref")[0]
    rows_ref, rows_res = rows_of(tmp_path / "ref"), rows_of(out)
    assert rows_res == rows_ref  # every evaluation once, none lost, same values
    assert n_before < len(rows_res)


@pytest.mark.slow
@pytest.mark.parametrize("delay", [1.3, 2.1])
def test_sigkill_at_an_arbitrary_moment_and_resume(tmp_path, delay):
    overrides = {"algorithm.pop_size": 8, "algorithm.n_gen": 6, "parallel.chunk_size": 2,
                 "parallel.backend": "serial", "robustness.enabled": False}
    cfg = write_config(tmp_path / "c.toml", **overrides)
    ref = _start(cfg, tmp_path / "ref")
    assert ref.wait(timeout=300) == 0, ref.stderr.read()
    out = tmp_path / "killed"
    proc = _start(cfg, out)
    time.sleep(delay)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    for _ in range(3):  # resume until done (the first resume may itself have nothing left to do)
        resumed = _start(cfg, out) if out.exists() else _start(cfg, out)
        assert resumed.wait(timeout=300) == 0, resumed.stderr.read()
        if (out / "summary.json").exists():
            break
    assert rows_of(out) == rows_of(tmp_path / "ref")
    assert _front_key(out)[0] == _front_key(tmp_path / "ref")[0]


def test_pymoo_minimize_works_on_the_tuning_problem():
    """TuningProblem is a vectorised pymoo problem: minimize() returns a front without the driver."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize

    from tuning.search.problem import TuningProblem

    cfg = small_config()
    res = minimize(TuningProblem(cfg), NSGA2(pop_size=6), ("n_gen", 2), seed=1, verbose=False)
    again = minimize(TuningProblem(cfg), NSGA2(pop_size=6), ("n_gen", 2), seed=1, verbose=False)
    assert res.F.ndim == 2 and res.F.shape[1] == 3 and len(res.F) >= 1
    np.testing.assert_array_equal(res.F, again.F)  # seeded and reproducible
    assert np.all(np.isfinite(res.F)) and np.all(res.G <= 0)  # pymoo's result is the feasible front
