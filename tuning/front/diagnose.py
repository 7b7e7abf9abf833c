"""Diagnosis of one controller on a config's scenarios: where do prediction and estimation fail?

:func:`diagnose` simulates the candidate on each scenario (the same compiled loop as the
tuner), replays the plant with the recorded inputs to recover its true states, and reports:

* **prediction error** at each prediction point l = 1..n_p, along the closed-loop trace, at the
  sample offset k_l = round(l Δt_J / Δt) (Δt_J = t_p / n_p, Δt the sample time):

  - ``model``: the observer's model run open loop from the estimate x̂(t) with the inputs that
    were really applied over [t, t + k_l Δt) (its disturbance estimate held): model and estimate
    quality, x̂₁ + x_op − x_true(t + k_l Δt);
  - ``trajectory``: the controller's own prediction of its chosen trajectory, Φ_l z(t) + Γ_l v(t)
    (the input (rate) held over the horizon, or with ``ramp_points`` for the first points, as
    the trajectory set assumes: the candidate tables' Γ; v the applied rate):
    what the cost saw, minus the true position then. With scheduled local models, each sample
    uses the tables of the model that served it (``models``: the share of samples per model).

  Samples whose horizon runs past the end of the scenario are NaN.
* **observer error**: x̂ − x_true for the model states (position deviation, then its
  derivatives: the valve's velocity is its state, its acceleration the velocity's numerical
  derivative; the linear plant's states are the model's), and the disturbance estimate d̂
  against the **static disturbance** d_s(x) = g (x − x_op) − (u_hold(x) − u_op) that explains
  the valve's holding input u_hold at its true position x with the model's static gain g
  (the equilibrium input per unit position): the value d̂ must reach at rest.
* **static map**: the valve's holding input against position for each scenario pressure, beside
  the model's straight line u_op + g (x − x_op).

Only for the observer-fed MPTSC with ``scenarios.pre_roll_s = 0`` (the replay starts where the
recording starts). The traces are those of ``mptsc simulate`` on the same scenario list (same
candidate id, hence the same noise seeds).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mptsc.discretize import zoh
from mptsc.errors import ConfigError
from mptsc.input_rate import input_rate_form
from plant_models.errors import PlantModelError
from plant_models.valve import valve_initial_state
from plant_models.valve_params import S_UDEL, S_V, S_X, valve_param_vector
from tuning.search.config import TuneConfig
from tuning.search.evaluator import Candidate, SimulationEvaluator
from tuning.sim.closed_loop import candidate_tables, simulate
from tuning.sim.config import Scenario
from tuning.sim.estimator import observer_model
from tuning.sim.plant_steps import PLANT_VALVE, plant_step
from tuning.sim.plants import ValvePlant
from tuning.sim.scenarios import Perturbation, scenario_arrays

__all__ = ["Diagnosis", "ScenarioDiagnosis", "StaticMap", "diagnose", "static_map", "summary_lines"]


@dataclass
class ScenarioDiagnosis:
    """One scenario. Times t (N,) [s]; positions in the config's units; n_p prediction points.

    Attributes:
        offsets: k_l (n_p,) samples of each prediction point; model_error, trajectory_error
            (N, n_p) (NaN past the end); true_states, state_error (N, p) (model states);
            d_hat, d_static (N,) (NaN without a disturbance state; d_static NaN where the valve
            cannot hold the position); replay_error: max |replayed − recorded| true position;
            model_share (M,): share of the samples each local model served (one model: [1.0]).
    """

    name: str
    t: np.ndarray
    reference: float
    x_true: np.ndarray
    y: np.ndarray
    u: np.ndarray
    xhat: np.ndarray
    offsets: np.ndarray
    model_error: np.ndarray
    trajectory_error: np.ndarray
    true_states: np.ndarray
    state_error: np.ndarray
    d_hat: np.ndarray
    d_static: np.ndarray
    replay_error: float
    model_share: np.ndarray


@dataclass
class StaticMap:
    """Holding input [% input] against position (n_x,) per pressure [bar] (n_p,): valve
    (n_p, n_x), NaN where the valve cannot hold; model (n_x,) the model's line."""

    positions: np.ndarray
    pressures: np.ndarray
    valve: np.ndarray
    model: np.ndarray


