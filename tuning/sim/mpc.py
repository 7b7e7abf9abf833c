"""The linear MPC of ``controller.kind = "mpc"``: its decision variables and one candidate's QPs.

Decision variables (:data:`MPC_PARAMETERS`, natural units): ``q11``, ``q22`` the position and
velocity weights (entries 0 and 1 of Q; the other entries are ``controller.q_diag``'s),
``r_move`` the weight of the move (the input rate in %/s in the input-rate form, the input in %
in the direct form), ``horizon`` the prediction horizon in samples and ``n_blocks`` the number of
move blocks (:func:`mptsc.condensed_mpc.block_lengths`). The two integers are searched as
continuous variables and decoded by rounding half to even (:func:`mpc_shape`): the same stored
value gives the same QP on every replay. ``n_blocks`` is clipped to the horizon.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np

from mptsc.condensed_mpc import CondensedQp, SoftBox, block_lengths, condense
from mptsc.discretize import zoh

__all__ = ["MPC_PARAMETERS", "MpcSetup", "candidate_qps", "mpc_shape"]

#: the MPC's decision variables, in decision-vector order
MPC_PARAMETERS: tuple[str, ...] = ("q11", "q22", "r_move", "horizon", "n_blocks")


class MpcSetup(Protocol):
    """What the MPC's QPs take from the loop's set-up (:class:`tuning.sim.closed_loop.LoopSetup`):
    the local models' continuous (A (pc, pc), B (pc,)), the sample time dt [s], the fixed Q
    diagonal (pc,), the move bounds, the state box (pc,) and the soft-box option."""

    @property
    def ctrl_models(self) -> Sequence[tuple[np.ndarray, np.ndarray]]: ...
    @property
    def dt(self) -> float: ...
    @property
    def q_diag(self) -> np.ndarray: ...
    @property
    def move_bounds(self) -> tuple[float, float]: ...
    @property
    def x_min(self) -> np.ndarray: ...
    @property
    def x_max(self) -> np.ndarray: ...
    @property
    def mpc_soft(self) -> SoftBox | None: ...


def mpc_shape(params: Mapping[str, float]) -> tuple[int, int]:
    """(horizon, n_blocks) [samples, blocks] decoded from a candidate's continuous values
    (Python's ``round``; n_blocks within 1 .. horizon).

    Raises:
        ValueError: a non-finite value or a horizon below 1 sample.
    """
    h, b = float(params["horizon"]), float(params["n_blocks"])
    if not (np.isfinite(h) and np.isfinite(b)):
        raise ValueError("params.horizon, params.n_blocks: must be finite")
    horizon = int(round(h))
    if horizon < 1:
        raise ValueError(f"params.horizon: must round to >= 1 sample, got {h}")
    return horizon, min(max(int(round(b)), 1), horizon)


def candidate_qps(setup: MpcSetup, params: Mapping[str, float]) -> list[CondensedQp]:
    """The condensed QP of each local model (M,) of *setup* for one candidate's *params* (module
    doc), discretised by zero-order hold at the loop's sample time, with the setup's move bounds,
    state box and soft-box option.

    Raises:
        ValueError: parameters the MPC cannot use (named), e.g. no DARE solution.
    """
    horizon, n_blocks = mpc_shape(params)
    q = np.array(setup.q_diag, dtype=np.float64)
    q[0] = float(params["q11"])
    q[1] = float(params["q22"])
    blocks = block_lengths(horizon, n_blocks)
    out = []
    for A, B in setup.ctrl_models:
        Phi, Gam = zoh(A, B, setup.dt)
        out.append(condense(Phi, Gam, q, float(params["r_move"]), blocks, setup.move_bounds, setup.x_min,
                            setup.x_max, setup.mpc_soft))
    return out
