"""Resume by replay: the archive rebuilds the algorithm bit for bit; nothing in a run directory is
unpickled or executed; tampering and version changes are detected (tuning.search.replay)."""

from __future__ import annotations

import json
import pickle
import shutil
import sqlite3
import warnings

import numpy as np
import pytest

from mptsc.cli import main
from tests.tuning.tune_helpers import rows_of, small_config, write_config
from tuning.errors import ReplayMismatch, ReplayVersionWarning, RunDirError
from tuning.search.config import config_sha256
from tuning.search.driver import run_tune
from tuning.search.parallel import SerialEvaluator
from tuning.search.replay import current_versions, version_changes
from tuning.search.store import Store

N_GEN = 3


def _cli_resume(tmp_path, run, capsys):
    """``mptsc tune CONFIG --out RUN --resume`` in-process on the small job: (exit code, stdout, stderr)."""
    cfg_path = write_config(tmp_path / "c.toml", **{"parallel.backend": "serial", "algorithm.pop_size": 8,
                                                     "algorithm.n_gen": N_GEN, "parallel.chunk_size": 4,
                                                     "robustness.enabled": False})
    capsys.readouterr()
    code = main(["tune", str(cfg_path), "--out", str(run), "--resume", "--serial", "--quiet"])
    out, err = capsys.readouterr()
    return code, out, err


class CountingEvaluator(SerialEvaluator):
    """The serial evaluator, recording which candidates it was asked to evaluate."""

    def __init__(self, cfg) -> None:
        super().__init__(cfg, config_sha256(cfg), cfg.parallel.chunk_size)
        self.asked: list[str] = []

    def run(self, candidates, which="train", pert=None, on_chunk=None):
        self.asked += [c.id for c in candidates]
        return super().run(candidates, which, pert, on_chunk)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """An uninterrupted small run (pop 8 x 3 generations), copied per test."""
    out = tmp_path_factory.mktemp("ref") / "run"
    run_tune(small_config(**{"algorithm.n_gen": N_GEN}), out, finalize=False)
    return out


def _copy(run, dest):
    shutil.copytree(run, dest)
    return dest


def _sql(run, *statements):
    con = sqlite3.connect(run / "evaluations.sqlite")
    with con:
        for st in statements:
            con.execute(*st) if isinstance(st, tuple) else con.execute(st)
    con.close()


def _kill_after(run, gen, keep):
    """The archive as a kill in generation *gen* leaves it: its first *keep* evaluations."""
    _sql(run, ("DELETE FROM evaluations WHERE gen > ? OR (gen = ? AND idx >= ?)", (gen, gen, keep)),
         ("DELETE FROM generations WHERE gen >= ?", (gen,)))


def _meta(run, key):
    con = sqlite3.connect(run / "evaluations.sqlite")
    row = con.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
    con.close()
    return None if row is None else json.loads(row[0])


