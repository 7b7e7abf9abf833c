"""The float32 check of ``mptsc export``: the tuned controller along the validation scenarios.

What the export carries (:mod:`mptsc.export`): the controller tables of every local model with
the schedule (:class:`mptsc.export.ScheduledTables`), the run-time options of the loop (adaptive
input set, bounds moved by the disturbance estimate) and the observer (its gain is an observer
gain whether pole placement or the steady-state Kalman filter chose it).
:func:`export_support` refuses, naming the field, a config whose controller uses anything else
(e.g. ``controller.static_map_feedforward``).

With local models the check compares, per sample, the float32 controller's scheduled model
(:func:`mptsc.export.float32_schedule`) and choice with the float64 loop's (the compiled loop's
``schedule_index`` in float64); a sample where the float32 schedule picks another model counts
as a mismatch.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mptsc.adaptive_inputs import fill_adaptive_inputs
from mptsc.config_io import StrictModel
from mptsc.export import (
    LoopConstants,
    RuntimeOptions,
    ScheduledTables,
    float32_choices,
    float32_schedule,
)
from mptsc.kernel import make_workspace, select_index
from mptsc.loop import LOOP_OPTIONS
from tuning.search.config import TuneConfig
from tuning.search.evaluator import Candidate, SimulationEvaluator
from tuning.sim.closed_loop import LoopSetup, candidate_tables
from tuning.sim.config import ControllerConfig, ModelConfig, ObserverConfig

__all__ = ["ExportCheck", "check_export", "export_support", "loop_constants",
           "runtime_options"]

_SCHEMAS: dict[str, type[StrictModel]] = {"controller": ControllerConfig, "observer": ObserverConfig,
                                          "model": ModelConfig}


def export_support(cfg: TuneConfig, carried: Mapping[str, frozenset[str]] = LOOP_OPTIONS) -> None:
    """Raise ValueError naming the first controller, observer or model option (set away from
    its default) that the export does not carry (*carried*: the shipped loop's declaration,
    :data:`mptsc.loop.LOOP_OPTIONS`), or an MPTSC loop the check cannot replay."""
    for section, schema in _SCHEMAS.items():
        values = getattr(cfg, section)
        for name, field in schema.model_fields.items():
            if name in carried[section]:
                continue
            default = field.get_default(call_default_factory=True)
            if getattr(values, name) != default:
                raise ValueError(f"{section}.{name}: not carried by the export (the C header and JSON "
                                 f"hold the local models' tables with their schedule, the adaptive set, "
                                 f"the moved bounds and the observer); nothing written")
    if cfg.controller.kind != "mptsc":
        raise ValueError(f"controller.kind: export needs an MPTSC config, got {cfg.controller.kind!r}")
    if not cfg.observer.enabled:
        raise ValueError("observer.enabled: the export check needs the observer-fed loop")
    if cfg.controller.input_set == "adaptive" and cfg.scenarios.pre_roll_s > 0:
        raise ValueError("scenarios.pre_roll_s: the check cannot replay an adaptive set after a pre-roll "
                         "(the rate before the first recorded sample is not recorded); set it to 0")


def runtime_options(setup: LoopSetup) -> RuntimeOptions:
    """The loop's run-time options for the export: the adaptive pattern and the moved bound."""
    pc = setup.eq1.shape[0]
    pm = pc - 1 if setup.input_rate else pc
    return RuntimeOptions(
        pattern=setup.pattern.copy() if setup.pattern[0] > 0 else None,
        bound_index=pm if setup.shift_bounds else None,
        bound_lower=setup.u_min - setup.u_op, bound_upper=setup.u_max - setup.u_op,
    )


def loop_constants(setup: LoopSetup) -> LoopConstants:
    """The observer and loop constants of ``setup`` for the export (one target direction per
    local model)."""
    return LoopConstants(obs_phi=setup.obs_Phi, obs_gamma=setup.obs_Gamma, obs_L=setup.obs_L,
                         x_op=setup.x_op, u_op=setup.u_op, target=setup.eq1_set, u_min=setup.u_min,
                         u_max=setup.u_max, dt=setup.dt, input_rate=setup.input_rate)


@dataclass(frozen=True)
class ExportCheck:
    """The candidate's tables (every local model, with the schedule), run-time options and loop
    constants, and the float32-vs-float64 choice mismatch along the validation scenarios
    (``samples`` controller steps in all; ``model_use``: samples per local model in float64);
    ``replay_error``: the largest |u| difference between the float64 replay and the recorded
    loop (0 up to rounding: the check saw what the loop saw)."""

    tables: ScheduledTables
    options: RuntimeOptions
    loop: LoopConstants
    mismatch_rate: float
    samples: int
    scenarios: list[str]
    replay_error: float
    model_use: tuple[int, ...] = ()


