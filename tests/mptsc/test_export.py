"""The float32 hand-over: the exported header (the shared C unit, float32) compiled with gcc
chooses and applies what its host reference, mptsc.c_mirror in EXPORT precision, does - bit
for bit, for the step alone and for the whole loop on the shipped valve configs."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from mptsc import TrajectorySetController, c_mirror, equidistant_inputs, input_rate_form
from mptsc.export import (
    ScheduledTables,
    c_header,
    choice_mismatch_rate,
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


GCC = ["gcc", "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-Wshadow",
       "-Wno-unused-function"]


def _compile(tmp_path, header: str, main: str):
    (tmp_path / "ctrl.h").write_text(header)
    (tmp_path / "main.c").write_text('#include <stdio.h>\n#include "ctrl.h"\n' + main)
    exe = tmp_path / "ctrl"
    subprocess.run([*GCC, "-o", str(exe), str(tmp_path / "main.c"), "-lm"], check=True)
    return exe


def _run(exe, rows: np.ndarray) -> list[str]:
    """Feed float32 rows (exact, as hex) to exe; its output lines."""
    text = "\n".join(" ".join(float(v).hex() for v in row) for row in rows.astype(np.float32))
    return subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout.split("\n")


def _mirror_choices(tables, states, targets, models=None) -> np.ndarray:
    """The EXPORT mirror's step (set at rest) at every row, with per-row local models."""
    tset = ScheduledTables.of(tables)
    t32 = [c_mirror.step_tables(t, np.float32) for t in tset.models]
    first = tset.models[0]
    cand = c_mirror.candidates(first.inputs, first.x_min, first.x_max, np.float32)
    m = np.zeros(states.shape[0], dtype=int) if models is None else models
    return np.array([c_mirror.select(t32[m[k]], cand, states[k].astype(np.float32), targets[k].astype(np.float32))
                     for k in range(states.shape[0])])


def test_float32_controller_chooses_like_float64_along_a_closed_loop():
    ctrl = _paper_controller()
    states, targets = _closed_loop_samples(ctrl)
    rate = choice_mismatch_rate(ctrl.tables, ctrl.step_index, states, targets)
    assert rate < 0.05
    # and the comparison is not vacuous: a perturbed table set does disagree
    flipped = ctrl.tables._replace(weights=ctrl.tables.weights[::-1].copy())
    assert np.any(_mirror_choices(flipped, states, targets) != [ctrl.step_index(s, t)
                                                                   for s, t in zip(states, targets, strict=True)])


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
@pytest.mark.parametrize("bounded", [False, True])
def test_c_header_compiles_and_matches_float32_reference(tmp_path, bounded):
    extra = dict(x_min=[-np.inf, -0.6, -3, -np.inf], x_max=[np.inf, 0.6, 3, np.inf]) if bounded else {}
    ctrl = _paper_controller(**extra)
    states, targets = _closed_loop_samples(ctrl)
    exe = _compile(tmp_path, c_header(ctrl.tables, "mp", {"test": True}),
                   "int main(void) { float x[4], xf[4]; mptsc_candidates_t c; mptsc_work_t w;\n"
                   "  mp_candidates(&c);\n"
                   '  while (scanf("%a %a %a %a %a %a %a %a", x, x+1, x+2, x+3, xf, xf+1, xf+2, xf+3) == 8)\n'
                   '    printf("%d\\n", mp_step(&c, x, xf, &w));\n  return 0; }\n')
    c_choice = np.array(" ".join(_run(exe, np.hstack([states, targets]))).split(), dtype=int)
    py_choice = _mirror_choices(ctrl.tables, states, targets)
    assert c_choice.shape == py_choice.shape == (states.shape[0],)
    assert np.array_equal(c_choice, py_choice)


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


def _two_models(bounded=True):
    """Two local models of the paper plant (the second with half the input gain) sharing input set,
    bounds, r and zeta; switch point 0.5 of the remaining step."""
    A, B = benchmark_plant()
    extra = dict(x_min=[-np.inf, -0.6, -3, -np.inf], x_max=[np.inf, 0.6, 3, np.inf]) if bounded else {}
    kw = dict(t_p=0.6, n_points=5, Q=[1.0, 0.2, 0.0, 0.0], r=1e-8, zeta=5.0, lam=0.9, **extra)
    inputs = equidistant_inputs(-1000, 1000, 71)
    ctrls = [TrajectorySetController(A, B, inputs, **kw), TrajectorySetController(A, 0.5 * np.asarray(B), inputs, **kw)]
    return ctrls, ScheduledTables((ctrls[0].tables, ctrls[1].tables), np.array([0.5]))


