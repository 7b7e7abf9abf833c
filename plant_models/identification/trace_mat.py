"""Identification traces from MATLAB ``.mat`` files: v4/v5/v7 with :func:`scipy.io.loadmat`,
v7.3 (HDF5) with h5py (the ``mat73`` extra; without it such a file is refused, naming the version).

A signal (``--signals u=NAME,x1=NAME``) is a variable, or a field of a struct written as a dotted
path (``meas.x1``), in one of these layouts:

* a struct with a ``time`` field and the values in ``signals.values`` (Simulink's "Structure With
  Time" of a To Workspace block), ``values`` or ``data``;
* an (n, 2) matrix of ``[time, value]`` rows (or its transpose);
* a vector of values, whose time is the vector ``t`` (or ``time``) next to it: in the same struct,
  or at the top level.

Times in s. Different time bases per signal are resampled by :mod:`.trace_channels`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from plant_models.errors import PlantModelError
from plant_models.identification.trace_channels import Channel, Recording, channels_to_recording, parse_signals

__all__ = ["mat_version", "read_mat_trace"]

#: names of the shared time vector of plain value vectors, in the order looked for
TIME_NAMES = ("t", "time")
#: struct fields holding the values next to a ``time`` field
VALUE_FIELDS = ("signals.values", "values", "data")


def mat_version(path: str | Path) -> str:
    """``"4"``, ``"5"`` (v5, v6 and v7 files share it) or ``"7.3"`` (HDF5) of a .mat file.

    Raises:
        PlantModelError: not a MAT-file.
    """
    from scipy.io.matlab import matfile_version

    try:
        major, _ = matfile_version(str(path), appendmat=False)
    except (ValueError, TypeError, OSError) as exc:
        raise PlantModelError(f"{path}: not a MATLAB .mat file ({exc})") from None
    return {0: "4", 1: "5", 2: "7.3"}.get(major, str(major))


class _Hdf5Node:
    """A v7.3 file's group or dataset seen like loadmat's dicts and arrays: a group maps field names
    to nodes, a dataset is read as an array transposed back to MATLAB's (row, column) order."""

    def __init__(self, obj: Any) -> None:
        self.obj = obj

    def get(self, key: str) -> Any:
        if not hasattr(self.obj, "keys") or key not in self.obj:
            return None
        child = self.obj[key]
        return _Hdf5Node(child) if hasattr(child, "keys") else np.asarray(child[()]).T


def _lookup(root: Any, dotted: str) -> Any:
    node = root
    for part in dotted.split("."):
        node = node.get(part) if isinstance(node, (dict, _Hdf5Node)) else None
        if node is None:
            return None
    return node


def _vector(value: Any) -> np.ndarray | None:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    return arr.ravel() if arr.ndim <= 1 or min(arr.shape) == 1 else None


def _channel(root: Any, name: str, sig: str, path: Path) -> Channel:
    where = f"{path}: variable {name!r} ({sig})"
    node = _lookup(root, name)
    if node is None:
        top = sorted(root.keys()) if isinstance(root, dict) else sorted(root.obj.keys())
        raise PlantModelError(f"{path}: no variable {name!r} for {sig} (variables: {', '.join(top) or 'none'})")
    if isinstance(node, (dict, _Hdf5Node)):
        t = _vector(node.get("time"))
        values = next((v for v in (_vector(_lookup(node, f)) for f in VALUE_FIELDS) if v is not None), None)
        if t is None or values is None:
            raise PlantModelError(f"{where}: a struct needs a 'time' field and one of {', '.join(VALUE_FIELDS)}")
        return Channel(name, t, values)
    try:
        arr = np.asarray(node, dtype=float)
    except (TypeError, ValueError):
        raise PlantModelError(f"{where}: not numeric") from None
    if arr.ndim == 2 and 2 in arr.shape and min(arr.shape) == 2 and max(arr.shape) > 2:
        pairs = arr if arr.shape[1] == 2 else arr.T
        return Channel(name, pairs[:, 0], pairs[:, 1])
    values = _vector(arr)
    if values is None:
        raise PlantModelError(f"{where}: shape {arr.shape} is neither a vector nor [time, value] rows")
    parent = _lookup(root, name.rsplit(".", 1)[0]) if "." in name else root
    for scope in (parent, root):
        for t_name in TIME_NAMES:
            t = _vector(scope.get(t_name)) if isinstance(scope, (dict, _Hdf5Node)) else None
            if t is not None and t.size == values.size:
                return Channel(name, t, values)
    raise PlantModelError(f"{where}: a value vector needs a time vector {' or '.join(TIME_NAMES)} of "
                          f"{values.size} samples next to it")


def read_mat_trace(path: str | Path, signals: str | Mapping[str, str] | None = None,
                   raster_s: float | None = None) -> Recording:
    """The ``u`` and ``x1`` signals of a MATLAB .mat file on one raster (layouts: module doc).

    Parameters
    ----------
    path: the ``.mat`` file.
    signals: variable names (dotted for struct fields), ``"u=NAME,x1=NAME"`` or a mapping
        (default: variables ``u``, ``x1``).
    raster_s: the raster [s] (default: ``x1``'s own).

    Raises:
        PlantModelError: missing file, not a MAT-file, a v7.3 file without h5py (naming the
            version), a missing variable, NaN gaps, a time base that is not increasing (one line
            naming the file and the variable).
    """
    names = parse_signals(signals)
    p = Path(path)
    if not p.is_file():
        raise PlantModelError(f"{p}: no such file")
    version = mat_version(p)
    if version == "7.3":
        try:
            import h5py  # optional: only v7.3 files need it
        except ImportError:
            raise PlantModelError(f"{p}: a MATLAB v7.3 (HDF5) MAT-file needs h5py: pip install 'mptsc[mat73]' "
                                  f"(or save it with save(..., '-v7'))") from None
        with h5py.File(p, "r") as fh:
            node = _Hdf5Node(fh)
            channels = {sig: _channel(node, name, sig, p) for sig, name in names.items()}
    else:
        from scipy.io import loadmat

        try:
            data = loadmat(p, simplify_cells=True)
        except (ValueError, TypeError, NotImplementedError) as exc:
            raise PlantModelError(f"{p}: MATLAB v{version} file scipy cannot read ({exc})") from None
        root = {k: v for k, v in data.items() if not k.startswith("__")}
        channels = {sig: _channel(root, name, sig, p) for sig, name in names.items()}
    return channels_to_recording(channels, p, raster_s)
