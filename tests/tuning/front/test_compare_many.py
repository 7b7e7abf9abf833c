"""``front compare`` and ``front unseen`` with more than two runs: the pairwise dominance matrix,
the common reference point, the CLI's keys for every ordered pair and the knees, and the unseen
verdicts of the first run against each other one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.tuning.tune_helpers import mptsc, write_config
from tuning.front.inspect import compare_fronts, compare_many, distinct_names
from tuning.front.unseen import StepResult, unseen_table
from tuning.pareto import dominated_share, hypervolume


def _fronts() -> list[np.ndarray]:
    a = np.array([[1.0, 2.0, 0.5], [2.0, 1.0, 0.5]])
    b = a + 0.5  # dominated by a everywhere
    c = np.array([[0.5, 3.0, 0.1]])  # dominated by no one
    return [a, b, c]


def test_three_fronts_pair_by_pair() -> None:
    fronts = _fronts()
    ref = np.array([5.0, 5.0, 5.0])
    cmp = compare_many(["a", "b", "c"], fronts, ref)
    assert cmp.names == ("a", "b", "c")
    assert cmp.hypervolumes == tuple(hypervolume(F, ref) for F in fronts)
    for i in range(3):
        for j in range(3):
            want = 0.0 if i == j else dominated_share(fronts[i], fronts[j])
            assert cmp.dominance[i, j] == want
    assert cmp.dominance[1, 0] == 1.0 and cmp.dominance[2].max() == 0.0
    two = compare_fronts("a", fronts[0], "b", fronts[1], ref)  # the two-run form is the same numbers
    assert two.dominated_share == (cmp.dominance[0, 1], cmp.dominance[1, 0])
    with pytest.raises(ValueError, match="two or more"):
        compare_many(["a"], fronts[:1])


def test_names_made_distinct() -> None:
    assert distinct_names(["x", "y", "x"]) == ["x (A)", "y", "x (C)"]


def _steps(name: str, settling: list[float], overshoot: list[float]) -> StepResult:
    n = len(settling)
    return StepResult(name, "g0-i0", np.full(n, 0.01), np.array(settling), np.array(overshoot), np.ones(n, bool))


def test_unseen_judges_the_first_run_against_each_other() -> None:
    out = unseen_table(_steps("mptsc", [0.02], [1.0]), _steps("mpc", [0.01], [0.5]), _steps("pid", [0.03], [1.2]))
    assert [r["run"] for r in out["runs"]] == ["mptsc", "mpc", "pid"]
    assert [(v["run"], v["settling_ok"], v["overshoot_ok"]) for v in out["verdicts"]] == [
        ("mpc", False, True), ("pid", True, True)]
    assert out["settling_ok"] is False  # the two-run keys: against the first other run


@pytest.mark.slow
def test_cli_compare_with_three_runs(tmp_path: Path) -> None:
    runs = []
    for seed in (1, 2, 3):
        cfg = write_config(tmp_path / f"c{seed}.toml", **{"algorithm.pop_size": 6, "algorithm.n_gen": 2,
                                                          "algorithm.seed": seed, "parallel.backend": "serial",
                                                          "robustness.enabled": False, "run.name": f"s{seed}"})
        done = mptsc("tune", cfg, "--out", tmp_path / f"s{seed}", "--quiet", "--serial")
        assert done.returncode == 0, done.stderr
        runs.append(tmp_path / f"s{seed}")
    done = mptsc("front", "compare", *runs, "--json", "--out", tmp_path / "c.png")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert doc["runs"] == ["s1", "s2", "s3"] and set(doc["hypervolume"]) == {"s1", "s2", "s3"}
    pairs = {k for k in doc if k.startswith("share_of_")}
    assert pairs == {f"share_of_{a}_dominated_by_{b}" for a in doc["runs"] for b in doc["runs"] if a != b}
    assert set(doc["knee"]) == {"s1", "s2", "s3"} and all(k is None or "id" in k for k in doc["knee"].values())
    assert (tmp_path / "c.png").stat().st_size > 0
    text = mptsc("front", "compare", *runs, "--out", tmp_path / "c.png")
    assert text.returncode == 0 and "s3" in text.stdout
    one = mptsc("front", "compare", runs[0])
    assert one.returncode == 1 and "two or more run directories" in one.stderr
