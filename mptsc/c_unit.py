"""The shared C controller unit and the C text of its data.

The unit (``mptsc/c/mptsc_ctrl.h``, ``mptsc/c/mptsc_ctrl.c``, package data) is the one C
definition of the shipped controller: the trajectory-set step and one loop sample around it,
with caller-owned state, dimensions by macros and its precision by two typedefs (the header
says which). The C bench (``hil/firmware``) compiles it; ``mptsc export --format c-header``
pastes it (:func:`amalgamation`) between the dimensions and the tables. Its NumPy mirror is
:mod:`mptsc.c_mirror`.

This module writes what the unit reads, from the core's own objects: the loop constants
(:class:`mptsc.loop.LoopConstants`, every field by name: a field the C struct lacks does not
compile), the shared candidate set and box, a local model's tables
(:class:`mptsc.kernel.ControllerTables`) as an initializer or in the flat layout of
``mptsc_tables_load`` (:func:`pack_tables`). Every number is a C99 hexadecimal literal: exact
in double; rounded once to float32 (``single``) for a float32 build.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt

from mptsc.kernel import ControllerTables
from mptsc.loop import LoopConstants

__all__ = ["UNIT_DIR", "UNIT_FILES", "amalgamation", "c_literal", "c_values", "dimension_macros",
           "loop_initializer", "pack_tables", "set_initializer", "tables_initializer"]

#: where the unit's sources are (installed with the package)
UNIT_DIR = Path(__file__).resolve().parent / "c"
#: the unit's files, header first
UNIT_FILES = ("mptsc_ctrl.h", "mptsc_ctrl.c")
#: the tables in mptsc_tables_load's flat layout, in order (then r, zeta)
TABLE_ORDER = ("phi", "gamma", "factor", "gamma_f", "weights", "reach")


def c_literal(value: float, single: bool = False) -> str:
    """*value* as an exact C99 literal: hexadecimal (``0x1.8p+1``; ``single``: rounded to
    float32 first, with the ``f`` suffix), ``HUGE_VAL``/``HUGE_VALF`` for ±inf.

    Raises:
        ValueError: NaN (no table of the controller may hold one).
    """
    v = float(np.float32(value)) if single else float(value)
    if math.isnan(v):
        raise ValueError("C literal: NaN in the controller's data")
    if math.isinf(v):
        huge = "HUGE_VALF" if single else "HUGE_VAL"
        return huge if v > 0 else f"-{huge}"
    return v.hex() + ("f" if single else "")


def c_values(values: npt.ArrayLike, single: bool = False) -> str:
    """An array as a nested C initializer (a scalar as its literal)."""
    a = np.asarray(values, dtype=float)
    if a.ndim == 0:
        return c_literal(float(a), single)
    return "{" + ", ".join(c_values(row, single) for row in a) + "}"


def loop_initializer(const: LoopConstants, single: bool = False) -> str:
    """The initializer of a ``mptsc_loop_t`` from *const*, every field by name (arrays
    nested, the flags 0/1; an empty ``thresholds`` - one model - as one unused 0, since C has
    no empty arrays)."""
    items = []
    for name in LoopConstants._fields:
        value = getattr(const, name)
        if isinstance(value, bool | np.bool_):
            text = str(int(bool(value)))
        else:
            array = np.asarray(value, dtype=float)
            if name == "thresholds" and array.size == 0:
                array = np.zeros(1)
            text = c_values(array, single)
        items.append(f".{name} = {text}")
    return "{" + ", ".join(items) + "}"


def set_initializer(inputs: np.ndarray, x_min: np.ndarray, x_max: np.ndarray, single: bool = False) -> str:
    """The initializer of a ``mptsc_set_t``: the candidates at rest (n_u,) and the controller
    state box (pc,) (±inf where unbounded)."""
    return (f"{{.inputs = {c_values(inputs, single)}, .x_min = {c_values(x_min, single)}, "
            f".x_max = {c_values(x_max, single)}}}")


def tables_initializer(tables: ControllerTables, single: bool = False) -> str:
    """The initializer of a ``mptsc_tables_t`` from one local model's tables (its inputs,
    bounds and ``bounded`` are the shared set's: :func:`set_initializer`)."""
    items = [f".{name} = {c_values(getattr(tables, name), single)}" for name in TABLE_ORDER]
    items += [f".r = {c_literal(tables.r, single)}", f".zeta = {c_literal(tables.zeta, single)}"]
    return "{" + ", ".join(items) + "}"


def pack_tables(tables: ControllerTables) -> np.ndarray:
    """*tables* as the doubles ``mptsc_tables_load`` reads (``MPTSC_TABLES_DOUBLES`` of them):
    phi, gamma, factor, gamma_f, weights, reach row-major in that order, then r, zeta."""
    parts = [np.asarray(getattr(tables, name), dtype=np.float64).ravel() for name in TABLE_ORDER]
    parts.append(np.array([tables.r, tables.zeta], dtype=np.float64))
    return np.ascontiguousarray(np.concatenate(parts))


def dimension_macros(const: LoopConstants, tables: ControllerTables) -> dict[str, int]:
    """The unit's dimensions (``MPTSC_*``) of a controller: controller and observer states,
    points, candidates, weighted rows, local models."""
    return {"MPTSC_PC": int(const.target.shape[1]), "MPTSC_PO": int(const.obs_phi.shape[0]),
            "MPTSC_NP": int(tables.gamma.shape[0]), "MPTSC_NU": int(tables.inputs.shape[0]),
            "MPTSC_M": int(tables.factor.shape[0]), "MPTSC_N_MODELS": int(const.target.shape[0])}


def amalgamation() -> str:
    """The unit's header and source as one text to paste after its configuration macros (the
    source's include of the header is guarded, so it is skipped there)."""
    parts = []
    for name in UNIT_FILES:
        text = (UNIT_DIR / name).read_text(encoding="utf-8")
        parts.append(f"/* ---- {name} (mptsc/c/{name}, verbatim) */\n{text}")
    return "\n".join(parts)
