"""The discrete input set of the trajectory-set controller (the paper's eq. (3))."""

from __future__ import annotations

import numpy as np

from mptsc.checks import finite_array, finite_scalar


def equidistant_inputs(u_min: float, u_max: float, n_u: int) -> np.ndarray:
    """Return ``{u_min, u_min + Δu, ..., u_max}`` with ``n_u`` values, shape (n_u,).

    ``u_min`` and ``u_max`` are in the input's unit; both ends are always members.
    """
    lo = finite_scalar("u_min", u_min)
    hi = finite_scalar("u_max", u_max)
    if lo >= hi:
        raise ValueError(f"u_min: must be < u_max, got u_min={lo}, u_max={hi}")
    if isinstance(n_u, bool) or not isinstance(n_u, (int, np.integer)) or n_u < 2:
        raise ValueError(f"n_u: must be an integer >= 2, got {n_u!r}")
    return np.linspace(lo, hi, int(n_u))


def check_input_set(inputs: object) -> np.ndarray:
    """Validate an explicit input set: finite, 1-D, at least one value, strictly increasing."""
    values = finite_array("inputs", inputs)
    if values.ndim != 1 or values.size < 1:
        raise ValueError(f"inputs: expected a non-empty 1-D array, got shape {values.shape}")
    if values.size > 1 and np.any(np.diff(values) <= 0):
        raise ValueError("inputs: must be sorted in strictly increasing order")
    return values
