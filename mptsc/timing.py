"""Timing helpers for the controller benchmark: compiled-loop and Python-call step times."""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from mptsc.controller import TrajectorySetController
from mptsc.kernel import make_workspace, select_index


@njit(cache=True)
def _closed_loop(tables, work, F, G, x0, targets, states, inputs_out):  # pragma: no cover
    x = x0.copy()
    for k in range(targets.shape[0]):
        states[k] = x
        u = tables.inputs[select_index(tables, x, targets[k], work)]
        inputs_out[k] = u
        x = F @ x + G * u


@njit(cache=True)
def _replay(tables, work, states, targets, repeats):  # pragma: no cover
    checksum = 0
    for _ in range(repeats):
        for k in range(states.shape[0]):
            checksum += select_index(tables, states[k], targets[k], work)
    return checksum


def record_closed_loop(
    ctrl: TrajectorySetController, F: np.ndarray, G: np.ndarray, targets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Run ``x⁺ = F x + G u`` under ``ctrl`` from x = 0 for targets (n, p); returns (states (n, p), u (n,))."""
    n, p = targets.shape
    states = np.empty((n, p))
    inputs = np.empty(n)
    _closed_loop(
        ctrl.tables, make_workspace(ctrl.tables), F, G, np.zeros(p), targets, states, inputs
    )
    return states, inputs


def in_loop_step_seconds(
    ctrl: TrajectorySetController, states: np.ndarray, targets: np.ndarray, min_seconds: float = 0.3
) -> float:
    """Median seconds per step of the compiled kernel replayed over recorded (states, targets)."""
    work = make_workspace(ctrl.tables)
    _replay(ctrl.tables, work, states[:2], targets[:2], 1)  # compile / load outside the timing
    repeats = 1
    while True:
        start = time.perf_counter()
        _replay(ctrl.tables, work, states, targets, repeats)
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds / 5:
            break
        repeats *= 2
    samples = []
    for _ in range(5):
        start = time.perf_counter()
        _replay(ctrl.tables, work, states, targets, repeats)
        samples.append((time.perf_counter() - start) / (repeats * states.shape[0]))
    return float(np.median(samples))


def call_seconds(step, states: np.ndarray, targets: np.ndarray, min_seconds: float = 0.3) -> float:
    """Median seconds per Python call of ``step(x, x_f)`` over the recorded states."""
    n = states.shape[0]
    rows = [(states[k].copy(), targets[k].copy()) for k in range(n)]
    samples = []
    deadline = time.perf_counter() + min_seconds
    while time.perf_counter() < deadline or len(samples) < 3:
        start = time.perf_counter()
        for x, x_f in rows:
            step(x, x_f)
        samples.append((time.perf_counter() - start) / n)
    return float(np.median(samples))
