"""The QP of a conventional linear MPC (the peer a user would otherwise pick), built once.

``min Σ_{k=1..N} (x_k − x_f)ᵀ Q (x_k − x_f) + r u_{k−1}²`` over the discrete model
``x_{k+1} = Φ x_k + Γ u_k``, subject to ``u_min <= u_k <= u_max`` and, optionally, the state box
``x_min <= x_k <= x_max`` (k = 1..N) held hard or softened by non-negative slacks ``s_k`` (one per
bounded state and step, cost ``ρ₁ Σ s + ρ₂ Σ s²``).

Two formulations of the same QP (``min ½ vᵀ P v + qᵀ v`` s.t. ``l <= A v <= u``):

- ``condensed``: the inputs (and slacks) are the decision variables, the states are eliminated
  (``X = S_x x + S_u U``); P is dense (N × N), the state box is a dense block of A.
- ``sparse``: states, inputs (and slacks) are decision variables with the dynamics as equality
  rows; P and A are banded.

:class:`MpcProblem` states the problem (checked once, then frozen); :class:`MpcQp` builds P and A
once and updates q, l and u for each state and target (:meth:`MpcQp.update`). The decision
variables of the inputs are scaled, ``v = u / max(|u_min|, |u_max|)``: the same QP, far better
conditioned for an ADMM solver when ``|u| ~ 1e3`` and the state errors ``~ 1``. Pure NumPy: a
solver is the caller's (the OSQP peer of ``mptsc benchmark controller`` is
:class:`tuning.benchmark.osqp_peer.OsqpMpc`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from mptsc.checks import psd_weight

__all__ = ["SLACK_LINEAR", "SLACK_QUADRATIC", "Formulation", "MpcBounds", "MpcProblem", "MpcQp", "SlackPenalty",
           "StateConstraints"]

Formulation = Literal["condensed", "sparse"]
StateConstraints = Literal["input", "state_hard", "state_soft"]

#: Default slack penalties of ``state_soft``: linear ρ₁ (exact penalty) and quadratic ρ₂.
SLACK_LINEAR = 1e3
SLACK_QUADRATIC = 1e3


class MpcBounds(NamedTuple):
    """Input bounds ``u_min < u_max`` (finite) and the state box ``x_min``, ``x_max`` ((p,), ±inf
    or None where unbounded; used by the ``state_*`` constraints only)."""

    u_min: float
    u_max: float
    x_min: object = None
    x_max: object = None


class SlackPenalty(NamedTuple):
    """ρ₁ (linear, >= 0) and ρ₂ (quadratic, > 0) of the slacks of ``state_soft``."""

    linear: float = SLACK_LINEAR
    quadratic: float = SLACK_QUADRATIC


def _check_bounds(name: str, value: object, p: int, fill: float) -> np.ndarray:
    if value is None:
        return np.full(p, fill)
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (p,) or np.any(np.isnan(arr)):
        raise ValueError(f"{name}: expected {p} numbers (±inf for unbounded), got {value!r}")
    return arr.copy()


@dataclass(frozen=True, eq=False)
class MpcProblem:
    """One linear MPC problem: phi (p, p), gamma (p,) the discrete model at the sample time;
    horizon N steps; Q (p,) or (p, p) state weight; r > 0 input weight; the bounds; formulation
    ``"condensed"`` or ``"sparse"``; constraints ``"input"``, ``"state_hard"`` or
    ``"state_soft"``; the slack penalty of the soft box. Checked on construction; the arrays are
    kept as float64 copies (``weight`` the (p, p) matrix, ``x_min``/``x_max`` (p,) with ±inf)."""

    phi: np.ndarray
    gamma: np.ndarray
    horizon: int
    Q: object
    r: float
    bounds: MpcBounds
    formulation: Formulation = "condensed"
    constraints: StateConstraints = "input"
    slack: SlackPenalty = field(default_factory=SlackPenalty)
    weight: np.ndarray = field(init=False, repr=False)
    x_min: np.ndarray = field(init=False, repr=False)
    x_max: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        phi = np.array(self.phi, dtype=np.float64)
        p = phi.shape[0] if phi.ndim else 0
        if phi.shape != (p, p):
            raise ValueError(f"phi: expected a square matrix, got shape {phi.shape}")
        gamma = np.array(self.gamma, dtype=np.float64).reshape(-1)
        if gamma.shape != (p,):
            raise ValueError(f"gamma: expected {p} numbers, got shape {gamma.shape}")
        horizon = self.horizon
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon: must be an integer >= 1, got {horizon!r}")
        if self.formulation not in ("condensed", "sparse"):
            raise ValueError(f"formulation: expected 'condensed' or 'sparse', got {self.formulation!r}")
        if self.constraints not in ("input", "state_hard", "state_soft"):
            raise ValueError(
                f"constraints: expected 'input', 'state_hard' or 'state_soft', got {self.constraints!r}"
            )
        r = float(self.r)
        if not (r > 0.0 and np.isfinite(r)):
            raise ValueError(f"r: must be finite and > 0, got {self.r}")
        b = MpcBounds(*self.bounds)
        u_min, u_max = float(b.u_min), float(b.u_max)
        if not (np.isfinite(u_min) and np.isfinite(u_max) and u_min < u_max):
            raise ValueError(f"u_min, u_max: need finite u_min < u_max, got {b.u_min}, {b.u_max}")
        slack = SlackPenalty(*self.slack)
        if not (slack.linear >= 0.0 and slack.quadratic > 0.0):
            raise ValueError("slack_linear must be >= 0 and slack_quadratic > 0")
        lower = _check_bounds("x_min", b.x_min, p, -np.inf)
        upper = _check_bounds("x_max", b.x_max, p, np.inf)
        if np.any(lower > upper):
            raise ValueError("x_min: must be <= x_max in every entry")
        for name, value in (("phi", phi), ("gamma", gamma), ("horizon", int(horizon)), ("r", r),
                            ("bounds", MpcBounds(u_min, u_max, lower, upper)), ("slack", slack),
                            ("weight", psd_weight("Q", self.Q, p)), ("x_min", lower), ("x_max", upper)):
            object.__setattr__(self, name, value)


class MpcQp:
    """The QP of *problem* (see the module doc): P and A built once; :meth:`update` sets q, l and
    u for a state and a target; :meth:`inputs`, :meth:`slacks` and :meth:`first_input` read a
    solution vector."""

    def __init__(self, problem: MpcProblem) -> None:
        self.problem = problem
        Phi, weight = problem.phi, problem.weight
        p = Phi.shape[0]
        N = problem.horizon
        lower, upper = problem.x_min, problem.x_max
        bounded = (
            np.flatnonzero(np.isfinite(lower) | np.isfinite(upper))
            if problem.constraints != "input"
            else np.zeros(0, dtype=np.int64)
        )
        nb = bounded.size
        soft = problem.constraints == "state_soft" and nb > 0
        ns = N * nb if soft else 0
        self.horizon = N
        self.formulation = problem.formulation
        self._p = p
        self._bounded = bounded
        self._lower = lower[bounded]
        self._upper = upper[bounded]
        self._n_slack = ns

        u_min, u_max = problem.bounds.u_min, problem.bounds.u_max
        scale = max(abs(u_min), abs(u_max))
        self.scale = scale
        Gam = problem.gamma * scale
        r = problem.r * scale * scale
        v_min, v_max = u_min / scale, u_max / scale
        C = np.eye(p)[bounded]  # (nb, p)
        if problem.formulation == "condensed":
            powers = [np.linalg.matrix_power(Phi, k) for k in range(N + 1)]
            Sx = np.vstack(powers[1:])  # (N p, p)
            Su = np.zeros((N * p, N))
            for k in range(N):
                for j in range(k + 1):
                    Su[k * p : (k + 1) * p, j] = powers[k - j] @ Gam
            Qbar = np.kron(np.eye(N), weight)
            H = 2.0 * (Su.T @ Qbar @ Su + r * np.eye(N))
            self._G = 2.0 * Su.T @ Qbar  # q_u = G (Sx x − X_f)
            self._Sx = Sx
            n_var = N + ns
            P = np.zeros((n_var, n_var))
            P[:N, :N] = H
            blocks = [np.hstack([np.eye(N), np.zeros((N, ns))])]
            lo = [np.full(N, v_min)]
            hi = [np.full(N, v_max)]
            if nb:
                Cbar = np.kron(np.eye(N), C)  # (N nb, N p)
                self._CSx = Cbar @ Sx  # (N nb, p)
                CSu = Cbar @ Su
                if soft:
                    # C x_k + s_k >= x_min, C x_k − s_k <= x_max, s_k >= 0
                    eye = np.eye(ns)
                    blocks += [np.hstack([CSu, eye]), np.hstack([CSu, -eye]),
                               np.hstack([np.zeros((ns, N)), eye])]
                else:
                    blocks.append(CSu)
            self._u_slice = slice(0, N)
            self._s_slice = slice(N, N + ns)
        else:
            nx = N * p
            n_var = nx + N + ns
            P = np.zeros((n_var, n_var))
            P[:nx, :nx] = 2.0 * np.kron(np.eye(N), weight)
            P[nx : nx + N, nx : nx + N] = 2.0 * r * np.eye(N)
            # dynamics: x_1 − Γ u_0 = Φ x_0; x_{k+1} − Φ x_k − Γ u_k = 0
            dyn = np.zeros((nx, n_var))
            for k in range(N):
                dyn[k * p : (k + 1) * p, k * p : (k + 1) * p] = np.eye(p)
                if k > 0:
                    dyn[k * p : (k + 1) * p, (k - 1) * p : k * p] = -Phi
                dyn[k * p : (k + 1) * p, nx + k] = -Gam
            inputs = np.zeros((N, n_var))
            inputs[:, nx : nx + N] = np.eye(N)
            blocks = [dyn, inputs]
            lo = [np.zeros(nx), np.full(N, v_min)]
            hi = [np.zeros(nx), np.full(N, v_max)]
            if nb:
                Cx = np.zeros((N * nb, n_var))
                Cx[:, :nx] = np.kron(np.eye(N), C)
                if soft:
                    eye = np.zeros((ns, n_var))
                    eye[:, nx + N :] = np.eye(ns)
                    blocks += [Cx + eye, Cx - eye, eye]
                else:
                    blocks.append(Cx)
            self._u_slice = slice(nx, nx + N)
            self._s_slice = slice(nx + N, nx + N + ns)
            self._qx = -2.0 * weight  # q_x,k = −2 Q x_f
        if nb:
            lo_box = np.tile(self._lower, N)
            hi_box = np.tile(self._upper, N)
            if soft:
                lo += [lo_box, np.full(ns, -np.inf), np.zeros(ns)]
                hi += [np.full(ns, np.inf), hi_box, np.full(ns, np.inf)]
            else:
                lo.append(lo_box)
                hi.append(hi_box)
        if soft:
            P[self._s_slice, self._s_slice] += 2.0 * problem.slack.quadratic * np.eye(ns)
        self._n_var = n_var
        self._A = np.vstack(blocks)
        self._l = np.concatenate(lo)
        self._u = np.concatenate(hi)
        self._P = P
        self._q = np.zeros(n_var)
        self._q[self._s_slice] = problem.slack.linear

    @property
    def n_variables(self) -> int:
        """Number of decision variables of the QP."""
        return self._n_var

    @property
    def n_constraints(self) -> int:
        """Number of constraint rows of the QP."""
        return self._A.shape[0]

    @property
    def P(self) -> np.ndarray:
        """The cost matrix (n, n), full symmetric (a solver may want its upper triangle)."""
        return self._P

    @property
    def A(self) -> np.ndarray:
        """The constraint matrix (m, n)."""
        return self._A

    def qp_data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Copies of (P (n, n) full symmetric, q (n,), A (m, n), l (m,), u (m,)) of the last update."""
        return self._P.copy(), self._q.copy(), self._A.copy(), self._l.copy(), self._u.copy()

    def update(self, x: np.ndarray, x_f: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Set q, l and u for state ``x`` (p,) and target ``x_f`` (p,); returns them (the QP's own
        arrays, valid until the next update; l and u hold ±inf where unbounded)."""
        x = np.asarray(x, dtype=np.float64)
        x_f = np.asarray(x_f, dtype=np.float64)
        N = self.horizon
        if self.formulation == "condensed":
            self._q[:N] = self._G @ (self._Sx @ x - np.tile(x_f, N))
            if self._bounded.size:
                offset = self._CSx @ x
                nb_rows = N * self._bounded.size
                lo_box = np.tile(self._lower, N) - offset
                hi_box = np.tile(self._upper, N) - offset
                if self._n_slack:
                    self._l[N : N + nb_rows] = lo_box
                    self._u[N + nb_rows : N + 2 * nb_rows] = hi_box
                else:
                    self._l[N : N + nb_rows] = lo_box
                    self._u[N : N + nb_rows] = hi_box
        else:
            p = self._p
            self._q[: N * p] = np.tile(self._qx @ x_f, N)
            first = self.problem.phi @ x
            self._l[:p] = first
            self._u[:p] = first
        return self._q, self._l, self._u

    def inputs(self, solution: np.ndarray) -> np.ndarray:
        """The input sequence u_0..u_{N−1} (N,) of a solution vector."""
        return solution[self._u_slice] * self.scale

    def slacks(self, solution: np.ndarray) -> np.ndarray:
        """The slacks (N, n_bounded) inside a solution vector (empty unless ``state_soft``)."""
        return solution[self._s_slice].reshape(self.horizon, -1) if self._n_slack else np.zeros(
            (self.horizon, 0)
        )

    def first_input(self, solution: np.ndarray) -> float:
        """The first input of a solution vector, clipped to the input bounds; NaN if it is not finite."""
        u0 = float(solution[self._u_slice.start]) * self.scale
        if not np.isfinite(u0):
            return float("nan")
        return min(max(u0, self.problem.bounds.u_min), self.problem.bounds.u_max)