@dataclass
class Diagnosis:
    """Every scenario's diagnosis, the static maps (None for the linear plant) and the
    prediction points' times l Δt_J [s]."""

    scenarios: list[ScenarioDiagnosis]
    static: StaticMap | None
    point_times: np.ndarray
    params: dict[str, float]


def _static_gain(A: np.ndarray, B: np.ndarray) -> float:
    """The model's equilibrium input per unit position deviation."""
    return float(input_rate_form(A, B).equilibrium(1.0)[-1])


def _holding_input(params: np.ndarray, x: float) -> float:
    """The valve's holding input [%] at position x [% stroke] (NaN where it cannot hold)."""
    try:
        return float(valve_initial_state(params, float(x), 0)[S_UDEL])
    except PlantModelError:
        return math.nan


def _replay(plant_kind: int, params: np.ndarray, state0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Plant states (N, n) before each sample, replayed with the applied inputs u (N,)."""
    state = np.array(state0, dtype=np.float64)
    out = np.zeros((u.size, state.size))
    for k in range(u.size):
        out[k] = state
        plant_step(plant_kind, params, state, float(u[k]))
    return out


def _true_model_states(plant_kind: int, states: np.ndarray, p: int, x_op: float, dt: float) -> np.ndarray:
    """The model states' true values (N, p): linear plant: its state; valve: position deviation,
    velocity, then numerical derivatives of the velocity."""
    if plant_kind != PLANT_VALVE:
        return states[:, :p].copy()
    out = np.zeros((states.shape[0], p))
    out[:, 0] = states[:, S_X] - x_op
    if p > 1:
        out[:, 1] = states[:, S_V]
    for i in range(2, p):
        out[:, i] = np.gradient(out[:, i - 1], dt)
    return out


def _model_errors(Phi: np.ndarray, Gamma: np.ndarray, xhat: np.ndarray, u: np.ndarray, u_op: float,
                  x_true: np.ndarray, x_op: float, offsets: np.ndarray) -> np.ndarray:
    """(N, n_p): the observer model run open loop from every x̂(t) with the applied inputs."""
    n = u.size
    err = np.full((n, offsets.size), np.nan)
    X = xhat.copy()
    for i in range(int(offsets.max(initial=0))):
        valid = n - i - 1  # rows whose input u[j + i] exists and whose target sample exists
        if valid <= 0:
            break
        X[:valid] = X[:valid] @ Phi.T + np.outer(u[i : i + valid] - u_op, Gamma)
        for l_index in np.flatnonzero(offsets == i + 1):
            err[:valid, l_index] = X[:valid, 0] + x_op - x_true[i + 1 : i + 1 + valid]
    for l_index in np.flatnonzero(offsets == 0):
        err[:, l_index] = xhat[:, 0] + x_op - x_true
    return err


def static_map(valve_params_at: Callable[[float], np.ndarray], pressures: list[float], A: np.ndarray,
               B: np.ndarray, x_op: float, u_op: float, positions: np.ndarray) -> StaticMap:
    """The valve's holding input at ``positions`` (n_x,) for each pressure [bar] (parameter
    vectors from ``valve_params_at(pressure_bar)``) and the model's line."""
    g = _static_gain(A, B)
    valve = np.array([[_holding_input(valve_params_at(p), x) for x in positions] for p in pressures])
    return StaticMap(positions=np.asarray(positions, float), pressures=np.asarray(pressures, float),
                     valve=valve.reshape(len(pressures), len(positions)), model=u_op + g * (positions - x_op))


