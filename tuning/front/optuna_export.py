"""A run's archive as a multi-objective Optuna study (``mptsc front export RUN --optuna URL``).

One trial per archived evaluation, in archive order (generation, index): the decision variables
as params with ``FloatDistribution(lower, upper, log)`` from the run's config, the three
objectives as values (directions all "minimize", metric names rise_time_s, settling_time_s,
overshoot_pct), the constraints both as user attributes ``g_<name>`` and in Optuna's own
``constraints`` system attribute (<= 0 is feasible, as in pymoo), so Optuna's Pareto-front and
hypervolume plots and ``optuna-dashboard`` tell feasible from infeasible trials. The status
(COMPLETE, RETRIED, CANDIDATE_FAULT, ...) and the id (``g3-i7``) are user attributes;
evaluations whose status is neither COMPLETE nor RETRIED, or whose objectives are not finite,
become FAIL trials without values (their archived penalty objectives kept as user attributes
``f_<name>``). Study user attributes: run, config sha256, hypervolume reference point.

Optuna is an optional dependency (``pip install mptsc[optuna]``, Optuna >= 3.2 for
FloatDistribution and ``set_metric_names``).
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from tuning.front.run_reader import RunReader
from tuning.sim.metrics import OBJECTIVE_NAMES

__all__ = ["export_optuna"]

#: archive statuses whose objectives are real measurements (the rest are penalties)
_MEASURED = ("COMPLETE", "RETRIED")


def _decision_bounds(reader: RunReader) -> dict[str, tuple[float, float, bool]]:
    decision = reader.config().get("decision", {})
    out = {}
    for name, spec in decision.items():
        out[name] = (float(spec["lower"]), float(spec["upper"]), bool(spec.get("log", False)))
    return out


def export_optuna(reader: RunReader, storage: str, study_name: str | None = None) -> Any:
    """Write the archive of *reader* into a new study *study_name* (default: the run's name) in
    the Optuna *storage* URL (e.g. ``sqlite:///study.db``) and return the ``optuna.Study``.
    Raises ValueError if the storage already holds a study of that name."""
    import optuna
    from optuna.distributions import BaseDistribution, FloatDistribution
    from optuna.trial import TrialState, create_trial

    archive = reader.archive()
    bounds = _decision_bounds(reader)
    missing = [n for n in archive.var_names if n not in bounds]
    if missing:
        raise ValueError(f"RUN: config.toml has no [decision.{missing[0]}] bounds")
    distributions: dict[str, BaseDistribution] = {
        n: FloatDistribution(bounds[n][0], bounds[n][1], log=bounds[n][2]) for n in archive.var_names}
    name = study_name or reader.name
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = optuna.create_study(storage=storage, study_name=name, directions=["minimize"] * len(OBJECTIVE_NAMES))
    except optuna.exceptions.DuplicatedStudyError:
        raise ValueError(f"--study: {storage} already holds a study named {name!r}") from None
    with warnings.catch_warnings():  # set_metric_names is marked experimental
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study.set_metric_names(list(OBJECTIVE_NAMES))
    study.set_user_attr("run", str(reader.path.resolve()))
    study.set_user_attr("config_sha256", reader.config_sha256())
    ref = reader.reference_point()
    study.set_user_attr("reference_point", None if ref is None else [float(v) for v in ref])

    trials = []
    for k, cid in enumerate(archive.ids):
        # decoded log variables can leave [lower, upper] by one rounding step (10 ** log10(hi))
        params = {n: float(min(max(archive.P[k, j], bounds[n][0]), bounds[n][1]))
                  for j, n in enumerate(archive.var_names)}
        g = [float(v) for v in archive.G[k]]
        f = archive.F[k]
        attrs: dict[str, Any] = {"id": cid, "status": archive.statuses[k]}
        attrs.update({f"g_{n}": v for n, v in zip(archive.constraint_names, g, strict=True)})
        measured = archive.statuses[k] in _MEASURED and bool(np.all(np.isfinite(f)))
        if not measured:
            attrs.update({f"f_{n}": (float(v) if math.isfinite(v) else None)
                          for n, v in zip(OBJECTIVE_NAMES, f, strict=True)})
        system = {"constraints": g} if g and all(math.isfinite(v) for v in g) else {}
        trials.append(create_trial(
            state=TrialState.COMPLETE if measured else TrialState.FAIL,
            values=[float(v) for v in f] if measured else None,
            params=params, distributions=distributions, user_attrs=attrs, system_attrs=system,
        ))
    study.add_trials(trials)
    return study
