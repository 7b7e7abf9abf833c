"""The C bench's arithmetic against the Python reference (ctypes on the shared build, no bus):
CRC-32 vs zlib, expm vs scipy, the START-time tables vs tuning's candidate_tables, and the
chosen input of the shared unit's step (mptsc/c/mptsc_ctrl.c) vs mptsc.kernel.select_index
(double build: identical) and vs its float32 mirror mptsc.c_mirror.select (float32 build:
identical) - for the one-model bench config and for a config with two scheduled local models
(configs/valve_sim.toml), whose schedule must pick the documented model. The whole loop sample
(mptsc_loop_step) against the Python loop: test_firmware_loop.py."""

from __future__ import annotations

import ctypes as C
import zlib

import numpy as np
import pytest
from scipy.linalg import expm

from hil.bench.firmware_config import load_bench_config
from hil.protocol.params import BenchParams
from mptsc import c_mirror
from mptsc.kernel import ControllerTables, make_workspace, select_index
from mptsc.loop import schedule_index
from plant_models.identification.model_set import scheduled_model
from tests.hil.firmware_lib import DEFAULT_CONFIG, ONE_MODEL_CONFIG, TWO_MODEL_CONFIG, load
from tuning.sim.closed_loop import candidate_tables
from tuning.sim.sim_model import SimModel


@pytest.fixture(scope="module")
def lib():
    return load("pytest-double", "double")


def _setup(config):
    ecfg, tcfg = load_bench_config(config)
    return SimModel(tcfg, sensor_noise=ecfg.settings.sensor_noise, run_seed=1).setup


@pytest.fixture(scope="module")
def setup():
    return _setup(DEFAULT_CONFIG)


@pytest.fixture(scope="module")
def lib1():
    """The double build for the one-model variant (configs/valve_sim_one_model.toml)."""
    return load("pytest-double-1model", "double", ONE_MODEL_CONFIG)


@pytest.fixture(scope="module")
def setup1():
    return _setup(ONE_MODEL_CONFIG)


@pytest.fixture(scope="module")
def lib2():
    """The double build for a config with two scheduled local models (configs/valve_sim.toml)."""
    return load("pytest-double-2models", "double", TWO_MODEL_CONFIG)


@pytest.fixture(scope="module")
def setup2():
    return _setup(TWO_MODEL_CONFIG)


@pytest.fixture(scope="module")
def ramp_config(tmp_path_factory):
    """The two-model config with ``controller.ramp_points = [2, 0]`` (model 0: the rate for two
    points, then held; model 1: the rate held over the horizon)."""
    path = tmp_path_factory.mktemp("ramp") / "ramp.toml"
    path.write_text(f'extends = "{TWO_MODEL_CONFIG}"\n[controller]\nramp_points = [2, 0]\n')
    return path


@pytest.fixture(scope="module")
def lib_ramp(ramp_config):
    return load("pytest-double-ramp", "double", ramp_config)


@pytest.fixture(scope="module")
def setup_ramp(ramp_config):
    return _setup(ramp_config)


def _ptr(a: np.ndarray) -> C.c_void_p:
    return a.ctypes.data_as(C.c_void_p)


def _random_params(rng: np.random.Generator) -> dict:
    """Candidates over the decision ranges of configs/valve_sim.toml, as float32 (what a bench holds)."""
    p = BenchParams(float(10 ** rng.uniform(-2, 2)), float(10 ** rng.uniform(-8, -3)), float(10 ** rng.uniform(0, 3)),
                    float(rng.uniform(0.3, 1.0)), float(10 ** rng.uniform(np.log10(5e-4), -2)), 0).as_float32()
    return {"q11": p.q11, "q22": p.q22, "zeta": p.zeta, "lambda": p.lam, "t_p": p.t_p}


def _c_tables(lib, prm: dict, model: int = 0) -> C.Array:
    buf = C.create_string_buffer(lib.mptsc_tables_sizeof())
    assert lib.mptsc_build_tables(buf, model, prm["q11"], prm["q22"], prm["zeta"], prm["lambda"], prm["t_p"]) == 0
    return buf


def _candidates(lib) -> C.Array:
    """The compiled-in candidate set at rest and its box (mptsc_candidates_init)."""
    buf = C.create_string_buffer(lib.mptsc_candidates_sizeof())
    lib.mptsc_candidates_init(buf, lib.mptsc_bench_set())
    return buf


