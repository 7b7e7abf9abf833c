"""A Simulink-ready C API over the exported header: ``PREFIX_init(&s)`` / ``PREFIX_update(&s, x1, x_ref)``.

``mptsc export PARAMS --format c-header --simulink`` writes, beside the header (:func:`mptsc.export.c_header`,
which pastes the shared C unit ``mptsc/c/mptsc_ctrl.h``, ``mptsc/c/mptsc_ctrl.c``), three files named after the prefix:

* ``PREFIX_simulink.h`` - includes the header and declares the state and the functions:
  ``PREFIX_state_t`` (``loop``: the unit's ``mptsc_loop_state_t`` - observer estimate ``xhat``,
  the controller's input ``u``, the previous choice ``v_prev``, the adaptive set's placement
  ``inputs``, the step's candidates and moved bounds ``cand``, the scheduled model ``model`` and
  the chosen ``index``; ``ready``: 1 after a successful init), ``int PREFIX_init(PREFIX_state_t *s)``
  and ``float PREFIX_update(PREFIX_state_t *s, float x1, float x_ref)``, and the same two over a
  block of ``PREFIX_STATE_WORDS`` floats (``PREFIX_init_words`` / ``PREFIX_update_words``: what a
  Simulink block's work vector holds);
* ``PREFIX_simulink.c`` - their definitions, each one call of the header's entry points: init is
  ``PREFIX_begin(&s->loop, x_op, u_op)`` (at rest at the operating point of the loop constants,
  ``PREFIX_loop.x_op`` held by ``PREFIX_loop.u_op``), update is ``PREFIX_sample(&s->loop, x1, x_ref)``;
  no controller code of their own, no static state: every instance is its struct;
* ``PREFIX_simulink.m`` - the Legacy Code Tool definition that builds the S-function ``PREFIX_sfun``
  (inputs x1 [%], x_ref [%], output u [%], all single; sample time the loop's dt; the state in the
  block's work vector, so each block instance is its own controller) and its block. The C Caller
  block has no persistent state, so it cannot hold the controller's (docs/front.md).

The words form exists because Simulink's work vectors are arrays of a numeric type: a bus typed
work vector would need ``Simulink.importExternalCTypes``, which does not import the
multi-dimensional arrays of the step's scratch. :func:`state_words` counts the 32-bit words of
``PREFIX_state_t`` from the unit's struct declarations; the header holds a compile-time check
that they suffice.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from mptsc.c_unit import UNIT_DIR, dimension_macros
from mptsc.kernel import ControllerTables
from mptsc.loop import LoopConstants

__all__ = ["SIMULINK_NAMES", "SimulinkFiles", "check_simulink_prefix", "simulink_files", "state_words"]

#: the names the Simulink API adds (PREFIX_NAME), beside the header's own
SIMULINK_NAMES = ("init", "update", "init_words", "update_words", "state_t", "state", "sfun", "simulink")
#: MATLAB's namelengthmax: the longest script or S-function name
MATLAB_NAME_MAX = 63
#: the unit's scalar types: one 32-bit word each in the export's float32 build
_WORD_TYPES = ("mptsc_lreal_t", "mptsc_real_t", "int")


@dataclass(frozen=True)
class SimulinkFiles:
    """The three files of the Simulink API (texts; names relative to the header's folder).

    Attributes:
        header_name, source_name, script_name: ``PREFIX_simulink.h``, ``.c``, ``.m``.
        header, source, script: their texts.
        words: ``PREFIX_STATE_WORDS``, the 32-bit words of one ``PREFIX_state_t``.
    """

    header_name: str
    source_name: str
    script_name: str
    header: str
    source: str
    script: str
    words: int

    def items(self) -> tuple[tuple[str, str], ...]:
        """(file name, text) of each file, header first."""
        return ((self.header_name, self.header), (self.source_name, self.source), (self.script_name, self.script))


def check_simulink_prefix(prefix: str) -> None:
    """Refuse a prefix the Simulink API cannot carry: MATLAB names (script, S-function) start
    with a letter and have at most 63 characters; its names must not be the unit's.

    Raises:
        ValueError: naming ``--prefix``.
    """
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", prefix):
        raise ValueError(f"--prefix: {prefix!r} is not a MATLAB name (a letter, then letters, digits, _), "
                         "which --simulink needs for the script and the S-function")
    longest = max((f"{prefix}_{name}" for name in SIMULINK_NAMES), key=len)
    if len(longest) > MATLAB_NAME_MAX:
        raise ValueError(f"--prefix: {longest!r} is longer than MATLAB's {MATLAB_NAME_MAX} characters")
    unit = "\n".join((UNIT_DIR / name).read_text(encoding="utf-8") for name in ("mptsc_ctrl.h", "mptsc_ctrl.c"))
    taken = [f"{prefix}_{name}" for name in SIMULINK_NAMES if re.search(rf"\b{prefix}_{name}\b", unit)]
    if taken:
        raise ValueError(f"--prefix: {prefix!r} gives {', '.join(taken)}, a name of the C controller unit")


def _struct_members() -> dict[str, list[tuple[str, list[str]]]]:
    """The unit header's structs: name -> [(member type, [dimension expressions])]."""
    text = (UNIT_DIR / "mptsc_ctrl.h").read_text(encoding="utf-8")
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    structs: dict[str, list[tuple[str, list[str]]]] = {}
    for body, name in re.findall(r"typedef struct \w+\s*\{(.*?)\}\s*(\w+)\s*;", text, flags=re.S):
        members: list[tuple[str, list[str]]] = []
        for decl in (d.strip() for d in body.split(";") if d.strip()):
            ctype, rest = decl.split(None, 1)
            for declarator in rest.split(","):
                members.append((ctype, re.findall(r"\[([^\]]+)\]", declarator)))
        structs[name] = members
    return structs


def state_words(dims: dict[str, int], struct: str = "mptsc_loop_state_t") -> int:
    """32-bit words of the unit's *struct* with the dimensions *dims* (``MPTSC_*``; ``MPTSC_N_THRESH``
    derived) in the export's float32 build, where every scalar member is one word, so there is no padding.

    Raises:
        ValueError: a member of a type or dimension this count does not know.
    """
    sizes = dict(dims)
    sizes.setdefault("MPTSC_N_THRESH", max(dims["MPTSC_N_MODELS"] - 1, 1))
    structs = _struct_members()

    def words(name: str) -> int:
        total = 0
        for ctype, shape in structs[name]:
            if ctype in _WORD_TYPES:
                unit = 1
            elif ctype in structs:
                unit = words(ctype)
            else:
                raise ValueError(f"{name}: member of type {ctype} has no known size")
            for dim in shape:
                key = dim.strip()
                if key.isdigit():
                    unit *= int(key)
                elif key in sizes:
                    unit *= sizes[key]
                else:
                    raise ValueError(f"{name}: dimension {key} is not one of {sorted(sizes)}")
            total += unit
        return total

    return words(struct)


def _matlab_number(value: float) -> str:
    """*value* as a MATLAB literal that reads back to the same double."""
    return repr(float(value))


def simulink_files(header_name: str, prefix: str, loop: LoopConstants, tables: ControllerTables,
                   provenance_note: str = "") -> SimulinkFiles:
    """The Simulink API's files over the exported header *header_name* (module doc).

    Args:
        header_name: the exported header's file name (the wrapper includes it from its folder).
        prefix: the header's ``--prefix``.
        loop: the loop constants the header carries (dimensions, dt, operating point).
        tables: model 0's tables (their dimensions).
        provenance_note: one line for the files' head comments.

    Raises:
        ValueError: a prefix :func:`check_simulink_prefix` refuses; a header name with a quote,
            a backslash or a line break.
    """
    check_simulink_prefix(prefix)
    if re.search(r"[\"'\\\n\r]", header_name) or not header_name:
        raise ValueError(f"--out: {header_name!r}: the header's name must not hold quotes, backslashes or line breaks")
    P, U = prefix, prefix.upper()
    dims = dimension_macros(loop, tables)
    n = state_words(dims) + 1  # + ready
    dt = float(np.float64(loop.dt))
    clean = re.sub(r"\s+", " ", provenance_note).replace("*/", "* /").strip()
    note = f" {clean}" if clean else ""
    names = SimulinkFiles(f"{P}_simulink.h", f"{P}_simulink.c", f"{P}_simulink.m", "", "", "", n)
    header = f"""/* {names.header_name}: the Simulink-ready C API of the controller in {header_name} (mptsc export
 * --simulink).{note}
 * Every piece of state is the caller's: one {P}_state_t per controller instance, no statics.
 *   {P}_init(&s): 0 (the loop at rest at the operating point: x1 = {P}_loop.x_op held by
 *       u = {P}_loop.u_op, the model-0 estimate of that equilibrium, v_prev 0, the set at rest),
 *       or -1 if the constants do not fit the compiled-in dimensions (then update returns NaN);
 *   u = {P}_update(&s, x1, x_ref): one sample with the measured position x1 [%] and the reference
 *       x_ref [%]; returns the input to apply [%] ({P}_sample: schedule, moved bounds, adaptive set,
 *       step, integration, observer; s.loop.model and s.loop.index say what it chose).
 * The _words forms take the state as {U}_STATE_WORDS floats (a Simulink work vector). */
#ifndef {U}_SIMULINK_H
#define {U}_SIMULINK_H
#include "{header_name}"

typedef struct {P}_state {{
    mptsc_loop_state_t loop; /* xhat, u, v_prev, model, index, inputs (adaptive placement), cand (moved bounds) */
    int ready;               /* 1 after {P}_init succeeded */
}} {P}_state_t;

/* 32-bit words of one {P}_state_t (float32 build: every member one word, no padding) */
#define {U}_STATE_WORDS {n}
typedef char {P}_state_words_check[sizeof({P}_state_t) <= sizeof(float) * {U}_STATE_WORDS ? 1 : -1];

int {P}_init({P}_state_t *s);
float {P}_update({P}_state_t *s, float x1, float x_ref);
void {P}_init_words(float *work);
float {P}_update_words(float *work, float x1, float x_ref);

#endif /* {U}_SIMULINK_H */
"""
    source = f"""/* {names.source_name}: the Simulink API over {header_name} ({names.header_name});
 * each function is one call of the header's entry points, which hold the one controller definition.{note} */
#include "{names.header_name}"

int {P}_init({P}_state_t *s)
{{
    s->ready = {P}_begin(&s->loop, {P}_loop.x_op, {P}_loop.u_op) == 0;
    return s->ready ? 0 : -1;
}}

float {P}_update({P}_state_t *s, float x1, float x_ref)
{{
    if (!s->ready) return NAN;
    return {P}_sample(&s->loop, x1, x_ref);
}}

/* work: {U}_STATE_WORDS floats owned by the caller, touched only through these two functions */
void {P}_init_words(float *work)
{{
    (void){P}_init(({P}_state_t *)(void *)work);
}}

float {P}_update_words(float *work, float x1, float x_ref)
{{
    return {P}_update(({P}_state_t *)(void *)work, x1, x_ref);
}}
"""
    script = f"""%{P.upper()}_SIMULINK  Build the Simulink block of the MPTSC controller {P} (Legacy Code Tool).
%   Generated by mptsc export --simulink.{note}
%   Files, in this script's folder: {header_name} (the controller: the shared C unit and its data),
%   {names.header_name} and {names.source_name} (the C API: {P}_init, {P}_update).
%   Run this script; it builds the S-function {P}_sfun and opens its block:
%     input 1 x1 [%] (single), input 2 x_ref [%] (single), output 1 u [%] (single),
%     sample time {dt!r} s; each block holds its controller's state in its work vector
%     ({n} single words), initialized by {P}_init_words at the start and on reset.
%   The float32 reference the tests hold the C code to assumes no fused multiply-add: with gcc,
%   compile with -ffp-contract=off (see the legacy_code compile line).
here = fileparts(mfilename('fullpath'));
def = legacy_code('initialize');
def.SFunctionName = '{P}_sfun';
def.InitializeConditionsFcnSpec = '{P}_init_words(single work1[{n}])';
def.OutputFcnSpec = 'single y1 = {P}_update_words(single work1[{n}], single u1, single u2)';
def.HeaderFiles = {{'{names.header_name}'}};
def.SourceFiles = {{'{names.source_name}'}};
def.IncPaths = {{here}};
def.SrcPaths = {{here}};
def.SampleTime = [{_matlab_number(dt)} 0];
def.Options.language = 'C';
legacy_code('sfcn_cmex_generate', def);
if isunix
    options = {{'CFLAGS=$CFLAGS -ffp-contract=off'}};
else
    options = {{}};
end
legacy_code('compile', def, options);
legacy_code('sfcn_tlc_generate', def);
legacy_code('rtwmakecfg_generate', def);
legacy_code('slblock_generate', def);
"""
    return SimulinkFiles(names.header_name, names.source_name, names.script_name, header, source, script, n)
