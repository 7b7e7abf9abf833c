"""PNG figures of :func:`tuning.front.diagnose.diagnose` (``mptsc diagnose --out``).

One figure per scenario (positions, prediction errors per point, observer state errors, the
disturbance estimate against the static disturbance) and one of the static maps. Each function
returns the path it wrote.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from tuning.front.diagnose import Diagnosis, ScenarioDiagnosis, StaticMap

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["plot_scenario", "plot_static_map", "write_figures"]


def _pyplot() -> ModuleType:
    import matplotlib  # heavy optional dependency: imported when a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Figure, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=80, metadata={"Software": None})
    _pyplot().close(fig)


def plot_scenario(sd: ScenarioDiagnosis, point_times: np.ndarray, path: Path) -> Path:
    """Positions, model and trajectory prediction errors per point l, observer errors and the
    disturbance of one scenario."""
    plt = _pyplot()
    n_states = sd.state_error.shape[1]
    rows = 3 + n_states + 1
    fig, axes = plt.subplots(rows, 1, figsize=(8, 2.0 * rows), sharex=True)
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
    _save(fig, path)
    return path


def plot_static_map(sm: StaticMap, path: Path) -> Path:
    """The valve's holding input against position per pressure, and the model's line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for p_index, pressure in enumerate(sm.pressures):
        ax.plot(sm.positions, sm.valve[p_index], lw=1.0, label=f"valve at {pressure:g} bar")
    ax.plot(sm.positions, sm.model, "k--", lw=1.2, label="model (linear)")
    ax.set_xlabel("position [% stroke]")
    ax.set_ylabel("holding input [%]")
    ax.set_title("static map: holding input vs position")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    _save(fig, path)
    return path


def write_figures(diag: Diagnosis, out_dir: Path) -> list[Path]:
    """All figures of ``diag`` into ``out_dir`` (created): ``NN_<scenario>.png`` and
    ``static_map.png`` (valve only)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for index, sd in enumerate(diag.scenarios):
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in sd.name)
        paths.append(plot_scenario(sd, diag.point_times, out_dir / f"{index:02d}_{safe}.png"))
    if diag.static is not None:
        paths.append(plot_static_map(diag.static, out_dir / "static_map.png"))
    return paths
