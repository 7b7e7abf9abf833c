"""The export's float32 check on the valve loop, and ``mptsc export`` end to end."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from tests.tuning.tune_helpers import REPO, mptsc

PARAMS = {"q11": 1.0, "q22": 1e-6, "zeta": 10.0, "lambda": 0.8, "t_p": 0.003}


def _params_file(path, params=PARAMS, run=None):
    lines = ["[params]"] + [f"{k} = {v!r}" for k, v in params.items()]
    if run:
        lines += ["[provenance]", f'run = "{run}"']
    path.write_text("\n".join(lines) + "\n")
    return path


def test_recorded_controller_inputs_reproduce_what_the_loop_decided():
    """Feeding the recorded (z, x_f) - what the loop saw - to the kernel reproduces every recorded
    input (fixed input set: the paper-faithful config; the adaptive one is replayed in
    test_controller_options.py), and z holds the recorded previous input and estimate."""
    from mptsc.kernel import make_workspace, select_index
    from tuning.search.config import load_config
    from tuning.search.evaluator import Candidate, SimulationEvaluator
    from tuning.sim.closed_loop import candidate_tables

    cfg = load_config(REPO / "configs" / "valve_sim_paper.toml")
    ev = SimulationEvaluator(cfg)
    scenarios = list(cfg.scenarios.validation)
    batch, arrays = ev.simulate([Candidate("c", PARAMS)], scenarios, controller_record=True)
    assert batch.record is not None
    tables = candidate_tables(ev.setup, PARAMS)
    work = make_workspace(tables)
    pm = ev.setup.model_A.shape[0]
    for s, scenario in enumerate(scenarios):
        n = int(batch.n_steps[s])
        u = batch.u[0, s, :n]
        z, x_f = batch.record.z[0, s, :n], batch.record.x_f[0, s, :n]
        previous = np.concatenate([[arrays.u0[s]], u[:-1]])
        np.testing.assert_array_equal(z[:, :pm], batch.xhat[0, s, :n, :pm])
        d = batch.xhat[0, s, :n, pm] if batch.xhat.shape[-1] > pm else 0.0  # the disturbance estimate
        np.testing.assert_array_equal(z[:, pm], (previous - ev.setup.u_op) + d)
        np.testing.assert_array_equal(x_f, (scenario.target - ev.setup.x_op) * np.tile(ev.setup.eq1, (n, 1)))
        v = np.array([tables.inputs[select_index(tables, z[k], x_f[k], work)] for k in range(n)])
        rebuilt = np.clip(previous + v * batch.dt, ev.setup.u_min, ev.setup.u_max)
        np.testing.assert_array_equal(rebuilt, u)
        assert np.ptp(v) > 0  # the controller did act


@pytest.mark.slow
def test_export_writes_a_header_gcc_compiles_and_json(tmp_path):
    params = _params_file(tmp_path / "p.toml")
    done = mptsc("export", params, "--config", _single_model_sim(tmp_path),
                 "--out", tmp_path / "ctrl.h")
    assert done.returncode == 0, done.stderr
    assert "choices differ in" in done.stdout and "operations per step" in done.stdout
    header = (tmp_path / "ctrl.h").read_text()
    assert "static int mptsc_step(" in header and '"q11": 1.0' in header
    assert "static float mptsc_sample(mptsc_loop_state_t *s, float y, float ref)" in header
    assert "MPTSC_API int mptsc_select(" in header  # the shared unit, pasted
    assert "run-time options: adaptive input set, bounds moved by the disturbance estimate" in done.stdout
    if shutil.which("gcc"):
        (tmp_path / "main.c").write_text('#include "ctrl.h"\nint main(void){float x[4]={0},f[4]={0};'
                                         " mptsc_candidates_t c; mptsc_work_t w; mptsc_loop_state_t s;"
                                         " mptsc_candidates(&c); if (mptsc_begin(&s, 0.0f, 0.0f)) return 2;"
                                         " mptsc_sample(&s, 0.0f, 5.0f);"
                                         " return mptsc_step(&c, x, f, &w) < 0;}\n")
        subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-Wno-missing-braces", "-Wno-unused-function",
                        "-o", str(tmp_path / "a"), str(tmp_path / "main.c"), "-lm"], check=True)
    done = mptsc("export", params, "--config", _single_model_sim(tmp_path),
                 "--format", "json", "--out", tmp_path / "ctrl.json")
    assert done.returncode == 0, done.stderr
    doc = json.loads((tmp_path / "ctrl.json").read_text())
    assert len(doc["tables"]["inputs"]) == 41 and doc["operations_per_step"]["total"] > 0
    assert doc["runtime"]["adaptive_inputs"]["n_coarse"] == 20 and doc["runtime"]["shifted_bound"]["index"] == 3
    assert len(doc["loop"]["obs_L"]) == 4


def _single_model_sim(tmp_path):
    """valve_sim.toml with one model (the default's two local models: test_export_of_local_models)."""
    path = tmp_path / "valve_sim_single.toml"
    path.write_text(f'extends = "{REPO / "configs" / "valve_sim.toml"}"\n[model]\n'
                    f'source = "{REPO / "configs" / "valve_model_small.toml"}"\n'
                    '[controller]\nramp_points = 0\n')  # the default's [0, 1] names two models
    return path


@pytest.mark.slow
def test_export_of_local_models_writes_every_model(tmp_path):
    """The default (two scheduled local models): the header holds both models' tables and the
    schedule, gcc compiles it, and the check reports the models' use."""
    params = _params_file(tmp_path / "p.toml")
    done = mptsc("export", params, "--config", REPO / "configs" / "valve_sim.toml", "--out", tmp_path / "x.h")
    assert done.returncode == 0, done.stderr
    assert "local models: 2, scheduled by |x_ref - x_hat1| against 40" in done.stdout
    header = (tmp_path / "x.h").read_text()
    assert "#define MPTSC_N_MODELS 2" in header and "static int mptsc_step_model(int model," in header
    if shutil.which("gcc"):
        (tmp_path / "main.c").write_text(
            '#include "x.h"\nint main(void){mptsc_loop_state_t s; if (mptsc_begin(&s, 0.0f, 0.0f)) return 2;'
            " mptsc_sample(&s, 0.0f, 50.0f); return s.model != 1;}\n")
        subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-Wno-missing-braces", "-Wno-unused-function",
                        "-o", str(tmp_path / "a"), str(tmp_path / "main.c"), "-lm"], check=True)
        assert subprocess.run([str(tmp_path / "a")]).returncode == 0  # 50 % to go: the large-area model


