"""Tuning of the paper benchmark's MPTSC: the analytic gain match and the GA.

:func:`gain_match` finds the weights whose linear gain equals the LQR gain (they seed the GA);
:func:`tune` maximizes the fit against the LQR with pymoo's differential evolution over the
genome of :func:`decode`, evaluating each population in one compiled batch call. With the
adaptive input set the genome has two more genes: the number of fine values n_fine (odd, 1 ..
n_inputs − 2) and log10 of their spacing (the pattern is tuned once, then fixed at run time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from mptsc.kernel import ControllerTables
from tuning.paper.controller import (
    MptscParams,
    batch_closed_loops,
    batch_fits,
    build_tables,
    input_pattern,
)
from tuning.paper.plant import DT, lqr_reference

# ------------------------------------------------------------------------------- gain match


def linear_gain(tables: ControllerTables) -> np.ndarray:
    """The state feedback K_M (4,) that the unconstrained, ζ = 1 MPTSC cost minimizes to:
    ``u* = −K_M (x − x_f)`` for an equilibrium x_f (the chosen input is the grid value
    nearest u*). K_M = Σ w_l Γ_lᵀ Q Φ_l / Σ w_l (Γ_lᵀ Q Γ_l + r)."""
    Q = tables.factor.T @ tables.factor
    w = tables.weights
    num = np.einsum("l,li,ij,ljk->k", w, tables.gamma, Q, tables.phi)
    den = float(np.einsum("l,li,ij,lj->", w, tables.gamma, Q, tables.gamma) + tables.r * w.sum())
    return num / den


def gain_match(
    K: np.ndarray, n_points: int, substeps: int, lam: float, zeta: float = 1.0
) -> MptscParams | None:
    """Diagonal Q_M = diag(1, q22, q33, q44) and r_M (Euler prediction, t_p = n_p substeps ΔT_e)
    whose :func:`linear_gain` equals ``K`` (4,); None if that needs a negative weight.

    Solves the linear equations M_1 + Σ_i q_i M_i = α K (M_i = Σ_l w_l Γ_l[i] Φ_l[i, :]) for
    q22, q33, q44, α, then r_M = (α − Σ_l w_l Γ_lᵀ Q Γ_l) / Σ_l w_l.
    """
    base = MptscParams(q=(1.0, 1.0, 1.0, 1.0), r=0.0, t_p=n_points * substeps * DT,
                       n_points=n_points, substeps=substeps, lam=lam, zeta=zeta)
    tables = build_tables(base, 2)
    w = tables.weights
    M = np.einsum("l,li,lik->ik", w, tables.gamma, tables.phi)
    lhs = np.column_stack([M[1], M[2], M[3], -np.asarray(K, dtype=np.float64)])
    if np.linalg.matrix_rank(lhs) < 4:
        return None
    sol = np.linalg.solve(lhs, -M[0])
    q = np.array([1.0, sol[0], sol[1], sol[2]])
    r = (sol[3] - float(np.sum(w[:, None] * tables.gamma**2 * q[None, :]))) / float(w.sum())
    if np.any(q < 0.0) or not r >= 0.0:
        return None
    return MptscParams(q=(1.0, float(sol[0]), float(sol[1]), float(sol[2])), r=float(r), t_p=base.t_p,
                       n_points=n_points, substeps=substeps, lam=lam, zeta=zeta)


# -------------------------------------------------------------------------------------- GA

#: GA search box: log10 q22, log10 q33, log10 q44, log10 r_M, log10 ζ, λ, n_p, substeps.
SEARCH_LOWER = np.array([-6.0, -10.0, -13.0, -15.0, -1.0, 0.2, 2.0, 1.0])
SEARCH_UPPER = np.array([0.0, -2.0, -4.0, -7.0, 4.0, 1.0, 12.0, 12.0])
#: extra genes of the adaptive set: share of the odd n_fine choices (0..1), log10 fine_step.
ADAPTIVE_LOWER = np.array([0.0, 0.0])
ADAPTIVE_UPPER = np.array([1.0, 2.7])


def search_box(input_set: str = "equidistant") -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) of the genome for ``input_set``: (8,) or, adaptive, (10,)."""
    if input_set == "adaptive":
        return np.concatenate([SEARCH_LOWER, ADAPTIVE_LOWER]), np.concatenate([SEARCH_UPPER, ADAPTIVE_UPPER])
    if input_set != "equidistant":
        raise ValueError(f"--input-set: expected 'equidistant' or 'adaptive', got {input_set!r}")
    return SEARCH_LOWER, SEARCH_UPPER


