"""The model predictive trajectory set controller (MPTSC) with its argument checks."""

from __future__ import annotations

import numpy as np

from mptsc.checks import finite_scalar, psd_weight, state_space
from mptsc.inputs import check_input_set
from mptsc.kernel import (
    assemble_tables,
    checked_feasible_costs,
    checked_select_index,
    entry_point,
    make_workspace,
)
from mptsc.prediction import PredictionMode, prediction_matrices


def weight_factor(Q: np.ndarray) -> np.ndarray:
    """Return F (m, p) with ``Fᵀ F = Q`` for a symmetric PSD (p, p) ``Q``; m = rank(Q).

    A diagonal Q gives rows ``sqrt(q_ii) e_i`` for its non-zero entries (exact); a full Q its
    scaled eigenvectors, dropping eigenvalues below 1e-14 of the largest.
    """
    p = Q.shape[0]
    if np.count_nonzero(Q - np.diag(np.diag(Q))) == 0:
        diag = np.diag(Q)
        rows = [np.sqrt(diag[i]) * np.eye(p)[i] for i in range(p) if diag[i] > 0.0]
        return np.ascontiguousarray(np.array(rows).reshape(len(rows), p))
    values, vectors = np.linalg.eigh(Q)
    keep = values > 1e-14 * max(float(values.max()), 0.0)
    return np.ascontiguousarray((vectors[:, keep] * np.sqrt(values[keep])).T)


def _bounds(name: str, value: object, p: int, fill: float) -> np.ndarray:
    if value is None:
        return np.full(p, fill)
    try:
        given = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not a numeric array") from None
    array = given.reshape(-1)
    if array.shape != (p,):
        raise ValueError(f"{name}: expected shape ({p},), got {given.shape}")
    if np.any(np.isnan(array)):
        raise ValueError(f"{name}: contains NaN (use ±inf for an unbounded state)")
    return array


class TrajectorySetController:
    """MPTSC for ``dx/dt = A x + B u`` (single input): at each step, predict one trajectory per
    input of the set (held constant over the horizon), score it, apply the cheapest.

    Args:
        A: (p, p) continuous-time system matrix (time in s).
        B: (p,) or (p, 1) input vector.
        inputs: (n_u,) strictly increasing candidate inputs (see :func:`mptsc.equidistant_inputs`).
        t_p: prediction horizon in s (> 0); points at ``t_l = l t_p / n_points``, l = 1..n_points.
        n_points: number of prediction points n_p (>= 1).
        Q: (p, p) PSD state-error weight or its length-p diagonal.
        r: input weight (>= 0).
        zeta: factor on the state-error term of points whose x1 has crossed x_ref (>= 0).
        lam: decay λ > 0; point l is weighted λ^l.
        x_min, x_max: (p,) state box bounds at every prediction point (±inf = unbounded).
        prediction: ``"exact"`` (matrix exponential) or ``"euler"`` (explicit Euler, Δt_J steps).
    """

    def __init__(
        self,
        A: object,
        B: object,
        inputs: object,
        *,
        t_p: float,
        n_points: int,
        Q: object,
        r: float = 0.0,
        zeta: float = 1.0,
        lam: float = 1.0,
        x_min: object = None,
        x_max: object = None,
        prediction: PredictionMode = "exact",
    ) -> None:
        A_arr, b = state_space(A, B)
        p = A_arr.shape[0]
        input_set = check_input_set(inputs)
        horizon = finite_scalar("t_p", t_p)
        if horizon <= 0.0:
            raise ValueError(f"t_p: must be > 0, got {horizon}")
        if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 1:
            raise ValueError(f"n_points: must be an integer >= 1, got {n_points!r}")
        weight = psd_weight("Q", Q, p)
        r_val = finite_scalar("r", r)
        if r_val < 0.0:
            raise ValueError(f"r: must be >= 0, got {r_val}")
        zeta_val = finite_scalar("zeta", zeta)
        if zeta_val < 0.0:
            raise ValueError(f"zeta: must be >= 0, got {zeta_val}")
        lam_val = finite_scalar("lam", lam)
        if lam_val <= 0.0:
            raise ValueError(f"lam: must be > 0, got {lam_val}")
        lower = _bounds("x_min", x_min, p, -np.inf)
        upper = _bounds("x_max", x_max, p, np.inf)
        if np.any(lower > upper):
            raise ValueError("x_min: must be <= x_max in every entry")
        if prediction not in ("exact", "euler"):
            raise ValueError(f"prediction: expected 'exact' or 'euler', got {prediction!r}")

        phi, gamma = prediction_matrices(A_arr, b, horizon, int(n_points), prediction)
        self.A = A_arr
        self.B = b
        self.Q = weight
        self.t_p = horizon
        self.n_points = int(n_points)
        self.prediction = prediction
        self.tables = assemble_tables(
            phi, gamma, weight_factor(weight), input_set, dt_j=horizon / n_points, lam=lam_val,
            r=r_val, zeta=zeta_val, x_min=lower, x_max=upper,
        )
        self._work = make_workspace(self.tables)
        self._shape = (p,)
        probe = np.zeros(p)
        self._select = entry_point(checked_select_index, self.tables, probe, probe, self._work)
        self._costs = entry_point(
            checked_feasible_costs, self.tables, probe, probe, self._work, np.empty(input_set.size)
        )

    @property
    def inputs(self) -> np.ndarray:
        """The candidate input set, shape (n_u,)."""
        return self.tables.inputs

    @property
    def n_states(self) -> int:
        """Number of model states p."""
        return self.A.shape[0]

    def _state(self, name: str, value: object) -> np.ndarray:
        if (
            type(value) is np.ndarray
            and value.shape == self._shape
            and value.dtype == np.float64
            and value.flags.c_contiguous
        ):
            return value
        array = np.ascontiguousarray(value, dtype=np.float64)
        if array.shape != self._shape:
            raise ValueError(f"{name}: expected shape {self._shape}, got {array.shape}")
        return array

    def _not_finite(self, x: np.ndarray, x_f: np.ndarray) -> ValueError:
        name = "x" if not np.isfinite(x).all() else "x_f"
        return ValueError(f"{name}: contains NaN or inf")

    def step_index(self, x: object, x_f: object) -> int:
        """Index into :attr:`inputs` of the input chosen at state ``x`` (p,) for target ``x_f`` (p,)."""
        x_arr = self._state("x", x)
        xf_arr = self._state("x_f", x_f)
        index = self._select(self.tables, x_arr, xf_arr, self._work)
        if index < 0:
            raise self._not_finite(x_arr, xf_arr)
        return index

    def step(self, x: object, x_f: object) -> float:
        """The chosen input (the input's unit) at state ``x`` (p,) for target state ``x_f`` (p,)."""
        return float(self.tables.inputs[self.step_index(x, x_f)])

    def costs(self, x: object, x_f: object) -> np.ndarray:
        """J of every candidate, shape (n_u,), +inf where the candidate is infeasible."""
        x_arr = self._state("x", x)
        xf_arr = self._state("x_f", x_f)
        out = np.empty(self.tables.inputs.size)
        if not self._costs(self.tables, x_arr, xf_arr, self._work, out):
            raise self._not_finite(x_arr, xf_arr)
        return out
