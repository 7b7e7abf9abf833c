"""MPTSC of the paper benchmark: its parameters, controller tables and closed loops.

:class:`MptscParams` are the free parameters, :func:`build_tables` turns them into controller
tables, :func:`mptsc_closed_loop` runs one compiled closed loop over the reference sequence of
:mod:`tuning.paper.plant`, and :func:`batch_closed_loops` runs many candidates in one compiled
batch kernel (each result equals its single loop).

Input set: the paper's ``n_inputs`` equidistant values in [−1000, 1000], or (``input_set =
"adaptive"``, :mod:`mptsc.adaptive_inputs`) ``n_inputs − n_fine`` equidistant values plus
``n_fine`` values spaced ``fine_step`` around the previous input u_{k−1} (0 at the start),
within the bounds; placed anew before every choice, exact costs and constraints as for a fixed
set. ``n_inputs`` is the number of candidates per step either way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple, cast

import numpy as np
from numba import njit, prange

from mptsc.adaptive_inputs import (
    FIXED_SET,
    adaptive_inputs,
    adaptive_pattern,
    fill_adaptive_inputs,
)
from mptsc.fit import fit_percent
from mptsc.inputs import equidistant_inputs
from mptsc.kernel import ControllerTables, assemble_tables, new_workspace, select_index
from mptsc.prediction import prediction_matrices
from tuning.paper.plant import U_MAX, plant_matrices, reference_sequence

PaperPrediction = Literal["euler", "exact"]
PaperInputSet = Literal["equidistant", "adaptive"]

# --------------------------------------------------------------------------------- MPTSC tables


@dataclass(frozen=True)
class MptscParams:
    """Free parameters of the MPTSC in the benchmark.

    q: diag Q_M (4 entries, >= 0); r: r_M (>= 0); t_p: horizon in s; n_points: cost points n_p;
    substeps: Euler steps per cost point (``"euler"`` only; Euler step t_p / (n_p substeps) s,
    t_p = n_p substeps ΔT_e gives the plant's own model); zeta, lam: crossing factor ζ and
    decay λ; prediction: ``"euler"`` or ``"exact"`` (matrix exponential at t_l = l t_p / n_p);
    input_set: ``"equidistant"`` (the paper's) or ``"adaptive"`` with ``n_fine`` fine values
    (odd, <= n_inputs − 2) spaced ``fine_step`` (input units) around the previous input.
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
    input_set: PaperInputSet = "equidistant"
    n_fine: int = 1
    fine_step: float = 1.0

    def to_dict(self) -> dict[str, object]:
        """Plain values (TOML/JSON friendly; unbounded x_max entries as None); n_fine and
        fine_step only for the adaptive set."""
        adaptive = ({"n_fine": int(self.n_fine), "fine_step": float(self.fine_step)}
                    if self.input_set == "adaptive" else {})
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
            "input_set": self.input_set,
            **adaptive,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MptscParams:
        """Inverse of :meth:`to_dict`; raises ValueError on a missing or malformed entry."""
        # the casts claim no more than check() below verifies (four entries, known names)
        try:
            q = tuple(float(v) for v in data["q"])
            raw_max = data.get("x_max", [None] * 4)
            x_max = tuple(math.inf if v is None else float(v) for v in raw_max)
            params = cls(
                q=cast("tuple[float, float, float, float]", q),
                r=float(data["r"]),
                t_p=float(data["t_p"]),
                n_points=int(data["n_points"]),
                substeps=int(data.get("substeps", 1)),
                zeta=float(data.get("zeta", 1.0)),
                lam=float(data.get("lam", 1.0)),
                prediction=cast("PaperPrediction", str(data.get("prediction", "euler"))),
                x_max=cast("tuple[float, float, float, float]", x_max),
                input_set=cast("PaperInputSet", str(data.get("input_set", "equidistant"))),
                n_fine=int(data.get("n_fine", 1)),
                fine_step=float(data.get("fine_step", 1.0)),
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
        if self.input_set not in ("equidistant", "adaptive"):
            raise ValueError(f"input_set: expected 'equidistant' or 'adaptive', got {self.input_set!r}")
        if self.n_fine < 1 or self.n_fine % 2 == 0:
            raise ValueError(f"n_fine: must be odd and >= 1, got {self.n_fine}")
        if not (math.isfinite(self.fine_step) and self.fine_step > 0.0):
            raise ValueError(f"fine_step: must be finite and > 0, got {self.fine_step}")


def input_pattern(params: MptscParams, n_inputs: int) -> np.ndarray:
    """The packed adaptive pattern (5,) of :func:`mptsc.adaptive_inputs.adaptive_pattern` for
    ``params`` with ``n_inputs`` candidates, or zeros (5,) for the fixed equidistant set.

    Raises:
        ValueError: ``n_fine`` > n_inputs − 2.
    """
    if params.input_set == "equidistant":
        return FIXED_SET.copy()
    return adaptive_pattern(-U_MAX, U_MAX, n_inputs, params.n_fine, params.fine_step)


def build_tables(params: MptscParams, n_inputs: int) -> ControllerTables:
    """The controller tables of ``params`` with ``n_inputs`` equidistant inputs in [−1000, 1000].

    Same contents as :class:`mptsc.TrajectorySetController` builds (its cost, eq. (8) with ζ, λ),
    with the Euler prediction optionally sub-stepped: point l is Euler step l·substeps.
    The factor keeps one row per diagonal entry (zero rows for zero weights), shape (4, 4).
    An adaptive set's ``inputs`` are its set at rest (placed at u = 0); the loops re-place them.
    """
    params.check()
    A, B, _, _ = plant_matrices()
    if params.input_set == "adaptive":
        inputs = adaptive_inputs(input_pattern(params, n_inputs), 0.0, n_inputs)
    else:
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
def _mptsc_loop(tables, pattern, F, G, refs, x_out, u_out, idx_out):  # pragma: no cover - compiled
    """MPTSC on the Euler plant from x0 = 0: fills x_out (N+1, p), u_out (N+1,) and idx_out
    (N+1,) int64 (index into that step's set). ``pattern[0] > 0``: the adaptive set, written
    into ``tables.inputs`` at the previous input before every choice."""
    p = F.shape[0]
    n = refs.shape[0] - 1
    work = new_workspace(tables)
    x = np.zeros(p)
    x_new = np.zeros(p)
    x_f = np.zeros(p)
    adaptive = pattern[0] > 0.0
    u_prev = 0.0
    for k in range(n + 1):
        for i in range(p):
            x_out[k, i] = x[i]
        x_f[0] = refs[k]
        if adaptive:
            fill_adaptive_inputs(tables.inputs, pattern, u_prev)
        j = select_index(tables, x, x_f, work)
        idx_out[k] = j
        u = tables.inputs[j]
        u_out[k] = u
        u_prev = u
        if k == n:
            break
        for i in range(p):
            s = G[i] * u
            for q in range(p):
                s += F[i, q] * x[q]
            x_new[i] = s
        for i in range(p):
            x[i] = x_new[i]


def mptsc_closed_loop(tables: ControllerTables, pattern: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """One MPTSC closed loop over the sequence: (x (N+1, 4), u (N+1,)); u from the input set
    (fixed, or adaptive with ``pattern`` of :func:`input_pattern`; ``tables`` stays unchanged)."""
    _, _, F, G = plant_matrices()
    refs = reference_sequence()
    x = np.zeros((refs.size, 4))
    u = np.zeros(refs.size)
    idx = np.zeros(refs.size, dtype=np.int64)
    pattern = FIXED_SET.copy() if pattern is None else np.asarray(pattern, dtype=np.float64)
    own = tables._replace(inputs=tables.inputs.copy()) if pattern[0] > 0 else tables
    _mptsc_loop(own, pattern, F, G, refs, x, u, idx)
    return x, u


class PaddedTables(NamedTuple):
    """The tables of n_c candidates zero-padded to one prediction length (:func:`stack_tables`),
    with the bounds they share: phi (n_c, n_max, p, p), gamma, gamma_f, reach (n_c, n_max, ·),
    weights (n_c, n_max), factor (n_c, m, p), n_points (n_c,) int64, r, zeta (n_c,), inputs
    (n_c, n_u), patterns (n_c, 5), x_min, x_max (p,), bounded (n_b,) int64."""

    phi: np.ndarray
    gamma: np.ndarray
    n_points: np.ndarray
    factor: np.ndarray
    gamma_f: np.ndarray
    weights: np.ndarray
    r: np.ndarray
    zeta: np.ndarray
    reach: np.ndarray
    inputs: np.ndarray
    patterns: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray
    bounded: np.ndarray


@njit(cache=True)
def _batch_one(c, padded, F, G, refs, x_out, u_out, idx_out):  # pragma: no cover - compiled
    n_p = padded.n_points[c]
    tables = ControllerTables(
        np.ascontiguousarray(padded.phi[c, :n_p]),
        np.ascontiguousarray(padded.gamma[c, :n_p]),
        np.ascontiguousarray(padded.factor[c]),
        np.ascontiguousarray(padded.gamma_f[c, :n_p]),
        padded.inputs[c],
        np.ascontiguousarray(padded.weights[c, :n_p]),
        padded.r[c],
        padded.zeta[c],
        padded.x_min,
        padded.x_max,
        padded.bounded,
        np.ascontiguousarray(padded.reach[c, :n_p]),
    )
    _mptsc_loop(tables, padded.patterns[c], F, G, refs, x_out[c], u_out[c], idx_out[c])


@njit(cache=True)
def _batch_serial(padded, F, G, refs, x_out, u_out, idx_out):  # pragma: no cover - compiled
    for c in range(padded.n_points.shape[0]):
        _batch_one(c, padded, F, G, refs, x_out, u_out, idx_out)


@njit(cache=True, parallel=True)
def _batch_parallel(padded, F, G, refs, x_out, u_out, idx_out):  # pragma: no cover - compiled
    for c in prange(padded.n_points.shape[0]):
        _batch_one(c, padded, F, G, refs, x_out, u_out, idx_out)


def stack_tables(tables: list[ControllerTables], patterns: list[np.ndarray] | None = None
                 ) -> dict[str, np.ndarray]:
    """Stack per-candidate tables (same inputs and bounds; with ``patterns``, adaptive sets of
    one size whose patterns may differ) into zero-padded arrays:
    phi (n_c, n_max, p, p), gamma/gamma_f/reach (n_c, n_max, ·), weights (n_c, n_max),
    factor (n_c, m, p), n_points (n_c,) int64, r and zeta (n_c,), inputs (n_c, n_u) (each
    candidate's own copy) and patterns (n_c, 4) (zeros: fixed set)."""
    if not tables:
        raise ValueError("tables: need at least one candidate")
    if patterns is not None and len(patterns) != len(tables):
        raise ValueError("patterns: need one per candidate")
    first = tables[0]
    adaptive = patterns is not None and any(np.asarray(pt)[0] > 0 for pt in patterns)
    for t in tables[1:]:
        same_inputs = (t.inputs.shape == first.inputs.shape if adaptive
                       else np.array_equal(t.inputs, first.inputs))
        if not (same_inputs and np.array_equal(t.x_max, first.x_max)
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
        "inputs": np.array([t.inputs for t in tables], dtype=np.float64),
        "patterns": (np.zeros((n_c, 4)) if patterns is None
                     else np.array([np.asarray(pt, dtype=np.float64) for pt in patterns])),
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
    tables: list[ControllerTables], parallel: bool = True, patterns: list[np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Closed loops of many candidates in one compiled call: (x (n_c, N+1, 4), u (n_c, N+1)).

    ``patterns`` (one (5,) per candidate, :func:`input_pattern`; None: fixed sets) select
    adaptive input sets. Each candidate's result equals :func:`mptsc_closed_loop` of its
    tables (and pattern), whatever its position in the batch.
    """
    stacked = stack_tables(tables, patterns)
    _, _, F, G = plant_matrices()
    refs = reference_sequence()
    n_c = len(tables)
    x = np.zeros((n_c, refs.size, F.shape[0]))
    u = np.zeros((n_c, refs.size))
    idx = np.zeros((n_c, refs.size), dtype=np.int64)
    first = tables[0]
    kernel = _batch_parallel if parallel else _batch_serial
    padded = PaddedTables(stacked["phi"], stacked["gamma"], stacked["n_points"], stacked["factor"],
                          stacked["gamma_f"], stacked["weights"], stacked["r"], stacked["zeta"], stacked["reach"],
                          stacked["inputs"], stacked["patterns"], first.x_min, first.x_max, first.bounded)
    kernel(padded, F, G, refs, x, u, idx)
    return x, u


def batch_fits(x1_lqr: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Fit (%) of each candidate's x1 (x of shape (n_c, N+1, p)) against ``x1_lqr`` (N+1,);
    −inf where a trajectory is not finite."""
    fits = np.full(x.shape[0], -np.inf)
    for c in range(x.shape[0]):
        if np.all(np.isfinite(x[c, :, 0])):
            fits[c] = fit_percent(x1_lqr, x[c, :, 0])
    return fits