def _replay64(setup: LoopSetup, tables: ScheduledTables, options: RuntimeOptions, z: np.ndarray,
              x_f: np.ndarray, model: np.ndarray, d: np.ndarray, u: np.ndarray, u_prev0: float
              ) -> tuple[np.ndarray, np.ndarray, float]:
    """Float64 choices of one run replayed in order (the adaptive set needs the previous rate),
    sample k with local model ``model[k]``'s tables (the models share one input set and bounds,
    as in the compiled loop): (indices (n,), previous rates (n,), max |u replayed − u recorded|)."""
    first = tables.models[0]
    inputs, x_min, x_max = first.inputs.copy(), first.x_min.copy(), first.x_max.copy()
    own = [t._replace(inputs=inputs, x_min=x_min, x_max=x_max) for t in tables.models]
    work = make_workspace(own[0])
    n = z.shape[0]
    idx = np.zeros(n, dtype=np.int64)
    v_prev = np.zeros(n)
    v, u_prev, error = 0.0, u_prev0, 0.0
    for k in range(n):
        v_prev[k] = v
        if options.pattern is not None:
            fill_adaptive_inputs(inputs, options.pattern, v)
        if options.bound_index is not None:
            x_min[options.bound_index] = options.bound_lower + d[k]
            x_max[options.bound_index] = options.bound_upper + d[k]
        idx[k] = select_index(own[int(model[k])], z[k], x_f[k], work)
        v = float(inputs[idx[k]])
        replayed = min(max(u_prev + v * setup.dt, setup.u_min), setup.u_max) if setup.input_rate else v
        error = max(error, abs(replayed - u[k]))
        u_prev = float(u[k])
    return idx, v_prev, error


def check_export(cfg: TuneConfig, params: dict[str, float]) -> ExportCheck:
    """Simulate ``params`` on ``cfg``'s validation scenarios (training ones if it has none) and
    compare, at every controller step, the float32 controller's choice with the float64 one
    (same state, same previous input (rate), same disturbance estimate).

    Raises:
        ValueError: an option the export does not carry (:func:`export_support`).
    """
    export_support(cfg)
    evaluator = SimulationEvaluator(cfg)
    setup = evaluator.setup
    tables = ScheduledTables(tuple(candidate_tables(setup, params, m) for m in range(setup.n_models)),
                             setup.thresholds)
    options = runtime_options(setup)
    scenarios = list(cfg.scenarios.validation or cfg.scenarios.train)
    batch, arrays = evaluator.simulate([Candidate("export", dict(params))], scenarios, controller_record=True)
    seen = batch.record
    if seen is None:  # pragma: no cover - asked for above
        raise RuntimeError("the simulation did not record what the controller saw")
    n_pre = int(round(cfg.scenarios.pre_roll_s / batch.dt))
    pc = setup.eq1.shape[0]
    pm = pc - 1 if setup.input_rate else pc
    mismatches, samples, replay_error = 0, 0, 0.0
    use = np.zeros(setup.n_models, dtype=np.int64)
    thresholds32 = setup.thresholds.astype(np.float32)
    for s, scenario in enumerate(scenarios):
        n = int(batch.n_steps[s])
        xhat, u = batch.xhat[0, s, :n], batch.u[0, s, :n]
        # what the loop saw (the first sample after a pre-roll is left out: the input before it
        # was not recorded, and the replay integrates from it)
        rows = np.arange(1 if n_pre > 0 else 0, n)
        z, x_f, model = seen.z[0, s, rows], seen.x_f[0, s, rows], seen.model[0, s, rows]
        finite = np.all(np.isfinite(z), axis=1)
        if not finite.all():  # a diverged run: keep its finite start
            last = int(np.argmin(finite))
            z, x_f, rows, model = z[:last], x_f[:last], rows[:last], model[:last]
        d = xhat[rows, pm] if xhat.shape[1] > pm else np.zeros(rows.size)
        if rows.size == 0:
            continue
        u_prev0 = float(arrays.u0[s]) if rows[0] == 0 else float(u[rows[0] - 1])
        idx64, v_prev, error = _replay64(setup, tables, options, z, x_f, model, d, u[rows], u_prev0)
        # as PREFIX_controller_state forms it: ref - x_op in float32
        ref_dev = np.float32(scenario.target) - np.float32(setup.x_op)
        model32 = np.array([float32_schedule(thresholds32, ref_dev, x1) for x1 in xhat[rows, 0]], dtype=np.int64)
        idx32 = float32_choices(tables, z, x_f, options, v_prev, d, model32)
        mismatches += int(np.sum((idx32 != idx64) | (model32 != model)))
        samples += int(rows.size)
        use += np.bincount(model, minlength=setup.n_models)
        replay_error = max(replay_error, error)
    if samples == 0:
        raise ValueError("states: need at least one sample to check the float32 controller")
    return ExportCheck(tables, options, loop_constants(setup), mismatches / samples, samples,
                       [s.name for s in scenarios], replay_error, tuple(int(v) for v in use))
