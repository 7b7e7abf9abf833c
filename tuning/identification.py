"""Identification of the paper's third-order linear valve model from a recorded trace.

Model (Makarow et al., CCTA 2017, eq. (7) without the virtual integrator)::

    x1''' = -a2 x1'' - a1 x1' - a0 x1 + b0 u        (x1 in % stroke, u in %, t in s)

fitted in *deviation* form around the operating point at which the trace
starts at rest (``x1 - x1_op`` driven by ``u - u_op``).  The fit is an
output-error fit: the continuous model, discretised exactly (zero-order hold,
``expm``) at the trace sample time, is simulated from rest and its output is
fitted to the measured x1 with :func:`scipy.optimize.least_squares` over the log
of the time-scaled coefficients (a2 dt, a1 dt^2, a0 dt^3, b0 dt^3), started from
an ARX (equation-error) estimate and a few pole guesses.  Fit quality is the
NRMSE (% of the signal's standard deviation) on the held-out tail of the trace.

Sampling convention of a trace: ``u[k]`` is the controller output of sample k,
``x1[k]`` the position measured at the end of sample k (time ``t[k]``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomllib
from pydantic import BaseModel, ConfigDict, Field, model_validator
from scipy import linalg, optimize, signal

from plant_models.reference_pid import simulate_closed_loop_pid
from plant_models.valve import ValveConfig, load_valve_config, valve_param_vector

__all__ = [
    "AREAS",
    "AreaSpec",
    "LinearModelConfig",
    "load_linear_model",
    "save_linear_model",
    "simulate_linear_model",
    "nrmse_percent",
    "record_identification_trace",
    "identify_from_trace",
    "generate_default_models",
]


# --------------------------------------------------------------------- schema
class LinearModelConfig(BaseModel):
    """Identified linear model ``x1''' = -a2 x1'' - a1 x1' - a0 x1 + b0 u`` (deviation form).

    Units: a2 [1/s], a1 [1/s^2], a0 [1/s^3], b0 [1/s^3] (x1 and u both in %).
    Steady state: ``x1 - x1_op = b0/a0 (u - u_op)``.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    a2: float = Field(gt=0.0)
    a1: float = Field(gt=0.0)
    a0: float = Field(gt=0.0)
    b0: float
    sample_time_s: float = Field(gt=0.0, description="sample time of the identification data [s]")
    area: str = Field(min_length=1, description="operating area the model is valid for")
    operating_point_percent: float = Field(description="x1 at which the trace started at rest [%]")
    u_operating_point_percent: float = Field(description="u holding the operating point [%]")
    x1_range_percent: tuple[float, float] = Field(description="x1 range covered by the data [%]")
    nrmse_percent: float = Field(ge=0.0, description="NRMSE of the simulated output on held-out data [%]")
    nrmse_estimation_percent: float = Field(ge=0.0, description="NRMSE on the estimation data [%]")
    provenance: str = Field(default="", description="where the data and the fit came from")

    @model_validator(mode="after")
    def _stable(self) -> "LinearModelConfig":
        if self.b0 == 0.0:
            raise ValueError("b0 must be non-zero")
        if not self.a2 * self.a1 > self.a0:
            raise ValueError("model is not asymptotically stable (needs a2 * a1 > a0)")
        if self.x1_range_percent[0] > self.x1_range_percent[1]:
            raise ValueError("x1_range_percent must be (low, high)")
        return self

    def continuous_state_space(self) -> tuple[np.ndarray, np.ndarray]:
        """Companion form with state [x1, x1', x1'']: A float64 ``(3, 3)``, B float64 ``(3, 1)``."""
        return _companion(self.a2, self.a1, self.a0, self.b0)

    def discrete_state_space(self, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Exact ZOH discretisation at ``dt`` [s] (default ``sample_time_s``): Phi ``(3, 3)``, Gamma ``(3, 1)``."""
        h = self.sample_time_s if dt is None else dt
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        a, b = self.continuous_state_space()
        return _zoh(a, b, h)

    def poles(self) -> np.ndarray:
        """Continuous poles [1/s], complex ``(3,)``."""
        return np.roots([1.0, self.a2, self.a1, self.a0])

    @property
    def dc_gain(self) -> float:
        """b0 / a0 [% stroke per % u]."""
        return self.b0 / self.a0


def _companion(a2: float, a1: float, a0: float, b0: float) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-a0, -a1, -a2]])
    b = np.array([[0.0], [0.0], [b0]])
    return a, b


def _zoh(a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = a.shape[0], b.shape[1]
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = a * h
    blk[:n, n:] = b * h
    e = linalg.expm(blk)
    return e[:n, :n], e[:n, n:]


def load_linear_model(path: str | Path) -> LinearModelConfig:
    """Read and validate an identified model TOML (e.g. ``configs/valve_model_small.toml``).

    Raises
    ------
    ValueError
        if the file is not valid TOML; pydantic.ValidationError for bad fields.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"path: {p} is not valid TOML: {exc}") from exc
    return LinearModelConfig.model_validate(data)


def save_linear_model(model: LinearModelConfig, path: str | Path, header: str = "") -> None:
    """Write ``model`` as TOML; ``header`` lines become comments at the top."""
    lines = [f"# {ln}".rstrip() for ln in header.splitlines()]
    lines += [
        "# x1''' = -a2 x1'' - a1 x1' - a0 x1 + b0 u   (deviation form around the operating point;",
        "# x1, u in %, t in s).  Schema: tuning.identification.LinearModelConfig",
        "",
        f"a2 = {model.a2!r}   # [1/s]",
        f"a1 = {model.a1!r}   # [1/s^2]",
        f"a0 = {model.a0!r}   # [1/s^3]",
        f"b0 = {model.b0!r}   # [1/s^3]  (DC gain b0/a0 = {model.dc_gain:.4g} %/%)",
        f"sample_time_s = {model.sample_time_s!r}",
        f"area = {json.dumps(model.area)}",
        f"operating_point_percent = {model.operating_point_percent!r}",
        f"u_operating_point_percent = {model.u_operating_point_percent!r}",
        f"x1_range_percent = [{model.x1_range_percent[0]!r}, {model.x1_range_percent[1]!r}]",
        f"nrmse_percent = {model.nrmse_percent!r}   # held-out data",
        f"nrmse_estimation_percent = {model.nrmse_estimation_percent!r}",
        f"provenance = {json.dumps(model.provenance)}",
        "",
    ]
    Path(path).write_text("\n".join(lines), encoding="utf-8")