def _mirror_choice(tables: ControllerTables, z: np.ndarray, x_f: np.ndarray) -> int:
    """The float32 step's choice (mptsc.c_mirror in the C bench's step precision) at z, x_f."""
    t32 = c_mirror.step_tables(tables, np.float32)
    cand = c_mirror.candidates(tables.inputs, tables.x_min, tables.x_max, np.float32)
    return c_mirror.select(t32, cand, z.astype(np.float32), x_f.astype(np.float32))


def _copy(lib, buf, which: int, shape: tuple[int, ...]) -> np.ndarray:
    out = np.zeros(int(np.prod(shape)))
    assert lib.mptsc_table_copy(buf, which, _ptr(out), out.size) == out.size
    return out.reshape(shape)


def _states(setup, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Controller states z = [x1, x1', x1'', u + d] and targets x_f around the valve's range."""
    z = np.column_stack([rng.uniform(-110, 110, n), rng.normal(0, 3e3, n), rng.normal(0, 3e6, n),
                         rng.uniform(-100, 100, n)])
    ref = rng.uniform(-100, 100, n)
    x_f = (ref - setup.x_op)[:, None] * setup.eq1[None, :]
    return np.ascontiguousarray(z), np.ascontiguousarray(x_f)


def test_crc32_is_zlib(lib) -> None:
    rng = np.random.default_rng(5)
    for n in (0, 1, 5, 6, 192, 1000, 16_001):
        data = bytes(rng.integers(0, 256, n, dtype=np.uint8))
        assert lib.crc32_update(0, data, n) == zlib.crc32(data)
        half = n // 2  # chained
        assert lib.crc32_update(lib.crc32_update(0, data[:half], half), data[half:], n - half) == zlib.crc32(data)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 12])
def test_expm_matches_scipy(lib, n: int) -> None:
    rng = np.random.default_rng(n)
    for scale in (1e-4, 1e-2, 0.3, 1.0, 4.0, 30.0, 300.0):
        A = np.ascontiguousarray(rng.normal(size=(n, n)) * scale / np.sqrt(n))
        A -= np.eye(n) * abs(scale)  # keep the exponential bounded for the large scales
        E = np.zeros((n, n))
        assert lib.mptsc_expm(n, _ptr(A), _ptr(E)) == 0
        ref = expm(A)
        np.testing.assert_allclose(E, ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref)))


def test_expm_refuses_bad_input(lib) -> None:
    A = np.array([[np.nan]])
    E = np.zeros((1, 1))
    assert lib.mptsc_expm(1, _ptr(A), _ptr(E)) == -1
    assert lib.mptsc_expm(13, _ptr(np.zeros((13, 13))), _ptr(np.zeros((13, 13)))) == -1


def _exact_zoh(A: np.ndarray, b: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH (Φ, Γ) from mpmath's expm at 60 digits, rounded to float64 once."""
    import mpmath

    p = A.shape[0]
    M = np.zeros((p + 1, p + 1))
    M[:p, :p], M[:p, p] = A, b
    with mpmath.workdps(60):
        E = mpmath.expm(mpmath.matrix((M * t).tolist()))
        block = np.array([[float(E[i, j]) for j in range(p + 1)] for i in range(p + 1)])
    return block[:p, :p], block[:p, p]


def test_zoh_of_the_valve_model_is_exact_to_1e_12(lib, setup) -> None:
    """Against a 60-digit expm: scipy's own float64 result is off by up to 2.3e-12 (relative to
    the largest entry) on this stiff model at t = 10 ms with some BLAS builds, so scipy is the
    wrong yardstick for 1e-12; the C result must be within it of the exact one."""
    from mptsc.discretize import zoh

    A = np.ascontiguousarray(setup.ctrl_A)
    b = np.ascontiguousarray(setup.ctrl_B)
    p = A.shape[0]
    for t in (1e-4, 5e-4, 2e-3, 1e-2):
        Phi, Gam = np.zeros((p, p)), np.zeros(p)
        assert lib.mptsc_zoh(p, _ptr(A), _ptr(b), t, _ptr(Phi), _ptr(Gam)) == 0
        Phi_e, Gam_e = _exact_zoh(A, b, t)
        np.testing.assert_allclose(Phi, Phi_e, rtol=1e-12, atol=1e-12 * np.max(np.abs(Phi_e)))
        np.testing.assert_allclose(Gam, Gam_e, rtol=1e-12, atol=1e-12 * np.max(np.abs(Gam_e)))
        Phi_s, Gam_s = zoh(A, b, t)  # and scipy (the Python side's ZOH) agrees to 1e-11
        np.testing.assert_allclose(Phi, Phi_s, rtol=1e-11, atol=1e-11 * np.max(np.abs(Phi_s)))
        np.testing.assert_allclose(Gam, Gam_s, rtol=1e-11, atol=1e-11 * np.max(np.abs(Gam_s)))


@pytest.mark.parametrize("models", ["one", "two", "ramp"])
def test_tables_match_candidate_tables(request, models: str) -> None:
    """Every local model's START tables against tuning's candidate_tables of that model (and
    with ramp_points, whose Γ differs from the held rate's)."""
    suffix = {"one": "1", "two": "2", "ramp": "_ramp"}[models]
    lib, setup = request.getfixturevalue(f"lib{suffix}"), request.getfixturevalue(f"setup{suffix}")
    assert lib.mptsc_n_models() == setup.n_models == (1 if models == "one" else 2)
    assert setup.ramp_points == {"one": (0,), "two": (0, 1), "ramp": (2, 0)}[models]
    rng = np.random.default_rng(2)
    n_p, pc, m = setup.n_points, setup.ctrl_A.shape[0], setup.active.size
    for k in range(50):
        prm = _random_params(rng)
        model = k % setup.n_models
        buf = _c_tables(lib, prm, model)
        ref = candidate_tables(setup, prm, model)
        for which, name, shape in ((0, "phi", (n_p, pc, pc)), (1, "gamma", (n_p, pc)), (2, "factor", (m, pc)),
                                   (3, "gamma_f", (n_p, m)), (4, "weights", (n_p,)), (5, "reach", (n_p, pc))):
            want = getattr(ref, name)
            got = _copy(lib, buf, which, shape)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)), err_msg=name)


