"""The valve's lane step: every lane bit for bit the single-valve step, lanes independent."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from plant_models.valve import valve_initial_state, valve_set_safe, valve_step
from plant_models.valve_lanes import valve_lane_workspace, valve_step_lanes
from plant_models.valve_params import P_DELAY, P_NOISE_PCT, S_SAFE


@njit(cache=False)
def _drive_lanes(p, states, u, y):  # pragma: no cover - compiled
    work = valve_lane_workspace(states.shape[0])
    out = np.zeros(states.shape[0])
    for t in range(u.shape[0]):
        valve_step_lanes(p, states, u[t], out, work)
        y[t] = out


@njit(cache=False)
def _drive_one_by_one(p, states, u, y):  # pragma: no cover - compiled
    for t in range(u.shape[0]):
        for c in range(states.shape[0]):
            y[t, c] = valve_step(p, states[c], u[t, c])


def _start(params, n_lanes, rng):
    return np.array([valve_initial_state(params, float(x), int(i))
                     for i, x in enumerate(rng.uniform(-90.0, 90.0, n_lanes))])


@pytest.mark.parametrize("n_lanes", [1, 3, 4, 7, 16])
@pytest.mark.parametrize("delay", [0.0, 1.0])
def test_each_lane_is_the_single_valve_step_bit_for_bit(params, n_lanes, delay):
    """Random inputs (saturating ones included) and starts, with noise and with and without the
    one-sample delay: traces and final states equal the single-valve step's exactly."""
    p = params.copy()
    p[P_DELAY] = delay
    p[P_NOISE_PCT] = max(p[P_NOISE_PCT], 0.05)
    rng = np.random.default_rng(n_lanes + int(10 * delay))
    u = np.clip(np.cumsum(rng.normal(0.0, 15.0, (400, n_lanes)), axis=0), -130.0, 130.0)
    s0 = _start(p, n_lanes, rng)
    lanes, alone = s0.copy(), s0.copy()
    y_lanes, y_alone = np.zeros_like(u), np.zeros_like(u)
    _drive_lanes(p, lanes, u, y_lanes)
    _drive_one_by_one(p, alone, u, y_alone)
    assert np.array_equal(y_lanes, y_alone)
    assert np.array_equal(lanes, alone)
    assert np.ptp(y_lanes) > 10.0  # the valves did move


def test_a_broken_lane_leaves_its_neighbours_alone(params):
    """One lane gets NaN inputs (the safe-state latch), one a NaN state (a diverged lane);
    the others' traces equal those of a run without them."""
    rng = np.random.default_rng(3)
    n = 6
    u = np.clip(np.cumsum(rng.normal(0.0, 15.0, (300, n)), axis=0), -100.0, 100.0)
    s0 = _start(params, n, rng)
    clean, broken = s0.copy(), s0.copy()
    u_broken = u.copy()
    u_broken[50:, 1] = np.nan
    broken[4, :7] = np.nan
    y_clean, y_broken = np.zeros_like(u), np.zeros_like(u)
    _drive_lanes(params, clean, u, y_clean)
    _drive_lanes(params, broken, u_broken, y_broken)
    others = [0, 2, 3, 5]
    assert np.array_equal(y_clean[:, others], y_broken[:, others])
    assert np.array_equal(clean[others], broken[others])
    assert np.all(np.isnan(broken[4, :7]))
    assert broken[1, S_SAFE] == 1.0  # lane 1 latched its safe state


def test_a_safe_lane_matches_the_single_valve_in_the_safe_state(params):
    rng = np.random.default_rng(4)
    u = np.full((300, 5), 40.0)
    s0 = _start(params, 5, rng)
    valve_set_safe(s0[2], True)
    lanes, alone = s0.copy(), s0.copy()
    y_lanes, y_alone = np.zeros_like(u), np.zeros_like(u)
    _drive_lanes(params, lanes, u, y_lanes)
    _drive_one_by_one(params, alone, u, y_alone)
    assert np.array_equal(y_lanes, y_alone)
    assert y_lanes[-1, 2] < -100.0  # the safe lane went to the fail-safe stop


def test_the_lane_loop_is_vectorised(params):
    """LLVM turns the lane loop's divisions and square roots into vector instructions (any
    width: AVX2 gives 4 lanes, SSE2 2). A call left in the loop (``_rhs`` not inlined, an
    error-model check) makes it scalar again and this test fail; the speed itself is measured by
    ``mptsc benchmark sim``, not here. Compiled afresh: numba does not show cached code's IR."""
    import re

    from plant_models import valve_lanes
    from plant_models.valve_params import N_ODE, P_DT, P_SUBSTEPS

    fresh = njit(error_model="numpy")(valve_lanes._rk4_lanes.py_func)
    n_sub = int(params[P_SUBSTEPS])
    fresh(params, np.zeros((N_ODE, 8)), np.zeros(8), np.zeros(8), n_sub, params[P_DT] / n_sub)
    ir = next(iter(fresh.inspect_llvm().values()))
    assert re.search(r"fdiv <\d+ x double>", ir), "no vector division in the lane loop"
    assert re.search(r"@llvm\.sqrt\.v\d+f64", ir), "no vector square root in the lane loop"
