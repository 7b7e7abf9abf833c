"""Identification experiments on the simulated valve: closed-loop excitation per operating
area, and reading recorded traces: npz / CSV here, MF4 (:mod:`.trace_mf4`) and MATLAB .mat
(:mod:`.trace_mat`) with channels of their own names and rates (:func:`read_recording`).

Sampling convention of a trace: ``u[k]`` is the controller output of sample k, ``x1[k]`` the
position measured at the end of sample k (time ``t[k]``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from plant_models.errors import PlantModelError
from plant_models.identification.trace_channels import Recording
from plant_models.identification.trace_mat import read_mat_trace
from plant_models.identification.trace_mf4 import read_mf4_trace
from plant_models.reference_pid import simulate_closed_loop_pid
from plant_models.valve_config import ValveConfig, load_valve_config
from plant_models.valve_params import valve_param_vector

__all__ = ["AREAS", "RECORDING_SUFFIXES", "AreaSpec", "load_trace", "read_recording", "record_identification_trace",
           "record_static_map_trace"]

#: file types a trace is read from (:func:`read_recording`)
RECORDING_SUFFIXES = (".npz", ".csv", ".mf4", ".mat")


@dataclass(frozen=True)
class AreaSpec:
    """Closed-loop excitation of one operating area.

    center_percent: operating point x1 [%]; ref_half_range_percent: reference
    levels drawn uniformly in center +/- this [%]; hold_ms: (min, max) hold time
    of a level [ms]; dither_percent: amplitude of a PRBS added to the controller
    output [%]; dither_hold_ms: PRBS bit length [ms]; duration_s: trace length [s];
    rest_ms: initial rest period [ms].
    """

    center_percent: float
    ref_half_range_percent: float
    hold_ms: tuple[float, float]
    dither_percent: float
    dither_hold_ms: float = 1.0
    duration_s: float = 3.0
    rest_ms: float = 20.0


AREAS: dict[str, AreaSpec] = {
    "small": AreaSpec(center_percent=0.0, ref_half_range_percent=5.0, hold_ms=(5.0, 40.0), dither_percent=1.5),
    "large": AreaSpec(center_percent=0.0, ref_half_range_percent=70.0, hold_ms=(10.0, 50.0), dither_percent=5.0),
}


def _area(area: str) -> AreaSpec:
    if area not in AREAS:
        raise PlantModelError(f"area must be one of {sorted(AREAS)}, got {area!r}")
    return AREAS[area]


def record_identification_trace(
    valve_cfg: ValveConfig | str | Path, area: str, seed: int, *, pressure_bar: float | None = None
) -> dict[str, np.ndarray]:
    """Record an identification experiment on the simulated valve.

    The valve runs under the reference PI loop (:mod:`plant_models.reference_pid`)
    so that it stays inside the area; the reference is a random multi-level step
    pattern and a PRBS is added to the controller output.  The trace starts with
    ``rest_ms`` at rest at the operating point.

    Parameters
    ----------
    valve_cfg: valve configuration or its TOML path.
    area: key of :data:`AREAS` (``"small"`` or ``"large"``).
    seed: seeds the excitation and the sensor noise.
    pressure_bar: optional supply-pressure override [bar].

    Returns
    -------
    dict
        ``t`` [s], ``u`` [%] (applied, clipped), ``x1`` [%] (measured sensor signal),
        ``x1_true`` [%], ``r`` [%]; all float64 ``(n,)``.
    """
    spec = _area(area)
    cfg = valve_cfg if isinstance(valve_cfg, ValveConfig) else load_valve_config(valve_cfg)
    params = valve_param_vector(cfg, pressure_bar=pressure_bar)
    dt = cfg.simulation.sample_time_us * 1e-6
    n = int(round(spec.duration_s / dt))
    n_rest = int(round(spec.rest_ms * 1e-3 / dt))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x1D]))
    r = np.full(n, spec.center_percent)
    k = n_rest
    while k < n:
        hold = int(round(rng.uniform(*spec.hold_ms) * 1e-3 / dt))
        r[k : k + hold] = spec.center_percent + rng.uniform(-1.0, 1.0) * spec.ref_half_range_percent
        k += hold
    bit = max(int(round(spec.dither_hold_ms * 1e-3 / dt)), 1)
    n_bits = -(-(n - n_rest) // bit)
    prbs = np.repeat(rng.choice([-1.0, 1.0], size=n_bits), bit)[: n - n_rest]
    u_ff = np.concatenate([np.zeros(n_rest), spec.dither_percent * prbs])
    out = simulate_closed_loop_pid(params, r, spec.center_percent, int(seed), u_ff=u_ff)
    return {"t": out["t"], "u": out["u"], "x1": out["y"], "x1_true": out["x1"], "r": r}


def read_recording(path: str | Path, signals: str | Mapping[str, str] | None = None,
                   raster_s: float | None = None) -> Recording:
    """A recorded trace file on one raster, with its sample time (:class:`Recording`).

    ``.npz`` / ``.csv``: the columns ``t``, ``u``, ``x1`` (already on one raster; *signals* and
    *raster_s* must be None). ``.mf4`` (:func:`.trace_mf4.read_mf4_trace`) and ``.mat``
    (:func:`.trace_mat.read_mat_trace`): the channels named by *signals* (``"u=NAME,x1=NAME"``
    or a mapping; default ``u``, ``x1``), resampled onto *raster_s* [s] (default: ``x1``'s own
    raster; :mod:`.trace_channels`).

    Raises:
        PlantModelError: unsupported file type, missing or bad channel (one line naming the file
            and the channel), *signals* or *raster_s* given for npz/CSV.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".mf4":
        return read_mf4_trace(p, signals, raster_s)
    if suffix == ".mat":
        return read_mat_trace(p, signals, raster_s)
    if suffix not in RECORDING_SUFFIXES:
        raise PlantModelError(f"{p}: unsupported trace file type {p.suffix!r} (use {', '.join(RECORDING_SUFFIXES)})")
    if signals is not None or raster_s is not None:
        raise PlantModelError(f"{p}: --signals and --raster are for .mf4 and .mat recordings; "
                              f"{suffix} traces have the columns t, u, x1 on one raster")
    trace = load_trace(p)
    steps = np.diff(trace["t"])
    dt = float(np.median(steps)) if steps.size else float("nan")
    return Recording(trace=trace, sample_time_s=dt, source=str(p))