def test_build_tables_refuses_non_finite(lib1) -> None:
    lib = lib1
    buf = C.create_string_buffer(lib.mptsc_tables_sizeof())
    assert lib.mptsc_build_tables(buf, 0, float("nan"), 1e-5, 20.0, 0.8, 0.002) == -1
    assert lib.mptsc_build_tables(buf, 0, 1.0, 1e-5, 20.0, 0.8, float("inf")) == -1
    assert lib.mptsc_build_tables(buf, 0, 1.0, 1e-5, 20.0, 0.8, 0.0) == -1
    assert lib.mptsc_build_tables(buf, 1, 1.0, 1e-5, 20.0, 0.8, 0.002) == -1  # one model only
    assert lib.mptsc_build_tables(buf, -1, 1.0, 1e-5, 20.0, 0.8, 0.002) == -1


def test_step_in_double_chooses_the_kernels_index(lib, setup) -> None:
    """10,000 random states over 20 candidates: the C step (double build) returns exactly
    select_index's choice on the same tables (the C tables, copied into ControllerTables)."""
    assert lib.mptsc_real_bytes() == 8
    rng = np.random.default_rng(3)
    n_p, pc, m = setup.n_points, setup.ctrl_A.shape[0], setup.active.size
    work_c = C.create_string_buffer(lib.mptsc_work_sizeof())
    cand = _candidates(lib)
    n_total = agree = 0
    for _ in range(20):
        prm = _random_params(rng)
        buf = _c_tables(lib, prm)
        py = candidate_tables(setup, prm)
        tables = ControllerTables(
            _copy(lib, buf, 0, (n_p, pc, pc)), _copy(lib, buf, 1, (n_p, pc)), _copy(lib, buf, 2, (m, pc)),
            _copy(lib, buf, 3, (n_p, m)), py.inputs, _copy(lib, buf, 4, (n_p,)), py.r, py.zeta, py.x_min,
            py.x_max, py.bounded, _copy(lib, buf, 5, (n_p, pc)))
        work = make_workspace(tables)
        z, x_f = _states(setup, rng, 500)
        z[:5] *= 1e298  # a few states beyond the fast path's safe magnitude
        for k in range(z.shape[0]):
            want = select_index(tables, z[k], x_f[k], work)
            got = lib.mptsc_select(buf, cand, _ptr(z[k]), _ptr(x_f[k]), work_c)
            n_total += 1
            agree += int(got == want)
            assert got == want, f"state {z[k]}, target {x_f[k]}, params {prm}"
    assert n_total == 10_000 and agree == n_total


