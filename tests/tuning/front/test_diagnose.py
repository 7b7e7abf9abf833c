"""``tuning.front.diagnose``: prediction, observer and static-map errors of a controller."""

from __future__ import annotations

import numpy as np
import pytest

from tests.tuning.tune_helpers import REPO, mptsc

LINEAR = {"q11": 10.0, "q22": 1.0, "zeta": 5.0, "lambda": 0.9, "t_p": 1.0}
VALVE = {"q11": 1.0, "q22": 1e-6, "zeta": 10.0, "lambda": 0.8, "t_p": 0.003}


def _linear_config():
    from tuning.search.config import load_config

    return load_config(REPO / "configs" / "linear_benchmark.toml", {
        "observer.enabled": True, "observer.disturbance": True, "controller.input_rate": True,
        "controller.v_min": -1.0, "controller.v_max": 1.0})


def test_exact_model_predicts_the_linear_plant():
    """The plant itself as the model, no noise: the model run with the applied inputs hits the
    true trace, the observer has no error, and the disturbance estimate stays at its truth 0."""
    from tuning.front.diagnose import diagnose

    diag = diagnose(_linear_config(), LINEAR)
    assert diag.static is None and list(diag.point_times) == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0])
    for sd in diag.scenarios:
        assert sd.replay_error == 0.0
        assert list(sd.offsets) == [10, 20, 30, 40, 50]
        assert np.isfinite(sd.model_error[: -50]).all() and np.isnan(sd.model_error[-50:, -1]).all()
        assert np.nanmax(np.abs(sd.model_error)) < 1e-9
        assert np.max(np.abs(sd.state_error)) < 1e-9
        assert np.max(np.abs(sd.d_hat - sd.d_static)) < 1e-9
        # the held-input trajectory is only what the controller believed: it does differ
        assert np.nanmax(np.abs(sd.trajectory_error)) > 1e-3
        assert np.ptp(sd.x_true) > 0.2  # the loop did move


def test_a_wrong_model_shows_a_large_prediction_error():
    """The plant's gain 1.5 times the model's: large prediction and observer errors, and the
    disturbance estimate moves away from the (model-defined) static disturbance."""
    from tuning.front.diagnose import diagnose
    from tuning.sim.scenarios import Perturbation

    diag = diagnose(_linear_config(), LINEAR, pert=Perturbation(pressure=1.5))
    worst = max(np.nanmax(np.abs(sd.model_error)) for sd in diag.scenarios)
    assert worst > 1e-2
    assert max(np.max(np.abs(sd.state_error)) for sd in diag.scenarios) > 1e-3
    # errors grow along the horizon: the last point is off by more than the first
    for sd in diag.scenarios:
        rms = np.sqrt(np.nanmean(sd.model_error**2, axis=0))
        assert rms[-1] > rms[0]


def test_valve_static_map_and_start_disturbance():
    """valve_sim_one_model.toml: the valve's holding input rises with position at every pressure, the
    model's line is u_op + g (x - x_op), and at the start (at rest, holding input = start
    input) the static disturbance equals the observer's start estimate."""
    from mptsc.input_rate import input_rate_form
    from tuning.front.diagnose import diagnose
    from tuning.search.config import load_config
    from tuning.search.evaluator import SimulationEvaluator

    cfg = load_config(REPO / "configs" / "valve_sim_one_model.toml")
    scenarios = [s.model_copy(update={"duration_s": 0.03}) for s in cfg.scenarios.validation]
    diag = diagnose(cfg, VALVE, scenarios, map_points=21)
    setup = SimulationEvaluator(cfg).setup
    sm = diag.static
    assert sorted(sm.pressures) == sorted({s.pressure_bar for s in scenarios})
    finite = np.isfinite(sm.valve)
    assert finite.mean() > 0.8
    for row in sm.valve:
        values = row[np.isfinite(row)]
        assert np.all(np.diff(values) > 0)
    g = float(input_rate_form(setup.model_A, setup.model_B).equilibrium(1.0)[-1])
    np.testing.assert_allclose(sm.model, setup.u_op + g * (sm.positions - setup.x_op))
    # higher pressure needs more input away from the centre (flow force): the maps differ
    assert np.nanmax(np.abs(sm.valve[-1] - sm.valve[0])) > 1.0
    from tuning.search.evaluator import Candidate

    batch, _ = SimulationEvaluator(cfg).simulate([Candidate("simulate", VALVE)], scenarios)
    for s, sd in enumerate(diag.scenarios):
        np.testing.assert_array_equal(sd.x_true, batch.x[0, s, : sd.t.size])  # mptsc simulate's trace
        assert sd.replay_error == 0.0
        assert sd.d_hat[0] == pytest.approx(sd.d_static[0], abs=1e-9)
        assert np.isfinite(sd.model_error[:, 0]).sum() > 0.9 * sd.t.size


