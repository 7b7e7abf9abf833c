"""Input-rate form: the paper's "virtual integrator" (section IV).

The plant ``dx/dt = A x + b u`` is augmented with its input as a state, ``z = [x..., u]``, and
driven by the rate ``v = du/dt``. The controller then discretizes v (e.g. in %/s), ``r``
penalizes v, and a bound on u becomes a state constraint on the last entry of z. The caller
integrates ``u += v ΔT`` and clips it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mptsc.checks import finite_scalar, state_space


@dataclass(frozen=True)
class InputRateModel:
    """Augmented model ``dz/dt = A z + B v`` with ``z = [x (p), u]`` (x1 stays at index 0).

    Attributes: A (p+1, p+1), B (p+1,), plant_A (p, p), plant_B (p,).
    """

    A: np.ndarray
    B: np.ndarray
    plant_A: np.ndarray
    plant_B: np.ndarray

    @property
    def n_plant_states(self) -> int:
        """Number of plant states p (the augmented model has p + 1)."""
        return self.plant_A.shape[0]

    def equilibrium(self, x_ref: float) -> np.ndarray:
        """The plant equilibrium ``[x (p), u]`` with ``x[0] = x_ref``, shape (p + 1,).

        Solves ``A x + b u = 0`` with ``x1 = x_ref``; raises ValueError if the model has no
        such equilibrium.
        """
        ref = finite_scalar("x_ref", x_ref)
        p = self.n_plant_states
        system = np.zeros((p + 1, p + 1))
        system[:p, :p] = self.plant_A
        system[:p, p] = self.plant_B
        system[p, 0] = 1.0
        rhs = np.zeros(p + 1)
        rhs[p] = ref
        solution, *_ = np.linalg.lstsq(system, rhs, rcond=None)
        residual = np.linalg.norm(system @ solution - rhs)
        if residual > 1e-9 * max(1.0, abs(ref)) * np.linalg.norm(system) * max(1.0, np.linalg.norm(solution)):
            raise ValueError(f"x_ref: the model has no equilibrium with x1 = {ref}")
        return solution

    def target(self, x_ref: float) -> np.ndarray:
        """Target state ``x_f`` for the controller: the equilibrium for ``x_ref``, shape (p + 1,)."""
        return self.equilibrium(x_ref)

    def steady_input_gain(self) -> float:
        """Steady-state input per unit x1 (u_ss / x_ref), for compiled loops that form x_f."""
        return float(self.equilibrium(1.0)[-1])

    def state_bounds(
        self, u_min: float, u_max: float, x_min: object = None, x_max: object = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Augmented box bounds (p + 1,) from plant-state bounds (p,) (default unbounded) and
        the input range [u_min, u_max], which becomes a bound on the last state."""
        p = self.n_plant_states
        lo = np.full(p, -np.inf) if x_min is None else np.asarray(x_min, dtype=float).reshape(p)
        hi = np.full(p, np.inf) if x_max is None else np.asarray(x_max, dtype=float).reshape(p)
        umin = finite_scalar("u_min", u_min)
        umax = finite_scalar("u_max", u_max)
        if umin >= umax:
            raise ValueError(f"u_min: must be < u_max, got {umin} >= {umax}")
        return np.append(lo, umin), np.append(hi, umax)


def input_rate_form(A: object, B: object) -> InputRateModel:
    """Augment ``dx/dt = A x + B u`` (A (p, p), B (p,) or (p, 1)) with the input as a state."""
    plant_A, plant_b = state_space(A, B)
    p = plant_A.shape[0]
    aug_A = np.zeros((p + 1, p + 1))
    aug_A[:p, :p] = plant_A
    aug_A[:p, p] = plant_b
    aug_B = np.zeros(p + 1)
    aug_B[p] = 1.0
    return InputRateModel(A=aug_A, B=aug_B, plant_A=plant_A, plant_B=plant_b)
