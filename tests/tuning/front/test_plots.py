"""The front's figures (:mod:`tuning.front.plots`, :mod:`tuning.front.diagnose_plots`) on
synthetic archives: each returns a pyplot-free Figure showing the archive's data, draws into a
given figure and writes a file only given a path."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest
from matplotlib.figure import Figure

from tuning.front import (
    plot_comparison,
    plot_hypervolume,
    plot_objectives,
    plot_parallel_coordinates,
    plot_step_responses,
)
from tuning.front.diagnose import ScenarioDiagnosis, StaticMap
from tuning.front.diagnose_plots import plot_scenario, plot_static_map
from tuning.front.inspect import compare_fronts
from tuning.front.run_reader import Archive


def _archive(n: int = 30, seed: int = 4) -> Archive:
    rng = np.random.default_rng(seed)
    F = rng.uniform(0.001, 0.05, (n, 3))
    F[:, 2] = rng.uniform(0.0, 20.0, n)
    G = rng.uniform(-1.0, 0.2, (n, 1))
    P = np.column_stack([rng.uniform(1.0, 2.0, n), 10.0 ** rng.uniform(-3, 3, n)])
    return Archive([f"g{i // 10}-i{i % 10}" for i in range(n)], P, F, G, ["ok"] * n, ("lam", "q"), ("overshoot",))


class _Reader:
    """The three methods of RunReader the figures read."""

    def __init__(self, traces: dict[str, dict[str, dict[str, np.ndarray]]], gens: np.ndarray) -> None:
        self._traces, self._gens = traces, gens

    def trace(self, cid: str) -> dict[str, dict[str, np.ndarray]] | None:
        return self._traces.get(cid)

    def scenario_names(self) -> list[str]:
        return ["up", "down"]

    def generations(self) -> np.ndarray:
        return self._gens


def _trace(seed: int) -> dict[str, dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    t = np.arange(50) * 1e-4
    return {name: {"t": t, "x1": rng.normal(size=50), "u": rng.normal(size=50), "x_ref": np.full(50, 10.0)}
            for name in ("up", "down")}


@pytest.fixture()
def pyplot_untouched():
    backend = matplotlib.get_backend()
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    yield
    assert plt.get_fignums() == before, "a figure was registered with pyplot"
    assert matplotlib.get_backend() == backend, "the backend was switched"


def test_objectives_show_every_evaluation_and_the_front(pyplot_untouched, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    archive = _archive()
    fig = plot_objectives(archive)
    assert isinstance(fig, Figure) and len(fig.axes) == 3
    assert list(tmp_path.iterdir()) == []  # no path: nothing written
    front = archive.front_indices()
    assert len(front) > 1
    for ax, (a, b) in zip(fig.axes, ((0, 1), (0, 2), (1, 2)), strict=True):
        infeasible, feasible, drawn_front = (c.get_offsets() for c in ax.collections)
        assert len(infeasible) + len(feasible) == len(archive.ids)
        np.testing.assert_array_equal(drawn_front, archive.F[front][:, [a, b]])
    assert fig.axes[0].collections[2].get_gid().split(",") == [archive.ids[i] for i in front]


def test_parallel_coordinates_draw_one_line_per_member_scaled_to_unit(pyplot_untouched):
    archive = _archive()
    fig = plot_parallel_coordinates(archive)
    lines = fig.axes[0].get_lines()
    assert len(lines) == len(archive.front_indices())
    ys = np.array([line.get_ydata() for line in lines])
    assert ys.min() >= 0.0 and ys.max() <= 1.0
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["lam", "log10 q"]


def test_step_responses_and_hypervolume_draw_the_readers_data(pyplot_untouched, tmp_path):
    reader = _Reader({"g0-i1": _trace(1), "g0-i2": _trace(2)},
                     np.array([[0, 10, 0.5], [1, 20, 0.7], [2, 30, 0.8]]))
    own = Figure()
    own.subplots()
    fig = plot_step_responses(reader, ["g0-i1", "g0-i2", "g9-i9"], tmp_path / "s.png", fig=own)  # type: ignore[arg-type]
    assert fig is own and len(fig.axes) == 4 and (tmp_path / "s.png").stat().st_size > 1000
    top_left = fig.axes[0]
    assert [line.get_label() for line in top_left.get_lines()] == ["g0-i1", "g0-i2", "reference"]
    np.testing.assert_array_equal(top_left.get_lines()[1].get_ydata(), reader.trace("g0-i2")["up"]["x1"])
    hv = plot_hypervolume(reader)  # type: ignore[arg-type]
    np.testing.assert_array_equal(hv.axes[0].get_lines()[0].get_ydata(), [0.5, 0.7, 0.8])


def test_comparison_draws_both_fronts(pyplot_untouched):
    a, b = _archive(seed=1), _archive(seed=2)
    comparison = compare_fronts("a", a.F[a.front_indices()], "b", b.F[b.front_indices()])
    fig = plot_comparison(comparison)
    first = fig.axes[0].collections
    np.testing.assert_array_equal(first[0].get_offsets(), comparison.fronts[0][:, [0, 1]])
    np.testing.assert_array_equal(first[1].get_offsets(), comparison.fronts[1][:, [0, 1]])


def test_diagnosis_figures(pyplot_untouched, tmp_path):
    n, n_p, p = 40, 3, 3
    rng = np.random.default_rng(0)
    sd = ScenarioDiagnosis(
        name="up", t=np.arange(n) * 1e-4, reference=10.0, x_true=rng.normal(size=n), y=rng.normal(size=n),
        u=rng.normal(size=n), xhat=rng.normal(size=(n, p)), offsets=np.arange(1, n_p + 1),
        model_error=rng.normal(size=(n, n_p)), trajectory_error=rng.normal(size=(n, n_p)),
        true_states=rng.normal(size=(n, p)), state_error=rng.normal(size=(n, p)), d_hat=rng.normal(size=n),
        d_static=rng.normal(size=n), replay_error=0.0, model_share=np.array([1.0]))
    fig = plot_scenario(sd, np.array([1e-4, 2e-4, 3e-4]))
    assert len(fig.axes) == 3 + p + 1
    np.testing.assert_array_equal(fig.axes[1].get_lines()[2].get_ydata(), sd.model_error[:, 2])
    sm = StaticMap(np.linspace(-90, 90, 7), np.array([100.0, 200.0]), rng.normal(size=(2, 7)), np.linspace(-1, 1, 7))
    fig = plot_static_map(sm, tmp_path / "m.png")
    assert len(fig.axes[0].get_lines()) == 3 and (tmp_path / "m.png").exists()
    np.testing.assert_array_equal(fig.axes[0].get_lines()[1].get_ydata(), sm.valve[1])
