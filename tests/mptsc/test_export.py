"""The float32 hand-over: C header compiled with gcc agrees with the float32 reference."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from mptsc import TrajectorySetController, equidistant_inputs, input_rate_form
from mptsc.export import (
    c_header,
    choice_mismatch_rate,
    float32_choice,
    float32_tables,
    json_export,
    operation_counts,
)
from plant_models.linear_benchmark import benchmark_plant, euler_step_matrices
from tuning.benchmark.timing import record_closed_loop


def _paper_controller(**extra):
    A, B = benchmark_plant()
    return TrajectorySetController(
        A, B, equidistant_inputs(-1000, 1000, 71), t_p=0.6, n_points=5,
        Q=[1.0, 0.2, 0.0, 0.0], r=1e-8, zeta=5.0, lam=0.9, **extra,
    )


def _closed_loop_samples(ctrl):
    A, B = benchmark_plant()
    F, G = euler_step_matrices(A, B, 0.01)
    t = np.arange(0, 10, 0.01)
    targets = np.zeros((t.size, 4))
    targets[:, 0] = np.where(t < 5, 1.0, -0.5)
    states, _ = record_closed_loop(ctrl, F, G, targets)
    return states, targets


def test_float32_controller_chooses_like_float64_along_a_closed_loop():
    ctrl = _paper_controller()
    states, targets = _closed_loop_samples(ctrl)
    rate = choice_mismatch_rate(ctrl.tables, ctrl.step_index, states, targets)
    assert rate < 0.05
    # and the comparison is not vacuous: a perturbed table set does disagree
    t32 = float32_tables(ctrl.tables)
    t32["weights"] = t32["weights"][::-1].copy()
    flipped = sum(float32_choice(t32, s, t) != ctrl.step_index(s, t) for s, t in zip(states, targets, strict=True))
    assert flipped > 0


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
@pytest.mark.parametrize("bounded", [False, True])
def test_c_header_compiles_and_matches_float32_reference(tmp_path, bounded):
    extra = dict(x_min=[-np.inf, -0.6, -3, -np.inf], x_max=[np.inf, 0.6, 3, np.inf]) if bounded else {}
    ctrl = _paper_controller(**extra)
    states, targets = _closed_loop_samples(ctrl)
    (tmp_path / "ctrl.h").write_text(c_header(ctrl.tables, "mp", {"test": True}))
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "ctrl.h"\n'
        "int main(void) { float x[4], xf[4];\n"
        "  while (scanf(\"%f %f %f %f %f %f %f %f\", x, x+1, x+2, x+3, xf, xf+1, xf+2, xf+3) == 8)\n"
        '    printf("%d\\n", mp_step(x, xf));\n  return 0; }\n'
    )
    exe = tmp_path / "ctrl"
    subprocess.run(["gcc", "-std=c99", "-O2", "-ffp-contract=off", "-o", str(exe),
                    str(tmp_path / "main.c"), "-lm"], check=True)
    rows = np.hstack([states, targets]).astype(np.float32)
    text = "\n".join(" ".join(f"{v:.9g}" for v in row) for row in rows)
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True)
    c_choice = np.array(out.stdout.split(), dtype=int)
    t32 = float32_tables(ctrl.tables)
    py_choice = np.array([float32_choice(t32, s, t) for s, t in zip(rows[:, :4], rows[:, 4:], strict=True)])
    assert c_choice.shape == py_choice.shape
    assert np.mean(c_choice != py_choice) < 0.005


def test_operation_counts_grow_with_the_problem():
    small = operation_counts(_paper_controller().tables)
    A, B = benchmark_plant()
    big = TrajectorySetController(A, B, equidistant_inputs(-1, 1, 142), t_p=0.6, n_points=5,
                                  Q=[1.0, 0.2, 0.0, 0.0])
    assert operation_counts(big.tables)["total"] > 1.9 * small["total"] - 200


def test_json_export_has_null_for_unbounded_states():
    model = input_rate_form(*benchmark_plant())
    lo, hi = model.state_bounds(-100, 100)
    ctrl = TrajectorySetController(model.A, model.B, equidistant_inputs(-1, 1, 5), t_p=0.5,
                                   n_points=3, Q=[1, 0, 0, 0, 0], x_min=lo, x_max=hi)
    import json

    doc = json.loads(json_export(ctrl.tables, {"run": "x"}))
    assert doc["tables"]["x_min"] == [None, None, None, None, -100.0]
    assert doc["provenance"] == {"run": "x"}


# ------------------------------------------------------------------ run-time options (issue 12)

ADAPTIVE_N_U = 11


def _adaptive_loop(bounded, ratio=None):
    """The paper controller with an adaptive set of 11 (7 fine values, spacing 7, or with
    ``ratio`` the geometric grid ±7 ratio^(k−1)) and, if ``bounded``, a moved bound on x2 (d
    drawn per sample): states, targets, previous inputs and estimates of a closed loop whose
    every choice was made by the float64 kernel."""
    from mptsc.adaptive_inputs import adaptive_pattern
    from mptsc.export import RuntimeOptions, runtime_tables
    from mptsc.kernel import make_workspace, select_index

    A, B = benchmark_plant()
    pattern = adaptive_pattern(-1000.0, 1000.0, ADAPTIVE_N_U, 7, 7.0, ratio)
    extra = dict(x_min=[-np.inf, -0.6, -3, -np.inf], x_max=[np.inf, 0.6, 3, np.inf]) if bounded else {}
    ctrl = TrajectorySetController(A, B, equidistant_inputs(-1000, 1000, ADAPTIVE_N_U), t_p=0.6, n_points=5,
                                   Q=[1.0, 0.2, 0.0, 0.0], r=1e-8, zeta=5.0, lam=0.9, **extra)
    options = RuntimeOptions(pattern=pattern, bound_index=1 if bounded else None,
                             bound_lower=-0.6, bound_upper=0.6)
    F, G = euler_step_matrices(A, B, 0.01)
    rng = np.random.default_rng(4)
    x = np.zeros(4)
    rows = []
    v_prev = 0.0
    for k in range(1000):
        x_f = np.array([1.0 if k < 500 else -0.5, 0.0, 0.0, 0.0])
        d = float(rng.uniform(-0.3, 0.3)) if bounded else 0.0
        tables = runtime_tables(ctrl.tables, options, v_prev, d)
        j = select_index(tables, x, x_f, make_workspace(tables))
        rows.append((x.copy(), x_f, v_prev, d, j))
        v_prev = float(tables.inputs[j])
        x = F @ x + G * v_prev
    states, targets, v, d, idx = (np.array(c) for c in zip(*rows, strict=True))
    return ctrl, options, states, targets, v, d, idx


ADAPTIVE_CASES = [(False, None), (True, None), (True, 2.5)]  # (moved bound, geometric ratio)


@pytest.mark.parametrize(("bounded", "ratio"), ADAPTIVE_CASES)
def test_float32_adaptive_controller_chooses_like_float64(bounded, ratio):
    from mptsc.export import float32_choices

    ctrl, options, states, targets, v, d, idx64 = _adaptive_loop(bounded, ratio)
    grid = equidistant_inputs(-1000, 1000, ADAPTIVE_N_U - 7)
    off_grid = np.min(np.abs(v[:, None] - grid[None, :]), axis=1) > 0
    assert off_grid.mean() > 0.5 and len(set(v.tolist())) > 4  # the fine values moved with the input
    idx32 = float32_choices(ctrl.tables, states, targets, options, v, d)
    assert np.mean(idx32 != idx64) < 0.005
    # not vacuous: the set at rest (no placing) chooses differently
    rest = float32_choices(ctrl.tables, states, targets)
    assert np.mean(rest != idx64) > 0.1


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
@pytest.mark.parametrize(("bounded", "ratio"), ADAPTIVE_CASES)
def test_c_header_with_adaptive_set_matches_float32_reference(tmp_path, bounded, ratio):
    from mptsc.export import LoopConstants, float32_choices

    ctrl, options, states, targets, v, d, _ = _adaptive_loop(bounded, ratio)
    A, B = benchmark_plant()
    loop = LoopConstants(obs_phi=np.eye(4), obs_gamma=np.ones(4), obs_L=np.ones(4), x_op=0.0, u_op=0.0,
                         target=np.array([1.0, 0.0, 0.0, 0.0]), u_min=-1000.0, u_max=1000.0, dt=0.01,
                         input_rate=False)
    (tmp_path / "ctrl.h").write_text(c_header(ctrl.tables, "mp", {"test": True}, options, loop))
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "ctrl.h"\n'
        "int main(void) { float x[4], xf[4], v, d;\n"
        "  while (scanf(\"%f %f %f %f %f %f %f %f %f %f\", x, x+1, x+2, x+3, xf, xf+1, xf+2, xf+3, &v, &d) == 10)"
        " {\n    mp_prepare(v, d);\n"
        '    printf("%d\\n", mp_step(x, xf));\n  }\n  return 0; }\n'
    )
    exe = tmp_path / "ctrl"
    subprocess.run(["gcc", "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Werror", "-Wno-unused-function",
                    "-Wno-missing-braces", "-o", str(exe), str(tmp_path / "main.c"), "-lm"], check=True)
    rows = np.hstack([states, targets, v[:, None], d[:, None]]).astype(np.float32)
    text = "\n".join(" ".join(f"{val:.9g}" for val in row) for row in rows)
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True)
    c_choice = np.array(out.stdout.split(), dtype=int)
    py_choice = float32_choices(ctrl.tables, rows[:, :4].astype(float), rows[:, 4:8].astype(float), options,
                                rows[:, 8].astype(float), rows[:, 9].astype(float))
    assert c_choice.shape == py_choice.shape
    assert np.array_equal(c_choice, py_choice)


def test_json_export_carries_the_runtime_options_and_observer():
    import json

    from mptsc.export import LoopConstants

    ctrl, options, *_ = _adaptive_loop(True)
    loop = LoopConstants(obs_phi=np.eye(4), obs_gamma=np.ones(4), obs_L=np.full(4, 0.5), x_op=1.0, u_op=2.0,
                         target=np.array([1.0, 0.0, 0.0, 0.0]), u_min=-1000.0, u_max=1000.0, dt=0.01,
                         input_rate=False)
    doc = json.loads(json_export(ctrl.tables, {}, options, loop))
    assert doc["runtime"]["adaptive_inputs"] == {"n_coarse": 4, "fine_step": 7.0, "v_min": -1000.0,
                                                 "v_max": 1000.0, "fine_offsets": None}
    ctrl_g, options_g, *_ = _adaptive_loop(True, 2.5)
    geometric = json.loads(json_export(ctrl_g.tables, {}, options_g, loop))["runtime"]["adaptive_inputs"]
    assert geometric["fine_offsets"] == [-43.75, -17.5, -7.0, 0.0, 7.0, 17.5, 43.75]
    assert doc["runtime"]["shifted_bound"] == {"index": 1, "lower": -0.6000000238418579,
                                               "upper": 0.6000000238418579}
    assert doc["loop"]["obs_L"] == [0.5] * 4 and doc["loop"]["u_op"] == 2.0
    plain = json.loads(json_export(ctrl.tables, {}))
    assert plain["runtime"] == {"adaptive_inputs": None, "shifted_bound": None} and "loop" not in plain


# ------------------------------------------------------------------ local models (issue 12 item 2)

def _two_models(bounded=True):
    """Two local models of the paper plant (the second with half the input gain) sharing input set,
    bounds, r and zeta; switch point 0.5 of the remaining step."""
    from mptsc.export import ScheduledTables

    A, B = benchmark_plant()
    extra = dict(x_min=[-np.inf, -0.6, -3, -np.inf], x_max=[np.inf, 0.6, 3, np.inf]) if bounded else {}
    kw = dict(t_p=0.6, n_points=5, Q=[1.0, 0.2, 0.0, 0.0], r=1e-8, zeta=5.0, lam=0.9, **extra)
    inputs = equidistant_inputs(-1000, 1000, 71)
    ctrls = [TrajectorySetController(A, B, inputs, **kw), TrajectorySetController(A, 0.5 * np.asarray(B), inputs, **kw)]
    return ctrls, ScheduledTables((ctrls[0].tables, ctrls[1].tables), np.array([0.5]))


def test_scheduled_tables_refuse_inconsistent_sets():
    from mptsc.export import ScheduledTables

    ctrls, tset = _two_models()
    assert tset.n_models == 2 and ScheduledTables.of(ctrls[0].tables).n_models == 1
    with pytest.raises(ValueError, match="thresholds"):
        ScheduledTables(tset.models, np.array([]))
    with pytest.raises(ValueError, match="inputs"):
        ScheduledTables((ctrls[0].tables, ctrls[1].tables._replace(inputs=ctrls[1].tables.inputs * 2)), [0.5])
    with pytest.raises(ValueError, match="ascending"):
        ScheduledTables(tset.models + (ctrls[0].tables,), [0.5, 0.5])


def test_float32_schedule_picks_the_documented_model():
    from mptsc.export import float32_schedule

    t = np.array([20.0, 50.0], dtype=np.float32)
    for ref_dev, x1, want in ((0.0, 0.0, 0), (19.9, 0.0, 0), (20.0, 0.0, 1), (0.0, -20.0, 1), (-49.0, 0.5, 1),
                              (-50.0, 0.0, 2), (80.0, -5.0, 2), (10.0, 30.0, 1)):
        assert float32_schedule(t, ref_dev, x1) == want, (ref_dev, x1)
    assert float32_schedule(np.zeros(0, np.float32), 1e6, 0.0) == 0


def test_model_set_uses_each_models_tables():
    """float32_choices with per-sample models = the single-model choices of each model's tables;
    and the models do choose differently (the check is not vacuous)."""
    from mptsc.export import float32_choices

    ctrls, tset = _two_models()
    states, targets = _closed_loop_samples(ctrls[0])
    model = (np.arange(states.shape[0]) // 7) % 2
    got = float32_choices(tset, states, targets, models=model)
    each = [float32_choices(c.tables, states, targets) for c in ctrls]
    np.testing.assert_array_equal(got, np.where(model == 0, each[0], each[1]))
    assert np.mean(each[0] != each[1]) > 0.05


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
def test_c_header_of_a_model_set_matches_float32_reference(tmp_path):
    """Two local models with the loop constants: the header's PREFIX_schedule and
    PREFIX_step_model agree with float32_schedule and float32_choices; PREFIX_step (the single
    model's entry) is not written; the JSON carries both models and the schedule."""
    import json

    from mptsc.export import (
        LoopConstants,
        RuntimeOptions,
        float32_choices,
        float32_schedule,
    )

    ctrls, tset = _two_models()
    states, targets = _closed_loop_samples(ctrls[0])
    rng = np.random.default_rng(9)
    ref_dev = targets[:, 0] + rng.uniform(-1, 1, targets.shape[0])
    options = RuntimeOptions(bound_index=1, bound_lower=-0.6, bound_upper=0.6)
    d = rng.uniform(-0.3, 0.3, states.shape[0])
    loop = LoopConstants(obs_phi=np.eye(4), obs_gamma=np.ones(4), obs_L=np.ones(4), x_op=0.0, u_op=0.0,
                         target=np.array([[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]), u_min=-1000.0,
                         u_max=1000.0, dt=0.01, input_rate=False)
    header = c_header(tset, "mp", {"test": True}, options, loop)
    assert "#define MP_N_MODELS 2" in header and "static int mp_step(" not in header
    (tmp_path / "ctrl.h").write_text(header)
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "ctrl.h"\n'
        "int main(void) { float x[4], xf[4], r, d; int m;\n"
        "  while (scanf(\"%f %f %f %f %f %f %f %f %f %f\", x, x+1, x+2, x+3, xf, xf+1, xf+2, xf+3, &r, &d) == 10)"
        " {\n    mp_prepare(0.0f, d);\n    m = mp_schedule(r, x[0]);\n"
        '    printf("%d %d\\n", m, mp_step_model(m, x, xf));\n  }\n  return 0; }\n'
    )
    exe = tmp_path / "ctrl"
    subprocess.run(["gcc", "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Werror", "-Wno-unused-function",
                    "-Wno-missing-braces", "-o", str(exe), str(tmp_path / "main.c"), "-lm"], check=True)
    rows = np.hstack([states, targets, ref_dev[:, None], d[:, None]]).astype(np.float32)
    text = "\n".join(" ".join(f"{val:.9g}" for val in row) for row in rows)
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True)
    c_out = np.array(out.stdout.split(), dtype=int).reshape(-1, 2)
    rows64 = rows.astype(float)
    model = np.array([float32_schedule(tset.thresholds.astype(np.float32), r, x1)
                      for r, x1 in zip(rows64[:, 8], rows64[:, 0], strict=True)])
    assert 0.1 < model.mean() < 0.9  # both models serve samples
    py = float32_choices(tset, rows64[:, :4], rows64[:, 4:8], options, np.zeros(rows.shape[0]), rows64[:, 9], model)
    np.testing.assert_array_equal(c_out[:, 0], model)
    np.testing.assert_array_equal(c_out[:, 1], py)
    doc = json.loads(json_export(tset, {}, options, loop))
    assert doc["schedule"] == {"n_models": 2, "variable": "remaining_step", "thresholds": [0.5]}
    assert np.array(doc["tables"]["phi"]).shape == (2, 5, 4, 4) and len(doc["loop"]["target_dir"]) == 2
