"""Argument checks shared by the controller modules: each raises ValueError naming the argument."""

from __future__ import annotations

import math

import numpy as np


def finite_array(name: str, value: object, shape: tuple[int | None, ...] | None = None) -> np.ndarray:
    """Return ``value`` as a float64 C-contiguous array, checking shape (None = any) and finiteness."""
    try:
        array = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: not a numeric array ({exc})") from None
    if shape is not None:
        if array.ndim != len(shape) or any(
            want is not None and have != want for have, want in zip(array.shape, shape, strict=True)
        ):
            want_text = "(" + ", ".join("?" if s is None else str(s) for s in shape) + ")"
            raise ValueError(f"{name}: expected shape {want_text}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: contains NaN or inf")
    return np.ascontiguousarray(array)


def finite_scalar(name: str, value: object) -> float:
    """Return ``value`` as a finite float."""
    try:
        number = float(value)  # type: ignore[arg-type]  # any object: float() raises TypeError for a non-number, caught below
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not a number ({value!r})") from None
    if not math.isfinite(number):
        raise ValueError(f"{name}: must be finite, got {number}")
    return number


def state_space(A: object, B: object) -> tuple[np.ndarray, np.ndarray]:
    """Check a single-input model: A of shape (p, p), B of shape (p,) or (p, 1); returns (A, b (p,))."""
    A_arr = finite_array("A", A)
    if A_arr.ndim != 2 or A_arr.shape[0] != A_arr.shape[1] or A_arr.shape[0] < 1:
        raise ValueError(f"A: expected a square (p, p) matrix, got shape {A_arr.shape}")
    p = A_arr.shape[0]
    B_arr = finite_array("B", B)
    if B_arr.shape not in ((p,), (p, 1)):
        raise ValueError(f"B: expected shape ({p},) or ({p}, 1) for a single input, got {B_arr.shape}")
    return A_arr, np.ascontiguousarray(B_arr.reshape(p))


def psd_weight(name: str, Q: object, p: int) -> np.ndarray:
    """Return a (p, p) symmetric PSD weight from a full matrix or a length-p diagonal."""
    Q_arr = finite_array(name, Q)
    if Q_arr.shape == (p,):
        if np.any(Q_arr < 0):
            raise ValueError(f"{name}: diagonal entries must be >= 0, got {Q_arr.tolist()}")
        return np.diag(Q_arr)
    if Q_arr.shape != (p, p):
        raise ValueError(f"{name}: expected shape ({p}, {p}) or ({p},), got {Q_arr.shape}")
    scale = max(1.0, float(np.max(np.abs(Q_arr))))
    if not np.allclose(Q_arr, Q_arr.T, rtol=1e-10, atol=1e-12 * scale):
        raise ValueError(f"{name}: must be symmetric")
    eig_min = float(np.min(np.linalg.eigvalsh(0.5 * (Q_arr + Q_arr.T))))
    if eig_min < -1e-10 * scale:
        raise ValueError(f"{name}: must be positive semi-definite (smallest eigenvalue {eig_min:.3g})")
    return 0.5 * (Q_arr + Q_arr.T)