def test_scheduled_tables_refuse_inconsistent_sets():
    ctrls, tset = _two_models()
    assert tset.n_models == 2 and ScheduledTables.of(ctrls[0].tables).n_models == 1
    with pytest.raises(ValueError, match="thresholds"):
        ScheduledTables(tset.models, np.array([]))
    with pytest.raises(ValueError, match="inputs"):
        ScheduledTables((ctrls[0].tables, ctrls[1].tables._replace(inputs=ctrls[1].tables.inputs * 2)), [0.5])
    with pytest.raises(ValueError, match="ascending"):
        ScheduledTables(tset.models + (ctrls[0].tables,), [0.5, 0.5])


def test_float32_schedule_picks_the_documented_model():
    t = np.array([20.0, 50.0], dtype=np.float32)
    f = np.float32
    for ref_dev, x1, want in ((0.0, 0.0, 0), (19.9, 0.0, 0), (20.0, 0.0, 1), (0.0, -20.0, 1), (-49.0, 0.5, 1),
                              (-50.0, 0.0, 2), (80.0, -5.0, 2), (10.0, 30.0, 1)):
        assert c_mirror.schedule(t, f(ref_dev), f(x1)) == want, (ref_dev, x1)
    assert c_mirror.schedule(np.zeros(0, np.float32), f(1e6), f(0.0)) == 0


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
def test_c_header_of_a_model_set_matches_float32_reference(tmp_path):
    """Two local models: the header's PREFIX_schedule and PREFIX_step_model agree with the
    mirror's schedule and step of that model; PREFIX_step (the single model's entry) is not
    written; the models do choose differently (not vacuous); the JSON carries both models."""
    import json

    ctrls, tset = _two_models()
    states, targets = _closed_loop_samples(ctrls[0])
    rng = np.random.default_rng(9)
    ref_dev = targets[:, 0] + rng.uniform(-1, 1, targets.shape[0])
    header = c_header(tset, "mp", {"test": True})
    assert "#define MP_N_MODELS 2" in header and "static int mp_step(" not in header
    exe = _compile(tmp_path, header,
                   "int main(void) { float x[4], xf[4], r; int m; mptsc_candidates_t c; mptsc_work_t w;\n"
                   "  mp_candidates(&c);\n"
                   '  while (scanf("%a %a %a %a %a %a %a %a %a", x, x+1, x+2, x+3, xf, xf+1, xf+2, xf+3, &r) == 9)'
                   " {\n    m = mp_schedule(r, x[0]);\n"
                   '    printf("%d %d\\n", m, mp_step_model(m, &c, x, xf, &w));\n  }\n  return 0; }\n')
    rows = np.hstack([states, targets, ref_dev[:, None]]).astype(np.float32)
    c_out = np.array(" ".join(_run(exe, rows)).split(), dtype=int).reshape(-1, 2)
    model = np.array([c_mirror.schedule(tset.thresholds.astype(np.float32), r, x1)
                      for r, x1 in zip(rows[:, 8], rows[:, 0], strict=True)])
    assert 0.1 < model.mean() < 0.9  # both models serve samples
    np.testing.assert_array_equal(c_out[:, 0], model)
    np.testing.assert_array_equal(c_out[:, 1], _mirror_choices(tset, rows[:, :4], rows[:, 4:8], model))
    each = [_mirror_choices(c.tables, states, targets) for c in ctrls]
    assert np.mean(each[0] != each[1]) > 0.05
    doc = json.loads(json_export(tset, {}))
    assert doc["schedule"] == {"n_models": 2, "variable": "remaining_step", "thresholds": [0.5]}
    assert np.array(doc["tables"]["phi"]).shape == (2, 5, 4, 4)


# ------------------------------------------------------------------ the exported loop (issue 25)

PARAMS = {"q11": 3.0, "q22": 1e-5, "zeta": 20.0, "lambda": 0.8, "t_p": 0.002}
LOOP_CASES = {  # config, overrides: the default (two models, geometric fine grid), one model, linear grid
    "two-models": ("valve_sim.toml", {}),
    "one-model-linear-grid": ("valve_sim_one_model.toml", {"controller.fine_grid": "linear"}),
}


