"""The paper's linear benchmark (Makarow et al. 2017, section II): MPTSC against the LQR optimum.

Plant eq. (6)/(7) with b0=1, a2=1.75, a1=1.5, a0=1, state ``[x, x', x'', x''']``, x0 = 0,
integrated with explicit Euler at ΔT_e = 0.01 s; the controllers sample at ΔT = 0.01 s.
Reference: x_ref = 1, −0.5, 0.5, 0 on [0,5), [5,10), [10,15), [15,20] s; x_f = [x_ref, 0, 0, 0];
no controller knows future steps. Time samples t_k = k ΔT, k = 0..N (N = 2000); the input u_k
is computed at every sample and applied over [t_k, t_k + ΔT) for k < N.

This module holds the closed loops (one compiled loop per controller and a batch kernel over
MPTSC candidates), the LQR r_L bisection, the tables builder, the analytic gain match that
seeds the GA, and the GA (pymoo DE) that maximizes the fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit, prange

from mptsc.fit import fit_percent
from mptsc.inputs import equidistant_inputs
from mptsc.kernel import ControllerTables, assemble_tables, new_workspace, select_index
from mptsc.lqr import lqr_gain
from mptsc.prediction import prediction_matrices
from plant_models.linear_benchmark import benchmark_plant, euler_step_matrices

#: Closed-loop sample time and Euler step of the plant, s.
DT = 0.01
#: Number of closed-loop intervals over the 20 s sequence.
N_STEPS = 2000
#: Input bound of both controllers (|u| <= U_MAX).
U_MAX = 1000.0
#: LQR state weight Q_L = diag(1, 0, 0, 0).
Q_LQR = (1.0, 0.0, 0.0, 0.0)
#: State bounds of the constrained scenario (Fig. 3): |x2| <= 0.6, |x3| <= 3.
CONSTRAINED_X_MAX = (math.inf, 0.6, 3.0, math.inf)

PaperPrediction = Literal["euler", "exact"]


def time_grid(n_steps: int = N_STEPS, dt: float = DT) -> np.ndarray:
    """Sample times t_k = k dt in s, shape (n_steps + 1,)."""
    return np.arange(n_steps + 1, dtype=np.float64) * dt


def reference_sequence(n_steps: int = N_STEPS, dt: float = DT) -> np.ndarray:
    """x_ref at every sample, shape (n_steps + 1,): 1, −0.5, 0.5, 0 on 5 s segments."""
    k = np.arange(n_steps + 1)
    per_segment = round(5.0 / dt)
    levels = np.array([1.0, -0.5, 0.5, 0.0])
    return levels[np.minimum(k // per_segment, 3)].astype(np.float64)


def plant_matrices() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A (4, 4), B (4,), F (4, 4), G (4,)): the continuous model and its Euler step at ΔT_e."""
    A, B = benchmark_plant()
    F, G = euler_step_matrices(A, B, DT)
    return A, B, np.ascontiguousarray(F), np.ascontiguousarray(G)


# --------------------------------------------------------------------------------------- LQR


@njit(cache=True)
def _lqr_loop(K, F, G, refs, x_out, u_out):  # pragma: no cover - compiled
    """u_k = −K (x_k − x_f,k) on the Euler plant; fills x_out (N+1, p) and u_out (N+1,)."""
    p = F.shape[0]
    n = refs.shape[0] - 1
    x = np.zeros(p)
    x_new = np.zeros(p)
    for k in range(n + 1):
        u = 0.0
        for i in range(p):
            x_out[k, i] = x[i]
            e = x[i] - refs[k] if i == 0 else x[i]
            u -= K[i] * e
        u_out[k] = u
        if k == n:
            break
        for i in range(p):
            s = G[i] * u
            for j in range(p):
                s += F[i, j] * x[j]
            x_new[i] = s
        for i in range(p):
            x[i] = x_new[i]


def lqr_closed_loop(r_L: float) -> tuple[np.ndarray, np.ndarray]:
    """LQR (Q_L = diag(1,0,0,0), input weight ``r_L``) over the sequence: (x (N+1, 4), u (N+1,))."""
    A, B, F, G = plant_matrices()
    K, _ = lqr_gain(A, B, np.array(Q_LQR), r_L)
    refs = reference_sequence()
    x = np.zeros((refs.size, 4))
    u = np.zeros(refs.size)
    _lqr_loop(np.ascontiguousarray(K), F, G, refs, x, u)
    return x, u