# ------------------------------------------------------------------ simulation
def simulate_linear_model(a2: float, a1: float, a0: float, b0: float, dt: float, u: np.ndarray) -> np.ndarray:
    """Output of the ZOH-discretised model from rest, same convention as a trace.

    ``y[k] = x1((k+1) dt)`` after ``u[0..k]`` were applied (each held for ``dt``).

    Parameters
    ----------
    a2, a1, a0, b0: model coefficients [1/s, 1/s^2, 1/s^3, 1/s^3].
    dt: sample time [s].
    u: input deviations [%], shape ``(n,)``.

    Returns
    -------
    numpy.ndarray
        float64 ``(n,)`` position deviations [%].
    """
    # time-scaled companion form (tau = t/dt) keeps expm well conditioned
    num, den = _discrete_tf(a2 * dt, a1 * dt**2, a0 * dt**3, b0 * dt**3)
    return signal.lfilter(num, den, np.asarray(u, dtype=float))


def _discrete_tf(s2: float, s1: float, s0: float, sb: float) -> tuple[np.ndarray, np.ndarray]:
    a, b = _companion(s2, s1, s0, sb)
    phi, gam = _zoh(a, b, 1.0)
    num, den = signal.ss2tf(phi, gam, np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 1)))
    # strictly proper: num[0, 0] == 0; dropping it advances the output by one sample
    return num[0, 1:], den


def nrmse_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """100 * ||y - yhat|| / ||y - mean(y)|| [%] (0 = perfect, 100 = as good as the mean)."""
    y = np.asarray(y, float)
    d = np.linalg.norm(y - y.mean())
    if d == 0.0:
        raise ValueError("y is constant: NRMSE undefined")
    return float(100.0 * np.linalg.norm(y - np.asarray(yhat, float)) / d)


# ------------------------------------------------------------------ excitation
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
        raise ValueError(f"area must be one of {sorted(AREAS)}, got {area!r}")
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