def load_trace(trace: dict[str, Any] | str | Path) -> dict[str, np.ndarray]:
    """``t``, ``u``, ``x1`` (float64, equal length, finite) of a trace dict or npz/CSV file
    (an ``.mf4`` / ``.mat`` file: its channels ``u`` and ``x1``, see :func:`read_recording`).

    Raises:
        ValueError: unsupported file, missing or non-finite column (named).
    """
    if isinstance(trace, (str, Path)):
        p = Path(trace)
        if p.suffix.lower() in (".mf4", ".mat"):
            return read_recording(p).trace
        if p.suffix == ".npz":
            with np.load(p) as z:
                data = {k: z[k] for k in z.files}
        elif p.suffix == ".csv":
            arr = np.genfromtxt(p, delimiter=",", names=True)
            data = {k: arr[k] for k in arr.dtype.names or ()}
        else:
            raise PlantModelError(f"trace: unsupported file type {p.suffix!r} (use {', '.join(RECORDING_SUFFIXES)})")
    elif isinstance(trace, dict):
        data = trace
    else:
        raise PlantModelError(f"trace must be a dict or a path, got {type(trace).__name__}")
    out = {}
    for key in ("t", "u", "x1"):
        if key not in data:
            raise PlantModelError(f"trace: missing column {key!r}")
        out[key] = np.asarray(data[key], dtype=float).ravel()
        if not np.all(np.isfinite(out[key])):
            raise PlantModelError(f"trace: column {key!r} has non-finite values")
    if not out["t"].size == out["u"].size == out["x1"].size:
        raise PlantModelError("trace: columns t, u, x1 must have equal length")
    return out


def record_static_map_trace(valve_cfg: ValveConfig | str | Path, x_levels: Sequence[float], *,
                            hold_ms: float = 60.0, pressure_bar: float | None = None,
                            seed: int = 1) -> dict[str, np.ndarray]:
    """A staircase of set points *x_levels* [% stroke], each held *hold_ms*, on the simulated
    valve under the reference PI loop (sensor noise seeded by *seed*): ``t``, ``u``, ``x1``,
    ``r`` (float64 (n,))."""
    cfg = valve_cfg if isinstance(valve_cfg, ValveConfig) else load_valve_config(valve_cfg)
    params = valve_param_vector(cfg, pressure_bar=pressure_bar)
    dt = cfg.simulation.sample_time_us * 1e-6
    hold = int(round(hold_ms * 1e-3 / dt))
    r = np.repeat(np.asarray(x_levels, float), hold)
    out = simulate_closed_loop_pid(params, r, float(x_levels[0]), int(seed))
    return {"t": out["t"], "u": out["u"], "x1": out["y"], "r": r}