def test_step_in_float32_is_the_float32_mirror(setup) -> None:
    """3,000 random states: the float32 build's step chooses what mptsc.c_mirror.select does in
    float32 on the same tables (the C tables, copied out in double, as the mirror rounds them)."""
    lib32 = load("pytest-float", "float")
    assert lib32.mptsc_real_bytes() == 4
    rng = np.random.default_rng(4)
    work_c = C.create_string_buffer(lib32.mptsc_work_sizeof())
    cand = _candidates(lib32)
    n = 0
    for _ in range(10):
        prm = _random_params(rng)
        buf = _c_tables(lib32, prm)
        tables = _c_tables_double(lib32, buf, setup, prm)
        z, x_f = _states(setup, rng, 300)
        z32, xf32 = z.astype(np.float32), x_f.astype(np.float32)
        for k in range(z.shape[0]):
            got = lib32.mptsc_select(buf, cand, _ptr(z32[k]), _ptr(xf32[k]), work_c)
            assert got == _mirror_choice(tables, z32[k], xf32[k]), f"state {z[k]}, target {x_f[k]}, params {prm}"
            n += 1
    assert n == 3000


def _c_tables_double(lib, buf, setup, prm: dict, model: int = 0) -> ControllerTables:
    """The C tables of *buf* as ControllerTables (float32 build: each value the float32 one),
    with the set's inputs and box."""
    n_p, pc, m = setup.n_points, setup.ctrl_A.shape[0], setup.active.size
    py = candidate_tables(setup, prm, model)
    return ControllerTables(
        _copy(lib, buf, 0, (n_p, pc, pc)), _copy(lib, buf, 1, (n_p, pc)), _copy(lib, buf, 2, (m, pc)),
        _copy(lib, buf, 3, (n_p, m)), py.inputs, _copy(lib, buf, 4, (n_p,)), float(np.float32(py.r)),
        float(np.float32(py.zeta)), py.x_min, py.x_max, py.bounded, _copy(lib, buf, 5, (n_p, pc)))