def fine_count(share: float, n_inputs: int) -> int:
    """The odd n_fine in [1, n_inputs − 2] that the gene ``share`` (0..1) picks."""
    choices = (n_inputs - 2 + 1) // 2  # odd values 1, 3, .. <= n_inputs - 2
    if choices < 1:
        raise ValueError(f"--inputs: the adaptive set needs >= 3 inputs, got {n_inputs}")
    return 2 * min(int(share * choices), choices - 1) + 1


def decode(v: np.ndarray, x_max: tuple[float, float, float, float] = (math.inf,) * 4,
           n_inputs: int | None = None) -> MptscParams:
    """GA genome (8,) -> parameters (Euler prediction of the plant's own model, t_p = n_p
    substeps ΔT_e); integers are rounded, everything is clipped to the search box. A genome of
    10 (with ``n_inputs``) also decodes the adaptive set's n_fine and fine_step."""
    g = np.asarray(v, dtype=np.float64)
    adaptive = g.size == SEARCH_LOWER.size + ADAPTIVE_LOWER.size
    if adaptive and n_inputs is None:
        raise ValueError("n_inputs: needed to decode an adaptive genome")
    lower, upper = search_box("adaptive" if adaptive else "equidistant")
    g = np.clip(g, lower, upper)
    n_p = int(round(g[6]))
    sub = int(round(g[7]))
    params = MptscParams(q=(1.0, float(10.0 ** g[0]), float(10.0 ** g[1]), float(10.0 ** g[2])),
                         r=float(10.0 ** g[3]),
                         t_p=n_p * sub * DT, n_points=n_p, substeps=sub, zeta=float(10.0 ** g[4]),
                         lam=float(g[5]), x_max=x_max)
    if adaptive and n_inputs is not None:  # (n_inputs is given for an adaptive genome: checked above)
        params = replace(params, input_set="adaptive", n_fine=fine_count(float(g[8]), int(n_inputs)),
                         fine_step=float(10.0 ** g[9]))
    return params


def encode(params: MptscParams) -> np.ndarray:
    """Inverse of :func:`decode` (8,) for Euler parameters with positive weights."""
    q = params.q
    return np.array([math.log10(q[1]), math.log10(q[2]), math.log10(q[3]),
                     math.log10(max(params.r, 1e-300)), math.log10(params.zeta), params.lam,
                     float(params.n_points), float(params.substeps)])


