"""Figures of :func:`tuning.front.diagnose.diagnose` (``mptsc diagnose --out``).

One figure per scenario (positions, prediction errors per point, observer state errors, the
disturbance estimate against the static disturbance) and one of the static maps. Each ``plot_*``
function returns its :class:`matplotlib.figure.Figure`, drawn without pyplot's global state
(``fig=`` draws into one's own, ``path=`` also writes the PNG; :mod:`tuning.figure`);
:func:`write_figures` writes them all into a folder and returns the paths.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tuning.figure import new_figure, save_figure
from tuning.front.diagnose import Diagnosis, ScenarioDiagnosis, StaticMap

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["plot_scenario", "plot_static_map", "write_figures"]


def plot_scenario(sd: ScenarioDiagnosis, point_times: np.ndarray, path: str | Path | None = None, *,
                  fig: Figure | None = None) -> Figure:
    """Positions, model and trajectory prediction errors per point l (*point_times* [s], (L,)),
    observer errors and the disturbance of one scenario, against t [ms]: 4 + n_states axes."""
    n_states = sd.state_error.shape[1]
    rows = 3 + n_states + 1
    fig = new_figure(fig, (8, 2.0 * rows))
    axes = fig.subplots(rows, 1, sharex=True)
    t = sd.t * 1e3
    axes[0].plot(t, sd.y, lw=0.5, color="0.6", label="measured")
    axes[0].plot(t, sd.x_true, lw=1.0, label="true")
    axes[0].plot(t, np.full_like(t, sd.reference), "k--", lw=0.8, label="reference")
    axes[0].set_ylabel("position")
    axes[0].legend(fontsize=7, loc="best")
    axes[0].set_title(f"{sd.name}: prediction and estimation")
    for ax, error, label in ((axes[1], sd.model_error, "model (applied u)"),
                             (axes[2], sd.trajectory_error, "trajectory (held v)")):
        for l_index, t_l in enumerate(point_times):
            ax.plot(t, error[:, l_index], lw=0.7, label=f"l = {l_index + 1} ({t_l * 1e3:.2g} ms)")
        ax.set_ylabel(f"{label}\nx̂_l − x_true")
        ax.legend(fontsize=6, loc="best", ncol=2)
    for i in range(n_states):
        axes[3 + i].plot(t, sd.state_error[:, i], lw=0.7)
        axes[3 + i].set_ylabel(f"x̂{i + 1} − x{i + 1}")
    ax = axes[-1]
    ax.plot(t, sd.d_hat, lw=0.8, label="d̂ (estimate)")
    ax.plot(t, sd.d_static, lw=0.8, label="static disturbance at the true position")
    ax.set_ylabel("disturbance [% input]")
    ax.legend(fontsize=7, loc="best")
    ax.set_xlabel("t [ms]")
    return save_figure(fig, path, dpi=80)


def plot_static_map(sm: StaticMap, path: str | Path | None = None, *, fig: Figure | None = None) -> Figure:
    """The valve's holding input [%] against position [% stroke], a line per pressure, and the
    model's line (dashed, last)."""
    fig = new_figure(fig, (7, 4.5))
    ax = fig.subplots()
    for p_index, pressure in enumerate(sm.pressures):
        ax.plot(sm.positions, sm.valve[p_index], lw=1.0, label=f"valve at {pressure:g} bar")
    ax.plot(sm.positions, sm.model, "k--", lw=1.2, label="model (linear)")
    ax.set_xlabel("position [% stroke]")
    ax.set_ylabel("holding input [%]")
    ax.set_title("static map: holding input vs position")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=80)


def write_figures(diag: Diagnosis, out_dir: Path) -> list[Path]:
    """All figures of ``diag`` into ``out_dir`` (created): ``NN_<scenario>.png`` and
    ``static_map.png`` (valve only)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for index, sd in enumerate(diag.scenarios):
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in sd.name)
        path = out_dir / f"{index:02d}_{safe}.png"
        plot_scenario(sd, diag.point_times, path)
        paths.append(path)
    if diag.static is not None:
        plot_static_map(diag.static, out_dir / "static_map.png")
        paths.append(out_dir / "static_map.png")
    return paths
