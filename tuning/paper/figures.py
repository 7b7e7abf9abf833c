"""Figures of the paper benchmark (Figs. 1-3 of Makarow et al. 2017).

Each ``plot_*`` function returns a :class:`matplotlib.figure.Figure` drawn without pyplot's
global state, so no backend is touched (:mod:`tuning.figure`): ``fig=`` draws into one's own
(cleared first), ``path=`` also writes the PNG. :func:`make_figures` writes them all. Times in
s, states in the plant's units, u in the input's unit.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tuning.figure import new_figure, save_figure
from tuning.paper.controller import MptscParams, build_tables, mptsc_closed_loop
from tuning.paper.plant import DT, reference_sequence, time_grid
from tuning.paper.study import Evaluation, PaperStudy

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: Fan figure (Fig. 2): number of inputs, horizon in s and the sample steps shown.
FAN_INPUTS = 11
FAN_HORIZON = 0.5
FAN_STEPS = (0, 40, 80)


def _figure(fig: Figure | None, figsize: tuple[float, float]) -> Figure:
    fig = new_figure(fig, figsize)
    fig.set_layout_engine("constrained")
    return fig


def plot_comparison(evaluation: Evaluation, path: str | Path | None = None, *, fig: Figure | None = None) -> Figure:
    """x1, x2 and u of MPTSC and LQR over the sequence (three axes); the input grid as faint lines."""
    e = evaluation
    fig = _figure(fig, (9, 7.5))
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
    ax1.plot(e.t, e.x_ref, color="0.5", ls="--", lw=1, label="x_ref")
    ax1.plot(e.t, e.x_lqr[:, 0], color="C0", lw=1.8, label="LQR")
    ax1.plot(e.t, e.x_mptsc[:, 0], color="C3", lw=1.0, label=f"MPTSC ({e.n_inputs} inputs)")
    ax1.set_ylabel("x1")
    ax1.set_title(f"MPTSC vs LQR, {e.n_inputs} inputs: fit = {e.fit_pct:.2f} %")
    ax1.legend(loc="upper right", fontsize=8)
    ax2.plot(e.t, e.x_lqr[:, 1], color="C0", lw=1.8, label="LQR")
    ax2.plot(e.t, e.x_mptsc[:, 1], color="C3", lw=1.0, label="MPTSC")
    ax2.set_ylabel("x2 = x'")
    for u in e.inputs:
        ax3.axhline(u, color="0.85", lw=0.4, zorder=0)
    ax3.step(e.t, e.u_lqr, where="post", color="C0", lw=1.4, label="LQR")
    ax3.step(e.t, e.u_mptsc, where="post", color="C3", lw=0.7, label="MPTSC")
    ax3.set_ylabel("u")
    ax3.set_xlabel("t in s")
    ax3.legend(loc="upper right", fontsize=8)
    return save_figure(fig, path, dpi=110, tight=False)


def plot_fan(params: MptscParams, path: str | Path | None = None, *, fig: Figure | None = None) -> Figure:
    """Predicted x1 of every input (11 inputs, t_p = 0.5 s) at three sample steps of the first
    reference step, the chosen one highlighted; the controller keeps the weights of ``params``."""
    fan = dataclasses.replace(params, t_p=FAN_HORIZON, n_points=round(FAN_HORIZON / DT),
                              substeps=1, lam=1.0, prediction="euler")
    tables = build_tables(fan, FAN_INPUTS)
    x, u = mptsc_closed_loop(tables)
    t = time_grid()
    refs = reference_sequence()
    fig = _figure(fig, (9, 5))
    ax = fig.subplots()
    last = FAN_STEPS[-1] + tables.gamma.shape[0]
    ax.plot(t[: last + 1], refs[: last + 1], color="0.5", ls="--", lw=1, label="x_ref")
    ax.plot(t[: last + 1], x[: last + 1, 0], color="k", lw=2, label="closed loop x1")
    t_pred = np.arange(tables.gamma.shape[0] + 1) * fan.t_p / fan.n_points
    for n, k in enumerate(FAN_STEPS):
        chosen = int(np.searchsorted(tables.inputs, u[k]))
        for j, u_j in enumerate(tables.inputs):
            pred = np.concatenate([[x[k, 0]], tables.phi[:, 0, :] @ x[k] + tables.gamma[:, 0] * u_j])
            style: dict[str, Any] = {"color": "C3", "lw": 2.2, "zorder": 3} if j == chosen else {
                "color": f"C{n}", "lw": 0.8, "alpha": 0.6}
            ax.plot(t[k] + t_pred, pred, **style)
        ax.plot([], [], color=f"C{n}", lw=0.8, label=f"candidates at t = {t[k]:.2f} s")
    ax.plot([], [], color="C3", lw=2.2, label="chosen candidate")
    ax.set_ylim(-0.3, 1.6)
    ax.set_xlabel("t in s")
    ax.set_ylabel("x1")
    ax.set_title(f"Predicted x1 trajectories: {FAN_INPUTS} inputs, t_p = {FAN_HORIZON} s")
    ax.legend(loc="lower right", fontsize=8)
    return save_figure(fig, path, dpi=110, tight=False)


def plot_constrained(evaluation: Evaluation, path: str | Path | None = None, *,
                     fig: Figure | None = None) -> Figure:
    """x1, x2, x3 and u of the constrained run with its bounds |x2| <= 0.6, |x3| <= 3 (four axes)."""
    e = evaluation
    bounds = e.params.x_max
    fig = _figure(fig, (9, 9))
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(e.t, e.x_ref, color="0.5", ls="--", lw=1, label="x_ref")
    axes[0].plot(e.t, e.x_lqr[:, 0], color="C0", lw=1.2, alpha=0.6, label="LQR (unconstrained)")
    axes[0].plot(e.t, e.x_mptsc[:, 0], color="C3", lw=1.2, label="MPTSC (constrained)")
    axes[0].set_title(f"MPTSC with box constraints, {e.n_inputs} inputs: fit = {e.fit_pct:.2f} %")
    axes[0].legend(loc="upper right", fontsize=8)
    for row, i in ((1, 1), (2, 2)):
        ax = axes[row]
        ax.plot(e.t, e.x_mptsc[:, i], color="C3", lw=1.2)
        peak = float(np.max(np.abs(e.x_mptsc[:, i])))
        if np.isfinite(bounds[i]):
            for sign in (-1.0, 1.0):
                ax.axhline(sign * bounds[i], color="k", ls=":", lw=1)
        ax.set_ylabel(f"x{i + 1}")
        ax.text(0.01, 0.9, f"max |x{i + 1}| = {peak:.3f} (bound {bounds[i]:g})",
                transform=ax.transAxes, fontsize=8, va="top")
    axes[0].set_ylabel("x1")
    for u in e.inputs:
        axes[3].axhline(u, color="0.85", lw=0.4, zorder=0)
    axes[3].step(e.t, e.u_mptsc, where="post", color="C3", lw=0.7)
    axes[3].set_ylabel("u")
    axes[3].set_xlabel("t in s")
    return save_figure(fig, path, dpi=110, tight=False)


def make_figures(study: PaperStudy, out_dir: str) -> list[str]:
    """Write every figure of ``study`` into ``out_dir``; returns the PNG paths."""
    paths = []
    for e in study.evaluations:
        paths.append(os.path.join(out_dir, f"mptsc_vs_lqr_{e.n_inputs}.png"))
        plot_comparison(e, paths[-1])
    fan_source = max(study.evaluations, key=lambda e: e.n_inputs)
    paths.append(os.path.join(out_dir, "trajectory_fan.png"))
    plot_fan(fan_source.params, paths[-1])
    paths.append(os.path.join(out_dir, "constrained.png"))
    plot_constrained(study.constrained, paths[-1])
    return paths
