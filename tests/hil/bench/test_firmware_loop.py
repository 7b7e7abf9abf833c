"""The C loop sample (mptsc_loop_step of the shared unit mptsc/c/mptsc_ctrl.c, as the C bench
builds it) against the Python loop: driven through ctypes with what the Python loop measured
(``simulate(..., controller_record=True)``: y, the reference, the feed-forward) from the same
start, on the Python tables loaded with mptsc_tables_load, it must apply the inputs the Python
loop applied - bit for bit in the double build, and exactly what the float32 mirror
(mptsc.c_mirror in the bench's precision: loop double, step float32) applies in the float32
build. Its constants are the generated bench_cfg.loop (hil.bench.firmware_config from
tuning.sim.closed_loop.loop_constants), so the test also checks that generation."""

from __future__ import annotations

import ctypes as C
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from hil.bench.firmware_config import load_bench_config
from mptsc import c_mirror
from mptsc.c_unit import pack_tables
from tests.hil.firmware_lib import DEFAULT_CONFIG, ONE_MODEL_CONFIG, load
from tuning.search.evaluator import Candidate, SimulationEvaluator
from tuning.sim.closed_loop import candidate_tables, feedforward, loop_constants
from tuning.sim.loop_state import STATUS_OK

PARAMS = {"q11": 3.0, "q22": 1e-5, "zeta": 20.0, "lambda": 0.8, "t_p": 0.002}
#: scenarios of the config's table run per case (each 2000 samples)
N_SCENARIOS = 3
BUILDS = {("double", "two"): ("pytest-double", DEFAULT_CONFIG),
          ("double", "one"): ("pytest-double-1model", ONE_MODEL_CONFIG),
          ("float", "two"): ("pytest-float", DEFAULT_CONFIG)}


@cache
def _recorded(config: Path):
    """The Python loop on the config's first scenarios, recording what the controller saw."""
    _, tcfg = load_bench_config(config)
    ev = SimulationEvaluator(tcfg)
    scenarios = (list(tcfg.scenarios.train) + list(tcfg.scenarios.validation))[:N_SCENARIOS]
    batch, arrays = ev.simulate([Candidate("c", dict(PARAMS))], scenarios, controller_record=True)
    return ev.setup, scenarios, batch, arrays


def _c_tables(lib, tables) -> C.Array:
    """The local models' tables, contiguous as mptsc_loop_step takes them."""
    size = lib.mptsc_tables_sizeof()
    buf = C.create_string_buffer(size * len(tables))
    for m, t in enumerate(tables):
        flat = pack_tables(t)
        assert lib.mptsc_tables_load(C.addressof(buf) + m * size, flat.ctypes.data_as(C.c_void_p)) == 0
    return buf