def _two_model_states(setup, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random controller states, references and the Python schedule's model of each sample
    (mptsc.loop.schedule_index on (ref - x_op, x̂1)); targets x_f of that model."""
    z, _ = _states(setup, rng, n)
    ref = rng.uniform(-100, 100, n)
    near = rng.random(n) < 0.2  # a fifth just at a switch point: |ref - x_op - x̂1| = T (+- a few ulp)
    sign = rng.choice([-1.0, 1.0], n)
    z[near, 0] = (ref[near] - setup.x_op) - sign[near] * (setup.thresholds[0] + rng.integers(-2, 3, near.sum())
                                                         * np.spacing(setup.thresholds[0]))
    model = np.array([schedule_index(setup.thresholds, r - setup.x_op, x1) for r, x1 in zip(ref, z[:, 0], strict=True)])
    x_f = (ref - setup.x_op)[:, None] * setup.eq1_set[model]
    return np.ascontiguousarray(z), np.ascontiguousarray(x_f), ref


def test_schedule_picks_the_documented_model(lib2, setup2) -> None:
    """Hand-made states: model 0 (small area) while |x_ref - x̂1| < T (configs/valve_models.toml's
    threshold, 40 % stroke), model 1 from T on, both directions; and the C rule equals the Python
    rules on random states, switch points included."""
    assert list(setup2.thresholds) == [40.0]
    t = 40.0
    for ref_dev, x1, want in ((0.0, 0.0, 0), (5.0, -5.0, 0), (t - 0.001, 0.0, 0), (t, 0.0, 1), (0.0, t, 1),
                              (-t, 0.0, 1), (80.0, 0.5, 1), (-70.0, -70.0 + t - 0.5, 0), (-70.0, -70.0 + t, 1),
                              (np.nextafter(t, 0.0), 0.0, 0)):
        assert lib2.mptsc_bench_schedule(ref_dev, x1) == want, (ref_dev, x1)
        assert scheduled_model(setup2.thresholds, ref_dev, x1) == want
    rng = np.random.default_rng(6)
    z, _, ref = _two_model_states(setup2, rng, 5000)
    for r, x1 in zip(ref, z[:, 0], strict=True):
        want = schedule_index(setup2.thresholds, r - setup2.x_op, x1)
        assert lib2.mptsc_bench_schedule(r - setup2.x_op, x1) == want == scheduled_model(setup2.thresholds,
                                                                                     r - setup2.x_op, x1)


def test_two_model_step_in_double_chooses_the_kernels_index(lib2, setup2) -> None:
    """10,000 random states of a two-model config: the C schedule picks the Python schedule's
    model and the C step (double build) with that model's tables picks select_index's choice."""
    rng = np.random.default_rng(7)
    n_p, pc, m = setup2.n_points, setup2.ctrl_A.shape[0], setup2.active.size
    work_c = C.create_string_buffer(lib2.mptsc_work_sizeof())
    cand = _candidates(lib2)
    used = np.zeros(setup2.n_models, dtype=int)
    for _ in range(20):
        prm = _random_params(rng)
        bufs, tables = [], []
        for model in range(setup2.n_models):
            buf = _c_tables(lib2, prm, model)
            py = candidate_tables(setup2, prm, model)
            bufs.append(buf)
            tables.append(ControllerTables(
                _copy(lib2, buf, 0, (n_p, pc, pc)), _copy(lib2, buf, 1, (n_p, pc)), _copy(lib2, buf, 2, (m, pc)),
                _copy(lib2, buf, 3, (n_p, m)), py.inputs, _copy(lib2, buf, 4, (n_p,)), py.r, py.zeta, py.x_min,
                py.x_max, py.bounded, _copy(lib2, buf, 5, (n_p, pc))))
        work = make_workspace(tables[0])
        z, x_f, ref = _two_model_states(setup2, rng, 500)
        for k in range(z.shape[0]):
            model = schedule_index(setup2.thresholds, ref[k] - setup2.x_op, z[k, 0])
            assert lib2.mptsc_bench_schedule(ref[k] - setup2.x_op, z[k, 0]) == model
            want = select_index(tables[model], z[k], x_f[k], work)
            got = lib2.mptsc_select(bufs[model], cand, _ptr(z[k]), _ptr(x_f[k]), work_c)
            assert got == want, f"model {model}, state {z[k]}, target {x_f[k]}, params {prm}"
            used[model] += 1
    assert used.sum() == 10_000 and used.min() > 1000, used


def test_two_model_step_in_float32_is_the_float32_mirror(setup2) -> None:
    """The float32 build of a two-model config: the C schedule (double, as the bench's loop)
    picks the model and the float32 step with its tables chooses what the mirror does."""
    lib32 = load("pytest-float-2models", "float", TWO_MODEL_CONFIG)
    assert lib32.mptsc_real_bytes() == 4 and lib32.mptsc_n_models() == 2
    rng = np.random.default_rng(8)
    work_c = C.create_string_buffer(lib32.mptsc_work_sizeof())
    cand = _candidates(lib32)
    used = np.zeros(setup2.n_models, dtype=int)
    for _ in range(10):
        prm = _random_params(rng)
        bufs = [_c_tables(lib32, prm, model) for model in range(setup2.n_models)]
        tables = [_c_tables_double(lib32, bufs[m], setup2, prm, m) for m in range(setup2.n_models)]
        z, x_f, ref = _two_model_states(setup2, rng, 300)
        z32, xf32 = z.astype(np.float32), x_f.astype(np.float32)
        for k in range(z.shape[0]):
            model = lib32.mptsc_bench_schedule(ref[k] - setup2.x_op, z[k, 0])
            assert model == schedule_index(setup2.thresholds, ref[k] - setup2.x_op, z[k, 0])
            got = lib32.mptsc_select(bufs[model], cand, _ptr(z32[k]), _ptr(xf32[k]), work_c)
            assert got == _mirror_choice(tables[model], z32[k], xf32[k]), f"model {model}, state {z[k]}"
            used[model] += 1
    assert used.min() > 300, used
