"""One candidate's closed loop on a config's scenarios, with its files: what ``mptsc simulate``
does, callable from Python (:func:`simulate`, published as ``tuning.simulate``).

Per scenario ``NN_<set>_<name>``: ``.npz`` (t, x1, y, u, aux, xhat, reference), ``.csv`` (the
same, as text), ``.png`` (position and reference, u, coil current, estimated vs true x2) and
with ``fmt="mf4"`` (valve plant) a ``.mf4`` measurement, with ``fmt="mat"`` a MATLAB ``.mat``
file (variables ``t`` [s], ``x_ref``, ``x1`` (true position), ``u``, (n, 1) each, and their
``units``: :mod:`mptsc.mat_file`); ``metrics.csv`` for all of them. Two
runs with the same inputs write identical files (an MF4 file records its writing time).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from mptsc.mat_file import save_mat
from tuning.figure import new_figure, save_figure
from tuning.search.config import TuneConfig, load_config
from tuning.search.evaluator import Candidate, SimulationEvaluator
from tuning.search.problem import TuningProblem, load_seed_params
from tuning.sim.config import Scenario
from tuning.sim.measurement_mf4 import VALVE_UNITS, write_measurement
from tuning.sim.metrics import METRIC_NAMES, MetricSettings, step_metrics
from tuning.sim.npz import save_npz

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["SimulationResult", "simulate"]


@dataclass(frozen=True)
class SimulationResult:
    """What :func:`simulate` ran and wrote.

    params: the decision variables used (natural units); scenarios: the file stems
    ``NN_<set>_<name>`` (n,); sets: ``"train"`` / ``"validation"`` per scenario; metrics: (n, 6)
    in the order of :data:`tuning.sim.metrics.METRIC_NAMES` (times in s, overshoot in %);
    statuses: ``"ok"`` or ``"fault"`` per scenario; out: the output directory (None: no files)."""

    params: dict[str, float]
    scenarios: list[str]
    sets: list[str]
    metrics: np.ndarray
    statuses: list[str]
    out: Path | None

    def rows(self) -> list[dict[str, object]]:
        """One dict per scenario: scenario, set, the metrics by name, status (as metrics.csv)."""
        return [{"scenario": n, "set": s, **{m: float(v) for m, v in zip(METRIC_NAMES, row, strict=True)}, "status": st}
                for n, s, row, st in zip(self.scenarios, self.sets, self.metrics, self.statuses, strict=True)]


def _params(problem: TuningProblem, params: str | Path | dict | None) -> dict[str, float]:
    if params is None:
        x = 0.5 * (problem.xl + problem.xu)
    elif isinstance(params, dict):
        unknown = [k for k in params if k not in problem.names]
        if unknown:
            raise ValueError(f"params.{unknown[0]}: not a decision variable ({', '.join(problem.names)})")
        x = problem.encode(params)
    else:
        x = load_seed_params(params, problem)[0]
    return problem.decode(x)[0]


def simulate(
    config: str | Path | TuneConfig, params: str | Path | dict | None = None, *,
    out: str | Path | None = "sim", which: Literal["train", "validation", "all"] = "all",
    fmt: Literal["npz", "mf4", "mat"] = "npz", plots: bool = True,
) -> SimulationResult:
    """Simulate one candidate on the *which* scenarios of *config* (a path or a loaded config).

    *params*: a parameter file (``[params]``), a dict of every decision variable (natural units)
    or None (the centre of the search bounds). *out*: the directory the files go to (created;
    None writes nothing); *fmt* ``"mf4"`` adds the MF4 measurements (valve plant, the ``mf4``
    extra), ``"mat"`` the .mat files (module doc); *plots*: write the PNGs.

    Raises:
        ConfigError / ValueError: bad config or params (named), ``mf4`` for a non-valve plant.
    """
    cfg = config if isinstance(config, TuneConfig) else load_config(config)
    if fmt == "mf4" and cfg.plant.kind != "valve":
        raise ValueError(f"--format mf4 writes the valve's channels (i_coil); plant.kind is {cfg.plant.kind!r}")
    problem = TuningProblem(cfg)
    values = _params(problem, params)
    scenarios = []
    if which in ("train", "all"):
        scenarios += [("train", s) for s in cfg.scenarios.train]
    if which in ("validation", "all"):
        scenarios += [("validation", s) for s in cfg.scenarios.validation]
    batch, _ = SimulationEvaluator(cfg).simulate([Candidate("simulate", values)], [s for _, s in scenarios])
    folder = None if out is None else Path(out)
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    settings = MetricSettings.from_config(cfg.metrics)
    aux_label = "coil current [A]" if cfg.plant.kind == "valve" else "aux"
    label = f"<config {cfg.run.name}>" if isinstance(config, TuneConfig) else str(config)
    names, sets, metrics, statuses = [], [], [], []
    for s, (kind, sc) in enumerate(scenarios):
        n = int(batch.n_steps[s])
        t = np.arange(n) * batch.dt
        x1, y, u, aux, xhat = (batch.x[0, s, :n], batch.y[0, s, :n], batch.u[0, s, :n],
                              batch.aux[0, s, :n], batch.xhat[0, s, :n])
        name = f"{s:02d}_{kind}_{sc.name or 'scenario'}"
        if folder is not None:
            _write_traces(folder, name, t, sc, x1, y, u, aux, xhat)
            if fmt == "mf4":
                write_measurement(folder / f"{name}.mf4", {"x_ref": np.full(n, sc.target), "x1": x1, "u": u,
                                                           "i_coil": aux},
                                  batch.dt, units=VALVE_UNITS, title=f"MPTSC simulation {name}", metadata={
                                      "scenario": name, "scenario_index": str(s), "scenario_set": kind,
                                      "scenario_name": sc.name or "", "candidate_id": "simulate",
                                      "params": ", ".join(f"{k} = {v:.9g}" for k, v in values.items()),
                                      "config": label})
            if fmt == "mat":
                save_mat(folder / f"{name}.mat", {"t": t, "x_ref": np.full(n, sc.target), "x1": x1, "u": u},
                         units=_mat_units(cfg.plant.kind))
            if plots:
                _plot(folder / f"{name}.png", t, sc, x1, y, u, aux, xhat, aux_label)
        m, ok = step_metrics(x1, u, batch.dt, sc.start, sc.target, settings)
        names.append(name)
        sets.append(kind)
        metrics.append(np.asarray(m, float))
        statuses.append("ok" if ok and batch.status[0, s] == 0 else "fault")
    result = SimulationResult(values, names, sets, np.array(metrics, float).reshape(len(names), len(METRIC_NAMES)),
                              statuses, folder)
    if folder is not None:
        with open(folder / "metrics.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["scenario", "set", *METRIC_NAMES, "status"])
            for name, kind, row, st in zip(names, sets, result.metrics, statuses, strict=True):
                w.writerow([name, kind, *[f"{v:.9g}" for v in row], st])
    return result


def _mat_units(plant_kind: str) -> dict[str, str]:
    """Units of the .mat variables: the valve's positions in % stroke and input in %; the linear
    plant's in its own (unnamed) units."""
    if plant_kind == "valve":
        return {"t": "s", "x_ref": "% stroke", "x1": "% stroke", "u": "% input"}
    return {"t": "s", "x_ref": "plant units", "x1": "plant units", "u": "input units"}