def _run_c(lib, tables_buf, setup, scenario, y, u0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """mptsc_loop_step over the recorded y of one scenario: (applied u (n,), model (n,), v (n,))."""
    state = C.create_string_buffer(lib.mptsc_loop_state_sizeof())
    po = setup.obs_Phi.shape[0]
    peek = np.zeros(po + 4)
    loop, cset = lib.mptsc_bench_loop(), lib.mptsc_bench_set()
    assert lib.mptsc_loop_check(loop) == 0
    ff0, ff = float(feedforward(setup, scenario.start)), float(feedforward(setup, scenario.target))
    lib.mptsc_loop_begin(loop, cset, state, scenario.start, u0, ff0)
    n = y.shape[0]
    u, model, v = np.zeros(n), np.zeros(n, dtype=np.int64), np.zeros(n)
    for j in range(n):
        u[j] = lib.mptsc_loop_step(loop, tables_buf, state, y[j], scenario.target, ff)
        lib.mptsc_state_peek(state, peek.ctypes.data_as(C.c_void_p))
        model[j], v[j] = int(peek[po + 2]), peek[po + 1]
    return u, model, v


@pytest.mark.parametrize(("step", "models"), list(BUILDS))
def test_loop_step_applies_the_inputs_of_its_reference(step: str, models: str) -> None:
    build, config = BUILDS[(step, models)]
    lib = load(build, step, config)
    setup, scenarios, batch, arrays = _recorded(config)
    assert setup.n_models == lib.mptsc_n_models() == (2 if models == "two" else 1)
    tables = [candidate_tables(setup, PARAMS, m) for m in range(setup.n_models)]
    buf = _c_tables(lib, tables)
    rec = batch.record
    assert rec is not None
    prec = c_mirror.BENCH_DOUBLE if step == "double" else c_mirror.BENCH
    mirror = c_mirror.LoopMirror(loop_constants(setup), tables, prec)
    acted = 0
    for s, scenario in enumerate(scenarios):
        assert batch.status[0, s] == STATUS_OK
        n = int(batch.n_steps[s])
        y, u_py = batch.y[0, s, :n], batch.u[0, s, :n]
        u_c, model_c, v_c = _run_c(lib, buf, setup, scenario, y, float(arrays.u0[s]))
        if step == "double":  # the Python loop's own bits: inputs, models, the rates it placed the set at
            np.testing.assert_array_equal(u_c, u_py)
            np.testing.assert_array_equal(model_c, rec.model[0, s, :n])
            np.testing.assert_array_equal(v_c[:-1], rec.v_prev[0, s, 1:n])
        mirror.begin(scenario.start, float(arrays.u0[s]), float(feedforward(setup, scenario.start)))
        ff = float(feedforward(setup, scenario.target))
        u_ref = np.array([mirror.step(y[j], scenario.target, ff) for j in range(n)], dtype=np.float64)
        np.testing.assert_array_equal(u_c, u_ref)
        acted += int(np.ptp(v_c) > 0)
    assert acted == len(scenarios)  # the controller did act
    if models == "two":  # both local models served samples
        assert set(np.unique(rec.model[0, :, :].ravel())) == {0, 1}


def _boundary_states(setup, tables, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n controller states (n, pc) within a few ulp of a point where the double step's choice
    changes (bisection between two states it decides differently), and their target (pc,)."""
    rng = np.random.default_rng(11)
    t64 = c_mirror.step_tables(tables, np.float64)
    cand = c_mirror.candidates(tables.inputs, tables.x_min, tables.x_max, np.float64)
    x_f = (40.0 - setup.x_op) * setup.eq1
    out = []
    while len(out) < n:
        a, b = x_f.copy(), x_f.copy()
        a[0] += rng.uniform(-2, 0)
        b[0] += rng.uniform(0, 2)
        pick_a = c_mirror.select(t64, cand, a, x_f)
        if pick_a == c_mirror.select(t64, cand, b, x_f):
            continue
        for _ in range(80):
            mid = 0.5 * (a + b)
            if c_mirror.select(t64, cand, mid, x_f) == pick_a:
                a = mid
            else:
                b = mid
        out.append(b)
    return np.array(out), x_f


def test_float_build_chooses_in_float32_at_decision_boundaries() -> None:
    """Where double and float32 arithmetic decide differently (states at the double step's
    decision boundaries), the float32 build's step chooses the float32 mirror's candidate and
    the double build's the kernel's: the float32 tests above are not double ones in disguise."""
    lib32, lib64 = load("pytest-float", "float"), load("pytest-double", "double")
    setup, *_ = _recorded(DEFAULT_CONFIG)
    tables = candidate_tables(setup, PARAMS, 0)
    states, x_f = _boundary_states(setup, tables, 40)
    t32 = c_mirror.step_tables(tables, np.float32)
    cand32 = c_mirror.candidates(tables.inputs, tables.x_min, tables.x_max, np.float32)
    t64 = c_mirror.step_tables(tables, np.float64)
    cand64 = c_mirror.candidates(tables.inputs, tables.x_min, tables.x_max, np.float64)
    differ = 0
    for lib, dtype in ((lib32, np.float32), (lib64, np.float64)):
        buf = _c_tables(lib, [tables])
        cand = C.create_string_buffer(lib.mptsc_candidates_sizeof())
        lib.mptsc_candidates_init(cand, lib.mptsc_bench_set())
        work = C.create_string_buffer(lib.mptsc_work_sizeof())
        xf = np.ascontiguousarray(x_f.astype(dtype))
        for z in states:
            zd = np.ascontiguousarray(z.astype(dtype))
            got = lib.mptsc_select(buf, cand, zd.ctypes.data_as(C.c_void_p), xf.ctypes.data_as(C.c_void_p), work)
            want32 = c_mirror.select(t32, cand32, z.astype(np.float32), x_f.astype(np.float32))
            want64 = c_mirror.select(t64, cand64, z, x_f)
            assert got == (want32 if dtype is np.float32 else want64)
            differ += int(dtype is np.float32 and want32 != want64)
    assert differ > 0