def test_check_carries_local_models():
    """valve_sim.toml: both local models serve validation samples, the float64 replay with the
    scheduled model's tables reproduces what the loop applied, and float32 agrees."""
    from tuning.front.export_check import check_export
    from tuning.search.config import load_config

    cfg = load_config(REPO / "configs" / "valve_sim.toml")
    check = check_export(cfg, PARAMS)
    assert check.tables.n_models == 2 and list(check.tables.thresholds) == [40.0]
    assert len(check.model_use) == 2 and min(check.model_use) > 0 and sum(check.model_use) == check.samples
    assert check.loop.target.shape == (2, 4)
    assert check.replay_error < 1e-9 and check.mismatch_rate < 0.01


def test_export_errors_name_the_field(tmp_path):
    params = _params_file(tmp_path / "p.toml")
    bad = mptsc("export", params)
    assert bad.returncode == 1 and "error: --config:" in bad.stderr
    bad = mptsc("export", params, "--config", _single_model_sim(tmp_path), "--prefix", "9x")
    assert "error: --prefix:" in bad.stderr
    bad = mptsc("export", tmp_path / "missing.toml")
    assert "error: params: file not found" in bad.stderr
    strict = mptsc("export", params, "--config", _single_model_sim(tmp_path),
                   "--max-mismatch", "-1", "--out", tmp_path / "never.h")
    assert "error: --max-mismatch:" in strict.stderr and not (tmp_path / "never.h").exists()


def test_check_carries_the_default_options():
    """valve_sim_one_model.toml (the default's options with one model): adaptive set, bounds moved
    by the estimate, Kalman gain - all exported, and the float64 replay of the check reproduces
    what the loop applied."""
    from tuning.front.export_check import check_export
    from tuning.search.config import load_config
    from tuning.search.evaluator import SimulationEvaluator

    cfg = load_config(REPO / "configs" / "valve_sim_one_model.toml")
    check = check_export(cfg, PARAMS)
    setup = SimulationEvaluator(cfg).setup
    assert check.loop.pattern[0] > 0 and check.loop.shift_bounds
    np.testing.assert_array_equal(check.loop.pattern, setup.pattern)
    np.testing.assert_array_equal(check.loop.obs_L, setup.obs_L)
    assert check.replay_error < 1e-9 and check.samples > 1000
    assert check.mismatch_rate < 0.01


def test_check_refuses_what_the_export_does_not_carry():
    from mptsc.loop import LOOP_OPTIONS
    from tuning.front import export_check
    from tuning.search.config import load_config

    cfg = load_config(REPO / "configs" / "valve_sim_one_model.toml", {"controller.fine_step": 5000.0})
    export_check.export_support(cfg)  # carried: no error
    fields = {**LOOP_OPTIONS, "controller": LOOP_OPTIONS["controller"] - {"fine_step"}}
    with pytest.raises(ValueError, match="controller.fine_step: not carried by the export"):
        export_check.export_support(cfg, fields)
    rolled = load_config(REPO / "configs" / "valve_sim.toml", {"scenarios.pre_roll_s": 0.001})
    with pytest.raises(ValueError, match="scenarios.pre_roll_s"):
        export_check.check_export(rolled, PARAMS)
    pid = load_config(REPO / "configs" / "valve_pid.toml")
    with pytest.raises(ValueError, match="controller.kind"):
        export_check.check_export(pid, PARAMS)


def test_every_schema_field_is_either_exported_or_refused():
    """A new controller, observer or model option is refused until the export carries it."""
    from mptsc.loop import LOOP_OPTIONS
    from tuning.sim.config import ControllerConfig, ModelConfig, ObserverConfig

    for section, schema in (("controller", ControllerConfig), ("observer", ObserverConfig),
                            ("model", ModelConfig)):
        assert LOOP_OPTIONS[section] <= set(schema.model_fields), section