def _write_traces(folder: Path, name: str, t: np.ndarray, sc: Scenario, x1: np.ndarray, y: np.ndarray,
                  u: np.ndarray, aux: np.ndarray, xhat: np.ndarray) -> None:
    n = t.shape[0]
    save_npz(folder / f"{name}.npz", {"t": t, "x1": x1, "y": y, "u": u, "aux": aux, "xhat": xhat,
                                      "reference": np.full(n, sc.target)})
    with open(folder / f"{name}.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "reference", "x1_true", "y_measured", "u", "aux",
                    *[f"xhat{i + 1}" for i in range(xhat.shape[1])]])
        for k in range(n):
            w.writerow([f"{t[k]:.6g}", f"{sc.target:.6g}", f"{x1[k]:.9g}", f"{y[k]:.9g}", f"{u[k]:.9g}",
                        f"{aux[k]:.9g}", *[f"{v:.9g}" for v in xhat[k]]])


def _plot(path: Path | None, t: np.ndarray, sc: Scenario, x: np.ndarray, y: np.ndarray, u: np.ndarray,
          aux: np.ndarray, xhat: np.ndarray, aux_label: str, fig: Figure | None = None) -> Figure:
    """The four-panel figure of one scenario against t [ms] (position, u, *aux*, x2), written
    to *path* when given; drawn without pyplot (:mod:`tuning.figure`)."""
    fig = new_figure(fig, (8, 9))
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(t * 1e3, y, lw=0.6, color="0.6", label="measured x1")
    axes[0].plot(t * 1e3, x, lw=1.0, label="true x1")
    axes[0].plot(t * 1e3, np.full_like(t, sc.target), "k--", lw=0.8, label="reference")
    axes[0].set_ylabel("position")
    axes[0].legend(fontsize=7, loc="best")
    axes[1].plot(t * 1e3, u, lw=0.8)
    axes[1].set_ylabel("u")
    axes[2].plot(t * 1e3, aux, lw=0.8)
    axes[2].set_ylabel(aux_label)
    dt = t[1] - t[0] if t.size > 1 else 1.0
    v_true = np.gradient(x, dt)
    axes[3].plot(t * 1e3, v_true, lw=1.0, label="true x2 (d/dt of true x1)")
    axes[3].plot(t * 1e3, xhat[:, 1], lw=0.8, label="estimated x2")
    axes[3].set_ylabel("x2")
    axes[3].legend(fontsize=7, loc="best")
    axes[3].set_xlabel("t [ms]")
    axes[0].set_title(sc.name or f"{sc.start} -> {sc.target}")
    return save_figure(fig, path, dpi=80)
