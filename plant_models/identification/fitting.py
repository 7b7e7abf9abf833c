"""Fitting the paper's third-order linear valve model from a recorded trace.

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

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize, signal

from plant_models.errors import PlantModelError
from plant_models.identification.model_file import (
    LinearModelConfig,
    _discrete_tf,
    simulate_linear_model,
)
from plant_models.identification.recording import load_trace

__all__ = ["identify_from_trace", "nrmse_percent", "static_map_from_trace"]


def nrmse_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """100 * ||y - yhat|| / ||y - mean(y)|| [%] (0 = perfect, 100 = as good as the mean)."""
    y = np.asarray(y, float)
    d = np.linalg.norm(y - y.mean())
    if d == 0.0:
        raise PlantModelError("y is constant: NRMSE undefined")
    return float(100.0 * np.linalg.norm(y - np.asarray(yhat, float)) / d)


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
        raise PlantModelError("area must be a non-empty string")
    if not 0.1 <= fit_fraction < 1.0:
        raise PlantModelError(f"fit_fraction must be in [0.1, 1), got {fit_fraction}")
    tr = load_trace(trace)
    t, u, y = tr["t"], tr["u"], tr["x1"]
    n = t.size
    if n < 200 or n_rest < 1 or n_rest > n // 10:
        raise PlantModelError(f"n_rest must be in [1, n/10] and the trace at least 200 samples "
                              f"(n={n}, n_rest={n_rest})")
    steps = np.diff(t)
    dt = float(np.round((t[-1] - t[0]) / (n - 1), 12))
    if not dt > 0.0 or np.max(np.abs(steps - dt)) > 1e-6 * dt + 1e-12:
        raise PlantModelError("trace: t must be uniformly sampled and increasing")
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
    assert best is not None  # starts holds at least the three pole guesses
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


def static_map_from_trace(trace: dict[str, Any] | str | Path, x_grid: Sequence[float], *,
                          window: int = 200, tol_percent: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """(x (G,), u (G,)) of the rest points of a trace averaged around each grid position
    (rest windows of *window* samples with peak-to-peak x1 <= *tol_percent*, mean (x1, u)
    pairs averaged in bins around each grid position; see plant_models.identification.static_map).

    Raises:
        PlantModelError: a grid position without rest data.
    """
    tr = load_trace(trace)
    x1, u = tr["x1"], tr["u"]
    n = x1.size // window
    xs, us = [], []
    for k in range(n):
        seg = slice(k * window, (k + 1) * window)
        if np.ptp(x1[seg]) <= tol_percent:
            xs.append(float(np.mean(x1[seg])))
            us.append(float(np.mean(u[seg])))
    grid = np.asarray(x_grid, float)
    edges = np.concatenate([[-np.inf], 0.5 * (grid[1:] + grid[:-1]), [np.inf]])
    xs_a, us_a = np.asarray(xs), np.asarray(us)
    out_x, out_u = np.empty(grid.size), np.empty(grid.size)
    for i in range(grid.size):
        sel = (xs_a >= edges[i]) & (xs_a < edges[i + 1]) & (np.abs(xs_a - grid[i]) <= 2.0 * tol_percent + 1e-9) \
            if xs_a.size else np.zeros(0, bool)
        if not np.any(sel):
            raise PlantModelError(f"static map: no rest data near x = {grid[i]} %")
        out_x[i] = float(np.mean(xs_a[sel]))
        out_u[i] = float(np.mean(us_a[sel]))
    return out_x, out_u