# ------------------------------------------------------------------ fitting
def _load_trace(trace: dict[str, Any] | str | Path) -> dict[str, np.ndarray]:
    if isinstance(trace, (str, Path)):
        p = Path(trace)
        if p.suffix == ".npz":
            with np.load(p) as z:
                data = {k: z[k] for k in z.files}
        elif p.suffix == ".csv":
            arr = np.genfromtxt(p, delimiter=",", names=True)
            data = {k: arr[k] for k in arr.dtype.names}
        else:
            raise ValueError(f"trace: unsupported file type {p.suffix!r} (use .npz or .csv)")
    elif isinstance(trace, dict):
        data = trace
    else:
        raise ValueError(f"trace must be a dict or a path, got {type(trace).__name__}")
    out = {}
    for key in ("t", "u", "x1"):
        if key not in data:
            raise ValueError(f"trace: missing column {key!r}")
        out[key] = np.asarray(data[key], dtype=float).ravel()
        if not np.all(np.isfinite(out[key])):
            raise ValueError(f"trace: column {key!r} has non-finite values")
    if not out["t"].size == out["u"].size == out["x1"].size:
        raise ValueError("trace: columns t, u, x1 must have equal length")
    return out


def _arx_guess(du: np.ndarray, dy: np.ndarray, dt: float) -> np.ndarray | None:
    """Equation-error ARX(3,3) -> continuous poles -> log scaled coefficients, or None."""
    y0, y1, y2, y3 = dy[3:], dy[2:-1], dy[1:-2], dy[:-3]
    u1, u2, u3 = du[2:-1], du[1:-2], du[:-3]
    phi = np.column_stack([-y1, -y2, -y3, u1, u2, u3])
    theta, *_ = np.linalg.lstsq(phi, y0, rcond=None)
    zp = np.roots(np.r_[1.0, theta[:3]])
    if np.any(np.abs(zp) >= 1.0) or np.any(np.abs(zp) < 1e-6):
        return None
    sp = np.log(zp.astype(complex))  # poles in tau = t/dt
    c = np.real(np.poly(sp))
    s2, s1, s0 = c[1], c[2], c[3]
    if not (s2 > 0 and s1 > 0 and s0 > 0):
        return None
    gain = np.sum(theta[3:]) / (1.0 + np.sum(theta[:3]))
    if not np.isfinite(gain) or gain <= 0:
        return None
    return np.log([s2, s1, s0, gain * s0])


def _pole_guess(omega_tau: float, du: np.ndarray, dy: np.ndarray, sl: slice) -> np.ndarray:
    s2, s1, s0 = 3 * omega_tau, 3 * omega_tau**2, omega_tau**3
    num, den = _discrete_tf(s2, s1, s0, s0)  # unit DC gain
    g = signal.lfilter(num, den, du)[sl]
    k = float(np.dot(g, dy[sl]) / max(np.dot(g, g), 1e-300))
    return np.log([s2, s1, s0, max(k, 1e-9) * s0])


