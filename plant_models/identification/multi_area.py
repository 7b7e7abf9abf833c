"""Identifying a set of local linear models, one per operating area, on the simulated valve or
from recorded traces (:mod:`plant_models.identification.model_set` holds and schedules them)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from plant_models.identification.fitting import (
    identify_from_trace,
    static_map_from_trace,
)
from plant_models.identification.model_set import ModelSet, ScheduleConfig
from plant_models.identification.recording import (
    record_identification_trace,
    record_static_map_trace,
)
from plant_models.identification.static_map import StaticMapConfig

__all__ = ["STATIC_MAP_GRID", "identify_model_set", "identify_static_map"]

#: positions [% stroke] of the shipped static map (every 10 % within +-90 %)
STATIC_MAP_GRID: tuple[float, ...] = tuple(float(x) for x in np.arange(-90.0, 91.0, 10.0))


def identify_static_map(trace: dict[str, Any] | str | Path | None = None, *, valve: str | Path | None = None,
                        x_grid: Sequence[float] = STATIC_MAP_GRID, pressure_bar: float | None = None,
                        seed: int = 1) -> StaticMapConfig:
    """The holding-input map from a recording at rest (*trace*), or recorded on the simulated
    *valve* as a staircase over *x_grid* at *pressure_bar* (default the valve file's)."""
    if trace is None and valve is not None:
        trace = record_static_map_trace(valve, x_grid, pressure_bar=pressure_bar, seed=seed)
        where = f"simulated valve {Path(valve).name}, staircase under the reference PI loop, seed {seed}"
    elif trace is not None and valve is None:
        where = f"trace {Path(trace).name}" if isinstance(trace, (str, Path)) else "trace"
    else:
        raise ValueError("identify_static_map: give either trace or valve")
    x, u = static_map_from_trace(trace, x_grid)
    return StaticMapConfig(x_percent=[float(v) for v in x], u_percent=[float(v) for v in u],
                           pressure_bar=pressure_bar, provenance=f"{where}; rest windows averaged per position")


def identify_model_set(
    traces: Mapping[str, dict[str, Any] | str | Path] | None = None,
    thresholds_percent: Sequence[float] = (),
    *,
    valve: str | Path | None = None,
    areas: Sequence[str] = (),
    seed: int = 1,
    pressure_bar: float | None = None,
    fit_fraction: float = 0.7,
    static_map: StaticMapConfig | None = None,
) -> tuple[ModelSet, dict[str, dict[str, Any]]]:
    """One model per area, in the order given (the first is the observer's and serves the
    smallest remaining steps), scheduled by *thresholds_percent* (% stroke, ascending, one fewer
    than areas); *static_map* (:func:`identify_static_map`) goes into the file as is.

    Either *traces* ({area: trace dict or .npz/.csv path}, in order) or *valve* (a valve config:
    record each of *areas* with :func:`record_identification_trace`, seed *seed*).

    Returns:
        (the model set, {area: fit report without ``x1_hat``}).
    """
    if traces is None and valve is not None:
        traces = {a: record_identification_trace(valve, a, seed, pressure_bar=pressure_bar) for a in areas}
        where = f"simulated valve {Path(valve).name}, reference PI loop, seed {seed}"
    elif traces is not None and valve is None:
        where = "recorded traces"
    else:
        raise ValueError("identify_model_set: give either traces or valve")
    models, reports = [], {}
    for area, trace in traces.items():
        src = f" ({Path(trace).name})" if isinstance(trace, (str, Path)) else ""
        model, rep = identify_from_trace(trace, area, fit_fraction=fit_fraction,
                                         provenance=f"{where}, area {area!r}{src}; output-error fit, "
                                                    f"first {fit_fraction:.0%} estimation")
        rep.pop("x1_hat")
        models.append(model)
        reports[area] = rep
    return ModelSet(schedule=ScheduleConfig(thresholds_percent=[float(t) for t in thresholds_percent]),
                    models=models, static_map=static_map), reports