def _valve_loop(case: str):
    """The Python loop on two validation scenarios of a shipped valve config: its set-up, the
    scenarios, the record and start inputs, and the loop constants and tables."""
    from tests.tuning.tune_helpers import REPO
    from tuning.search.config import load_config
    from tuning.search.evaluator import Candidate, SimulationEvaluator
    from tuning.sim.closed_loop import candidate_tables, loop_constants

    name, overrides = LOOP_CASES[case]
    cfg = load_config(REPO / "configs" / name, overrides)
    ev = SimulationEvaluator(cfg)
    scenarios = list(cfg.scenarios.validation or cfg.scenarios.train)[:2]
    batch, arrays = ev.simulate([Candidate("c", dict(PARAMS))], scenarios)
    tables = ScheduledTables(tuple(candidate_tables(ev.setup, PARAMS, m) for m in range(ev.setup.n_models)),
                             ev.setup.thresholds)
    return ev.setup, scenarios, batch, arrays, loop_constants(ev.setup), tables


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
@pytest.mark.parametrize("case", list(LOOP_CASES))
def test_exported_loop_step_is_the_float32_mirror(tmp_path, case):
    """The header's PREFIX_begin / PREFIX_sample fed what the Python loop measured: the same
    float32 inputs, models and indices as mptsc.c_mirror.LoopMirror(EXPORT), bit for bit; the
    adaptive set moved, and float32 is not the double loop (its inputs differ)."""
    setup, scenarios, batch, arrays, const, tset = _valve_loop(case)
    assert const.pattern[0] > 0 and const.shift_bounds and const.observer_on  # the shipped options
    assert (const.pattern[4] > 0) == (case == "two-models")
    exe = _compile(tmp_path, c_header(tset, "mp", {"test": True}, const),
                   "int main(void) { float start, u0, y, ref; int n, j; mptsc_loop_state_t s;\n"
                   '  while (scanf("%a %a %a %d", &start, &u0, &ref, &n) == 4) {\n'
                   "    if (mp_begin(&s, start, u0) != 0) return 2;\n"
                   '    for (j = 0; j < n && scanf("%a", &y) == 1; ++j) {\n'
                   "      float u = mp_sample(&s, y, ref);\n"
                   '      printf("%a %d %d\\n", (double)u, s.model, s.index);\n    }\n  }\n  return 0; }\n')
    mirror = c_mirror.LoopMirror(const, tset.models, c_mirror.EXPORT)
    lines, want = [], []
    for s, sc in enumerate(scenarios):
        n = int(batch.n_steps[s])
        y = batch.y[0, s, :n]
        lines.append(f"{float(np.float32(sc.start)).hex()} {float(np.float32(arrays.u0[s])).hex()} "
                     f"{float(np.float32(sc.target)).hex()} {n}")
        lines += [float(v).hex() for v in y.astype(np.float32)]
        mirror.begin(float(np.float32(sc.start)), float(np.float32(arrays.u0[s])))
        for j in range(n):
            u = mirror.step(float(np.float32(y[j])), float(np.float32(sc.target)))
            want.append((float(u), mirror.model, mirror.index))
    out = subprocess.run([str(exe)], input="\n".join(lines), capture_output=True, text=True, check=True).stdout
    got = [(float.fromhex(u), int(m), int(i)) for u, m, i in (ln.split() for ln in out.splitlines())]
    assert len(got) == len(want) == int(batch.n_steps[:2].sum())
    assert got == want
    u32 = np.array([g[0] for g in got[: int(batch.n_steps[0])]])
    assert not np.array_equal(u32, batch.u[0, 0, : int(batch.n_steps[0])])  # float32, not the double loop
    assert len({g[2] for g in got}) > 5  # many candidates chosen
    if case == "two-models":
        assert {g[1] for g in got} == {0, 1}


def test_json_export_carries_the_loop_constants():
    import json

    setup, _, _, _, const, tset = _valve_loop("two-models")
    doc = json.loads(json_export(tset, {"run": "x"}, const))
    assert doc["provenance"] == {"run": "x"}
    assert doc["runtime"]["adaptive_inputs"]["n_coarse"] == 20 and doc["runtime"]["adaptive_inputs"]["ratio"] > 1
    assert doc["runtime"]["shifted_bound"]["index"] == 3
    assert doc["loop"]["obs_L"] == np.asarray(setup.obs_L, dtype=np.float32).astype(float).tolist()
    assert len(doc["loop"]["target_dir"]) == 2 and doc["loop"]["observer_on"] is True
    plain = json.loads(json_export(tset, {}))
    assert plain["runtime"] == {"adaptive_inputs": None, "shifted_bound": None} and "loop" not in plain


def test_a_prefix_that_takes_a_unit_name_is_refused():
    """``mptsc_loop`` would write ``mptsc_loop_begin``, a function of the shared unit."""
    ctrl = _paper_controller()
    assert "static int mptsc_step(" in c_header(ctrl.tables, "mptsc", {})  # the default prefix is fine
    with pytest.raises(ValueError, match="mptsc_loop_begin"):
        c_header(ctrl.tables, "mptsc_loop", {})