def identify_from_trace(
    trace: dict[str, Any] | str | Path,
    area: str,
    *,
    fit_fraction: float = 0.7,
    n_rest: int = 100,
    provenance: str = "",
) -> tuple[LinearModelConfig, dict[str, Any]]:
    """Fit a2, a1, a0, b0 to a trace by output-error least squares.

    Parameters
    ----------
    trace:
        dict or ``.npz``/``.csv`` path with ``t`` [s], ``u`` [%], ``x1`` [%], shape ``(n,)``,
        uniformly sampled, starting at rest for at least ``n_rest`` samples.
    area:
        label of the operating area, stored in the model (any non-empty string).
    fit_fraction:
        leading fraction of the trace used for the fit; the rest is held out.
    n_rest:
        number of initial samples averaged for the operating point.
    provenance:
        free text stored in the model.

    Returns
    -------
    (LinearModelConfig, dict)
        the model and a report: ``nrmse_holdout_percent``, ``nrmse_estimation_percent``,
        ``n_fit``, ``n_holdout``, ``nfev``, ``starts`` (initial cost of each start),
        ``x1_hat`` (simulated model output, absolute %, ``(n,)``).
    """
    if not isinstance(area, str) or not area:
        raise ValueError("area must be a non-empty string")
    if not 0.1 <= fit_fraction < 1.0:
        raise ValueError(f"fit_fraction must be in [0.1, 1), got {fit_fraction}")
    tr = _load_trace(trace)
    t, u, y = tr["t"], tr["u"], tr["x1"]
    n = t.size
    if n < 200 or n_rest < 1 or n_rest > n // 10:
        raise ValueError(f"n_rest must be in [1, n/10] and the trace at least 200 samples (n={n}, n_rest={n_rest})")
    steps = np.diff(t)
    dt = float(np.round((t[-1] - t[0]) / (n - 1), 12))
    if not dt > 0.0 or np.max(np.abs(steps - dt)) > 1e-6 * dt + 1e-12:
        raise ValueError("trace: t must be uniformly sampled and increasing")
    u_op = float(np.mean(u[:n_rest]))
    y_op = float(np.mean(y[:n_rest]))
    du, dy = u - u_op, y - y_op
    n_fit = int(round(fit_fraction * n))
    sl = slice(0, n_fit)
    scale = float(np.std(dy[sl])) or 1.0

    def resid(theta: np.ndarray) -> np.ndarray:
        s2, s1, s0, sb = np.exp(theta)
        num, den = _discrete_tf(s2, s1, s0, sb)
        yh = signal.lfilter(num, den, du[sl])
        r = (yh - dy[sl]) / scale
        return np.clip(np.nan_to_num(r, nan=1e6, posinf=1e6, neginf=-1e6), -1e6, 1e6)

    starts = []
    g = _arx_guess(du[sl], dy[sl], dt)
    if g is not None:
        starts.append(g)
    for f_hz in (30.0, 100.0, 300.0):
        starts.append(_pole_guess(2 * np.pi * f_hz * dt, du, dy, sl))
    best = None
    start_costs = []
    nfev = 0
    for th0 in starts:
        start_costs.append(float(0.5 * np.sum(resid(th0) ** 2)))
        res = optimize.least_squares(resid, th0, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=4000)
        nfev += res.nfev
        if best is None or res.cost < best.cost:
            best = res
    s2, s1, s0, sb = np.exp(best.x)
    a2, a1, a0, b0 = s2 / dt, s1 / dt**2, s0 / dt**3, sb / dt**3
    yhat = simulate_linear_model(a2, a1, a0, b0, dt, du) + y_op
    nrmse_est = nrmse_percent(y[:n_fit], yhat[:n_fit])
    nrmse_hold = nrmse_percent(y[n_fit:], yhat[n_fit:])
    model = LinearModelConfig(
        a2=float(a2),
        a1=float(a1),
        a0=float(a0),
        b0=float(b0),
        sample_time_s=dt,
        area=area,
        operating_point_percent=y_op,
        u_operating_point_percent=u_op,
        x1_range_percent=(float(np.min(y)), float(np.max(y))),
        nrmse_percent=nrmse_hold,
        nrmse_estimation_percent=nrmse_est,
        provenance=provenance,
    )
    report = {
        "nrmse_holdout_percent": nrmse_hold,
        "nrmse_estimation_percent": nrmse_est,
        "n_fit": n_fit,
        "n_holdout": n - n_fit,
        "nfev": nfev,
        "starts": start_costs,
        "x1_hat": yhat,
    }
    return model, report


def generate_default_models(
    valve_config: str | Path = "configs/valve_4wrpeh6.toml",
    out_dir: str | Path = "configs",
    seed: int = 1,
) -> dict[str, dict[str, Any]]:
    """Identify the shipped models ``valve_model_small.toml`` and ``valve_model_large.toml``.

    Records one trace per area (seed ``seed``), fits on its first 70 %, reports
    the NRMSE on the held-out 30 % and, as a second check, on an independent trace
    recorded with ``seed + 1``.  Returns ``{area: report}`` (without ``x1_hat``).
    """
    cfg = load_valve_config(valve_config)
    reports = {}
    for area in AREAS:
        tr = record_identification_trace(cfg, area, seed)
        prov = (
            f"simulated valve {cfg.name} ({Path(valve_config).as_posix()}), reference PI loop, "
            f"area {area!r} excitation {AREAS[area]}, seed {seed}; output-error fit, "
            "first 70 % estimation / last 30 % held out"
        )
        model, rep = identify_from_trace(tr, area, provenance=prov)
        val = record_identification_trace(cfg, area, seed + 1)
        yv = simulate_linear_model(model.a2, model.a1, model.a0, model.b0, model.sample_time_s,
                                   val["u"] - np.mean(val["u"][:100])) + np.mean(val["x1"][:100])
        rep["nrmse_validation_trace_percent"] = nrmse_percent(val["x1"], yv)
        rep.pop("x1_hat")
        header = (
            f"Identified linear valve model, area {area!r} (generated, do not edit by hand).\n"
            "Command:\n"
            '  python -c "from tuning.identification import generate_default_models as g; print(g())"\n'
            f"held-out NRMSE {rep['nrmse_holdout_percent']:.2f} %, "
            f"independent validation trace (seed {seed + 1}) NRMSE {rep['nrmse_validation_trace_percent']:.2f} %"
        )
        save_linear_model(model, Path(out_dir) / f"valve_model_{area}.toml", header)
        reports[area] = rep
    return reports
