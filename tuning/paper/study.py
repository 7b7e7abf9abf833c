"""The paper benchmark study: evaluation against the LQR, trajectory CSVs, params TOML, runs.

:func:`run_paper` (what ``mptsc paper`` calls) tunes, or replays from a params TOML, the MPTSC
of each scenario, evaluates it against the LQR reference and writes one trajectory CSV per run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, TypedDict

import numpy as np

from mptsc.config_io import read_toml, write_toml
from mptsc.fit import fit_percent
from tuning.paper.controller import (
    MptscParams,
    build_tables,
    input_pattern,
    mptsc_closed_loop,
)
from tuning.paper.plant import (
    CONSTRAINED_X_MAX,
    lqr_reference,
    reference_sequence,
    time_grid,
)
from tuning.paper.tuner import BUDGET, tune

# ------------------------------------------------------------------------ evaluation and files

#: CSV columns of a trajectory file.
CSV_COLUMNS = ("t", "x_ref", "x1_lqr", "u_lqr", "x1_mptsc", "u_mptsc", "x2_lqr", "x3_lqr",
               "x4_lqr", "x2_mptsc", "x3_mptsc", "x4_mptsc")


@dataclass
class Evaluation:
    """One evaluated MPTSC against the LQR: trajectories x (N+1, 4), u (N+1,), fit in %;
    inputs: the fixed part of the input set (all of it, or an adaptive set's coarse grid)."""

    params: MptscParams
    n_inputs: int
    fit_pct: float
    r_L: float
    lqr_max_abs_u: float
    t: np.ndarray
    x_ref: np.ndarray
    x_lqr: np.ndarray
    u_lqr: np.ndarray
    x_mptsc: np.ndarray
    u_mptsc: np.ndarray
    inputs: np.ndarray

    def record(self, trajectory_file: str, scenario: str) -> dict[str, Any]:
        """JSON-ready summary (fit, params, LQR figures, peak |x2|, |x3|, |u|, CSV path)."""
        return {
            "scenario": scenario,
            "n_inputs": self.n_inputs,
            "input_set": self.params.input_set,
            "fit_pct": self.fit_pct,
            "params": self.params.to_dict(),
            "r_L": self.r_L,
            "lqr_max_abs_u": self.lqr_max_abs_u,
            "max_abs_u_mptsc": float(np.max(np.abs(self.u_mptsc))),
            "max_abs_x2": float(np.max(np.abs(self.x_mptsc[:, 1]))),
            "max_abs_x3": float(np.max(np.abs(self.x_mptsc[:, 2]))),
            "trajectory_file": trajectory_file,
        }


def evaluate(params: MptscParams, n_inputs: int,
             lqr: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None) -> Evaluation:
    """Run the LQR (or take ``lqr`` from :func:`lqr_reference`) and the MPTSC; fit eq. (13)."""
    r_L, _, x_lqr, u_lqr = lqr if lqr is not None else lqr_reference()
    tables = build_tables(params, n_inputs)
    pattern = input_pattern(params, n_inputs)
    x, u = mptsc_closed_loop(tables, pattern)
    fixed = tables.inputs[: int(pattern[0])] if pattern[0] > 0 else tables.inputs  # adaptive: the coarse grid
    return Evaluation(params, n_inputs, fit_percent(x_lqr[:, 0], x[:, 0]), r_L,
                      float(np.max(np.abs(u_lqr))), time_grid(), reference_sequence(),
                      x_lqr, u_lqr, x, u, fixed)


def write_csv(evaluation: Evaluation, path: str) -> None:
    """Write the trajectories with the columns :data:`CSV_COLUMNS` (17 significant digits)."""
    e = evaluation
    data = np.column_stack([e.t, e.x_ref, e.x_lqr[:, 0], e.u_lqr, e.x_mptsc[:, 0], e.u_mptsc,
                            e.x_lqr[:, 1:], e.x_mptsc[:, 1:]])
    np.savetxt(path, data, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.17g")


def read_csv(path: str) -> dict[str, np.ndarray]:
    """Columns of a trajectory file by name, each of shape (N+1,)."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.asarray(data[name], dtype=np.float64) for name in data.dtype.names or ()}


def params_toml(entries: list[dict[str, Any]], command: str) -> str:
    """TOML text of tuned entries (each with scenario, n_inputs, fit_pct, params, ...)."""
    runs = []
    for entry in entries:
        run = {key: entry[key] for key in ("scenario", "n_inputs", "fit_pct", "r_L", "lqr_max_abs_u",
                                           "max_abs_x2", "max_abs_x3")}
        params = dict(entry["params"])
        params["x_max"] = [math.inf if v is None else v for v in params["x_max"]]
        run["params"] = params
        runs.append(run)
    return write_toml({"run": runs}, header=f"Produced by: {command}\nFit figures are the tuner's; "
                      "`mptsc paper --replay` recomputes them.")


class ShippedRun(TypedDict):
    """One ``[[run]]`` of a params file, as :func:`read_params_toml` returns it."""

    scenario: str
    n_inputs: int
    fit_pct: float
    params: MptscParams


def read_params_toml(path: str) -> list[ShippedRun]:
    """Entries of a params file written by :func:`params_toml` (params as :class:`MptscParams`)."""
    data = read_toml(path, what="--replay")
    runs = data.get("run")
    if not isinstance(runs, list) or not runs:
        raise ValueError(f"--replay: {path} has no [[run]] entries")
    entries: list[ShippedRun] = []
    for run in runs:
        raw = dict(run.get("params", {}))
        raw["x_max"] = [None if v == math.inf else v for v in raw.get("x_max", [math.inf] * 4)]
        try:
            scenario, n_inputs, fit_pct = str(run["scenario"]), int(run["n_inputs"]), float(run["fit_pct"])
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"--replay: {path}: a run lacks scenario, n_inputs or fit_pct") from None
        entries.append({"scenario": scenario, "n_inputs": n_inputs, "fit_pct": fit_pct,
                        "params": MptscParams.from_dict(raw)})
    return entries


# ---------------------------------------------------------------------------- the whole study

#: Number of inputs of the constrained scenario (as in Fig. 3).
CONSTRAINED_INPUTS = 71


@dataclass
class PaperStudy:
    """Everything ``mptsc paper`` produced: JSON records and the evaluations behind them."""

    records: list[dict[str, Any]]
    evaluations: list[Evaluation]
    constrained: Evaluation
    tuned: bool


def run_paper(n_inputs: list[int], out_dir: str, replay: str | None = None, seed: int = 1,
              budget: dict[str, tuple[int, int]] | None = None,
              input_set: str = "equidistant") -> PaperStudy:
    """Tune (or replay from ``replay``, a params TOML) the MPTSC for each entry of ``n_inputs``
    and the constrained scenario, evaluate against the LQR and write one CSV per run to
    ``out_dir`` (created). Records carry ``shipped_fit_pct`` when replaying. ``input_set``
    ("equidistant" or "adaptive"; every run, the constrained one too): ``n_inputs`` is the
    number of candidates per step either way; adaptive CSVs are named ``..._adaptive.csv``."""
    import os

    if not n_inputs or any(n < 2 for n in n_inputs):
        raise ValueError(f"--inputs: need integers >= 2, got {n_inputs}")
    if input_set not in ("equidistant", "adaptive"):
        raise ValueError(f"--input-set: expected 'equidistant' or 'adaptive', got {input_set!r}")
    if input_set == "adaptive" and min(n_inputs) < 3:
        raise ValueError(f"--inputs: the adaptive set needs >= 3 inputs, got {min(n_inputs)}")
    budgets = dict(BUDGET if budget is None else budget)
    os.makedirs(out_dir, exist_ok=True)
    lqr = lqr_reference()
    shipped = read_params_toml(replay) if replay is not None else None

    def params_for(scenario: str, n: int, x_max: tuple[float, float, float, float]
                   ) -> tuple[MptscParams, float | None]:
        if shipped is None:
            pop, gen = budgets[scenario]
            return tune(n, seed=seed, pop_size=pop, n_gen=gen, x_max=x_max,
                        input_set=input_set).params, None
        for entry in shipped:
            if (entry["scenario"] == scenario and entry["n_inputs"] == n
                    and entry["params"].input_set == input_set):
                return entry["params"], float(entry["fit_pct"])
        raise ValueError(f"--replay: {replay} has no {scenario} run with {n} {input_set} inputs")

    records: list[dict[str, Any]] = []
    evaluations: list[Evaluation] = []
    jobs: list[tuple[str, int, tuple[float, float, float, float]]] = [
        ("unconstrained", n, (math.inf,) * 4) for n in dict.fromkeys(n_inputs)]
    jobs.append(("constrained", CONSTRAINED_INPUTS, CONSTRAINED_X_MAX))
    for scenario, n, x_max in jobs:
        params, shipped_fit = params_for(scenario, n, x_max)
        evaluation = evaluate(params, n, lqr)
        suffix = "_adaptive" if input_set == "adaptive" else ""
        path = os.path.join(out_dir, f"trajectory_{scenario}_{n}{suffix}.csv")
        write_csv(evaluation, path)
        record = evaluation.record(path, scenario)
        if shipped_fit is not None:
            record["shipped_fit_pct"] = shipped_fit
        records.append(record)
        evaluations.append(evaluation)
    return PaperStudy(records, evaluations[:-1], evaluations[-1], shipped is None)
