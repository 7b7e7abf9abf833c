"""Identified models as MATLAB ``.mat`` files (``mptsc identify ... --mat FILE``,
:func:`save_model_mat`).

Variables (names and units: :mod:`mptsc.mat_file`), for a model set ``models`` is a 1 x M struct
array of the per-model fields, model 0 first; a single model is a set of one:

* per model: ``A`` (3, 3), ``B`` (3, 1), ``C`` (1, 3), ``D`` (1, 1) of the continuous system
  (``ss(A, B, C, D)`` in MATLAB; state [x1, x1', x1''], input ``u - u_op``, output ``x1 - x1_op``,
  t in s), ``Ad``, ``Bd`` its ZOH discretisation at ``Ts`` (``ss(Ad, Bd, C, D, Ts)``), ``Ts`` [s],
  ``a2, a1, a0, b0``, ``x1_op`` and ``u_op`` (the operating point [%]), ``x1_range`` (1, 2) [%],
  ``nrmse`` [%], ``area`` and ``provenance`` (text);
* ``schedule``: a struct with ``variable`` (``'remaining_step'``) and ``thresholds`` (1, M-1)
  [% stroke] (model i serves ``|x_ref - x̂1|`` from ``thresholds(i-1)`` to ``thresholds(i)``);
* ``units``: ``units.models`` the unit of every per-model field as text (``units.models.Ts =
  's'``; x1 and u in %, so ``B`` is in 1/s^3), ``units.schedule.thresholds``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mptsc.mat_file import save_mat, struct_array
from plant_models.identification.model_file import LinearModelConfig
from plant_models.identification.model_set import ModelSet, ScheduleConfig

__all__ = ["MODEL_UNITS", "model_mat_variables", "save_model_mat"]

#: unit of each per-model field and of the schedule's thresholds
MODEL_UNITS: dict[str, str] = {
    "A": "1/s, 1/s^2, 1/s^3 (companion form)", "B": "1/s^3", "C": "1", "D": "1", "Ad": "1", "Bd": "1", "Ts": "s",
    "a2": "1/s", "a1": "1/s^2",
    "a0": "1/s^3", "b0": "1/s^3", "x1_op": "% stroke", "u_op": "% input", "x1_range": "% stroke", "nrmse": "%",
    "thresholds": "% stroke",
}


def _record(m: LinearModelConfig) -> dict[str, Any]:
    a, b = m.continuous_state_space()
    ad, bd = m.discrete_state_space()
    c, d = m.output_matrices()
    return {"A": a, "B": b, "C": c, "D": d, "Ad": ad, "Bd": bd, "Ts": m.sample_time_s, "a2": m.a2, "a1": m.a1,
            "a0": m.a0, "b0": m.b0, "x1_op": m.operating_point_percent, "u_op": m.u_operating_point_percent,
            "x1_range": np.asarray(m.x1_range_percent, float)[None, :], "nrmse": m.nrmse_percent, "area": m.area,
            "provenance": m.provenance}


def model_mat_variables(model: LinearModelConfig | ModelSet) -> dict[str, Any]:
    """The variables of the module doc (``models`` struct array, ``schedule``), without ``units``."""
    model_set = model if isinstance(model, ModelSet) else ModelSet(schedule=ScheduleConfig(), models=[model])
    return {"models": struct_array([_record(m) for m in model_set.models]),
            "schedule": {"variable": model_set.schedule.variable,
                         "thresholds": np.asarray(model_set.schedule.thresholds_percent, float)[None, :]}}


def save_model_mat(model: LinearModelConfig | ModelSet, path: str | Path) -> Path:
    """Write a model or a model set as .mat (module doc); returns the path."""
    variables = model_mat_variables(model)
    per_model = {k: v for k, v in MODEL_UNITS.items() if k != "thresholds"}
    return save_mat(path, variables, units={"models": per_model, "schedule": {"thresholds": MODEL_UNITS["thresholds"]}})
