"""Figures of a run for ``mptsc front plot`` and ``front compare``, and for notebooks.

Each ``plot_*`` function draws one :class:`matplotlib.figure.Figure` without pyplot's global
state and returns it (:mod:`tuning.figure`): ``fig=`` draws into a figure of one's own (cleared
first), ``path=`` also writes the PNG; without a path nothing is written. :func:`plot_run` writes
every figure of ``mptsc front plot`` into a folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tuning.figure import new_figure, save_figure
from tuning.front.inspect import Comparison
from tuning.front.run_reader import Archive, RunReader
from tuning.pareto import knee_index
from tuning.sim.metrics import OBJECTIVE_NAMES

if TYPE_CHECKING:
    from matplotlib.figure import Figure

LABELS = {"rise_time_s": "rise time [s]", "settling_time_s": "settling time [s]",
          "overshoot_pct": "overshoot [%]"}
PAIRS = ((0, 1), (0, 2), (1, 2))


__all__ = ["plot_comparison", "plot_hypervolume", "plot_objectives", "plot_parallel_coordinates", "plot_run",
           "plot_step_responses"]


def plot_objectives(archive: Archive, path: str | Path | None = None, *, fig: Figure | None = None) -> Figure:
    """Pairwise objective scatter (three axes: rise/settling, rise/overshoot, settling/overshoot;
    times in s, overshoot in %): the infeasible evaluations, the feasible ones, the front (in this
    order, one scatter collection each; the front's labelled with the member ids in ``gid``)."""
    front = archive.front_indices()
    feasible = np.all(archive.G <= 0, axis=1) if archive.G.shape[1] else np.ones(len(archive.ids), bool)
    fig = new_figure(fig, (14, 4.2))
    axes = fig.subplots(1, 3)
    for ax, (a, b) in zip(axes, PAIRS, strict=True):
        ax.scatter(archive.F[~feasible, a], archive.F[~feasible, b], s=8, c="0.8", label="infeasible")
        ax.scatter(archive.F[feasible, a], archive.F[feasible, b], s=10, c="tab:blue", label="feasible")
        drawn = ax.scatter(archive.F[front, a], archive.F[front, b], s=36, c="tab:red", label="front")
        drawn.set_gid(",".join(archive.ids[i] for i in front))
        ax.set_xlabel(LABELS[OBJECTIVE_NAMES[a]])
        ax.set_ylabel(LABELS[OBJECTIVE_NAMES[b]])
    axes[0].legend(fontsize=8)
    return save_figure(fig, path)


def plot_parallel_coordinates(archive: Archive, path: str | Path | None = None, *,
                              fig: Figure | None = None) -> Figure:
    """Decision variables of the front members, each scaled to [0, 1] over all evaluations
    (log10 first for variables spanning more than two decades): one line per member."""
    P = archive.P.copy()
    positive = np.all(P > 0, axis=0)
    wide = positive & (P.max(axis=0) > 100 * np.where(positive, P.min(axis=0), 1.0))
    P[:, wide] = np.log10(P[:, wide])
    low, high = P.min(axis=0), P.max(axis=0)
    scaled = (P - low) / np.where(high > low, high - low, 1.0)
    front = archive.front_indices()
    fig = new_figure(fig, (8, 4.5))
    ax = fig.subplots()
    x = np.arange(len(archive.var_names))
    for i in front:
        ax.plot(x, scaled[i], "-o", alpha=0.7, lw=1)
    ax.set_xticks(x, [f"log10 {n}" if w else n for n, w in zip(archive.var_names, wide, strict=True)])
    ax.set_ylabel("scaled over all evaluations")
    ax.set_title(f"decision variables of the {len(front)} front members")
    return save_figure(fig, path)


def plot_step_responses(reader: RunReader, ids: list[str], path: str | Path | None = None, *,
                        fig: Figure | None = None) -> Figure:
    """Position [%] (top row) and input u [%] (bottom row) against t [ms], one column per
    scenario, a line per id labelled with it (ids without traces skipped), the reference dashed."""
    drawn: dict[str, dict] = {}
    for cid in ids:
        trace = reader.trace(cid)
        if trace is not None:
            drawn[cid] = trace
    scenarios = reader.scenario_names() or ["-"]
    fig = new_figure(fig, (4 * len(scenarios), 6))
    axes = fig.subplots(2, len(scenarios), squeeze=False)
    for col, name in enumerate(scenarios):
        for cid, trace in drawn.items():
            if name not in trace:
                continue
            tr = trace[name]
            axes[0, col].plot(tr["t"] * 1e3, tr["x1"], lw=1, label=cid)
            axes[1, col].plot(tr["t"] * 1e3, tr["u"], lw=0.8, label=cid)
        first = next((t[name] for t in drawn.values() if name in t), None)
        if first is not None:
            axes[0, col].plot(first["t"] * 1e3, first["x_ref"], "k--", lw=1, label="reference")
        axes[0, col].set_title(name)
        axes[0, col].set_ylabel("position [%]")
        axes[1, col].set_ylabel("u [%]")
        axes[1, col].set_xlabel("t [ms]")
    axes[0, 0].legend(fontsize=7)
    return save_figure(fig, path)


def plot_hypervolume(reader: RunReader, path: str | Path | None = None, *, fig: Figure | None = None) -> Figure:
    """Archive hypervolume per generation (one line)."""
    gens = reader.generations()
    fig = new_figure(fig, (6, 4))
    ax = fig.subplots()
    ax.plot(gens[:, 0], gens[:, 2], "-o")
    ax.set_xlabel("generation")
    ax.set_ylabel("hypervolume of the archive front")
    return save_figure(fig, path)


def plot_comparison(comparison: Comparison, path: str | Path | None = None, *,
                    fig: Figure | None = None) -> Figure:
    """All fronts in one figure (pairwise objectives, one scatter collection per run and axes,
    in the comparison's order)."""
    fig = new_figure(fig, (14, 4.2))
    axes = fig.subplots(1, 3)
    markers = [("o", "s", "^", "D", "v", "P")[k % 6] for k in range(len(comparison.fronts))]
    for ax, (a, b) in zip(axes, PAIRS, strict=True):
        for F, name, marker in zip(comparison.fronts, comparison.names, markers, strict=True):
            ax.scatter(F[:, a], F[:, b], s=30, marker=marker, alpha=0.8, label=name)
        ax.set_xlabel(LABELS[OBJECTIVE_NAMES[a]])
        ax.set_ylabel(LABELS[OBJECTIVE_NAMES[b]])
    axes[0].legend(fontsize=8)
    return save_figure(fig, path)


def plot_run(reader: RunReader, out_dir: Path, ids: list[str] | None = None) -> dict[str, Path]:
    """Every figure of ``front plot`` into ``out_dir``; ``ids`` default: the knee and the two
    extreme members of the front. Returns {figure name: path}."""
    out_dir.mkdir(parents=True, exist_ok=True)
    archive = reader.archive()
    paths = {
        "objectives": out_dir / "objectives.png",
        "parallel_coordinates": out_dir / "parallel_coordinates.png",
        "step_responses": out_dir / "step_responses.png",
        "hypervolume": out_dir / "hypervolume.png",
    }
    plot_objectives(archive, paths["objectives"])
    plot_parallel_coordinates(archive, paths["parallel_coordinates"])
    if ids is None:
        front = archive.front_indices()
        chosen = []
        if len(front):
            F = archive.F[front]
            chosen = [front[knee_index(F)], front[np.argmin(F[:, 0])], front[np.argmin(F[:, 2])]]
        ids = list(dict.fromkeys(archive.ids[i] for i in chosen))
    plot_step_responses(reader, ids, paths["step_responses"])
    plot_hypervolume(reader, paths["hypervolume"])
    return paths
