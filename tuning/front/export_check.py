"""The float32 check of ``mptsc export``: the tuned controller along the validation scenarios.

What the export carries (:mod:`mptsc.export`): the controller tables of every local model with
the schedule (:class:`mptsc.export.ScheduledTables`) and the loop constants the simulation runs
(:func:`tuning.sim.closed_loop.loop_constants`: observer - its gain is an observer gain whether
pole placement or the steady-state Kalman filter chose it -, adaptive input set, bounds moved by
the disturbance estimate). :func:`export_support` refuses, naming the field, a config whose
controller uses anything else (e.g. ``controller.static_map_feedforward``).

Per sample of the float64 loop the check asks the exported controller's host reference
(:class:`mptsc.c_mirror.LoopMirror` in :data:`mptsc.c_mirror.EXPORT` precision, the float32
loop the header runs) what it decides from the same state (estimate, previous input and rate,
rounded to float32): its scheduled model and candidate against the float64 loop's; a sample
where either differs counts as a mismatch.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mptsc import c_mirror
from mptsc.adaptive_inputs import fill_adaptive_inputs
from mptsc.config_io import StrictModel
from mptsc.export import ScheduledTables
from mptsc.kernel import make_workspace, select_index
from mptsc.loop import LOOP_OPTIONS, LoopConstants
from tuning.search.config import TuneConfig
from tuning.search.evaluator import Candidate, SimulationEvaluator
from tuning.sim.closed_loop import LoopSetup, candidate_tables, loop_constants
from tuning.sim.config import ControllerConfig, ModelConfig, ObserverConfig

__all__ = ["ExportCheck", "check_export", "export_support"]

_SCHEMAS: dict[str, type[StrictModel]] = {"controller": ControllerConfig, "observer": ObserverConfig,
                                          "model": ModelConfig}


def export_support(cfg: TuneConfig, carried: Mapping[str, frozenset[str]] = LOOP_OPTIONS) -> None:
    """Raise ValueError naming the first controller, observer or model option (set away from
    its default) that the export does not carry (*carried*: the shipped loop's declaration,
    :data:`mptsc.loop.LOOP_OPTIONS`), or an MPTSC loop the check cannot replay. Another
    controller kind (the PID, the linear MPC) is refused first, by its kind."""
    if cfg.controller.kind != "mptsc":
        raise ValueError(f"controller.kind: export needs an MPTSC config, got {cfg.controller.kind!r}")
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
    if not cfg.observer.enabled:
        raise ValueError("observer.enabled: the export check needs the observer-fed loop")
    if cfg.controller.input_set == "adaptive" and cfg.scenarios.pre_roll_s > 0:
        raise ValueError("scenarios.pre_roll_s: the check cannot replay an adaptive set after a pre-roll "
                         "(the rate before the first recorded sample is not recorded); set it to 0")


@dataclass(frozen=True)
class ExportCheck:
    """The candidate's tables (every local model, with the schedule) and loop constants
    (:class:`mptsc.loop.LoopConstants`), and the float32-vs-float64 choice mismatch along the validation scenarios
    (``samples`` controller steps in all; ``model_use``: samples per local model in float64);
    ``replay_error``: the largest |u| difference between the float64 replay and the recorded
    loop (0 up to rounding: the check saw what the loop saw)."""

    tables: ScheduledTables
    loop: LoopConstants
    mismatch_rate: float
    samples: int
    scenarios: list[str]
    replay_error: float
    model_use: tuple[int, ...] = ()


def _replay64(setup: LoopSetup, tables: ScheduledTables, z: np.ndarray,
              x_f: np.ndarray, model: np.ndarray, d: np.ndarray, u: np.ndarray, u_prev0: float
              ) -> tuple[np.ndarray, np.ndarray, float]:
    """Float64 choices of one run replayed in order (the adaptive set needs the previous rate),
    sample k with local model ``model[k]``'s tables (the models share one input set and bounds,
    as in the compiled loop): (indices (n,), previous rates (n,), max |u replayed − u recorded|)."""
    first = tables.models[0]
    pm = z.shape[1] - 1 if setup.input_rate else z.shape[1]
    inputs, x_min, x_max = first.inputs.copy(), first.x_min.copy(), first.x_max.copy()
    own = [t._replace(inputs=inputs, x_min=x_min, x_max=x_max) for t in tables.models]
    work = make_workspace(own[0])
    n = z.shape[0]
    idx = np.zeros(n, dtype=np.int64)
    v_prev = np.zeros(n)
    v, u_prev, error = 0.0, u_prev0, 0.0
    for k in range(n):
        v_prev[k] = v
        if setup.pattern[0] > 0:
            fill_adaptive_inputs(inputs, setup.pattern, v)
        if setup.shift_bounds:
            x_min[pm] = setup.u_min - setup.u_op + d[k]
            x_max[pm] = setup.u_max - setup.u_op + d[k]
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
    const = loop_constants(setup)
    mirror = c_mirror.LoopMirror(const, tables.models, c_mirror.EXPORT)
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
        idx64, v_prev, error = _replay64(setup, tables, z, x_f, model, d, u[rows], u_prev0)
        u_prev = np.concatenate([[u_prev0], u[rows][:-1]])
        for k, row in enumerate(rows):  # the float32 loop's decision from the same state
            mirror.load_state(xhat[row], u_prev[k], v_prev[k])
            mirror.decide(scenario.target)
            mismatches += int(mirror.index != idx64[k] or mirror.model != model[k])
        samples += int(rows.size)
        use += np.bincount(model, minlength=setup.n_models)
        replay_error = max(replay_error, error)
    if samples == 0:
        raise ValueError("states: need at least one sample to check the float32 controller")
    return ExportCheck(tables, const, mismatches / samples, samples,
                       [s.name for s in scenarios], replay_error, tuple(int(v) for v in use))
