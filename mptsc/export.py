"""Hand-over of a controller to a low-cost real-time target: float32 tables and a C step.

The exported controller is the same contract as :mod:`mptsc.kernel`, in float32: the prediction
tables Φ_l, Γ_l, the factored weight F (Q = Fᵀ F) and F Γ_l, the input set, the point weights
Δt_J λ^l, r, ζ and the state bounds. :func:`float32_choice` evaluates it exactly as the C code
does (same operation order, float32 throughout) so the host can check, before writing, that
the float32 controller chooses the same inputs as the float64 one.

Run-time options (:class:`RuntimeOptions`) travel with the tables: an adaptive input set
(:mod:`mptsc.adaptive_inputs`; the header's ``PREFIX_prepare(v_prev, d)`` places the fine values
around the previous input (rate) before each step) and bounds moved by the disturbance estimate
d (``x_min[i] = lower + d``, ``x_max[i] = upper + d`` for one state i). :func:`float32_prepare`
mirrors ``PREFIX_prepare`` in float32. The observer (:class:`LoopConstants`: Φ, Γ, L in
predictor form - a Luenberger or a steady-state Kalman gain alike - and the operating point,
target direction and input bounds) is exported as data with a float32 update function.

Local linear models (:class:`ScheduledTables`: one table set per model, sharing the input set,
bounds, r and ζ, with the schedule's thresholds): the header holds every model's tables (arrays
with a leading model axis, ``PREFIX_N_MODELS``), ``PREFIX_schedule(ref_dev, x1)`` = the number of
thresholds that ``|ref_dev − x1|`` reaches (ref_dev = x_ref − x_op, x1 = x̂1, float32; the rule of
``plant_models.identification.model_set``) and ``PREFIX_step_model(m, x, x_f)`` chooses with
model m's tables; ``PREFIX_step(x, x_f)`` (model 0) is written only for a single model, so code
written for one model does not compile against a model set. With the loop constants,
``PREFIX_controller_state`` returns the scheduled model and forms x_f with its target direction.
A single :class:`ControllerTables` is a set of one (leading model axis of length 1).
:func:`float32_schedule` mirrors ``PREFIX_schedule``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from mptsc.adaptive_inputs import adaptive_inputs, fine_offsets
from mptsc.kernel import ControllerTables

#: the tables that differ between local models (the rest is shared)
PER_MODEL = ("phi", "gamma", "factor", "gamma_f", "weights")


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


@dataclass(frozen=True)
class RuntimeOptions:
    """What changes the tables at run time, per sample (none of it from the cost).

    Attributes:
        pattern: adaptive input set ``[n_coarse, δ, v_min, v_max, ρ]`` (5,)
            (:func:`mptsc.adaptive_inputs.adaptive_pattern`), or None for the fixed set. A
            geometric fine grid (ρ > 1) is exported as a float32 table of its offsets
            (:func:`fine_offsets32`); the linear one is formed as (j − m) δ in float32.
        bound_index: the state whose bounds move with the disturbance estimate d (the input
            entry u + d of the input-rate state), or None.
        bound_lower, bound_upper: its bounds at d = 0 (``u_min − u_op``, ``u_max − u_op``).
    """

    pattern: np.ndarray | None = None
    bound_index: int | None = None
    bound_lower: float = 0.0
    bound_upper: float = 0.0

    @property
    def active(self) -> bool:
        return self.pattern is not None or self.bound_index is not None


@dataclass(frozen=True)
class LoopConstants:
    """The observer and loop constants around the step (float64; exported as float32).

    Attributes:
        obs_phi (po, po), obs_gamma (po,), obs_L (po,): predictor-form observer
            ``x̂ ← Φ x̂ + Γ (u − u_op) + L ((y − x_op) − x̂₁)`` (Luenberger or Kalman gain).
        x_op, u_op: operating point (position units, input %); target: x_f = (ref − x_op) target
            (pc,), or (M, pc) one row per local model; u_min, u_max: input bounds (%); dt: sample
            time [s]; input_rate: the step
            chooses v = du/dt and u = clip(u + v dt).
    """

    obs_phi: np.ndarray
    obs_gamma: np.ndarray
    obs_L: np.ndarray
    x_op: float
    u_op: float
    target: np.ndarray
    u_min: float
    u_max: float
    dt: float
    input_rate: bool

F32 = np.float32


def float32_tables(tables: ControllerTables | ScheduledTables) -> dict[str, np.ndarray]:
    """The tables as float32 arrays (bounds keep ±inf), keyed by their C names. For a
    :class:`ScheduledTables` the per-model arrays (:data:`PER_MODEL`) are stacked along a leading
    model axis and ``thresholds`` (M − 1,) is added (float32)."""
    if isinstance(tables, ScheduledTables):
        out = float32_tables(tables.models[0])
        for name in PER_MODEL:
            out[name] = np.stack([getattr(t, name) for t in tables.models]).astype(F32)
        out["thresholds"] = tables.thresholds.astype(F32)
        return out
    return {
        "phi": tables.phi.astype(F32),
        "gamma": tables.gamma.astype(F32),
        "factor": tables.factor.astype(F32),
        "gamma_f": tables.gamma_f.astype(F32),
        "inputs": tables.inputs.astype(F32),
        "weights": tables.weights.astype(F32),
        "x_min": tables.x_min.astype(F32),
        "x_max": tables.x_max.astype(F32),
        "r": np.array([tables.r], dtype=F32),
        "zeta": np.array([tables.zeta], dtype=F32),
    }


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


def float32_schedule(thresholds: np.ndarray, ref_dev: float | np.floating, x1: float | np.floating) -> int:
    """The local model ``PREFIX_schedule`` picks: the number of float32 ``thresholds`` that
    ``|ref_dev − x1|`` (float32: ref_dev = x_ref − x_op, x1 = x̂1) reaches."""
    e = np.abs(F32(ref_dev) - F32(x1))
    return int(np.sum(e >= np.asarray(thresholds, dtype=F32)))


def float32_choice(t32: Mapping[str, np.ndarray], x: np.ndarray, x_f: np.ndarray, model: int = 0) -> int:
    """The index the exported float32 controller chooses at state ``x`` (p,) for ``x_f`` (p,),
    with local model *model*'s tables when *t32* holds a model set.

    Mirrors the C function written by :func:`c_header` (float32 arithmetic, same order).
    """
    phi, gamma, factor, gamma_f = t32["phi"], t32["gamma"], t32["factor"], t32["gamma_f"]
    inputs, weights = t32["inputs"], t32["weights"]
    if "thresholds" in t32:
        phi, gamma, factor, gamma_f, weights = phi[model], gamma[model], factor[model], gamma_f[model], weights[model]
    elif model != 0:
        raise ValueError(f"model: the tables hold one model, got model {model}")
    r, zeta = t32["r"][0], t32["zeta"][0]
    xs = np.asarray(x, dtype=F32)
    xfs = np.asarray(x_f, dtype=F32)
    b = np.einsum("lik,k->li", phi, xs, dtype=F32)
    z = np.einsum("qk,lk->lq", factor, b - xfs, dtype=F32)
    side = xs[0] - xfs[0]
    costs = np.zeros(inputs.shape, dtype=F32)
    violation = np.zeros(inputs.shape, dtype=F32)
    bounded = np.flatnonzero(np.isfinite(t32["x_min"]) | np.isfinite(t32["x_max"]))
    for point in range(phi.shape[0]):
        square = np.zeros(inputs.shape, dtype=F32)
        for q in range(factor.shape[0]):
            e = z[point, q] + inputs * gamma_f[point, q]
            square = square + e * e
        crossed = ((b[point, 0] - xfs[0]) + inputs * gamma[point, 0]) * side < 0
        w = np.where(crossed, zeta, F32(1.0)).astype(F32)
        costs = costs + weights[point] * (w * square + r * inputs * inputs)
        for i in bounded:
            xh = b[point, i] + inputs * gamma[point, i]
            violation = violation + np.maximum(
                F32(0.0), np.maximum(xh - t32["x_max"][i], t32["x_min"][i] - xh)
            )
    feasible = (violation == 0) & np.isfinite(costs)
    if feasible.any():
        return int(np.argmin(np.where(feasible, costs, np.inf)))
    order = np.lexsort((np.where(np.isfinite(costs), costs, np.inf), violation))
    return int(order[0])


def fine_offsets32(pattern: np.ndarray, n_u: int) -> np.ndarray | None:
    """The float32 offsets (n_fine,) of a geometric fine grid from ``v_prev`` (the float64
    :func:`mptsc.adaptive_inputs.fine_offsets` rounded), exported as ``PREFIX_fine_offsets``;
    None for a linear grid, which the C code forms as ``(float)(j − m) * δ``."""
    if float(pattern[4]) == 0.0:
        return None
    return fine_offsets(pattern, n_u).astype(F32)


def _offsets_json(pattern: np.ndarray, n_u: int) -> list[float] | None:
    offsets = fine_offsets32(pattern, n_u)
    return None if offsets is None else offsets.astype(float).tolist()


def float32_prepare(t32: Mapping[str, np.ndarray], options: RuntimeOptions, v_prev: float,
                    d: float) -> dict[str, np.ndarray]:
    """The float32 tables after ``PREFIX_prepare(v_prev, d)`` (a copy): the adaptive set's fine
    values ``min(max(v_prev + offset_j, v_min), v_max)`` (offset_j = (j − m) δ, or the geometric
    grid's :func:`fine_offsets32`) and the moved bounds ``lower + d``, ``upper + d``, in float32
    arithmetic as the C code does them."""
    out = dict(t32)
    if options.pattern is not None:
        pattern = np.asarray(options.pattern, dtype=F32)
        inputs = np.array(t32["inputs"], dtype=F32)
        n_coarse = int(options.pattern[0])
        n_fine = inputs.size - n_coarse
        m = (n_fine - 1) // 2
        offsets = fine_offsets32(options.pattern, inputs.size)
        if offsets is None:
            offsets = (np.arange(n_fine, dtype=np.int64) - m).astype(F32) * pattern[1]
        fine = F32(v_prev) + offsets
        inputs[n_coarse:] = np.minimum(np.maximum(fine, pattern[2]), pattern[3])
        out["inputs"] = inputs
    if options.bound_index is not None:
        i = options.bound_index
        x_min = np.array(t32["x_min"], dtype=F32)
        x_max = np.array(t32["x_max"], dtype=F32)
        x_min[i] = F32(options.bound_lower) + F32(d)
        x_max[i] = F32(options.bound_upper) + F32(d)
        out["x_min"], out["x_max"] = x_min, x_max
    return out


def runtime_tables(tables: ControllerTables, options: RuntimeOptions, v_prev: float,
                   d: float) -> ControllerTables:
    """The float64 tables of one sample (a copy): the adaptive set placed at ``v_prev``
    (:func:`mptsc.adaptive_inputs.adaptive_inputs`) and the bounds moved by ``d``, as the
    compiled closed loop forms them."""
    inputs, x_min, x_max = tables.inputs, tables.x_min, tables.x_max
    if options.pattern is not None:
        inputs = adaptive_inputs(options.pattern, float(v_prev), tables.inputs.shape[0])
    if options.bound_index is not None:
        x_min, x_max = x_min.copy(), x_max.copy()
        x_min[options.bound_index] = options.bound_lower + d
        x_max[options.bound_index] = options.bound_upper + d
    return tables._replace(inputs=inputs, x_min=x_min, x_max=x_max)


def float32_choices(tables: ControllerTables | ScheduledTables, states: np.ndarray, targets: np.ndarray,
                    options: RuntimeOptions | None = None, v_prev: np.ndarray | None = None,
                    d: np.ndarray | None = None, models: np.ndarray | None = None) -> np.ndarray:
    """The exported float32 controller's index at every sample (n,): states, targets (n, p);
    with run-time options, ``v_prev`` (n,) the previous input (rate) and ``d`` (n,) the
    disturbance estimate of each sample (``PREFIX_prepare`` before each step); ``models`` (n,)
    the local model whose tables each sample uses (default 0; a model set's
    ``PREFIX_schedule``, see :func:`float32_schedule`)."""
    t32 = float32_tables(tables)
    n = states.shape[0]
    m = np.zeros(n, dtype=np.int64) if models is None else np.asarray(models, dtype=np.int64)
    if m.shape != (n,):
        raise ValueError(f"models: expected shape ({n},), got {m.shape}")
    if options is None or not options.active:
        return np.array([float32_choice(t32, states[k], targets[k], int(m[k])) for k in range(n)], dtype=np.int64)
    v = np.zeros(n) if v_prev is None else np.asarray(v_prev, float)
    dist = np.zeros(n) if d is None else np.asarray(d, float)
    if v.shape != (n,) or dist.shape != (n,):
        raise ValueError(f"v_prev, d: expected shape ({n},), got {v.shape} and {dist.shape}")
    return np.array([float32_choice(float32_prepare(t32, options, v[k], dist[k]), states[k], targets[k], int(m[k]))
                     for k in range(n)], dtype=np.int64)


def choice_mismatch_rate(
    tables: ControllerTables, choose64: Callable[[np.ndarray, np.ndarray], int], states: np.ndarray,
    targets: np.ndarray,
) -> float:
    """Share of samples where float32 and float64 choices differ; ``choose64(x, x_f) -> index``,
    ``states`` and ``targets`` of shape (n, p)."""
    t32 = float32_tables(tables)
    if states.shape[0] == 0:
        raise ValueError("states: need at least one sample to check the float32 controller")
    mismatches = sum(
        float32_choice(t32, states[k], targets[k]) != choose64(states[k], targets[k])
        for k in range(states.shape[0])
    )
    return mismatches / states.shape[0]


def _c_float(value: float | np.floating) -> str:
    if np.isposinf(value):
        return "INFINITY"
    if np.isneginf(value):
        return "-INFINITY"
    text = f"{float(value):.9g}"
    if not any(c in text for c in ".e"):
        text += ".0"
    return text + "f"


def _c_array(name: str, values: np.ndarray, const: bool = True) -> str:
    flat = values.reshape(-1)
    items = [_c_float(v) for v in flat]
    dims = "".join(f"[{d}]" for d in values.shape) if values.ndim else ""
    body = ",\n    ".join(", ".join(items[i : i + 6]) for i in range(0, len(items), 6))
    qualifier = "static const float" if const else "static float"
    return f"{qualifier} {name}{dims or '[1]'} = {{\n    {body}\n}};\n"


def _c_runtime(P: str, t32: Mapping[str, np.ndarray], options: RuntimeOptions) -> str:
    """``PREFIX_prepare(v_prev, d)``: place the adaptive set and move the bounds (float32)."""
    body = []
    if options.pattern is not None:
        n_u = t32["inputs"].shape[0]
        n_coarse = int(options.pattern[0])
        m = (n_u - n_coarse - 1) // 2
        step, lo, hi = (np.float32(v) for v in options.pattern[1:4])
        offset = (f"(float)(j - {m}) * {_c_float(step)}" if fine_offsets32(options.pattern, n_u) is None
                  else f"{P}_fine_offsets[j]")
        body.append(
            f"""    for (j = 0; j < {n_u - n_coarse}; ++j) {{
        float v = v_prev + {offset};
        v = v > {_c_float(lo)} ? v : {_c_float(lo)};
        {P}_inputs[{n_coarse} + j] = v < {_c_float(hi)} ? v : {_c_float(hi)};
    }}""")
    if options.bound_index is not None:
        i = options.bound_index
        body.append(f"    {P}_x_min[{i}] = {_c_float(np.float32(options.bound_lower))} + d;\n"
                    f"    {P}_x_max[{i}] = {_c_float(np.float32(options.bound_upper))} + d;")
    return f"""
/* Before each {P}_step: place the adaptive input set around the previous input (rate) v_prev
   and move the bounds of the input state by the disturbance estimate d (both when exported;
   an empty function otherwise, so firmware can always call it). */
static void {P}_prepare(float v_prev, float d)
{{
    int j = 0;
    (void)v_prev; (void)d; (void)j;
{chr(10).join(body)}
}}
"""


def _c_loop(P: str, loop: LoopConstants) -> str:
    """Observer data and its float32 update, the target and the controller state."""
    po = loop.obs_phi.shape[0]
    pc = np.shape(loop.target)[-1]
    pm = pc - 1 if loop.input_rate else pc
    target = np.atleast_2d(np.asarray(loop.target, dtype=float))  # (M, pc)
    lines = [_c_array(f"{P}_obs_phi", loop.obs_phi.astype(F32)),
             _c_array(f"{P}_obs_gamma", loop.obs_gamma.astype(F32)),
             _c_array(f"{P}_obs_L", loop.obs_L.astype(F32)),
             _c_array(f"{P}_target_dir", target.astype(F32))]
    for name in ("x_op", "u_op", "u_min", "u_max", "dt"):
        lines.append(f"static const float {P}_{name} = {_c_float(np.float32(getattr(loop, name)))};")
    lines.append(f"#define {P.upper()}_N_OBSERVER {po}")
    lines.append(f"#define {P.upper()}_INPUT_RATE {1 if loop.input_rate else 0}")
    state_u = ""
    if loop.input_rate:
        state_u = f"    z[{pm}] = u - {P}_u_op{f' + xhat[{pm}]' if po > pm else ''};\n"
    lines.append(f"""
/* Observer (predictor form, Luenberger or Kalman gain): xhat <- Phi xhat + Gamma (u - u_op)
   + L ((y - x_op) - xhat[0]); y the measured position, u the input applied this sample. */
static void {P}_observer_update(float *xhat, float y, float u)
{{
    float next[{po}];
    float innovation = (y - {P}_x_op) - xhat[0];
    int i, m;
    for (i = 0; i < {po}; ++i) {{
        float s = {P}_obs_gamma[i] * (u - {P}_u_op) + {P}_obs_L[i] * innovation;
        for (m = 0; m < {po}; ++m) s += {P}_obs_phi[i][m] * xhat[m];
        next[i] = s;
    }}
    for (i = 0; i < {po}; ++i) xhat[i] = next[i];
}}

/* Controller state z[{pc}] from the estimate and the previous input u; the scheduled local model
   m of ref (returned; {P}_schedule) and its target x_f[{pc}]. Then: {P}_step_model(m, z, x_f). */
static int {P}_controller_state(const float *xhat, float u, float *z, float ref, float *x_f)
{{
    int i, m = {P}_schedule(ref - {P}_x_op, xhat[0]);
    for (i = 0; i < {pc}; ++i) x_f[i] = (ref - {P}_x_op) * {P}_target_dir[m][i];
    for (i = 0; i < {pm}; ++i) z[i] = xhat[i];
{state_u}    (void)u;
    return m;
}}
""")
    return "\n".join(lines)


def c_header(tables: ControllerTables | ScheduledTables, prefix: str, provenance: Mapping[str, object],
             options: RuntimeOptions | None = None, loop: LoopConstants | None = None) -> str:
    """A self-contained C99 header: float32 tables of every local model, ``int PREFIX_schedule(
    ref_dev, x1)`` and ``int PREFIX_step_model(m, x, x_f)`` returning the chosen index into
    ``PREFIX_inputs`` (and ``PREFIX_step(x, x_f)`` for a single model; module doc). With run-time
    ``options`` the input set (adaptive) and the bounds (moved) are writable and
    ``PREFIX_prepare(v_prev, d)`` must run before each step (it is always written; without
    options it does nothing); with ``loop`` the observer and loop constants are written too."""
    options = options or RuntimeOptions()
    tset = ScheduledTables.of(tables)
    first = tset.models[0]
    n_models = tset.n_models
    if loop is not None and np.atleast_2d(loop.target).shape[0] != n_models:
        raise ValueError(f"loop.target: needs one row per local model ({n_models}), "
                         f"got {np.atleast_2d(loop.target).shape[0]}")
    t32 = float32_tables(tset)
    n_p, p = first.gamma.shape
    m = first.factor.shape[0]
    n_u = first.inputs.shape[0]
    ops = operation_counts(tset)
    guard = f"{prefix.upper()}_H"
    lines = [
        f"/* MPTSC controller exported by mptsc. Provenance: {json.dumps(dict(provenance))} */",
        f"/* Operations per step: {ops['mul']} mul, {ops['add']} add, {ops['compare']} compare. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "#include <math.h>",
        f"#define {prefix.upper()}_N_POINTS {n_p}",
        f"#define {prefix.upper()}_N_STATES {p}",
        f"#define {prefix.upper()}_N_FACTOR {m}",
        f"#define {prefix.upper()}_N_INPUTS {n_u}",
        f"#define {prefix.upper()}_N_MODELS {n_models}",
        f"#define {prefix.upper()}_ADAPTIVE_INPUTS {0 if options.pattern is None else 1}",
        f"#define {prefix.upper()}_SHIFTED_BOUNDS {0 if options.bound_index is None else 1}",
    ]
    writable = {"inputs"} if options.pattern is not None else set()
    if options.bound_index is not None:
        writable |= {"x_min", "x_max"}
    for name in ("phi", "gamma", "factor", "gamma_f", "inputs", "weights", "x_min", "x_max"):
        array = t32[name]
        if array.size == 0:  # C has no empty arrays: keep one unused element
            array = np.zeros((1,) * array.ndim, dtype=F32)
        lines.append(_c_array(f"{prefix}_{name}", array, const=name not in writable))
    lines.append(f"static const float {prefix}_r = {_c_float(t32['r'][0])};")
    lines.append(f"static const float {prefix}_zeta = {_c_float(t32['zeta'][0])};")
    P = prefix
    thresholds = t32["thresholds"] if t32["thresholds"].size else np.zeros(1, dtype=F32)
    lines.append(_c_array(f"{P}_thresholds", thresholds))
    offsets = None if options.pattern is None else fine_offsets32(options.pattern, n_u)
    if offsets is not None:
        lines.append(_c_array(f"{P}_fine_offsets", offsets))
    lines.append(f"""
/* The local model that serves a sample: the number of {P}_thresholds that the remaining step
   |ref_dev - x1| reaches (ref_dev = x_ref - x_op, x1 = the estimate x_hat1); 0 with one model. */
static int {P}_schedule(float ref_dev, float x1)
{{
    float e = fabsf(ref_dev - x1);
    int t, m = 0;
    for (t = 0; t < {n_models - 1}; ++t)
        if (e >= {P}_thresholds[t]) m += 1;
    return m;
}}
""")
    lines.append(_c_runtime(P, t32, options))
    if loop is not None:
        lines.append(_c_loop(P, loop))
    single = "" if n_models > 1 else f"""
/* The single model's step (a model set has no {P}_step: pick the model with {P}_schedule). */
static int {P}_step(const float *x, const float *x_f) {{ return {P}_step_model(0, x, x_f); }}
"""
    lines.append(
        f"""
/* Chosen index into {P}_inputs at state x[{p}] for target state x_f[{p}] (x_f[0] = x_ref) with
   local model `model`'s tables ({P}_schedule, 0 .. {P.upper()}_N_MODELS - 1). */
static int {P}_step_model(int model, const float *x, const float *x_f)
{{
    float b[{n_p}][{p}], z[{n_p}][{max(m, 1)}];
    float cost[{n_u}], viol[{n_u}], sq[{n_u}];
    int l, i, k, q, j, best = -1;
    float side = x[0] - x_f[0];
    for (l = 0; l < {n_p}; ++l) {{
        for (i = 0; i < {p}; ++i) {{
            float s = 0.0f;
            for (k = 0; k < {p}; ++k) s += {P}_phi[model][l][i][k] * x[k];
            b[l][i] = s;
        }}
        for (q = 0; q < {m}; ++q) {{
            float s = 0.0f;
            for (k = 0; k < {p}; ++k) s += {P}_factor[model][q][k] * (b[l][k] - x_f[k]);
            z[l][q] = s;
        }}
    }}
    for (j = 0; j < {n_u}; ++j) {{ cost[j] = 0.0f; viol[j] = 0.0f; }}
    for (l = 0; l < {n_p}; ++l) {{
        for (j = 0; j < {n_u}; ++j) sq[j] = 0.0f;
        for (q = 0; q < {m}; ++q)
            for (j = 0; j < {n_u}; ++j) {{
                float e = z[l][q] + {P}_inputs[j] * {P}_gamma_f[model][l][q];
                sq[j] += e * e;
            }}
        for (j = 0; j < {n_u}; ++j) {{
            float u = {P}_inputs[j];
            float w = (((b[l][0] - x_f[0]) + u * {P}_gamma[model][l][0]) * side < 0.0f) ? {P}_zeta : 1.0f;
            cost[j] += {P}_weights[model][l] * (w * sq[j] + {P}_r * u * u);
        }}
        for (i = 0; i < {p}; ++i) {{
            if (isinf({P}_x_min[i]) && isinf({P}_x_max[i])) continue;
            for (j = 0; j < {n_u}; ++j) {{
                float xh = b[l][i] + {P}_inputs[j] * {P}_gamma[model][l][i];
                float over = xh - {P}_x_max[i], under = {P}_x_min[i] - xh;
                float v = over > under ? over : under;
                if (v > 0.0f) viol[j] += v;
            }}
        }}
    }}
    for (j = 0; j < {n_u}; ++j)
        if (viol[j] == 0.0f && isfinite(cost[j]) && (best < 0 || cost[j] < cost[best])) best = j;
    if (best >= 0) return best;
    best = 0;
    for (j = 1; j < {n_u}; ++j)
        if (viol[j] < viol[best] || (viol[j] == viol[best] && cost[j] < cost[best])) best = j;
    return best;
}}
{single}#endif /* {guard} */
"""
    )
    return "\n".join(lines)


def json_export(tables: ControllerTables | ScheduledTables, provenance: Mapping[str, object],
                options: RuntimeOptions | None = None, loop: LoopConstants | None = None) -> str:
    """The float32 tables, operation counts and provenance as JSON (bounds: null for ±inf);
    the per-model tables (:data:`PER_MODEL`) with a leading model axis (length 1 for a single
    model) and ``schedule`` (``{n_models, variable: "remaining_step", thresholds}``: model m =
    the number of thresholds that |x_ref − x_op − x̂1| reaches); ``runtime`` (adaptive set
    ``{n_coarse, fine_step, v_min, v_max}`` or null, moved bound ``{index, lower, upper}`` or
    null; ``inputs`` holds the set at rest) and, with ``loop``, ``loop`` (observer Φ, Γ, L, the
    target direction of every model (M, pc) and the constants of :class:`LoopConstants`)."""
    tset = ScheduledTables.of(tables)
    t32 = float32_tables(tset)
    thresholds = t32.pop("thresholds")
    options = options or RuntimeOptions()

    def plain(array: np.ndarray) -> object:
        return np.where(np.isfinite(array), array, np.nan).astype(float).tolist()

    pattern = options.pattern
    document: dict[str, object] = {
        "provenance": dict(provenance),
        "operations_per_step": operation_counts(tset),
        "tables": {k: plain(v) for k, v in t32.items()},
        "schedule": {"n_models": tset.n_models, "variable": "remaining_step",
                     "thresholds": thresholds.astype(float).tolist()},
        "runtime": {
            "adaptive_inputs": None if pattern is None else {
                "n_coarse": int(pattern[0]), "fine_step": float(F32(pattern[1])),
                "v_min": float(F32(pattern[2])), "v_max": float(F32(pattern[3])),
                "fine_offsets": _offsets_json(pattern, t32["inputs"].shape[0])},
            "shifted_bound": None if options.bound_index is None else {
                "index": int(options.bound_index), "lower": float(F32(options.bound_lower)),
                "upper": float(F32(options.bound_upper))},
        },
    }
    if loop is not None:
        document["loop"] = {
            "obs_phi": plain(loop.obs_phi.astype(F32)), "obs_gamma": plain(loop.obs_gamma.astype(F32)),
            "obs_L": plain(loop.obs_L.astype(F32)),
            "target_dir": plain(np.atleast_2d(np.asarray(loop.target, float)).astype(F32)),
            **{name: float(F32(getattr(loop, name))) for name in ("x_op", "u_op", "u_min", "u_max", "dt")},
            "input_rate": bool(loop.input_rate),
        }
    return json.dumps(document, allow_nan=True).replace("NaN", "null")
