"""The simulated valve for L independent lanes at once (candidates run in lockstep).

:func:`valve_step_lanes` is :func:`plant_models.valve.valve_step` for ``L`` valves in one call.
The bookkeeping (delay, safe-state latch, sensor, noise) runs lane by lane with the very
functions of :mod:`plant_models.valve`; the RK4 substeps, the bulk of a sample's work, run in
one loop whose innermost index is the lane (structure of arrays, ``z`` of shape
``(N_ODE, L)``), so LLVM vectorises them across lanes.

Bit identity with the single-valve step: both run :func:`plant_models.valve._rk4_substep` (and
its right-hand side ``_rhs``), inlined at numba's IR level (a call would keep the loop from
vectorising), here with numpy's error model (no division checks; the divisions of ``_rhs`` are
guarded or by validated non-zero parameters).
No fastmath and no reassociation: every lane performs the same IEEE operations in the same
order as :func:`valve_step` (vector ``vdivpd``/``vsqrtpd`` round like their scalar forms; ``exp``
stays libm's, called per lane), so each lane's trace is bit for bit that of one valve.
Lanes are independent: a lane whose state is not finite only produces non-finite numbers of
its own.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import numpy as np
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple

from plant_models.valve import _applied_input, _end_sample, _reciprocals, _rk4_substep
from plant_models.valve_params import N_ODE, N_PARAMS, P_DT, P_SUBSTEPS, S_SAFE

__all__ = ["valve_step_lanes", "valve_lane_workspace"]

# the intrinsic itself, as jitted code calls it (numba's stub types the raw (typingctx, array, length) -> Never)
_fixed_tuple = cast("Callable[[np.ndarray, int], tuple[float, ...]]", to_fixed_tuple)


@njit(cache=True, error_model="numpy")
def _rk4_lanes(params, z, u, safe, n_sub, h):  # pragma: no cover - compiled
    """``n_sub`` RK4 steps of ``h`` s on every lane of z (N_ODE, L) in place; u, safe (L,):
    :func:`plant_models.valve._rk4_substep` per lane, lane innermost. The parameters go in as
    a tuple, so their loads leave the lane loop."""
    p = _fixed_tuple(params, N_PARAMS)
    n_l = z.shape[1]
    inv = _reciprocals(p)
    r0, r1, r2, r3, r4, r5, r6 = z[0], z[1], z[2], z[3], z[4], z[5], z[6]
    for _ in range(n_sub):
        for k in range(n_l):
            r0[k], r1[k], r2[k], r3[k], r4[k], r5[k], r6[k] = _rk4_substep(
                p, r0[k], r1[k], r2[k], r3[k], r4[k], r5[k], r6[k], u[k], safe[k] != 0.0, inv, h,
            )


@njit(cache=True)
def valve_lane_workspace(n_lanes: int) -> np.ndarray:  # pragma: no cover - compiled
    """Scratch of :func:`valve_step_lanes` for ``n_lanes`` lanes: float64 ``(N_ODE + 2, L)``."""
    return np.zeros((N_ODE + 2, n_lanes))


@njit(cache=True)
def valve_step_lanes(params: np.ndarray, states: np.ndarray, u_percent: np.ndarray,
                     y: np.ndarray, work: np.ndarray) -> None:  # pragma: no cover - compiled
    """Advance every lane's valve by one controller sample, as :func:`valve_step` does one.

    Parameters
    ----------
    params:
        float64 ``(N_PARAMS,)``, shared by all lanes (one scenario's valve).
    states:
        float64 ``(L, N_STATE)``, one :func:`valve_initial_state` per lane; modified in place.
    u_percent:
        float64 ``(L,)``, each lane's controller output [%] (clipped; non-finite latches that
        lane's safe state).
    y:
        float64 ``(L,)``, out: each lane's measured position [% stroke].
    work:
        float64 ``(N_ODE + 2, L)`` from :func:`valve_lane_workspace`.
    """
    n_l = states.shape[0]
    u_app = work[N_ODE]
    safe = work[N_ODE + 1]
    for c in range(n_l):
        st = states[c]
        u_app[c] = _applied_input(params, st, u_percent[c])
        safe[c] = st[S_SAFE]
        for j in range(N_ODE):
            work[j, c] = st[j]
    n_sub = int(params[P_SUBSTEPS])
    _rk4_lanes(params, work[:N_ODE], u_app, safe, n_sub, params[P_DT] / n_sub)
    for c in range(n_l):
        st = states[c]
        for j in range(N_ODE):
            st[j] = work[j, c]
        y[c] = _end_sample(params, st)
