"""Hand-over of a controller to a low-cost real-time target: float32 tables and a C step.

The exported controller is the same contract as :mod:`mptsc.kernel`, in float32: the prediction
tables Φ_l, Γ_l, the factored weight F (Q = Fᵀ F) and F Γ_l, the input set, the point weights
Δt_J λ^l, r, ζ and the state bounds. :func:`float32_choice` evaluates it exactly as the C code
does (same operation order, float32 throughout) so the host can check, before writing, that
the float32 controller chooses the same inputs as the float64 one.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np

from mptsc.kernel import ControllerTables

F32 = np.float32


def float32_tables(tables: ControllerTables) -> dict[str, np.ndarray]:
    """The tables as float32 arrays (bounds keep ±inf), keyed by their C names."""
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


def operation_counts(tables: ControllerTables) -> dict[str, int]:
    """Arithmetic operations of one exported step (the C code's loops), by kind."""
    n_p, p = tables.gamma.shape
    m = tables.factor.shape[0]
    n_u = tables.inputs.shape[0]
    n_b = int(tables.bounded.shape[0])
    mul = n_p * (p * p + m * p) + n_p * n_u * (2 * m + 5) + n_p * n_u * n_b
    add = n_p * (p * p + m * p + m) + n_p * n_u * (2 * m + 2) + n_p * n_u * n_b * 3
    compare = n_p * n_u * (1 + 2 * n_b) + 2 * n_u
    return {"mul": mul, "add": add, "compare": compare, "total": mul + add + compare}


def float32_choice(t32: Mapping[str, np.ndarray], x: np.ndarray, x_f: np.ndarray) -> int:
    """The index the exported float32 controller chooses at state ``x`` (p,) for ``x_f`` (p,).

    Mirrors the C function written by :func:`c_header` (float32 arithmetic, same order).
    """
    phi, gamma, factor, gamma_f = t32["phi"], t32["gamma"], t32["factor"], t32["gamma_f"]
    inputs, weights = t32["inputs"], t32["weights"]
    r, zeta = t32["r"][0], t32["zeta"][0]
    xs = np.asarray(x, dtype=F32)
    xfs = np.asarray(x_f, dtype=F32)
    b = np.einsum("lik,k->li", phi, xs, dtype=F32)
    z = np.einsum("qk,lk->lq", factor, b - xfs, dtype=F32)
    side = xs[0] - xfs[0]
    costs = np.zeros(inputs.shape, dtype=F32)
    violation = np.zeros(inputs.shape, dtype=F32)
    bounded = np.flatnonzero(np.isfinite(t32["x_min"]) | np.isfinite(t32["x_max"]))
    for l in range(phi.shape[0]):
        square = np.zeros(inputs.shape, dtype=F32)
        for q in range(factor.shape[0]):
            e = z[l, q] + inputs * gamma_f[l, q]
            square = square + e * e
        crossed = ((b[l, 0] - xfs[0]) + inputs * gamma[l, 0]) * side < 0
        w = np.where(crossed, zeta, F32(1.0)).astype(F32)
        costs = costs + weights[l] * (w * square + r * inputs * inputs)
        for i in bounded:
            xh = b[l, i] + inputs * gamma[l, i]
            violation = violation + np.maximum(
                F32(0.0), np.maximum(xh - t32["x_max"][i], t32["x_min"][i] - xh)
            )
    feasible = (violation == 0) & np.isfinite(costs)
    if feasible.any():
        return int(np.argmin(np.where(feasible, costs, np.inf)))
    order = np.lexsort((np.where(np.isfinite(costs), costs, np.inf), violation))
    return int(order[0])


def choice_mismatch_rate(
    tables: ControllerTables, choose64, states: np.ndarray, targets: np.ndarray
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


def _c_float(value: float) -> str:
    if np.isposinf(value):
        return "INFINITY"
    if np.isneginf(value):
        return "-INFINITY"
    text = f"{float(value):.9g}"
    if not any(c in text for c in ".e"):
        text += ".0"
    return text + "f"


def _c_array(name: str, values: np.ndarray) -> str:
    flat = values.reshape(-1)
    items = [_c_float(v) for v in flat]
    dims = "".join(f"[{d}]" for d in values.shape) if values.ndim else ""
    body = ",\n    ".join(", ".join(items[i : i + 6]) for i in range(0, len(items), 6))
    return f"static const float {name}{dims or '[1]'} = {{\n    {body}\n}};\n"


def c_header(tables: ControllerTables, prefix: str, provenance: Mapping[str, object]) -> str:
    """A self-contained C99 header: float32 tables and ``int PREFIX_step(x, x_f)`` returning the
    chosen index into ``PREFIX_inputs``."""
    t32 = float32_tables(tables)
    n_p, p = tables.gamma.shape
    m = tables.factor.shape[0]
    n_u = tables.inputs.shape[0]
    ops = operation_counts(tables)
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
    ]
    for name in ("phi", "gamma", "factor", "gamma_f", "inputs", "weights", "x_min", "x_max"):
        array = t32[name]
        if array.size == 0:  # C has no empty arrays: keep one unused element
            array = np.zeros((1,) * array.ndim, dtype=F32)
        lines.append(_c_array(f"{prefix}_{name}", array))
    lines.append(f"static const float {prefix}_r = {_c_float(t32['r'][0])};")
    lines.append(f"static const float {prefix}_zeta = {_c_float(t32['zeta'][0])};")
    P = prefix
    lines.append(
        f"""
/* Chosen index into {P}_inputs at state x[{p}] for target state x_f[{p}] (x_f[0] = x_ref). */
static int {P}_step(const float *x, const float *x_f)
{{
    float b[{n_p}][{p}], z[{n_p}][{max(m, 1)}];
    float cost[{n_u}], viol[{n_u}], sq[{n_u}];
    int l, i, k, q, j, best = -1;
    float side = x[0] - x_f[0];
    for (l = 0; l < {n_p}; ++l) {{
        for (i = 0; i < {p}; ++i) {{
            float s = 0.0f;
            for (k = 0; k < {p}; ++k) s += {P}_phi[l][i][k] * x[k];
            b[l][i] = s;
        }}
        for (q = 0; q < {m}; ++q) {{
            float s = 0.0f;
            for (k = 0; k < {p}; ++k) s += {P}_factor[q][k] * (b[l][k] - x_f[k]);
            z[l][q] = s;
        }}
    }}
    for (j = 0; j < {n_u}; ++j) {{ cost[j] = 0.0f; viol[j] = 0.0f; }}
    for (l = 0; l < {n_p}; ++l) {{
        for (j = 0; j < {n_u}; ++j) sq[j] = 0.0f;
        for (q = 0; q < {m}; ++q)
            for (j = 0; j < {n_u}; ++j) {{
                float e = z[l][q] + {P}_inputs[j] * {P}_gamma_f[l][q];
                sq[j] += e * e;
            }}
        for (j = 0; j < {n_u}; ++j) {{
            float u = {P}_inputs[j];
            float w = (((b[l][0] - x_f[0]) + u * {P}_gamma[l][0]) * side < 0.0f) ? {P}_zeta : 1.0f;
            cost[j] += {P}_weights[l] * (w * sq[j] + {P}_r * u * u);
        }}
        for (i = 0; i < {p}; ++i) {{
            if (isinf({P}_x_min[i]) && isinf({P}_x_max[i])) continue;
            for (j = 0; j < {n_u}; ++j) {{
                float xh = b[l][i] + {P}_inputs[j] * {P}_gamma[l][i];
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
#endif /* {guard} */
"""
    )
    return "\n".join(lines)


def json_export(tables: ControllerTables, provenance: Mapping[str, object]) -> str:
    """The float32 tables, operation counts and provenance as JSON (bounds: null for ±inf)."""
    t32 = float32_tables(tables)

    def plain(array: np.ndarray) -> object:
        return np.where(np.isfinite(array), array, np.nan).astype(float).tolist()

    document = {
        "provenance": dict(provenance),
        "operations_per_step": operation_counts(tables),
        "tables": {k: plain(v) for k, v in t32.items()},
    }
    return json.dumps(document, allow_nan=True).replace("NaN", "null")
