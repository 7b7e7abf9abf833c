"""End-of-run outputs of ``mptsc tune``: front traces (npz), pareto.png, convergence.png,
robustness.csv, summary.json (the interactive HTML report is :mod:`tuning.front.report`)."""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tuning.figure import new_figure, save_figure
from tuning.pareto import feasible_mask
from tuning.search.config import TuneConfig
from tuning.search.evaluator import Candidate, Evaluator, SimulationEvaluator
from tuning.search.front_csv import front_rows, read_front_csv
from tuning.search.problem import TuningProblem
from tuning.search.store import Store
from tuning.search.summary import RunSummary
from tuning.sim.config import Scenario
from tuning.sim.metrics import METRIC_NAMES, OBJECTIVE_NAMES
from tuning.sim.npz import save_npz
from tuning.sim.scenarios import Perturbation, perturbations

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["finalize_run", "plot_convergence", "plot_pareto", "robustness", "write_traces"]


def _front_candidates(out: Path, problem: TuningProblem) -> list[Candidate]:
    ids, cols = read_front_csv(out / "front.csv")
    return [Candidate(cid, {n: float(cols[n][i]) for n in problem.names}) for i, cid in enumerate(ids)]


def write_traces(cfg: TuneConfig, out: Path, cands: list[Candidate],
                 scenarios: list[Scenario] | None = None) -> list[Path]:
    """One npz per candidate: t (N,), and per scenario s: x_s, y_s, u_s, xhat_s, ref_s arrays."""
    ev = SimulationEvaluator(cfg)
    scen = list(cfg.scenarios.train if scenarios is None else scenarios)
    tdir = out / "traces"
    tdir.mkdir(exist_ok=True)
    paths: list[Path] = []
    if not cands:
        return paths
    batch, _ = ev.simulate(cands, scen)
    for i, c in enumerate(cands):
        arrays = {"dt": np.array(batch.dt)}
        for s, sc in enumerate(scen):
            n = int(batch.n_steps[s])
            arrays[f"x_{s}"] = batch.x[i, s, :n]
            arrays[f"y_{s}"] = batch.y[i, s, :n]
            arrays[f"u_{s}"] = batch.u[i, s, :n]
            arrays[f"xhat_{s}"] = batch.xhat[i, s, :n]
            arrays[f"ref_{s}"] = np.full(n, sc.target)
            arrays[f"start_{s}"] = np.array(sc.start)
        path = tdir / f"{c.id}.npz"
        save_npz(path, arrays)
        paths.append(path)
    return paths


def plot_pareto(F_all: np.ndarray, G_all: np.ndarray, F_front: np.ndarray, path: str | Path | None = None, *,
                fig: Figure | None = None) -> Figure:
    """Objectives of every evaluation, *F_all* (n, 3) with constraints *G_all* (n, m), and the
    front *F_front* (k, 3): rise time against settling time and overshoot (two axes; times in s,
    overshoot in %), without pyplot (:mod:`tuning.figure`); written to *path* when given."""
    feas = feasible_mask(G_all)
    fig = new_figure(fig, (10, 4))
    axes = fig.subplots(1, 2)
    for ax, (a, b) in zip(axes, ((0, 1), (0, 2)), strict=True):
        ax.scatter(F_all[~feas, a], F_all[~feas, b], s=8, c="0.8", label="infeasible")
        ax.scatter(F_all[feas, a], F_all[feas, b], s=10, c="tab:blue", label="feasible")
        if len(F_front):
            ax.scatter(F_front[:, a], F_front[:, b], s=30, c="tab:red", label="front")
        ax.set_xlabel(OBJECTIVE_NAMES[a])
        ax.set_ylabel(OBJECTIVE_NAMES[b])
    axes[0].legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def plot_convergence(gens: Sequence[Sequence[float]], path: str | Path | None = None, *,
                     fig: Figure | None = None) -> Figure:
    """Archive hypervolume against the number of evaluations; *gens*: the store's generation
    rows (generation, evaluations, hypervolume, ...). Without pyplot; written to *path* when given."""
    fig = new_figure(fig, (6, 4))
    ax = fig.subplots()
    if gens:
        g = np.array(gens, dtype=float)
        ax.plot(g[:, 1], g[:, 2], marker="o")
    ax.set_xlabel("evaluations")
    ax.set_ylabel("archive hypervolume")
    return save_figure(fig, path)


def robustness(cfg: TuneConfig, out: Path, cands: list[Candidate], evaluator: Evaluator) -> Path:
    """The front on the held-out validation scenarios and on perturbed plants -> robustness.csv."""

    cases: list[tuple[str, str, Perturbation | None]] = []
    if cfg.scenarios.validation:
        cases.append(("validation", "validation", None))
    for pert in perturbations(cfg.robustness.perturbation)[1:]:
        cases.append((pert.label, "train", pert))
    path = out / "robustness.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "case", *METRIC_NAMES, "feasible", "status"])
        if cands:
            for label, which, case_pert in cases:
                res = evaluator.run(cands, which, case_pert, None)
                if res.metrics is None:
                    raise ValueError("robustness: the evaluator returned no metrics")
                feas = feasible_mask(res.G)
                for i, c in enumerate(cands):
                    w.writerow([c.id, label, *[repr(float(v)) for v in res.metrics[i]], int(feas[i]),
                                res.statuses[i].value])
    return path


def finalize_run(cfg: TuneConfig, out: Path, problem: TuningProblem, evaluator: Evaluator,
                 summary: RunSummary) -> None:
    """The end-of-run outputs (module doc) of a finished run."""
    store = Store(out / "evaluations.sqlite", problem.names, problem.constraint_names)
    f_ids, _, f_F, _, (ids, _, F, G) = front_rows(store, problem)
    gens = store.generations()
    store.close()
    cands = _front_candidates(out, problem)
    write_traces(cfg, out, cands)
    plot_pareto(F, G, f_F, out / "pareto.png")
    plot_convergence(gens, out / "convergence.png")
    if cfg.robustness.enabled:
        robustness(cfg, out, cands, evaluator)
    (out / "summary.json").write_text(
        json.dumps(
            {"name": summary.name, "n_evals": summary.n_evals, "front_size": summary.front_size,
             "hypervolume": summary.hypervolume, "knee": summary.knee, "wall_s": summary.wall_s,
             "generations": summary.generations, "evals_per_s": summary.evals_per_s},
            indent=2,
        )
    )
