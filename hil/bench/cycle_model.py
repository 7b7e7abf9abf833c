"""A fixed cycle model of executed Cortex-M code: each instruction weighted by its class.

QEMU counts instructions, not cycles (no pipeline, caches, dual issue or VDIV latency). This
model turns an execution profile (every executed instruction address, in order, as QEMU logs
them: :func:`trace_addresses`) into cycles with the per-class cycle counts of the Cortex-M4
Technical Reference Manual (r0p1, instruction set summary and FPU instruction table), for a
single-issue core with zero wait states (code and data in TCM or zero-wait SRAM). Where the
manual gives a range, the model takes its upper end, so it is an upper bound for the M4 at zero
wait states and, applied to the dual-issue Cortex-M7's code, an upper bound for the M7 too:

============================  ====================================================  ========
class                         instructions (Thumb-2 / FPv4-SP / FPv5-SP mnemonics)   cycles
============================  ====================================================  ========
alu                           data processing, moves, compares, shifts, extends,     1
                              bit-field, IT, NOP, barriers, CPS, MRS/MSR
mul                           MUL, MLA, MLS, SMULL, UMULL, SMLAL, UMLAL, ...         1
div                           SDIV, UDIV (2 to 12)                                   12
load                          LDR, LDRB, LDRH, LDRSB, LDRSH (any form)               2
load_double / store_double    LDRD, STRD                                             3
store                         STR, STRB, STRH                                        2
load_multiple, store_multiple LDM, POP / STM, PUSH: 1 + N (N registers)              1 + N
branch (not taken)            B<cond>, CBZ, CBNZ falling through                     1
branch (taken)                B, B<cond>, CBZ, CBNZ, BL, BX, BLX taken: 1 + P        4
pc_write                      a load, POP or data-processing write of the pc: + P    + 3
fpu                           VADD, VSUB, VMUL, VNMUL, VABS, VNEG, VCMP(E), VCVT,    1
                              VMOV (register, immediate, core <-> one S), VMRS,
                              VMSR, VSEL, VMAXNM, VMINNM, VRINT (FPv5: as VADD)
fpu_mac                       VMLA, VMLS, VNMLA, VNMLS, VFMA, VFMS, VFNMA, VFNMS      3
fpu_div                       VDIV, VSQRT                                            14
fpu_move_two                  VMOV of two core registers <-> two S or one D          2
fpu_load / fpu_store          VLDR / VSTR                                            2
fpu_multiple                  VLDM, VSTM, VPUSH, VPOP: 1 + N (N words)               1 + N
============================  ====================================================  ========

P (pipeline refill) is 1 to 3 in the manual; the model takes 3. A branch is taken when the next
executed address is not the one after it (the profile is in execution order); a conditional
instruction inside an IT block is counted as executed (the manual gives 1 cycle for a failed
condition; the model keeps the class's count, again the upper end).
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CYCLES", "PIPELINE_REFILL", "Instruction", "classify", "cycles_of", "read_disassembly",
           "split_samples", "trace_addresses"]

#: the model's P: cycles of a pipeline refill (the Cortex-M4 TRM: 1 to 3)
PIPELINE_REFILL = 3
#: cycles per class (multiple transfers add their register count, taken branches P)
CYCLES = {"alu": 1, "mul": 1, "div": 12, "load": 2, "load_double": 3, "store": 2, "store_double": 3,
          "load_multiple": 1, "store_multiple": 1, "branch": 1, "fpu": 1, "fpu_mac": 3, "fpu_div": 14,
          "fpu_move_two": 2, "fpu_load": 2, "fpu_store": 2, "fpu_multiple": 1}

_CONDITIONS = ("eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le", "al")


@dataclass(frozen=True)
class Instruction:
    """One disassembled instruction: address, size [bytes], mnemonic (lower case, without
    ``.w``/``.n`` width or ``.f32`` type suffixes kept), operands, class, register count (the
    multiple transfers' N, else 0), whether it can branch (changes the pc)."""

    address: int
    size: int
    mnemonic: str
    operands: str
    kind: str
    n_registers: int
    branches: bool


_LINE = re.compile(r"^\s*([0-9a-f]+):\s+((?:[0-9a-f]{4}\s)+)\s*(\S+)\s*(.*)$")


def _strip_condition(base: str, known: Iterable[str]) -> str:
    """*base* without a trailing condition code when the rest is a known mnemonic."""
    for cond in _CONDITIONS:
        if base.endswith(cond) and base[: -len(cond)] in known:
            return base[: -len(cond)]
    return base


def _register_count(operands: str) -> int:
    """Registers in a list ``{r4, r5, lr}`` / ``{d8-d12}`` / ``{s16-s20}`` (a D register counts 2 words)."""
    match = re.search(r"\{([^}]*)\}", operands)
    if not match:
        return 0
    n = 0
    for item in match.group(1).split(","):
        item = item.strip()
        width = 2 if item.startswith("d") else 1
        if "-" in item:
            lo, hi = (int(re.sub(r"\D", "", p)) for p in item.split("-"))
            n += (hi - lo + 1) * width
        elif item:
            n += width
    return n


_LOADS = {"ldr", "ldrb", "ldrh", "ldrsb", "ldrsh", "ldrex", "ldrt", "ldrbt", "ldrht"}
_STORES = {"str", "strb", "strh", "strex", "strt", "strbt", "strht"}
_MULS = {"mul", "mla", "mls", "smull", "umull", "smlal", "umlal", "smulbb", "smlabb", "smmul", "smmla", "umaal"}
_BRANCHES = {"b", "bl", "bx", "blx", "cbz", "cbnz", "tbb", "tbh"}
_FPU_MAC = {"vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms", "vfnma", "vfnms"}
_KNOWN = _LOADS | _STORES | _MULS | _BRANCHES | _FPU_MAC | {
    "ldrd", "strd", "ldm", "ldmia", "ldmdb", "stm", "stmia", "stmdb", "pop", "push", "sdiv", "udiv", "mov", "add",
    "sub", "vmov", "vadd", "vsub", "vmul", "vldr", "vstr", "vsel", "vdiv", "vsqrt"}


def classify(mnemonic: str, operands: str) -> tuple[str, int, bool]:
    """(class, register count, can branch) of one instruction (module table)."""
    full = mnemonic.lower()
    base = full.split(".")[0]
    base = _strip_condition(base, _KNOWN)
    ops = operands.lower()
    writes_pc = bool(re.match(r"^pc\b", ops))
    if base.startswith("vsel"):
        return "fpu", 0, False
    if base.startswith("v"):
        if base in ("vdiv", "vsqrt"):
            return "fpu_div", 0, False
        if base in _FPU_MAC:
            return "fpu_mac", 0, False
        if base == "vldr":
            return "fpu_load", 0, False
        if base == "vstr":
            return "fpu_store", 0, False
        if base in ("vldm", "vldmia", "vldmdb", "vstm", "vstmia", "vstmdb", "vpush", "vpop"):
            return "fpu_multiple", _register_count(operands), False
        if base == "vmov" and len([p for p in ops.split(",") if p.strip()]) >= 3:
            return "fpu_move_two", 0, False
        return "fpu", 0, False
    if base in ("ldrd",):
        return "load_double", 0, False
    if base in ("strd",):
        return "store_double", 0, False
    if base in ("ldm", "ldmia", "ldmdb", "ldmfd", "pop"):
        return "load_multiple", _register_count(operands), "pc" in ops
    if base in ("stm", "stmia", "stmdb", "stmfd", "push"):
        return "store_multiple", _register_count(operands), False
    if base in _LOADS:
        return "load", 0, writes_pc
    if base in _STORES:
        return "store", 0, False
    if base in _MULS:
        return "mul", 0, False
    if base in ("sdiv", "udiv"):
        return "div", 0, False
    if base in _BRANCHES or (base.startswith("b") and _strip_condition(base, {"b"}) == "b"):
        return "branch", 0, True
    return "alu", 0, writes_pc


def read_disassembly(path: Path) -> dict[int, Instruction]:
    """The instructions of an ``objdump -d`` listing (with raw bytes) by address."""
    out: dict[int, Instruction] = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        match = _LINE.match(line)
        if not match:
            continue
        address, raw, mnemonic, operands = match.groups()
        if mnemonic.startswith("."):  # literal pool data
            continue
        size = 2 * len(raw.split())
        operands = operands.split("@")[0].split(";")[0].strip()
        kind, n, branches = classify(mnemonic, operands)
        out[int(address, 16)] = Instruction(int(address, 16), size, mnemonic, operands, kind, n, branches)
    return out


def trace_addresses(path: Path) -> Iterator[int]:
    """The guest addresses of a QEMU ``-d exec`` log in execution order (``Trace N: host
    [cs_base/pc/flags/cflags] symbol``; one instruction per line under ``-singlestep``).

    A line repeating the previous address is dropped: QEMU logs a block when it enters it, and
    under ``-icount`` a block entered when the instruction budget has run out exits before its
    instruction and is entered (logged) again; a real repeat needs a branch to itself, which
    the measured code does not have.
    """
    last = -1
    with path.open(encoding="utf-8", errors="replace") as log:
        for line in log:
            if line.startswith("Trace "):
                start = line.index("[") + 1
                address = int(line[start:].split("/", 2)[1], 16)
                if address != last:
                    yield address
                last = address


def split_samples(addresses: Iterable[int], entry: int) -> list[list[int]]:
    """The executed addresses cut at every execution of *entry* (the measured function's first
    instruction): one list per call, what ran before the first call dropped."""
    samples: list[list[int]] = []
    current: list[int] | None = None
    for a in addresses:
        if a == entry:
            current = []
            samples.append(current)
        if current is not None:
            current.append(a)
    return samples


def cycles_of(addresses: list[int], code: dict[int, Instruction]) -> tuple[int, Counter[str]]:
    """Model cycles of one call's executed addresses (the last one returns: taken), and the
    executed instructions per class.

    Raises:
        KeyError: an address that is not an instruction of *code* (the profile and the
            disassembly are of different images).
    """
    total = 0
    mix: Counter[str] = Counter()
    for i, a in enumerate(addresses):
        ins = code[a]
        mix[ins.kind] += 1
        cost = CYCLES[ins.kind] + ins.n_registers
        if ins.branches:
            nxt = addresses[i + 1] if i + 1 < len(addresses) else None
            if nxt != a + ins.size:
                cost += PIPELINE_REFILL
        total += cost
    return total, mix
