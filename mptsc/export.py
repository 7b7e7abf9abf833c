"""Hand-over of a controller to a low-cost real-time target: float32 tables and the C controller.

The exported header is self-contained C99: the build configuration of the shared C controller
unit (``mptsc/c/mptsc_ctrl.h``, ``mptsc/c/mptsc_ctrl.c``, :mod:`mptsc.c_unit` - the code the C bench compiles too),
the unit itself, pasted verbatim, and the data: every local model's tables
(:class:`ScheduledTables`), the candidate set and state box they share and, with the loop
constants (:class:`mptsc.loop.LoopConstants`, the tuple the simulation runs), the observer,
schedule, adaptive set, moved bounds and input bounds of the loop. Its precision is float32
throughout (``mptsc_lreal_t`` and ``mptsc_real_t`` float: a single-precision FPU), and
:mod:`mptsc.c_mirror` (precision :data:`mptsc.c_mirror.EXPORT`) is its reference on the host:
tests compile the header and hold it to the mirror bit for bit; the export check
(:mod:`tuning.front.export_check`) asks the mirror whether float32 chooses as float64 does.

The header's entry points (``PREFIX`` = ``--prefix``), every state caller-owned:

* with the loop constants: ``PREFIX_begin(&s, start, u_hold)`` (0, or -1 if the constants do not
  fit the unit) and ``float PREFIX_sample(&s, y, ref)`` - one sample: schedule, target and
  controller state, moved bounds, adaptive set, step, integration, observer; returns the input
  to apply [%] (``s`` a ``mptsc_loop_state_t``; ``s.model``, ``s.index`` what it chose);
* the step alone: ``PREFIX_candidates(&c)`` (the set at rest), ``int PREFIX_step_model(m, &c, x,
  x_f, &w)`` (the index into ``c.inputs`` with local model m's tables), ``PREFIX_step(&c, x, x_f,
  &w)`` for a single model only (code written for one model does not compile against a model
  set), ``int PREFIX_schedule(ref_dev, x1)``.

Local models share the candidate set, bounds, r and ζ; model m serves a sample while
``|x_ref − x_op − x̂1|`` reaches m thresholds (``plant_models.identification.model_set``).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from mptsc import c_mirror
from mptsc.c_unit import (
    amalgamation,
    c_literal,
    dimension_macros,
    loop_initializer,
    set_initializer,
    tables_initializer,
)
from mptsc.kernel import ControllerTables
from mptsc.loop import LoopConstants

__all__ = ["PER_MODEL", "ScheduledTables", "c_header", "choice_mismatch_rate", "json_export", "operation_counts"]

#: the tables that differ between local models (the rest is shared)
PER_MODEL = ("phi", "gamma", "factor", "gamma_f", "weights")

F32 = np.float32


@dataclass(frozen=True)
class ScheduledTables:
    """Local models' tables and their schedule, as the export carries them.

    Attributes:
        models: one :class:`ControllerTables` per local model (model 0 first: the observer's);
            they must share inputs, x_min, x_max, r and ζ (values) and the array shapes.
        thresholds: (M − 1,) ascending switch points of the remaining step ``|x_ref − x̂1|``
            (position units, deviation form; empty for one model).
    """

    models: tuple[ControllerTables, ...]
    thresholds: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        models = tuple(self.models)
        thresholds = np.asarray(self.thresholds, dtype=float).reshape(-1)
        if not models:
            raise ValueError("models: need at least one table set")
        if thresholds.size != len(models) - 1:
            raise ValueError(f"thresholds: need {len(models) - 1} values (one fewer than models), "
                             f"got {thresholds.size}")
        if np.any(np.diff(thresholds) <= 0) or not np.all(np.isfinite(thresholds)):
            raise ValueError("thresholds: must be finite and strictly ascending")
        first = models[0]
        for k, t in enumerate(models[1:], 1):
            for name in ("inputs", "x_min", "x_max"):
                if not np.array_equal(getattr(t, name), getattr(first, name)):
                    raise ValueError(f"models[{k}].{name}: local models share the input set and bounds")
            if t.r != first.r or t.zeta != first.zeta:
                raise ValueError(f"models[{k}]: local models share r and zeta")
            for name in PER_MODEL:
                if getattr(t, name).shape != getattr(first, name).shape:
                    raise ValueError(f"models[{k}].{name}: shape differs from model 0's")
        object.__setattr__(self, "models", models)
        object.__setattr__(self, "thresholds", thresholds)

    @property
    def n_models(self) -> int:
        return len(self.models)

    @classmethod
    def of(cls, tables: ControllerTables | ScheduledTables) -> ScheduledTables:
        """*tables* as a set (a single table set: a set of one)."""
        return tables if isinstance(tables, ScheduledTables) else cls((tables,))


def operation_counts(tables: ControllerTables | ScheduledTables) -> dict[str, int]:
    """Arithmetic operations of one exported step (the C code's loops, one table set), by kind;
    a model set adds its schedule (a subtraction and one compare per threshold)."""
    n_sched = 0
    if isinstance(tables, ScheduledTables):
        n_sched = tables.thresholds.size
        tables = tables.models[0]
    n_p, p = tables.gamma.shape
    m = tables.factor.shape[0]
    n_u = tables.inputs.shape[0]
    n_b = int(tables.bounded.shape[0])
    mul = n_p * (p * p + m * p) + n_p * n_u * (2 * m + 5) + n_p * n_u * n_b
    add = n_p * (p * p + m * p + m) + n_p * n_u * (2 * m + 2) + n_p * n_u * n_b * 3
    compare = n_p * n_u * (1 + 2 * n_b) + 2 * n_u + n_sched
    add += 1 if n_sched else 0
    return {"mul": mul, "add": add, "compare": compare, "total": mul + add + compare}


def choice_mismatch_rate(
    tables: ControllerTables, choose64: Callable[[np.ndarray, np.ndarray], int], states: np.ndarray,
    targets: np.ndarray,
) -> float:
    """Share of samples where the exported float32 step (:mod:`mptsc.c_mirror`, the set at
    rest) and ``choose64(x, x_f) -> index`` choose differently; ``states`` and ``targets`` (n, p)."""
    if states.shape[0] == 0:
        raise ValueError("states: need at least one sample to check the float32 controller")
    t32 = c_mirror.step_tables(tables, F32)
    cand = c_mirror.candidates(tables.inputs, tables.x_min, tables.x_max, F32)
    mismatches = sum(
        c_mirror.select(t32, cand, states[k].astype(F32), targets[k].astype(F32)) != choose64(states[k], targets[k])
        for k in range(states.shape[0])
    )
    return mismatches / states.shape[0]


def _check_loop(tset: ScheduledTables, loop: LoopConstants) -> None:
    first = tset.models[0]
    if loop.target.shape != (tset.n_models, first.gamma.shape[1]):
        raise ValueError(f"loop.target: needs one row of {first.gamma.shape[1]} per local model ({tset.n_models}), "
                         f"got shape {loop.target.shape}")
    if not np.array_equal(loop.thresholds, tset.thresholds):
        raise ValueError("loop.thresholds: differ from the tables' schedule")
    if not loop.observer_on:
        raise ValueError("loop.observer_on: the exported loop runs on the observer's estimate")


#: the header's entry points (PREFIX_NAME)
ENTRY_POINTS = ("candidates", "step_model", "schedule", "step", "begin", "sample", "tables", "set", "thresholds",
                "loop")


def _check_prefix(prefix: str) -> None:
    """A prefix whose entry points would take a name of the unit's is refused."""
    unit = amalgamation()
    taken = [f"{prefix}_{name}" for name in ENTRY_POINTS if re.search(rf"\b{prefix}_{name}\s*\(", unit)]
    if taken:
        raise ValueError(f"prefix: {prefix!r} gives {', '.join(taken)}, a name of the C controller unit")


def _entry_points(P: str, n_models: int, with_loop: bool) -> str:
    """The header's PREFIX_* functions over the unit (module doc)."""
    text = f"""
/* The candidate set at rest and the state box, as the step sees them. */
static void {P}_candidates(mptsc_candidates_t *c) {{ mptsc_candidates_init(c, &{P}_set); }}

/* The index into c->inputs chosen at controller state x for the target x_f (x_f[0] = x_ref)
   with local model `model`'s tables (0 .. {P.upper()}_N_MODELS - 1; {P}_schedule). */
static int {P}_step_model(int model, const mptsc_candidates_t *c, const float *x, const float *x_f, mptsc_work_t *w)
{{
    return mptsc_select(&{P}_tables[model], c, x, x_f, w);
}}

/* The local model that serves a sample: the number of thresholds that the remaining step
   |ref_dev - x1| reaches (ref_dev = x_ref - x_op, x1 = the estimate x_hat1); 0 with one model. */
static int {P}_schedule(float ref_dev, float x1)
{{
    return mptsc_schedule_index({P}_thresholds, {n_models - 1}, ref_dev, x1);
}}
"""
    if n_models == 1:
        text += f"""
/* The single model's step (a model set has no {P}_step: pick the model with {P}_schedule). */
static int {P}_step(const mptsc_candidates_t *c, const float *x, const float *x_f, mptsc_work_t *w)
{{
    return {P}_step_model(0, c, x, x_f, w);
}}
"""
    if with_loop:
        text += f"""
/* Start the loop at x1 = start [%] held by the input u_hold [%]: 0, or -1 if the constants do
   not fit the compiled-in dimensions. */
static int {P}_begin(mptsc_loop_state_t *s, float start, float u_hold)
{{
    if (mptsc_loop_check(&{P}_loop) != 0) return -1;
    mptsc_loop_begin(&{P}_loop, &{P}_set, s, start, u_hold, 0.0f);
    return 0;
}}

/* One sample with the measured position y [%] and the reference ref [%]: the input to apply
   [%] (mptsc_loop_step: schedule, controller state, moved bounds, adaptive set, step,
   integration, observer; s->model and s->index say what it chose). */
static float {P}_sample(mptsc_loop_state_t *s, float y, float ref)
{{
    return mptsc_loop_step(&{P}_loop, {P}_tables, s, y, ref, 0.0f);
}}
"""
    return text


def c_header(tables: ControllerTables | ScheduledTables, prefix: str, provenance: Mapping[str, object],
             loop: LoopConstants | None = None) -> str:
    """The self-contained C99 header of the controller (module doc): the unit's configuration
    (``MPTSC_*`` dimensions, float32 loop and step, static functions), the unit, the float32
    data and the ``PREFIX_*`` entry points; with *loop* (its ``target`` one row per local
    model, its thresholds the tables') the loop constants and ``PREFIX_begin`` /
    ``PREFIX_sample``.

    Raises:
        ValueError: *loop* does not fit the tables; a prefix whose entry points are names of the
            unit (e.g. ``mptsc_loop``: ``mptsc_loop_begin``...).
    """
    tset = ScheduledTables.of(tables)
    first = tset.models[0]
    _check_prefix(prefix)
    if loop is not None:
        _check_loop(tset, loop)
    pc = first.gamma.shape[1]
    dims = (dimension_macros(loop, first) if loop is not None else
            {"MPTSC_PC": pc, "MPTSC_PO": pc, "MPTSC_NP": first.gamma.shape[0], "MPTSC_NU": first.inputs.shape[0],
             "MPTSC_M": first.factor.shape[0], "MPTSC_N_MODELS": tset.n_models})
    ops = operation_counts(tset)
    P, U = prefix, prefix.upper()
    adaptive = loop is not None and loop.pattern[0] > 0
    shifted = loop is not None and loop.shift_bounds
    lines = [
        f"/* MPTSC controller exported by mptsc. Provenance: {json.dumps(dict(provenance))} */",
        f"/* Operations per step: {ops['mul']} mul, {ops['add']} add, {ops['compare']} compare. */",
        "/* Precision: float32 throughout (the loop's mptsc_lreal_t and the step's mptsc_real_t);",
        "   compile with -ffp-contract=off to get the host reference's bits (mptsc.c_mirror.EXPORT). */",
        f"#ifndef {U}_H",
        f"#define {U}_H",
        *(f"#define {k} {v}" for k, v in dims.items()),
        "#define MPTSC_LOOP_FLOAT 1",
        "#define MPTSC_API static",
        amalgamation(),
        "/* ---- the data */",
        f"#define {U}_N_POINTS {dims['MPTSC_NP']}",
        f"#define {U}_N_STATES {pc}",
        f"#define {U}_N_FACTOR {dims['MPTSC_M']}",
        f"#define {U}_N_INPUTS {dims['MPTSC_NU']}",
        f"#define {U}_N_MODELS {tset.n_models}",
        f"#define {U}_ADAPTIVE_INPUTS {int(adaptive)}",
        f"#define {U}_SHIFTED_BOUNDS {int(shifted)}",
        f"static const mptsc_tables_t {P}_tables[{tset.n_models}] = {{"
        + ", ".join(tables_initializer(t, single=True) for t in tset.models) + "};",
        f"static const mptsc_set_t {P}_set = {set_initializer(first.inputs, first.x_min, first.x_max, single=True)};",
    ]
    thresholds = tset.thresholds if tset.thresholds.size else np.zeros(1)
    lines.append(f"static const mptsc_lreal_t {P}_thresholds[MPTSC_N_THRESH] = "
                 f"{{{', '.join(c_literal(v, single=True) for v in thresholds)}}};")
    if loop is not None:
        lines.append(f"static const mptsc_loop_t {P}_loop = {loop_initializer(loop, single=True)};")
    lines.append(_entry_points(P, tset.n_models, loop is not None))
    lines.append(f"#endif /* {U}_H */\n")
    return "\n".join(lines)


def json_export(tables: ControllerTables | ScheduledTables, provenance: Mapping[str, object],
                loop: LoopConstants | None = None) -> str:
    """The float32 tables, operation counts and provenance as JSON (bounds: null for ±inf);
    the per-model tables (:data:`PER_MODEL`) with a leading model axis (length 1 for a single
    model) and ``schedule`` (``{n_models, variable: "remaining_step", thresholds}``: model m =
    the number of thresholds that |x_ref − x_op − x̂1| reaches); with *loop*, ``runtime``
    (adaptive set ``{n_coarse, fine_step, v_min, v_max, ratio}`` or null, moved bound
    ``{index, lower, upper}`` at d = 0 or null; ``inputs`` holds the set at rest) and ``loop``
    (every field of :class:`mptsc.loop.LoopConstants`, float32; ``target_dir`` its target)."""
    tset = ScheduledTables.of(tables)
    first = tset.models[0]

    def plain(array: object) -> object:
        a = np.asarray(array, dtype=np.float64).astype(F32)
        return np.where(np.isfinite(a), a, np.nan).astype(float).tolist()

    data = {name: plain(getattr(first, name)) for name in ("inputs", "x_min", "x_max")}
    data.update({name: plain(np.stack([getattr(t, name) for t in tset.models])) for name in PER_MODEL})
    data["r"], data["zeta"] = plain([first.r]), plain([first.zeta])
    document: dict[str, object] = {
        "provenance": dict(provenance),
        "operations_per_step": operation_counts(tset),
        "tables": data,
        "schedule": {"n_models": tset.n_models, "variable": "remaining_step",
                     "thresholds": plain(tset.thresholds)},
        "runtime": {"adaptive_inputs": None, "shifted_bound": None},
    }
    if loop is not None:
        pattern = np.asarray(loop.pattern, dtype=np.float64).astype(F32)
        pm = loop.target.shape[1] - (1 if loop.input_rate else 0)
        document["runtime"] = {
            "adaptive_inputs": None if pattern[0] <= 0 else {
                "n_coarse": int(pattern[0]), "fine_step": float(pattern[1]), "v_min": float(pattern[2]),
                "v_max": float(pattern[3]), "ratio": float(pattern[4])},
            "shifted_bound": None if not loop.shift_bounds else {
                "index": pm, "lower": float(F32(loop.u_min) - F32(loop.u_op)),
                "upper": float(F32(loop.u_max) - F32(loop.u_op))},
        }
        values = {name: (bool(value) if isinstance(value, bool | np.bool_) else plain(value))
                  for name, value in loop._asdict().items()}
        values["target_dir"] = values["target"]
        document["loop"] = values
    return json.dumps(document, allow_nan=True).replace("NaN", "null")
