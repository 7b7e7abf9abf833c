"""A plain NumPy reference of the controller contract, kept in the tests on purpose."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def reference_tables(A, B, t_p, n_points, mode, ramp_points=0):
    """(Φ_l, Γ_l) at t_l = l t_p / n_points; with ``ramp_points`` = j > 0 the input acts over
    [0, t_j] only: Γ_l = ∫ over [t_l − t_j, t_l] of e^{Aσ} B dσ for l > j."""
    p = A.shape[0]
    dt = t_p / n_points
    phis, gammas = [], []

    def held(t):
        M = np.zeros((p + 1, p + 1))
        M[:p, :p] = A
        M[:p, p] = B
        return expm(M * t)

    for point in range(1, n_points + 1):
        if mode == "exact":
            E = held(dt * point)
            phis.append(E[:p, :p])
            gammas.append(E[:p, p] - (held(dt * (point - ramp_points))[:p, p] if 0 < ramp_points < point else 0.0))
        else:
            F = np.eye(p) + A * dt
            phis.append(np.linalg.matrix_power(F, point))
            acting = range(point) if ramp_points == 0 else range(point - min(point, ramp_points), point)
            gammas.append(sum((np.linalg.matrix_power(F, m) @ B * dt for m in acting), np.zeros(p)))
    return np.array(phis), np.array(gammas)


def reference_costs(A, B, inputs, x, x_f, *, t_p, n_points, Q, r, zeta, lam, x_min, x_max, mode,
                    ramp_points=0):
    """(J (n_u,), violation (n_u,)) exactly as the contract defines them."""
    phi, gamma = reference_tables(A, B, t_p, n_points, mode, ramp_points)
    Q = np.diag(Q) if np.ndim(Q) == 1 else np.asarray(Q)
    dt = t_p / n_points
    J = np.zeros(len(inputs))
    V = np.zeros(len(inputs))
    for j, u in enumerate(inputs):
        for point in range(n_points):
            xh = phi[point] @ x + gamma[point] * u
            e = xh - x_f
            w = zeta if (xh[0] - x_f[0]) * (x[0] - x_f[0]) < 0 else 1.0
            J[j] += dt * lam ** (point + 1) * (w * e @ Q @ e + r * u * u)
            if not np.all(np.isfinite(xh)):
                V[j] = np.inf
            else:
                V[j] += np.sum(np.maximum(0, np.maximum(xh - x_max, x_min - xh)))
    return J, V


def reference_choice(J, V):
    feasible = (V == 0) & np.isfinite(J)
    if feasible.any():
        masked = np.where(feasible, J, np.inf)
        return int(np.argmin(masked))
    order = sorted(range(len(J)), key=lambda j: (V[j], J[j] if np.isfinite(J[j]) else np.inf, j))
    return order[0]
