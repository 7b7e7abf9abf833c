"""``mptsc front export RUN --optuna URL``: the archive as an Optuna study that reloads with the
same trials, params and values."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from mptsc.cli import main
from tests.tuning.tune_helpers import small_config
from tuning.front.run_reader import RunReader
from tuning.sim.metrics import OBJECTIVE_NAMES

optuna = pytest.importorskip("optuna")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    from tuning.search.driver import run_tune

    out = tmp_path_factory.mktemp("optuna") / "run"
    run_tune(small_config(**{"algorithm.pop_size": 6, "algorithm.n_gen": 2}), out)
    return out


def test_study_reloads_with_the_archive(run_dir, tmp_path, capsys):
    url = f"sqlite:///{tmp_path / 'study.db'}"
    assert main(["front", "export", str(run_dir), "--optuna", url, "--study", "tiny"]) == 0
    assert "12 trials" in capsys.readouterr().out
    archive = RunReader(run_dir).archive()
    study = optuna.load_study(study_name="tiny", storage=url)
    assert study.directions == [optuna.study.StudyDirection.MINIMIZE] * 3
    assert study.metric_names == list(OBJECTIVE_NAMES)
    trials = study.get_trials(deepcopy=False)
    assert [t.user_attrs["id"] for t in trials] == archive.ids
    assert all(t.state is optuna.trial.TrialState.COMPLETE for t in trials)
    np.testing.assert_array_equal([t.values for t in trials], archive.F)
    np.testing.assert_allclose([[t.params[n] for n in archive.var_names] for t in trials], archive.P, rtol=1e-12)
    for t, g in zip(trials, archive.G, strict=True):
        assert t.system_attrs["constraints"] == list(g)
        assert [t.user_attrs[f"g_{n}"] for n in archive.constraint_names] == list(g)
    # Optuna's own Pareto front is the archive's feasible front
    front = {archive.ids[i] for i in archive.front_indices()}
    feasible_best = {t.user_attrs["id"] for t in study.best_trials
                     if max(t.system_attrs["constraints"], default=0) <= 0}
    assert feasible_best == front
    # a second export into the same study name is refused, not merged
    assert main(["front", "export", str(run_dir), "--optuna", url, "--study", "tiny"]) == 1
    assert "already holds a study named 'tiny'" in capsys.readouterr().err


def test_penalised_evaluations_become_failed_trials(run_dir, tmp_path):
    from tuning.front.optuna_export import export_optuna

    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    con = sqlite3.connect(copy / "evaluations.sqlite")
    victim = con.execute("SELECT id FROM evaluations ORDER BY gen, idx LIMIT 1").fetchone()[0]
    con.execute("UPDATE evaluations SET status = 'CANDIDATE_FAULT' WHERE id = ?", (victim,))
    con.commit()
    con.close()
    study = export_optuna(RunReader(copy), f"sqlite:///{tmp_path / 's.db'}")
    first = study.trials[0]
    assert first.user_attrs["id"] == victim and first.user_attrs["status"] == "CANDIDATE_FAULT"
    assert first.state is optuna.trial.TrialState.FAIL and first.values is None
    assert all(t.state is optuna.trial.TrialState.COMPLETE for t in study.trials[1:])