def diagnose(cfg: TuneConfig, params: dict[str, float], scenarios: list[Scenario] | None = None,
             pert: Perturbation | None = None, map_points: int = 41) -> Diagnosis:
    """Diagnose the MPTSC ``params`` (q11, q22, zeta, lambda, t_p) of ``cfg`` (a
    :class:`tuning.search.config.TuneConfig`) on ``scenarios`` (default: training then
    validation) of the plant perturbed by ``pert`` (default nominal); see the module doc.

    Raises:
        ConfigError: not an observer-fed MPTSC loop, one with the static-map feed-forward, or
            ``scenarios.pre_roll_s`` > 0.
    """
    if cfg.controller.kind != "mptsc" or not cfg.observer.enabled:
        raise ConfigError("controller.kind: diagnose needs an observer-fed MPTSC config")
    if cfg.controller.static_map_feedforward:
        raise ConfigError("controller.static_map_feedforward: diagnose covers the loop without feed-forward")
    if cfg.scenarios.pre_roll_s > 0:
        raise ConfigError("scenarios.pre_roll_s: diagnose replays the plant from the recording's start; "
                          "set it to 0")
    scenarios = list(cfg.scenarios.train) + list(cfg.scenarios.validation) if scenarios is None else list(scenarios)
    ev = SimulationEvaluator(cfg)
    setup = ev.setup
    candidate = Candidate("simulate", dict(params))  # the noise of `mptsc simulate`'s traces
    arrays = scenario_arrays(ev.plant, scenarios, [candidate.id], ev.run_seed, ev.u_ss_gain, pert)
    batch = simulate(setup, [candidate.params], arrays.plant_params, arrays.states.copy(), arrays.seeds,
                     arrays.starts, arrays.targets, arrays.durations, 0.0, arrays.u0, controller_record=True)
    seen = batch.record
    if seen is None:  # pragma: no cover - asked for above
        raise RuntimeError("the simulation did not record what the controller saw")
    tables = [candidate_tables(setup, params, m) for m in range(setup.n_models)]
    phi = np.stack([t.phi for t in tables])  # (M, n_p, pc, pc)
    gamma = np.stack([t.gamma for t in tables])  # (M, n_p, pc)
    p = setup.model_A.shape[0]
    A_o, B_o = observer_model(setup.model_A, setup.model_B, setup.obs_Phi.shape[0] > p)
    Phi_o, Gamma_o = zoh(A_o, B_o, setup.dt)
    dt_j = float(params["t_p"]) / setup.n_points
    point_times = dt_j * np.arange(1, setup.n_points + 1)
    offsets = np.rint(point_times / setup.dt).astype(np.int64)
    g = _static_gain(setup.model_A, setup.model_B)
    pc = setup.eq1.shape[0]
    pm = pc - 1 if setup.input_rate else pc
    out = []
    for s, sc in enumerate(scenarios):
        n = int(batch.n_steps[s])
        x_true, y, u, xhat = (batch.x[0, s, :n], batch.y[0, s, :n], batch.u[0, s, :n], batch.xhat[0, s, :n])
        states = _replay(setup.plant_kind, arrays.plant_params[s], arrays.states[0, s], u)
        positions = states[:, S_X] if setup.plant_kind == PLANT_VALVE else states[:, 0]
        finite = np.isfinite(x_true)
        replay_error = float(np.max(np.abs(positions[finite] - x_true[finite]), initial=0.0))
        true_states = _true_model_states(setup.plant_kind, states, p, setup.x_op, setup.dt)
        model_error = _model_errors(Phi_o, Gamma_o, xhat, u, setup.u_op, x_true, setup.x_op, offsets)
        rows = np.arange(n)  # what the loop saw at every sample
        z, models = seen.z[0, s, :n], seen.model[0, s, :n]
        if setup.input_rate:
            v = (u - np.concatenate([[arrays.u0[s]], u[:-1]])) / setup.dt
        else:
            v = u.copy()
        pred = np.einsum("nlik,nk->nli", phi[models], z) + v[rows, None, None] * gamma[models]
        trajectory_error = np.full((n, offsets.size), np.nan)
        for l_index, k in enumerate(offsets):
            if k < n:
                trajectory_error[: n - k, l_index] = pred[: n - k, l_index, 0] + setup.x_op - x_true[k:]
        d_hat = xhat[:, pm] if xhat.shape[1] > pm and setup.input_rate else np.full(n, np.nan)
        if setup.plant_kind == PLANT_VALVE and not math.isnan(d_hat[0]):
            holding = np.array([_holding_input(arrays.plant_params[s], x) for x in x_true])
            d_static = g * (x_true - setup.x_op) - (holding - setup.u_op)
        elif not math.isnan(d_hat[0]):
            d_static = g * (x_true - setup.x_op) - (ev.u_ss_gain * x_true - setup.u_op)
        else:
            d_static = np.full(n, np.nan)
        out.append(ScenarioDiagnosis(
            name=sc.name or f"{sc.start:g}->{sc.target:g}", t=np.arange(n) * setup.dt, reference=float(sc.target),
            x_true=x_true, y=y, u=u, xhat=xhat, offsets=offsets, model_error=model_error,
            trajectory_error=trajectory_error, true_states=true_states, state_error=xhat[:, :p] - true_states,
            d_hat=d_hat, d_static=d_static, replay_error=replay_error,
            model_share=np.bincount(models, minlength=setup.n_models) / max(models.size, 1)))
    static = None
    if setup.plant_kind == PLANT_VALVE:
        assert isinstance(ev.plant, ValvePlant)  # the plant of PLANT_VALVE
        vcfg = ev.plant.valve_cfg
        default = vcfg.flow_force.supply_pressure_bar
        pressures = sorted({default if sc.pressure_bar is None else sc.pressure_bar for sc in scenarios})
        pert_ = pert or Perturbation()

        def at(pressure: float) -> np.ndarray:
            return valve_param_vector(vcfg, pressure_bar=pressure * pert_.pressure,
                                      scale={"friction": pert_.friction, "spring": pert_.spring})

        static = static_map(at, pressures, setup.model_A, setup.model_B, setup.x_op, setup.u_op,
                            np.linspace(-95.0, 95.0, map_points))
    return Diagnosis(out, static, point_times, dict(params))


