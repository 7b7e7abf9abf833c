"""A run's archive as a MATLAB ``.mat`` file (``mptsc front export RUN --mat FILE``,
:func:`export_mat`).

Variables (names by the rule of :mod:`mptsc.mat_file`: ``g0-i8`` -> ``g0_i8``; ``units``: the
unit of each variable as text, ``units.traces`` of the trace fields):

* ``ids`` (n, 1) cell of the evaluation ids as recorded; ``names`` (n, 1) cell of their MATLAB
  names; ``statuses`` (n, 1) cell;
* ``var_names`` (1, V) cell and ``P`` (n, V): the decision variables in natural units;
* ``objective_names`` (1, 3) cell and ``F`` (n, 3): rise time [s], settling time [s],
  overshoot [%];
* ``constraint_names`` (1, m) cell and ``G`` (n, m): the constraints, <= 0 is feasible;
* ``front`` (k, 1): the rows (1-based, as MATLAB indexes) of the feasible non-dominated set;
  ``knee``: the knee's row (1-based; 0 when the front is empty), ``knee_id`` its id;
* ``traces``: a 1 x k struct array over the front members that have stored traces, fields
  ``id`` (the original id), ``name`` (its MATLAB name) and ``scenarios`` (a 1 x S struct array:
  ``name``, ``t`` [s], ``x_ref``, ``x1``, ``u`` (n_s, 1) [%]); ``members``: a struct with one
  field per such member, named by its MATLAB name, holding the same ``scenarios`` (so
  ``members.g0_i8.scenarios(1).x1``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mptsc.mat_file import matlab_names, save_mat, struct_array
from tuning.front.run_reader import RunReader
from tuning.pareto import knee_index
from tuning.sim.metrics import OBJECTIVE_NAMES

__all__ = ["OBJECTIVE_UNITS", "TRACE_UNITS", "archive_mat_variables", "export_mat"]

#: units of the objectives, in the order of OBJECTIVE_NAMES
OBJECTIVE_UNITS = ("s", "s", "%")
#: units of the trace fields
TRACE_UNITS = {"t": "s", "x_ref": "% stroke", "x1": "% stroke", "u": "% input"}


def _cells(texts: list[str], column: bool = True) -> np.ndarray:
    arr = np.empty((len(texts), 1) if column else (1, len(texts)), dtype=object)
    arr.flat[:] = list(texts)
    return arr


def archive_mat_variables(reader: RunReader) -> dict[str, Any]:
    """The variables of the module doc, without ``units``."""
    archive = reader.archive()
    names = matlab_names(archive.ids)
    front = archive.front_indices()
    knee = int(front[knee_index(archive.F[front])]) if len(front) else -1
    records = []
    for i in front:
        trace = reader.trace(archive.ids[i])
        if trace is None:
            continue
        scenarios = struct_array([{"name": sc, "t": tr["t"], "x_ref": tr["x_ref"], "x1": tr["x1"], "u": tr["u"]}
                                  for sc, tr in trace.items()])
        records.append({"id": archive.ids[i], "name": names[i], "scenarios": scenarios})
    return {
        "ids": _cells(archive.ids), "names": _cells(names), "statuses": _cells(list(archive.statuses)),
        "var_names": _cells(list(archive.var_names), column=False), "P": archive.P,
        "objective_names": _cells(list(OBJECTIVE_NAMES), column=False), "F": archive.F,
        "constraint_names": _cells(list(archive.constraint_names), column=False), "G": archive.G,
        "front": (np.asarray(front, float) + 1.0)[:, None], "knee": float(knee + 1),
        "knee_id": archive.ids[knee] if knee >= 0 else "",
        "traces": struct_array(records),
        "members": {r["name"]: {"id": r["id"], "scenarios": r["scenarios"]} for r in records},
    }


def export_mat(reader: RunReader, path: str | Path) -> Path:
    """Write the run's archive, front, knee and the front members' traces as .mat (module doc);
    returns the path."""
    variables = archive_mat_variables(reader)
    units: dict[str, str | dict[str, str]] = {
        "P": "natural units of each decision variable (var_names)",
        "F": ", ".join(f"{n} [{u}]" for n, u in zip(OBJECTIVE_NAMES, OBJECTIVE_UNITS, strict=True)),
        "G": "<= 0 feasible", "front": "1-based rows", "knee": "1-based row", "traces": dict(TRACE_UNITS),
    }
    return save_mat(path, variables, units)
