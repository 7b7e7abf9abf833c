"""MATLAB ``.mat`` files (v5, read by MATLAB and Octave, :func:`scipy.io.loadmat`): names valid in
MATLAB, a ``units`` field, struct arrays.

Names (:func:`matlab_name`): MATLAB variable and field names start with a letter, hold only
letters, digits and underscores, and have at most 63 characters (``namelengthmax``). An id is
mapped by this rule: every other character becomes ``_``; a name that does not start with a
letter gets the prefix ``x``; the result is cut to 63 characters; among several names
(:func:`matlab_names`) a name already taken gets ``_2``, ``_3`` ... (cut to stay within 63).
So ``g0-i8`` becomes ``g0_i8`` and ``0.5`` becomes ``x0_5``; the writers keep the original id
beside it as a string.

Units: every file written by :func:`save_mat` has a struct ``units`` with one text field per
variable that has a unit (``units.t = 's'``), or for a struct variable a struct of its fields'
units (``units.models.Ts = 's'``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["NAME_MAX", "matlab_name", "matlab_names", "save_mat", "struct_array"]

#: MATLAB's namelengthmax
NAME_MAX = 63
_INVALID = re.compile(r"[^A-Za-z0-9_]")


def matlab_name(text: str) -> str:
    """*text* as a valid MATLAB name by the rule of the module doc (``g0-i8`` -> ``g0_i8``)."""
    name = _INVALID.sub("_", str(text))
    if not name or not name[0].isascii() or not name[0].isalpha():
        name = "x" + name
    return name[:NAME_MAX]


def matlab_names(texts: Iterable[str]) -> list[str]:
    """Distinct valid MATLAB names of *texts*, in order (a taken name gets ``_2``, ``_3`` ...)."""
    out: list[str] = []
    taken: set[str] = set()
    for text in texts:
        base = matlab_name(text)
        name, k = base, 1
        while name in taken:
            k += 1
            suffix = f"_{k}"
            name = base[: NAME_MAX - len(suffix)] + suffix
        taken.add(name)
        out.append(name)
    return out


def struct_array(records: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """A 1 x n MATLAB struct array of *records* (dicts with the same keys, valid MATLAB names)."""
    if not records:
        return np.empty((1, 0), dtype=[("empty", object)])
    keys = list(records[0])
    for rec in records:
        if list(rec) != keys:
            raise ValueError(f"struct_array: every record needs the fields {keys}, got {list(rec)}")
    arr = np.empty((1, len(records)), dtype=[(k, object) for k in keys])
    for i, rec in enumerate(records):
        for k in keys:
            arr[0, i][k] = rec[k]
    return arr


def save_mat(path: str | Path, variables: Mapping[str, Any],
             units: Mapping[str, str | Mapping[str, str]] | None = None) -> Path:
    """Write *variables* (valid MATLAB names; arrays, numbers, strings, dicts as structs, struct
    arrays of :func:`struct_array`) and the struct ``units`` (variable -> unit text, or for a
    struct variable field -> unit text; only variables in *variables*) as a v5 .mat file
    (compressed; parent folders created); returns the path.

    Raises:
        ValueError: a name that is not a valid MATLAB name, ``units`` among the variables, a
            unit for a variable not written.
    """
    bad = [k for k in variables if matlab_name(k) != k]
    if bad:
        raise ValueError(f".mat variables need valid MATLAB names, got {bad}")
    if "units" in variables:
        raise ValueError(".mat: 'units' is the units struct, not a variable name")
    units = dict(units or {})
    unknown = [k for k in units if k not in variables]
    if unknown:
        raise ValueError(f".mat units for variables not written: {unknown}")
    from scipy.io import savemat

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    savemat(p, {**variables, "units": units}, do_compression=True, oned_as="column")
    return p