def seed_genomes(K: np.ndarray, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` genomes (n, 8): gain-matched parameters (see :func:`gain_match`) over a grid of
    n_p, substeps, λ and ζ that lie in the search box, topped up with uniform random ones."""
    found = []
    for zeta in (1.0, 10.0, 100.0, 1000.0):
        for n_p in (2, 3, 4, 5, 6, 8):
            for sub in (1, 2, 3, 4, 6, 8, 10, 12):
                for lam in (1.0, 0.7):
                    params = gain_match(K, n_p, sub, lam, zeta)
                    if params is None or min(params.q[1:]) <= 0.0 or params.r <= 0.0:
                        continue
                    g = encode(params)
                    if np.all(g >= SEARCH_LOWER) and np.all(g <= SEARCH_UPPER):
                        found.append(g)
    seeds = np.array(found[:n]).reshape(-1, SEARCH_LOWER.size)
    if seeds.shape[0] > n // 2:  # keep half of the population random for diversity
        seeds = seeds[rng.permutation(seeds.shape[0])[: n // 2]]
    rest = SEARCH_LOWER + rng.random((n - seeds.shape[0], SEARCH_LOWER.size)) * (
        SEARCH_UPPER - SEARCH_LOWER)
    return np.vstack([seeds, rest])


def evaluate_population(genomes: np.ndarray, n_inputs: int, x1_lqr: np.ndarray,
                        x_max: tuple[float, float, float, float] = (math.inf,) * 4,
                        parallel: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Fit (%) and peak bound violation (≥ 0, 0 = holds |x_i| <= x_max_i) of every genome
    (n, 8) or, adaptive set, (n, 10), in one compiled batch call; non-finite runs get fit −inf,
    violation +inf."""
    params = [decode(g, x_max, n_inputs) for g in genomes]
    tables = [build_tables(p, n_inputs) for p in params]
    x, _ = batch_closed_loops(tables, parallel=parallel,
                              patterns=[input_pattern(p, n_inputs) for p in params])
    fits = batch_fits(x1_lqr, x)
    bound = np.array(x_max)
    excess = np.where(np.isfinite(bound), np.abs(x) - bound, 0.0)
    violation = np.max(np.maximum(excess, 0.0), axis=(1, 2))
    violation[~np.isfinite(fits)] = np.inf
    return fits, violation


@dataclass
class TuneResult:
    """Best parameters of a GA run: params, fit in %, closed-loop evaluations, seconds."""

    params: MptscParams
    fit_pct: float
    evaluations: int
    seconds: float


def tune(n_inputs: int, seed: int = 1, pop_size: int = 48, n_gen: int = 40,
         x_max: tuple[float, float, float, float] = (math.inf,) * 4,
         parallel: bool = True, input_set: str = "equidistant") -> TuneResult:
    """Maximize the fit with pymoo's differential evolution (DE/rand/1/bin), seeded and
    reproducible; with finite ``x_max`` the bounds are a constraint (closed-loop peak |x_i|).
    ``input_set = "adaptive"`` tunes the adaptive set's pattern too (two more genes)."""
    import time

    from pymoo.algorithms.soo.nonconvex.de import DE
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    if pop_size < 4 or n_gen < 1:
        raise ValueError("pop_size: must be >= 4 and n_gen >= 1")
    lower, upper = search_box(input_set)
    if input_set == "adaptive":
        fine_count(0.0, n_inputs)  # refuses a set too small for a fine grid
    start = time.perf_counter()
    _, K, x_lqr, _ = lqr_reference()
    x1_lqr = np.ascontiguousarray(x_lqr[:, 0])
    constrained = any(math.isfinite(v) for v in x_max)
    count = [0]

    class _Problem(Problem):
        def __init__(self) -> None:
            super().__init__(n_var=lower.size, n_obj=1, n_ieq_constr=1 if constrained else 0,
                             xl=lower, xu=upper)

        def _evaluate(self, X: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:  # pymoo's name
            fits, violation = evaluate_population(X, n_inputs, x1_lqr, x_max, parallel)
            count[0] += X.shape[0]
            out["F"] = np.where(np.isfinite(fits), -fits, 1e9)
            if constrained:
                out["G"] = np.minimum(violation, 1e9)

    rng = np.random.default_rng(seed)
    sampling = seed_genomes(K, rng, pop_size)
    if input_set == "adaptive":
        extra = ADAPTIVE_LOWER + rng.random((pop_size, ADAPTIVE_LOWER.size)) * (ADAPTIVE_UPPER - ADAPTIVE_LOWER)
        sampling = np.hstack([sampling, extra])
    algorithm = DE(pop_size=pop_size, sampling=sampling,
                   variant="DE/rand/1/bin", CR=0.7, F=0.5, dither="vector")
    result = minimize(_Problem(), algorithm, ("n_gen", n_gen), seed=seed, verbose=False)
    if result.X is None:
        raise RuntimeError("tune: no feasible candidate found")
    params = decode(np.asarray(result.X), x_max, n_inputs)
    fit = float(-np.asarray(result.F).reshape(-1)[0])
    return TuneResult(params, fit, count[0], time.perf_counter() - start)


# ------------------------------------------------------------------------------- budgets

#: GA budgets (population, generations) of ``mptsc paper``: unconstrained and constrained.
BUDGET = {"unconstrained": (96, 300), "constrained": (64, 120)}