def bisect_r_lqr(
    target: float = U_MAX, rel_tol: float = 1e-6, max_iter: int = 200
) -> tuple[float, float]:
    """r_L with max|u_LQR| over the sequence = ``target`` (relative ``rel_tol``), by bisection
    on log r_L; returns (r_L, max|u|). max|u| falls monotonically as r_L grows."""
    if not (math.isfinite(target) and target > 0.0):
        raise ValueError(f"target: must be a finite number > 0, got {target}")

    def peak(log_r: float) -> float:
        return float(np.max(np.abs(lqr_closed_loop(math.exp(log_r))[1])))

    lo, hi = math.log(1e-8), math.log(1e-4)
    for _ in range(60):  # widen until the bracket holds the target
        if peak(lo) < target:
            lo -= 2.0
        elif peak(hi) > target:
            hi += 2.0
        else:
            break
    for _ in range(max_iter):
        mid = 0.5 * (lo + hi)
        value = peak(mid)
        if abs(value - target) <= rel_tol * target:
            return math.exp(mid), value
        if value > target:
            lo = mid
        else:
            hi = mid
    raise RuntimeError(f"r_L bisection did not converge to max|u| = {target}")


# --------------------------------------------------------------------------------- MPTSC tables


@dataclass(frozen=True)
class MptscParams:
    """Free parameters of the MPTSC in the benchmark.

    q: diag Q_M (4 entries, >= 0); r: r_M (>= 0); t_p: horizon in s; n_points: cost points n_p;
    substeps: Euler steps per cost point (``"euler"`` only; Euler step t_p / (n_p substeps) s,
    t_p = n_p substeps ΔT_e gives the plant's own model); zeta, lam: crossing factor ζ and
    decay λ; prediction: ``"euler"`` or ``"exact"`` (matrix exponential at t_l = l t_p / n_p).
    """

    q: tuple[float, float, float, float]
    r: float
    t_p: float
    n_points: int
    substeps: int = 1
    zeta: float = 1.0
    lam: float = 1.0
    prediction: PaperPrediction = "euler"
    x_max: tuple[float, float, float, float] = field(default=(math.inf,) * 4)

    def to_dict(self) -> dict[str, object]:
        """Plain values (TOML/JSON friendly; unbounded x_max entries as None)."""
        return {
            "q": [float(v) for v in self.q],
            "r": float(self.r),
            "t_p": float(self.t_p),
            "n_points": int(self.n_points),
            "substeps": int(self.substeps),
            "zeta": float(self.zeta),
            "lam": float(self.lam),
            "prediction": self.prediction,
            "x_max": [None if math.isinf(v) else float(v) for v in self.x_max],
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> MptscParams:
        """Inverse of :meth:`to_dict`; raises ValueError on a missing or malformed entry."""
        try:
            q = tuple(float(v) for v in data["q"])  # type: ignore[union-attr]
            raw_max = data.get("x_max", [None] * 4)
            x_max = tuple(math.inf if v is None else float(v) for v in raw_max)  # type: ignore[union-attr]
            params = cls(
                q=q,  # type: ignore[arg-type]
                r=float(data["r"]),  # type: ignore[arg-type]
                t_p=float(data["t_p"]),  # type: ignore[arg-type]
                n_points=int(data["n_points"]),  # type: ignore[call-overload]
                substeps=int(data.get("substeps", 1)),  # type: ignore[call-overload]
                zeta=float(data.get("zeta", 1.0)),  # type: ignore[arg-type]
                lam=float(data.get("lam", 1.0)),  # type: ignore[arg-type]
                prediction=str(data.get("prediction", "euler")),  # type: ignore[arg-type]
                x_max=x_max,  # type: ignore[arg-type]
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"params: malformed entry ({exc})") from None
        params.check()
        return params

    def check(self) -> None:
        """Raise ValueError if a parameter is out of its domain."""
        if len(self.q) != 4 or any(not (math.isfinite(v) and v >= 0.0) for v in self.q):
            raise ValueError(f"q: expected 4 finite entries >= 0, got {self.q}")
        if len(self.x_max) != 4 or any(not v > 0.0 for v in self.x_max):
            raise ValueError(f"x_max: expected 4 entries > 0, got {self.x_max}")
        if not (math.isfinite(self.r) and self.r >= 0.0):
            raise ValueError(f"r: must be finite and >= 0, got {self.r}")
        if not (math.isfinite(self.t_p) and self.t_p > 0.0):
            raise ValueError(f"t_p: must be finite and > 0, got {self.t_p}")
        if self.n_points < 1 or self.substeps < 1:
            raise ValueError("n_points, substeps: must be >= 1")
        if not (math.isfinite(self.zeta) and self.zeta >= 0.0):
            raise ValueError(f"zeta: must be finite and >= 0, got {self.zeta}")
        if not (math.isfinite(self.lam) and self.lam > 0.0):
            raise ValueError(f"lam: must be finite and > 0, got {self.lam}")
        if self.prediction not in ("euler", "exact"):
            raise ValueError(f"prediction: expected 'euler' or 'exact', got {self.prediction!r}")


def build_tables(params: MptscParams, n_inputs: int) -> ControllerTables:
    """The controller tables of ``params`` with ``n_inputs`` equidistant inputs in [−1000, 1000].

    Same contents as :class:`mptsc.TrajectorySetController` builds (its cost, eq. (8) with ζ, λ),
    with the Euler prediction optionally sub-stepped: point l is Euler step l·substeps.
    The factor keeps one row per diagonal entry (zero rows for zero weights), shape (4, 4).
    """
    params.check()
    A, B, _, _ = plant_matrices()
    inputs = equidistant_inputs(-U_MAX, U_MAX, n_inputs)
    n_p = params.n_points
    if params.prediction == "euler":
        sub = params.substeps
        phi_all, gamma_all = prediction_matrices(A, B, params.t_p, n_p * sub, "euler")
        phi = np.ascontiguousarray(phi_all[sub - 1 :: sub])
        gamma = np.ascontiguousarray(gamma_all[sub - 1 :: sub])
    else:
        phi, gamma = prediction_matrices(A, B, params.t_p, n_p, "exact")
    factor = np.diag(np.sqrt(np.array(params.q, dtype=np.float64)))
    x_max = np.array(params.x_max, dtype=np.float64)
    return assemble_tables(phi, gamma, factor, inputs, dt_j=params.t_p / n_p, lam=params.lam,
                           r=params.r, zeta=params.zeta, x_min=-x_max, x_max=x_max)


# ------------------------------------------------------------------------------- MPTSC loops


@njit(cache=True)
def _mptsc_loop(tables, F, G, refs, x_out, idx_out):  # pragma: no cover - compiled
    """MPTSC on the Euler plant from x0 = 0: fills x_out (N+1, p) and idx_out (N+1,) int64."""
    p = F.shape[0]
    n = refs.shape[0] - 1
    work = new_workspace(tables)
    x = np.zeros(p)
    x_new = np.zeros(p)
    x_f = np.zeros(p)
    for k in range(n + 1):
        for i in range(p):
            x_out[k, i] = x[i]
        x_f[0] = refs[k]
        j = select_index(tables, x, x_f, work)
        idx_out[k] = j
        if k == n:
            break
        u = tables.inputs[j]
        for i in range(p):
            s = G[i] * u
            for q in range(p):
                s += F[i, q] * x[q]
            x_new[i] = s
        for i in range(p):
            x[i] = x_new[i]


def mptsc_closed_loop(tables: ControllerTables) -> tuple[np.ndarray, np.ndarray]:
    """One MPTSC closed loop over the sequence: (x (N+1, 4), u (N+1,)); u on the input grid."""
    _, _, F, G = plant_matrices()
    refs = reference_sequence()
    x = np.zeros((refs.size, 4))
    idx = np.zeros(refs.size, dtype=np.int64)
    _mptsc_loop(tables, F, G, refs, x, idx)
    return x, tables.inputs[idx]


@njit(cache=True)
def _batch_one(c, phi, gamma, n_points, factor, gamma_f, weights, r, zeta, reach, inputs,
               x_min, x_max, bounded, F, G, refs, x_out, idx_out):  # pragma: no cover - compiled
    n_p = n_points[c]
    tables = ControllerTables(
        np.ascontiguousarray(phi[c, :n_p]),
        np.ascontiguousarray(gamma[c, :n_p]),
        np.ascontiguousarray(factor[c]),
        np.ascontiguousarray(gamma_f[c, :n_p]),
        inputs,
        np.ascontiguousarray(weights[c, :n_p]),
        r[c],
        zeta[c],
        x_min,
        x_max,
        bounded,
        np.ascontiguousarray(reach[c, :n_p]),
    )
    _mptsc_loop(tables, F, G, refs, x_out[c], idx_out[c])


@njit(cache=True)
def _batch_serial(phi, gamma, n_points, factor, gamma_f, weights, r, zeta, reach, inputs,
                  x_min, x_max, bounded, F, G, refs, x_out, idx_out):  # pragma: no cover - compiled
    for c in range(n_points.shape[0]):
        _batch_one(c, phi, gamma, n_points, factor, gamma_f, weights, r, zeta, reach, inputs,
                   x_min, x_max, bounded, F, G, refs, x_out, idx_out)


@njit(cache=True, parallel=True)
def _batch_parallel(phi, gamma, n_points, factor, gamma_f, weights, r, zeta, reach, inputs,
                    x_min, x_max, bounded, F, G, refs, x_out, idx_out):  # pragma: no cover - compiled
    for c in prange(n_points.shape[0]):
        _batch_one(c, phi, gamma, n_points, factor, gamma_f, weights, r, zeta, reach, inputs,
                   x_min, x_max, bounded, F, G, refs, x_out, idx_out)


def stack_tables(tables: list[ControllerTables]) -> dict[str, np.ndarray]:
    """Stack per-candidate tables (same inputs and bounds) into zero-padded arrays:
    phi (n_c, n_max, p, p), gamma/gamma_f/reach (n_c, n_max, ·), weights (n_c, n_max),
    factor (n_c, m, p), n_points (n_c,) int64, r and zeta (n_c,)."""
    if not tables:
        raise ValueError("tables: need at least one candidate")
    first = tables[0]
    for t in tables[1:]:
        if not (np.array_equal(t.inputs, first.inputs) and np.array_equal(t.x_max, first.x_max)
                and np.array_equal(t.x_min, first.x_min) and t.factor.shape == first.factor.shape):
            raise ValueError("tables: candidates of one batch must share inputs, bounds and m")
    n_c = len(tables)
    n_max = max(t.gamma.shape[0] for t in tables)
    p = first.gamma.shape[1]
    m = first.factor.shape[0]
    out = {
        "phi": np.zeros((n_c, n_max, p, p)),
        "gamma": np.zeros((n_c, n_max, p)),
        "gamma_f": np.zeros((n_c, n_max, m)),
        "reach": np.zeros((n_c, n_max, p)),
        "weights": np.zeros((n_c, n_max)),
        "factor": np.zeros((n_c, m, p)),
        "n_points": np.zeros(n_c, dtype=np.int64),
        "r": np.zeros(n_c),
        "zeta": np.zeros(n_c),
    }
    for c, t in enumerate(tables):
        n_p = t.gamma.shape[0]
        for name in ("phi", "gamma", "gamma_f", "reach", "weights"):
            out[name][c, :n_p] = getattr(t, name)
        out["factor"][c] = t.factor
        out["n_points"][c] = n_p
        out["r"][c] = t.r
        out["zeta"][c] = t.zeta
    return out


def batch_closed_loops(
    tables: list[ControllerTables], parallel: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Closed loops of many candidates in one compiled call: (x (n_c, N+1, 4), idx (n_c, N+1)).

    ``idx`` indexes the shared input set. Each candidate's result equals
    :func:`mptsc_closed_loop` of its tables, whatever its position in the batch.
    """
    stacked = stack_tables(tables)
    _, _, F, G = plant_matrices()
    refs = reference_sequence()
    n_c = len(tables)
    x = np.zeros((n_c, refs.size, F.shape[0]))
    idx = np.zeros((n_c, refs.size), dtype=np.int64)
    first = tables[0]
    kernel = _batch_parallel if parallel else _batch_serial
    kernel(stacked["phi"], stacked["gamma"], stacked["n_points"], stacked["factor"],
           stacked["gamma_f"], stacked["weights"], stacked["r"], stacked["zeta"],
           stacked["reach"], first.inputs, first.x_min, first.x_max, first.bounded,
           F, G, refs, x, idx)
    return x, idx


def batch_fits(x1_lqr: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Fit (%) of each candidate's x1 (x of shape (n_c, N+1, p)) against ``x1_lqr`` (N+1,);
    −inf where a trajectory is not finite."""
    fits = np.full(x.shape[0], -np.inf)
    for c in range(x.shape[0]):
        if np.all(np.isfinite(x[c, :, 0])):
            fits[c] = fit_percent(x1_lqr, x[c, :, 0])
    return fits


# ------------------------------------------------------------------------------- gain match


def lqr_reference() -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(r_L, K (4,), x (N+1, 4), u (N+1,)) of the LQR whose max|u| over the sequence is 1000."""
    r_L, _ = bisect_r_lqr()
    A, B, _, _ = plant_matrices()
    K, _ = lqr_gain(A, B, np.array(Q_LQR), r_L)
    x, u = lqr_closed_loop(r_L)
    return r_L, K, x, u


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
    return MptscParams(q=tuple(float(v) for v in q), r=float(r), t_p=base.t_p,  # type: ignore[arg-type]
                       n_points=n_points, substeps=substeps, lam=lam, zeta=zeta)


# -------------------------------------------------------------------------------------- GA

#: GA search box: log10 q22, log10 q33, log10 q44, log10 r_M, log10 ζ, λ, n_p, substeps.
SEARCH_LOWER = np.array([-6.0, -10.0, -13.0, -15.0, -1.0, 0.2, 2.0, 1.0])
SEARCH_UPPER = np.array([0.0, -2.0, -4.0, -7.0, 4.0, 1.0, 12.0, 12.0])


def decode(v: np.ndarray, x_max: tuple[float, float, float, float] = (math.inf,) * 4) -> MptscParams:
    """GA genome (8,) -> parameters (Euler prediction of the plant's own model, t_p = n_p
    substeps ΔT_e); integers are rounded, everything is clipped to the search box."""
    g = np.clip(np.asarray(v, dtype=np.float64), SEARCH_LOWER, SEARCH_UPPER)
    n_p = int(round(g[6]))
    sub = int(round(g[7]))
    return MptscParams(q=(1.0, float(10.0 ** g[0]), float(10.0 ** g[1]), float(10.0 ** g[2])),
                       r=float(10.0 ** g[3]),
                       t_p=n_p * sub * DT, n_points=n_p, substeps=sub, zeta=float(10.0 ** g[4]),
                       lam=float(g[5]), x_max=x_max)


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
    (n, 8), in one compiled batch call; non-finite runs get fit −inf, violation +inf."""
    tables = [build_tables(decode(g, x_max), n_inputs) for g in genomes]
    x, _ = batch_closed_loops(tables, parallel=parallel)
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
         parallel: bool = True) -> TuneResult:
    """Maximize the fit with pymoo's differential evolution (DE/rand/1/bin), seeded and
    reproducible; with finite ``x_max`` the bounds are a constraint (closed-loop peak |x_i|)."""
    import time

    from pymoo.algorithms.soo.nonconvex.de import DE
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    if pop_size < 4 or n_gen < 1:
        raise ValueError("pop_size: must be >= 4 and n_gen >= 1")
    start = time.perf_counter()
    _, K, x_lqr, _ = lqr_reference()
    x1_lqr = np.ascontiguousarray(x_lqr[:, 0])
    constrained = any(math.isfinite(v) for v in x_max)
    count = [0]

    class _Problem(Problem):
        def __init__(self) -> None:
            super().__init__(n_var=SEARCH_LOWER.size, n_obj=1, n_ieq_constr=1 if constrained else 0,
                             xl=SEARCH_LOWER, xu=SEARCH_UPPER)

        def _evaluate(self, X, out, *args, **kwargs):  # noqa: N803 - pymoo's name
            fits, violation = evaluate_population(X, n_inputs, x1_lqr, x_max, parallel)
            count[0] += X.shape[0]
            out["F"] = np.where(np.isfinite(fits), -fits, 1e9)
            if constrained:
                out["G"] = np.minimum(violation, 1e9)

    rng = np.random.default_rng(seed)
    algorithm = DE(pop_size=pop_size, sampling=seed_genomes(K, rng, pop_size),
                   variant="DE/rand/1/bin", CR=0.7, F=0.5, dither="vector")
    result = minimize(_Problem(), algorithm, ("n_gen", n_gen), seed=seed, verbose=False)
    if result.X is None:
        raise RuntimeError("tune: no feasible candidate found")
    params = decode(np.asarray(result.X), x_max)
    fit = float(-np.asarray(result.F).reshape(-1)[0])
    return TuneResult(params, fit, count[0], time.perf_counter() - start)


# ------------------------------------------------------------------------ evaluation and files

#: CSV columns of a trajectory file.
CSV_COLUMNS = ("t", "x_ref", "x1_lqr", "u_lqr", "x1_mptsc", "u_mptsc", "x2_lqr", "x3_lqr",
               "x4_lqr", "x2_mptsc", "x3_mptsc", "x4_mptsc")


@dataclass
class Evaluation:
    """One evaluated MPTSC against the LQR: trajectories x (N+1, 4), u (N+1,), fit in %."""

    params: MptscParams
    n_inputs: int
    fit_pct: float
    r_L: float
    lqr_max_abs_u: float
    t: np.ndarray
    x_ref: np.ndarray
    x_lqr: np.ndarray
    u_lqr: np.ndarray
    x_mptsc: np.ndarray
    u_mptsc: np.ndarray
    inputs: np.ndarray

    def record(self, trajectory_file: str, scenario: str) -> dict[str, object]:
        """JSON-ready summary (fit, params, LQR figures, peak |x2|, |x3|, |u|, CSV path)."""
        return {
            "scenario": scenario,
            "n_inputs": self.n_inputs,
            "fit_pct": self.fit_pct,
            "params": self.params.to_dict(),
            "r_L": self.r_L,
            "lqr_max_abs_u": self.lqr_max_abs_u,
            "max_abs_u_mptsc": float(np.max(np.abs(self.u_mptsc))),
            "max_abs_x2": float(np.max(np.abs(self.x_mptsc[:, 1]))),
            "max_abs_x3": float(np.max(np.abs(self.x_mptsc[:, 2]))),
            "trajectory_file": trajectory_file,
        }


def evaluate(params: MptscParams, n_inputs: int,
             lqr: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None) -> Evaluation:
    """Run the LQR (or take ``lqr`` from :func:`lqr_reference`) and the MPTSC; fit eq. (13)."""
    r_L, _, x_lqr, u_lqr = lqr if lqr is not None else lqr_reference()
    tables = build_tables(params, n_inputs)
    x, u = mptsc_closed_loop(tables)
    return Evaluation(params, n_inputs, fit_percent(x_lqr[:, 0], x[:, 0]), r_L,
                      float(np.max(np.abs(u_lqr))), time_grid(), reference_sequence(),
                      x_lqr, u_lqr, x, u, tables.inputs)


def write_csv(evaluation: Evaluation, path: str) -> None:
    """Write the trajectories with the columns :data:`CSV_COLUMNS` (17 significant digits)."""
    e = evaluation
    data = np.column_stack([e.t, e.x_ref, e.x_lqr[:, 0], e.u_lqr, e.x_mptsc[:, 0], e.u_mptsc,
                            e.x_lqr[:, 1:], e.x_mptsc[:, 1:]])
    np.savetxt(path, data, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.17g")


def read_csv(path: str) -> dict[str, np.ndarray]:
    """Columns of a trajectory file by name, each of shape (N+1,)."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.asarray(data[name], dtype=np.float64) for name in data.dtype.names}


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        return "inf" if value == math.inf else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def params_toml(entries: list[dict[str, object]], command: str) -> str:
    """TOML text of tuned entries (each with scenario, n_inputs, fit_pct, params, ...)."""
    lines = [f"# Produced by: {command}", "# Fit figures are the tuner's; `mptsc paper --replay`"
             " recomputes them.", ""]
    for entry in entries:
        lines.append("[[run]]")
        for key in ("scenario", "n_inputs", "fit_pct", "r_L", "lqr_max_abs_u", "max_abs_x2",
                    "max_abs_x3"):
            lines.append(f"{key} = {_toml_value(entry[key])}")
        lines.append("[run.params]")
        params = dict(entry["params"])  # type: ignore[call-overload]
        params["x_max"] = [math.inf if v is None else v for v in params["x_max"]]
        for key, value in params.items():
            lines.append(f"{key} = {_toml_value(value)}")
        lines.append("")
    return "\n".join(lines)


def read_params_toml(path: str) -> list[dict[str, object]]:
    """Entries of a params file written by :func:`params_toml` (params as :class:`MptscParams`)."""
    import tomllib

    try:
        with open(path, "rb") as handle:
            data = tomllib.load(handle)
    except OSError as exc:
        raise ValueError(f"--replay: cannot read {path} ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"--replay: {path} is not valid TOML ({exc})") from None
    runs = data.get("run")
    if not isinstance(runs, list) or not runs:
        raise ValueError(f"--replay: {path} has no [[run]] entries")
    entries = []
    for run in runs:
        raw = dict(run.get("params", {}))
        raw["x_max"] = [None if v == math.inf else v for v in raw.get("x_max", [math.inf] * 4)]
        try:
            entry = {"scenario": str(run["scenario"]), "n_inputs": int(run["n_inputs"]),
                     "fit_pct": float(run["fit_pct"])}
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"--replay: {path}: a run lacks scenario, n_inputs or fit_pct") from None
        entry["params"] = MptscParams.from_dict(raw)
        entries.append(entry)
    return entries


# ---------------------------------------------------------------------------- the whole study

#: GA budgets (population, generations) of ``mptsc paper``: unconstrained and constrained.
BUDGET = {"unconstrained": (96, 300), "constrained": (64, 120)}
#: Number of inputs of the constrained scenario (as in Fig. 3).
CONSTRAINED_INPUTS = 71


@dataclass
class PaperStudy:
    """Everything ``mptsc paper`` produced: JSON records and the evaluations behind them."""

    records: list[dict[str, object]]
    evaluations: list[Evaluation]
    constrained: Evaluation
    tuned: bool


def run_paper(n_inputs: list[int], out_dir: str, replay: str | None = None, seed: int = 1,
              budget: dict[str, tuple[int, int]] | None = None) -> PaperStudy:
    """Tune (or replay from ``replay``, a params TOML) the MPTSC for each entry of ``n_inputs``
    and the constrained scenario, evaluate against the LQR and write one CSV per run to
    ``out_dir`` (created). Records carry ``shipped_fit_pct`` when replaying."""
    import os

    if not n_inputs or any(n < 2 for n in n_inputs):
        raise ValueError(f"--inputs: need integers >= 2, got {n_inputs}")
    budgets = dict(BUDGET if budget is None else budget)
    os.makedirs(out_dir, exist_ok=True)
    lqr = lqr_reference()
    shipped = read_params_toml(replay) if replay is not None else None

    def params_for(scenario: str, n: int, x_max: tuple[float, float, float, float]
                   ) -> tuple[MptscParams, float | None]:
        if shipped is None:
            pop, gen = budgets[scenario]
            return tune(n, seed=seed, pop_size=pop, n_gen=gen, x_max=x_max).params, None
        for entry in shipped:
            if entry["scenario"] == scenario and entry["n_inputs"] == n:
                return entry["params"], float(entry["fit_pct"])  # type: ignore[return-value]
        raise ValueError(f"--replay: {replay} has no {scenario} run with {n} inputs")

    records: list[dict[str, object]] = []
    evaluations: list[Evaluation] = []
    jobs = [("unconstrained", n, (math.inf,) * 4) for n in dict.fromkeys(n_inputs)]
    jobs.append(("constrained", CONSTRAINED_INPUTS, CONSTRAINED_X_MAX))
    for scenario, n, x_max in jobs:
        params, shipped_fit = params_for(scenario, n, x_max)  # type: ignore[arg-type]
        evaluation = evaluate(params, n, lqr)
        path = os.path.join(out_dir, f"trajectory_{scenario}_{n}.csv")
        write_csv(evaluation, path)
        record = evaluation.record(path, scenario)
        if shipped_fit is not None:
            record["shipped_fit_pct"] = shipped_fit
        records.append(record)
        evaluations.append(evaluation)
    return PaperStudy(records, evaluations[:-1], evaluations[-1], shipped is None)