def _set_meta(run, key, value):
    _sql(run, ("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value))))


def test_resume_replays_and_evaluates_only_what_the_archive_lacks(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run")
    _kill_after(run, 1, 5)
    ev = CountingEvaluator(small_config(**{"algorithm.n_gen": N_GEN}))
    s = run_tune(small_config(**{"algorithm.n_gen": N_GEN}), run, resume=True, evaluator=ev, finalize=False)
    assert ev.asked == [f"g1-i{i}" for i in range(5, 8)] + [f"g2-i{i}" for i in range(8)]
    assert rows_of(run) == rows_of(finished_run)  # same candidates, same values, each once
    assert s.extra["replay"]["generations"] == 1 and s.extra["replay"]["evaluations"] == 8 + 5
    con = sqlite3.connect(run / "evaluations.sqlite")
    assert [g for (g,) in con.execute("SELECT gen FROM generations ORDER BY gen")] == list(range(N_GEN))
    con.close()
    assert (run / "front.csv").read_text() == (finished_run / "front.csv").read_text()


def test_a_finished_run_replays_completely_without_evaluating(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run")
    (run / "front.csv").write_text("garbage\n")  # derived from the archive again, never read back
    ev = CountingEvaluator(small_config(**{"algorithm.n_gen": N_GEN}))
    s = run_tune(small_config(**{"algorithm.n_gen": N_GEN}), run, resume=True, evaluator=ev, finalize=False)
    assert ev.asked == []
    assert s.extra["replay"]["generations"] == N_GEN and s.generations == N_GEN
    assert (run / "front.csv").read_text() == (finished_run / "front.csv").read_text()


@pytest.mark.parametrize("cid", ["g0-i2", "g2-i7"])
def test_a_tampered_decision_vector_is_detected(finished_run, tmp_path, cid):
    run = _copy(finished_run, tmp_path / "run")
    x = json.loads(_meta_x(run, cid))
    x[1] = float(np.nextafter(x[1], np.inf))  # one unit in the last place
    _sql(run, ("UPDATE evaluations SET x = ? WHERE id = ?", (json.dumps(x), cid)))
    gen = cid.split("-")[0][1:]
    with pytest.raises(ReplayMismatch, match=rf"generation {gen}, candidate {cid}: .*does not belong to this config"):
        run_tune(small_config(**{"algorithm.n_gen": N_GEN}), run, resume=True, finalize=False)
    assert "the run was started under" not in _message(run)  # the same versions: not mentioned


def _meta_x(run, cid):
    con = sqlite3.connect(run / "evaluations.sqlite")
    (x,) = con.execute("SELECT x FROM evaluations WHERE id = ?", (cid,)).fetchone()
    con.close()
    return x


def _message(run):
    try:
        run_tune(small_config(**{"algorithm.n_gen": N_GEN}), run, resume=True, finalize=False)
    except ReplayMismatch as exc:
        return str(exc)
    return ""


def test_an_archive_of_another_seed_or_with_foreign_rows_is_refused(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run")
    with pytest.raises(ReplayMismatch, match="generation 0, candidate g0-i0"):  # another seed
        _resume_with_other_seed(run)
    run2 = _copy(finished_run, tmp_path / "run2")
    _sql(run2, "INSERT INTO evaluations (id, gen, idx, x) SELECT 'g1-i8', 1, 8, x FROM evaluations WHERE id = 'g1-i0'")
    with pytest.raises(ReplayMismatch,
                       match="generation 1, candidate g1-i8: archived, but the algorithm asks for only 8"):
        run_tune(small_config(**{"algorithm.n_gen": N_GEN}), run2, resume=True, finalize=False)
    run3 = _copy(finished_run, tmp_path / "run3")
    _sql(run3, "UPDATE evaluations SET x = 'not json' WHERE id = 'g1-i4'")
    with pytest.raises(ReplayMismatch, match="candidate g1-i4: the archived decision vector 'not json' is unreadable"):
        run_tune(small_config(**{"algorithm.n_gen": N_GEN}), run3, resume=True, finalize=False)


def _resume_with_other_seed(run):
    """The config hash would refuse another seed outright; change it as a code change would."""
    cfg = small_config(**{"algorithm.n_gen": N_GEN, "algorithm.seed": 7})
    (run / "config.sha256").write_text(config_sha256(cfg) + "\n")
    run_tune(cfg, run, resume=True, finalize=False)


def test_version_change_with_a_matching_replay_warns_and_is_recorded(finished_run, tmp_path):
    run = _copy(finished_run, tmp_path / "run")
    _kill_after(run, 2, 3)
    hist = _meta(run, "versions")
    assert hist == [{"from_gen": 0, **current_versions()}]
    _set_meta(run, "versions", [{**hist[0], "numpy": "1.0.0"}])
    with pytest.warns(ReplayVersionWarning, match=rf"numpy 1.0.0 -> {np.__version__}.*matched bit for bit"):
        run_tune(small_config(**{"algorithm.n_gen": N_GEN}), run, resume=True, finalize=False)
    assert rows_of(run) == rows_of(finished_run)
    assert _meta(run, "versions") == [{**hist[0], "numpy": "1.0.0"}, {"from_gen": 2, **current_versions()}]
    with warnings.catch_warnings():  # the versions now recorded: no warning on the next resume
        warnings.simplefilter("error", ReplayVersionWarning)
        run_tune(small_config(**{"algorithm.n_gen": N_GEN}), run, resume=True, finalize=False)


def test_version_change_with_a_replay_that_differs_is_refused_naming_the_versions(finished_run, tmp_path, capsys):
    run = _copy(finished_run, tmp_path / "run")
    _kill_after(run, 2, 3)
    hist = _meta(run, "versions")
    _set_meta(run, "versions", [{**hist[0], "pymoo": "0.6.1.6"}])
    x = json.loads(_meta_x(run, "g1-i3"))
    x[0] = x[0] + 1e-9  # as another pymoo's operators might have asked
    _sql(run, ("UPDATE evaluations SET x = ? WHERE id = 'g1-i3'", (json.dumps(x),)))
    n_before = len(rows_of(run))
    code, _, err = _cli_resume(tmp_path, run, capsys)
    assert code == 1
    assert err.startswith(f"error: {run}/evaluations.sqlite: replay of generation 1, candidate g1-i3")
    assert f"started under mptsc {hist[0]['mptsc']}, pymoo 0.6.1.6, numpy {hist[0]['numpy']}" in err
    assert f"resumed under mptsc {current_versions()['mptsc']}, pymoo {current_versions()['pymoo']}" in err
    assert len(rows_of(run)) == n_before  # refused before anything was evaluated


def test_version_change_warning_is_one_cli_line(finished_run, tmp_path, capsys):
    run = _copy(finished_run, tmp_path / "run")
    hist = _meta(run, "versions")
    _set_meta(run, "versions", [{**hist[0], "mptsc": "0.0.1"}])
    code, out, err = _cli_resume(tmp_path, run, capsys)
    assert code == 0, err
    lines = [ln for ln in err.splitlines() if "resumed under other versions" in ln]
    assert len(lines) == 1 and lines[0].startswith(f"warning: {run}/evaluations.sqlite: ")
    assert f"mptsc 0.0.1 -> {current_versions()['mptsc']}" in lines[0]
    assert f"resumed by replaying {N_GEN} archived generations ({8 * N_GEN} evaluations) in" in out


def test_version_changes():
    now = {"mptsc": "1", "pymoo": "2", "numpy": "3"}
    assert version_changes(dict(now), now) == []
    assert version_changes({"from_gen": 4, **now, "numpy": "2"}, now) == ["numpy 2 -> 3"]
    assert version_changes({"pymoo": "2"}, now) == ["mptsc ? -> 1", "numpy ? -> 3"]
    assert "not recorded" in version_changes(None, now)[0]


def test_seed_params_runs_replay(tmp_path):
    seed = tmp_path / "seed.toml"
    seed.write_text("[params]\nq11 = 12.5\nq22 = 0.7\nzeta = 3.0\nlambda = 0.9\nt_p = 2.5\n")
    ref = tmp_path / "ref"
    run_tune(small_config(), ref, seed_params=str(seed), finalize=False)
    run = _copy(ref, tmp_path / "run")
    _kill_after(run, 1, 2)
    run_tune(small_config(), run, resume=True, finalize=False)  # the recorded rows, no file needed
    assert rows_of(run) == rows_of(ref)
    other = tmp_path / "other.toml"
    other.write_text(seed.read_text().replace("12.5", "12.6"))
    with pytest.raises(RunDirError, match="--seed-params .*other.toml: .* was started with other --seed-params"):
        run_tune(small_config(), run, resume=True, seed_params=str(other), finalize=False)
    run_tune(small_config(), run, resume=True, seed_params=str(seed), finalize=False)  # the same file: fine


class _Payload:
    """Unpickling this creates the file *marker* (what a crafted pickle could do)."""

    def __init__(self, marker) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _crafted_pickle(tmp_path, marker):
    data = pickle.dumps(_Payload(marker))
    probe = tmp_path / "probe"
    pickle.loads(pickle.dumps(_Payload(probe)))  # the payload is live: unpickling it runs open()
    assert probe.exists()
    return data


@pytest.mark.parametrize("target, content", [
    ("evaluations.sqlite", "pickle"), ("evaluations.sqlite", "garbage"), ("checkpoint.pkl", "pickle"),
    ("checkpoint.pkl", "garbage"),
])
def test_a_crafted_pickle_or_garbage_in_the_run_directory_is_never_executed(finished_run, tmp_path, target, content,
                                                                             capsys):
    run = _copy(finished_run, tmp_path / "run")
    marker = tmp_path / "PWNED"
    data = _crafted_pickle(tmp_path, marker) if content == "pickle" else b"\x00garbage\xff" * 100
    for name in ("evaluations.sqlite-wal", "evaluations.sqlite-shm"):
        (run / name).unlink(missing_ok=True)
    (run / target).write_bytes(data)
    code, _, stderr = _cli_resume(tmp_path, run, capsys)
    assert code == 1
    assert not marker.exists()
    err = stderr.strip().splitlines()
    assert len(err) == 1, stderr
    if target == "evaluations.sqlite":
        assert err[0] == f"error: {run}/evaluations.sqlite: file is not a database"
        assert main(["front", "show", str(run)]) == 1  # the readers name the file too
        assert f"error: {run}/evaluations.sqlite: file is not a database" in capsys.readouterr().err
    else:
        assert err[0].startswith(f"error: {run}/checkpoint.pkl: a pickle checkpoint")
        assert "never loads a pickle" in err[0]
    assert not marker.exists()


def test_store_errors_name_the_file(tmp_path):
    bad = tmp_path / "evaluations.sqlite"
    bad.write_bytes(b"not a database at all" * 50)
    with pytest.raises(RunDirError, match=rf"^{bad}: file is not a database$"):
        Store(bad, ("a",), ())
