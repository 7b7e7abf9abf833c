"""The end-of-run figures of ``mptsc tune`` (pareto.png, convergence.png) as pyplot-free Figures."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from tuning.search.run_outputs import plot_convergence, plot_pareto


def test_pareto_figure_draws_all_feasible_and_front(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rng = np.random.default_rng(7)
    F = rng.uniform(size=(20, 3))
    G = np.where(np.arange(20)[:, None] % 4 == 0, 1.0, -1.0)
    fig = plot_pareto(F, G, F[:3])
    assert isinstance(fig, Figure) and list(tmp_path.iterdir()) == []
    infeasible, feasible, front = (c.get_offsets() for c in fig.axes[1].collections)
    assert (len(infeasible), len(feasible)) == (5, 15)
    np.testing.assert_array_equal(front, F[:3][:, [0, 2]])
    own = Figure()
    assert plot_pareto(F, G, F[:0], tmp_path / "p.png", fig=own) is own and len(own.axes[0].collections) == 2
    assert (tmp_path / "p.png").stat().st_size > 1000


def test_convergence_figure_draws_hypervolume_over_evaluations(tmp_path):
    gens = [[0, 10, 0.1], [1, 20, 0.4], [2, 30, 0.5]]
    fig = plot_convergence(gens, tmp_path / "c.png")
    line = fig.axes[0].get_lines()[0]
    np.testing.assert_array_equal(line.get_xdata(), [10, 20, 30])
    np.testing.assert_array_equal(line.get_ydata(), [0.1, 0.4, 0.5])
    assert plot_convergence([]).axes[0].get_lines() == []
