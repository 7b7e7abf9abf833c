"""Every notebook in notebooks/ runs top to bottom (nbclient) and fails the suite if a cell errors;
the paper notebook draws into a figure of its own and shows the library's returned figures."""

from __future__ import annotations

import os
import pathlib
from typing import Any

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def execute_notebook(path: pathlib.Path, env: dict[str, str], timeout: int = 600) -> Any:
    """Execute ``path`` in a fresh kernel with ``env`` added to the environment; returns the
    executed notebook (``nbformat.NotebookNode``, outputs filled in)."""
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        NotebookClient(nb, timeout=timeout, kernel_name="python3",
                       resources={"metadata": {"path": str(path.parent)}}).execute()
    finally:
        for key, value in old.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    return nb


def tagged_cell(nb: Any, tag: str) -> Any:
    """The one cell of *nb* tagged *tag*."""
    (cell,) = [c for c in nb.cells if tag in c.metadata.get("tags", [])]
    return cell


def images(cell: Any) -> int:
    """Number of PNG images among a cell's outputs."""
    return sum("image/png" in out.get("data", {}) for out in cell.get("outputs", []))


def test_every_notebook_is_covered():
    assert {p.name for p in NOTEBOOKS} == {"paper_reproduction.ipynb", "pareto_front.ipynb"}


def test_no_notebook_switches_the_backend():
    import nbformat

    for path in NOTEBOOKS:
        sources = [c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code"]
        assert not any("matplotlib.use" in s or "%matplotlib" in s for s in sources), path.name


@pytest.mark.notebook
def test_paper_reproduction_notebook(tmp_path):
    nb = execute_notebook(ROOT / "notebooks" / "paper_reproduction.ipynb",
                          {"MPTSC_REPO": str(ROOT), "MPTSC_NOTEBOOK_OUT": str(tmp_path),
                           "PYTHONPATH": str(ROOT)})
    assert (tmp_path / "paper" / "trajectory_fan.png").exists()
    # the cell asserts plot_fan drew into the notebook's pyplot figure; the inline backend shows it
    assert images(tagged_cell(nb, "own-figure")) == 1
    # two comparisons and the constrained run, each a returned Figure displayed as an image
    assert images(tagged_cell(nb, "returned-figures")) == 3


@pytest.mark.notebook
@pytest.mark.slow
def test_pareto_front_notebook_on_a_small_run(tmp_path):
    from tests.tuning.tune_helpers import mptsc, write_config

    cfg = write_config(tmp_path / "tiny.toml", **{"algorithm.pop_size": 8, "algorithm.n_gen": 2,
                                                  "robustness.enabled": False})
    done = mptsc("tune", cfg, "--out", tmp_path / "run", "--quiet", "--serial")
    assert done.returncode == 0, done.stderr
    execute_notebook(ROOT / "notebooks" / "pareto_front.ipynb",
                     {"MPTSC_REPO": str(ROOT), "MPTSC_RUN": str(tmp_path / "run"),
                      "PYTHONPATH": str(ROOT)})