def _rms(a: np.ndarray) -> float:
    finite = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(finite**2))) if finite.size else math.nan


def _max_abs(a: np.ndarray) -> float:
    finite = a[np.isfinite(a)]
    return float(np.max(np.abs(finite))) if finite.size else math.nan


def summary_lines(diag: Diagnosis) -> list[str]:
    """The printed report: per scenario, the prediction errors per point (RMS / max |·|), the
    observer errors per state and of the disturbance; then the static maps at a few positions."""
    lines = []
    for sd in diag.scenarios:
        lines.append(f"scenario {sd.name}: {sd.t.size} samples (plant replay reproduces the true position "
                     f"within {sd.replay_error:.2g})")
        if sd.model_share.size > 1:
            lines.append("  local models: " + ", ".join(f"model {i} {100 * s:.1f} %" for i, s in
                                                       enumerate(sd.model_share)) + " of the samples")
        lines.append(f"  {'point':>5} {'t ms':>7} {'samples':>7} {'model RMS':>10} {'model max':>10} "
                     f"{'traj RMS':>10} {'traj max':>10}")
        for l_index, (t_l, k) in enumerate(zip(diag.point_times, sd.offsets, strict=True)):
            lines.append(f"  {l_index + 1:>5} {t_l * 1e3:7.3f} {int(k):7d} {_rms(sd.model_error[:, l_index]):10.4g} "
                         f"{_max_abs(sd.model_error[:, l_index]):10.4g} {_rms(sd.trajectory_error[:, l_index]):10.4g} "
                         f"{_max_abs(sd.trajectory_error[:, l_index]):10.4g}")
        errs = ", ".join(f"x{i + 1} RMS {_rms(sd.state_error[:, i]):.4g} (max {_max_abs(sd.state_error[:, i]):.4g})"
                         for i in range(sd.state_error.shape[1]))
        lines.append(f"  observer: {errs}")
        if np.isfinite(sd.d_hat).any():
            tail = slice(int(0.8 * sd.t.size), None)
            lines.append(f"  disturbance: d_hat - d_static RMS {_rms(sd.d_hat - sd.d_static):.4g}, at the end "
                         f"(last 20 %) {float(np.nanmean(sd.d_hat[tail] - sd.d_static[tail])):.4g} "
                         f"(d_static there {float(np.nanmean(sd.d_static[tail])):.4g})")
    if diag.static is not None:
        sm = diag.static
        picks = [int(i) for i in np.linspace(0, sm.positions.size - 1, 7).round()]
        lines.append("static map: holding input [%] at position [%] (valve per pressure, model's line)")
        lines.append("  " + f"{'position':>12}" + "".join(f"{sm.positions[i]:9.1f}" for i in picks))
        for p_index, pressure in enumerate(sm.pressures):
            lines.append("  " + f"{f'{pressure:g} bar':>12}" + "".join(f"{sm.valve[p_index, i]:9.2f}" for i in picks))
        lines.append("  " + f"{'model':>12}" + "".join(f"{sm.model[i]:9.2f}" for i in picks))
    return lines