def test_diagnose_refuses_what_it_cannot_replay():
    from mptsc.errors import ConfigError
    from tuning.front.diagnose import diagnose
    from tuning.search.config import load_config

    with pytest.raises(ConfigError, match="scenarios.pre_roll_s"):
        diagnose(load_config(REPO / "configs" / "valve_sim_one_model.toml", {"scenarios.pre_roll_s": 0.001}), VALVE)
    with pytest.raises(ConfigError, match="controller.kind"):
        diagnose(load_config(REPO / "configs" / "valve_pid.toml"), VALVE)


def test_cli_prints_and_writes_figures(tmp_path):
    params = tmp_path / "p.toml"
    params.write_text("[params]\n" + "".join(f"{k} = {v!r}\n" for k, v in VALVE.items()))
    done = mptsc("diagnose", REPO / "configs" / "valve_sim_one_model.toml", "--params", params, "--set", "validation",
                 "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    assert "model RMS" in done.stdout and "static map" in done.stdout and "observer: x1 RMS" in done.stdout
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert "static_map.png" in names and len(names) == 4
    bad = mptsc("diagnose", REPO / "configs" / "valve_pid.toml", "--out", tmp_path / "pid")
    assert bad.returncode == 1 and "controller.kind" in bad.stderr


def test_loop_schedule_follows_the_documented_rule():
    """The loop's schedule equals the plain-Python rule of the model-set file on hand-made
    estimates, including the threshold itself and the other side of the reference."""
    from mptsc.loop import schedule_index
    from plant_models.identification.model_set import scheduled_model
    from tuning.search.config import load_config
    from tuning.search.evaluator import SimulationEvaluator

    setup = SimulationEvaluator(load_config(REPO / "configs" / "valve_sim.toml")).setup
    assert setup.n_models == 2
    target = 30.0
    t = float(setup.thresholds[0])
    x1 = np.array([0.0, target - t, target - t + 1e-9, target + t, target + 2 * t, -50.0]) - setup.x_op
    expected = [scheduled_model(setup.thresholds, target - setup.x_op, float(x)) for x in x1]
    assert [schedule_index(setup.thresholds, target - setup.x_op, float(x)) for x in x1] == expected
    assert set(expected) == {0, 1}


def test_two_models_each_sample_uses_the_model_that_served_it():
    """valve_sim.toml (two local models): the held-rate trajectory error at every sample is the
    prediction of the scheduled model's tables; both models serve samples on a large step, and
    the small-area model alone would have predicted something else."""
    from tuning.front.diagnose import diagnose
    from tuning.search.config import load_config
    from tuning.search.evaluator import Candidate, SimulationEvaluator
    from tuning.sim.closed_loop import candidate_tables

    cfg = load_config(REPO / "configs" / "valve_sim.toml", {"scenarios.pre_roll_s": 0.0})
    large = [s.model_copy(update={"duration_s": 0.02}) for s in cfg.scenarios.train if abs(s.target - s.start) > 50]
    diag = diagnose(cfg, VALVE, large, map_points=5)
    ev = SimulationEvaluator(cfg)
    setup = ev.setup
    batch, _ = ev.simulate([Candidate("simulate", dict(VALVE))], large, controller_record=True)
    assert batch.record is not None
    tables = [candidate_tables(setup, VALVE, m) for m in range(2)]
    k = int(diag.scenarios[0].offsets[0])
    for s, sd in enumerate(diag.scenarios):
        assert sd.model_share.shape == (2,) and np.all(sd.model_share > 0.01)
        np.testing.assert_array_equal(batch.u[0, s, : sd.t.size], sd.u)  # the run diagnose saw
        z, models = batch.record.z[0, s, : sd.t.size], batch.record.model[0, s, : sd.t.size]
        v = np.diff(sd.u) / setup.dt
        differs = 0
        for n in range(1, sd.t.size - k, 37):  # from sample 1 on, z[n] depends only on recorded u (not u0)
            m = int(models[n])
            own = tables[m].phi[0] @ z[n] + v[n - 1] * tables[m].gamma[0]
            assert sd.trajectory_error[n, 0] == pytest.approx(own[0] + setup.x_op - sd.x_true[n + k], abs=1e-9)
            other = tables[0].phi[0] @ z[n] + v[n - 1] * tables[0].gamma[0]
            differs += m == 1 and abs(other[0] - own[0]) > 1e-6
        assert differs > 0
