"""Timing helpers of ``mptsc benchmark controller`` (:mod:`tuning.benchmark.controller`): compiled-
loop and Python-call step times, and per-step time distributions (median, p99, max) of MPTSC and of
the OSQP peers; :func:`record_closed_loop` also gives tests a closed-loop state sequence. The
compiled helpers carry type annotations for mypy only (numba ignores them)."""

from __future__ import annotations

import ctypes
import time
from collections.abc import Callable

import numpy as np
from numba import njit

from mptsc.controller import TrajectorySetController
from mptsc.kernel import ControllerTables, Workspace, make_workspace, select_index


@njit(cache=True)
def _closed_loop(tables: ControllerTables, work: Workspace, F: np.ndarray, G: np.ndarray, x0: np.ndarray,
                 targets: np.ndarray, states: np.ndarray, inputs_out: np.ndarray) -> None:  # pragma: no cover
    x = x0.copy()
    for k in range(targets.shape[0]):
        states[k] = x
        u = tables.inputs[select_index(tables, x, targets[k], work)]
        inputs_out[k] = u
        x = F @ x + G * u


@njit(cache=True)
def _replay(tables: ControllerTables, work: Workspace, states: np.ndarray, targets: np.ndarray,
            repeats: int) -> int:  # pragma: no cover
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


def call_seconds(step: Callable[[np.ndarray, np.ndarray], object], states: np.ndarray, targets: np.ndarray,
                 min_seconds: float = 0.3) -> float:
    """Median seconds per Python call of ``step(x, x_f)`` over the recorded states."""
    n = states.shape[0]
    rows = [(states[k].copy(), targets[k].copy()) for k in range(n)]
    samples: list[float] = []
    deadline = time.perf_counter() + min_seconds
    while time.perf_counter() < deadline or len(samples) < 3:
        start = time.perf_counter()
        for x, x_f in rows:
            step(x, x_f)
        samples.append((time.perf_counter() - start) / n)
    return float(np.median(samples))


# Per-step clock inside compiled code: clock_gettime(CLOCK_MONOTONIC) through ctypes (Linux;
# ~25 ns per call via the vDSO). Functions that call it cannot use numba's disk cache (the
# function pointer is a run-time address), so they compile at first use (about a second).
_CLOCK_MONOTONIC = 1
_libc = ctypes.CDLL(None)
_clock_gettime = _libc.clock_gettime
_clock_gettime.argtypes = [ctypes.c_int, ctypes.c_void_p]
_clock_gettime.restype = ctypes.c_int


@njit(cache=False, inline="always")
def clock_ns(clock: np.ndarray) -> int:  # pragma: no cover - compiled
    """CLOCK_MONOTONIC in ns, read inside compiled code into the scratch *clock* (2,) int64
    (a function that calls it cannot be cached by numba, see above)."""
    _clock_gettime(_CLOCK_MONOTONIC, clock.ctypes.data)
    return clock[0] * 1_000_000_000 + clock[1]


@njit(cache=False)
def _timed_replay(tables: ControllerTables, work: Workspace, states: np.ndarray, targets: np.ndarray, passes: int,
                  out_ns: np.ndarray, clock: np.ndarray) -> int:  # pragma: no cover
    """Replay (states, targets) ``passes`` times, writing each step's ns into out_ns (passes n,);
    the first n entries of pass 0 are kept too (cold caches count)."""
    n = states.shape[0]
    checksum = 0
    for r in range(passes):
        for k in range(n):
            t0 = clock_ns(clock)
            checksum += select_index(tables, states[k], targets[k], work)
            out_ns[r * n + k] = clock_ns(clock) - t0
    return checksum


@njit(cache=False)
def _timer_overhead(passes: int, out_ns: np.ndarray, clock: np.ndarray) -> None:  # pragma: no cover
    for r in range(passes):
        t0 = clock_ns(clock)
        out_ns[r] = clock_ns(clock) - t0


def per_step_seconds(
    ctrl: TrajectorySetController, states: np.ndarray, targets: np.ndarray, passes: int = 5
) -> np.ndarray:
    """Seconds of every single compiled MPTSC step over ``passes`` replays of (states (n, p),
    targets (n, p)), shape (passes n,). Each figure includes one clock read (see
    :func:`timer_overhead_seconds`)."""
    work = make_workspace(ctrl.tables)
    clock = np.zeros(2, dtype=np.int64)
    warm = np.zeros(2, dtype=np.int64)
    _timed_replay(ctrl.tables, work, states[:2], targets[:2], 1, warm, clock)  # compile
    out = np.zeros(passes * states.shape[0], dtype=np.int64)
    _timed_replay(ctrl.tables, work, states, targets, passes, out, clock)
    return out * 1e-9


def timer_overhead_seconds(samples: int = 100_000) -> float:
    """Median seconds between two consecutive clock reads of :func:`per_step_seconds`."""
    clock = np.zeros(2, dtype=np.int64)
    out = np.zeros(samples, dtype=np.int64)
    _timer_overhead(samples, out, clock)
    return float(np.median(out)) * 1e-9


def peer_closed_loop_seconds(
    step: Callable[[np.ndarray, np.ndarray], float],
    F: np.ndarray,
    G: np.ndarray,
    targets: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Run ``x⁺ = F x + G u`` with ``u = step(x, x_f)`` from x = 0 for targets (n, p), timing every
    call (Python ``perf_counter_ns``); returns (seconds per step (n,), states (n, p)). A NaN input
    (no solution) is applied as the previous input."""
    n, p = targets.shape
    seconds = np.zeros(n)
    states = np.zeros((n, p))
    x = np.zeros(p)
    u_prev = 0.0
    for k in range(n):
        states[k] = x
        t0 = time.perf_counter_ns()
        u = step(x, targets[k])
        seconds[k] = (time.perf_counter_ns() - t0) * 1e-9
        if not np.isfinite(u):
            u = u_prev
        x = F @ x + G * u
        u_prev = u
    return seconds, states


def step_statistics(seconds: np.ndarray) -> dict[str, float]:
    """Median, 99th percentile and maximum (µs) of per-step times given in seconds."""
    us = np.asarray(seconds, dtype=np.float64) * 1e6
    return {
        "median": float(np.median(us)),
        "p99": float(np.percentile(us, 99)),
        "max": float(np.max(us)),
    }
