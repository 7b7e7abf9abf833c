"""A small reader for the subset of ASAP2 (A2L) that :mod:`hil.bench.a2l_export` writes and
the XCP host backend needs: MOD_PAR's EPK, CHARACTERISTICs of kind VALUE (address, address
extension, data type through their RECORD_LAYOUT, limits), MEASUREMENTs, INSTANCEs with
MATRIX_DIM, and IF_DATA XCP's XCP_ON_CAN (CAN_ID_MASTER / CAN_ID_SLAVE) and XCP_ON_UDP_IP
(port, ADDRESS). Written here (no GPL dependency); anything else in the file is skipped.

Errors are :class:`A2lError`, one line naming the file, and the line or item.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from mptsc.errors import ConfigError

_TOKEN = re.compile(r'"(?:[^"\\]|\\.|"")*"|/\*.*?\*/|//[^\n]*|\S+', re.S)
_SIZES = {"UBYTE": 1, "SBYTE": 1, "UWORD": 2, "SWORD": 2, "ULONG": 4, "SLONG": 4, "FLOAT32_IEEE": 4,
          "A_UINT64": 8, "A_INT64": 8, "FLOAT64_IEEE": 8}


class A2lError(ConfigError):
    """A damaged or incomplete A2L (the message names the file and where)."""


@dataclass
class Block:
    """``/begin KIND args... children... /end KIND``; ``line``: where it begins."""

    kind: str
    args: list[str]
    children: list[Block]
    line: int

    def find(self, kind: str) -> list[Block]:
        return [c for c in self.children if c.kind == kind]

    def keyword(self, key: str) -> str | None:
        """The token after keyword *key* among the block's own arguments (None: absent)."""
        for i, tok in enumerate(self.args[:-1]):
            if tok == key:
                return self.args[i + 1]
        return None


@dataclass(frozen=True)
class A2lItem:
    """A CHARACTERISTIC or MEASUREMENT: address (offset in its segment), address extension,
    data type, size [bytes], limits (physical, identity conversions here)."""

    name: str
    address: int
    ext: int
    a2l_type: str
    size: int
    lower: float
    upper: float


@dataclass
class A2lInfo:
    """What the XCP host takes from an A2L."""

    path: Path
    epk: str
    characteristics: dict[str, A2lItem] = field(default_factory=dict)
    measurements: dict[str, A2lItem] = field(default_factory=dict)
    instances: dict[str, tuple[int, int, int]] = field(default_factory=dict)  # name -> (address, ext, dim)
    can_ids: tuple[int, int] | None = None  # (master -> slave, slave -> master)
    udp: tuple[str, int] | None = None      # (host, port)


def _unquote(tok: str) -> str:
    if len(tok) < 2 or tok[0] != '"' or tok[-1] != '"':
        return tok
    return tok[1:-1].replace('\\"', '"').replace('""', '"').replace("\\\\", "\\")


def parse_blocks(text: str, where: str) -> Block:
    """The A2L *text* as a tree of blocks under a root (kind ``""``); *where* names it in errors."""
    root = Block("", [], [], 0)
    stack = [root]
    tokens = iter(_TOKEN.finditer(text))
    for m in tokens:
        tok = m.group(0)
        if tok.startswith("/*") or tok.startswith("//"):
            continue
        line = text.count("\n", 0, m.start()) + 1
        if tok == "/begin":
            nxt = next(tokens, None)
            if nxt is None:
                raise A2lError(f"{where}: line {line}: /begin at the end of the file")
            blk = Block(nxt.group(0), [], [], line)
            stack[-1].children.append(blk)
            stack.append(blk)
        elif tok == "/end":
            nxt = next(tokens, None)
            kind = nxt.group(0) if nxt else "(end of file)"
            if len(stack) == 1 or stack[-1].kind != kind:
                raise A2lError(f"{where}: line {line}: /end {kind} does not close /begin {stack[-1].kind or '(none)'}")
            stack.pop()
        else:
            stack[-1].args.append(tok)
    if len(stack) > 1:
        raise A2lError(f"{where}: /begin {stack[-1].kind} (line {stack[-1].line}) is never closed")
    return root


def _int(tok: str | None, where: str, what: str) -> int:
    try:
        if tok is None:
            raise ValueError
        return int(tok, 0)
    except ValueError:
        raise A2lError(f"{where}: {what}: expected an integer, got {tok!r}") from None


def _float(tok: str, where: str, what: str) -> float:
    try:
        return float(tok)
    except ValueError:
        raise A2lError(f"{where}: {what}: expected a number, got {tok!r}") from None


def read_a2l(path: str | Path) -> A2lInfo:
    """Read the subset (module doc) of the A2L at *path*.

    Raises:
        A2lError: unreadable file, unbalanced blocks, no MODULE / EPK, an item without its
            address or with an unknown record layout or data type.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="strict")
    except (OSError, UnicodeDecodeError) as exc:
        raise A2lError(f"{p}: cannot read the A2L: {exc}") from None
    root = parse_blocks(text, str(p))
    modules = [m for proj in root.find("PROJECT") for m in proj.find("MODULE")]
    if len(modules) != 1:
        raise A2lError(f"{p}: expected one PROJECT with one MODULE, found {len(modules)} modules")
    mod = modules[0]
    mod_par = mod.find("MOD_PAR")
    epk = mod_par[0].keyword("EPK") if mod_par else None
    if epk is None:
        raise A2lError(f"{p}: MOD_PAR has no EPK (the bench build cannot be checked)")
    info = A2lInfo(p, _unquote(epk))
    layouts = {}
    for rl in mod.find("RECORD_LAYOUT"):
        if len(rl.args) >= 4 and rl.args[1] == "FNC_VALUES":
            layouts[rl.args[0]] = rl.args[3]
    for ch in mod.find("CHARACTERISTIC"):
        where = f"{p}: CHARACTERISTIC {ch.args[0] if ch.args else '?'} (line {ch.line})"
        if len(ch.args) < 9:
            raise A2lError(f"{where}: {len(ch.args)} fields, expected at least 9")
        name, _desc, kind, addr, layout, _maxdiff, _conv, lo, hi = ch.args[:9]
        if kind != "VALUE":
            continue
        dtype = layouts.get(layout)
        if dtype not in _SIZES:
            raise A2lError(f"{where}: record layout {layout} is not defined or has no known data type")
        ext = _int(ch.keyword("ECU_ADDRESS_EXTENSION") or "0", where, "ECU_ADDRESS_EXTENSION")
        info.characteristics[name] = A2lItem(name, _int(addr, where, "address"), ext, dtype, _SIZES[dtype],
                                             _float(lo, where, "lower limit"), _float(hi, where, "upper limit"))
    for ms in mod.find("MEASUREMENT"):
        where = f"{p}: MEASUREMENT {ms.args[0] if ms.args else '?'} (line {ms.line})"
        if len(ms.args) < 8:
            raise A2lError(f"{where}: {len(ms.args)} fields, expected at least 8")
        name, _desc, dtype, _conv, _res, _acc, lo, hi = ms.args[:8]
        if dtype not in _SIZES:
            raise A2lError(f"{where}: unknown data type {dtype}")
        ecu_addr = ms.keyword("ECU_ADDRESS")
        if ecu_addr is None:
            raise A2lError(f"{where}: no ECU_ADDRESS")
        ext = _int(ms.keyword("ECU_ADDRESS_EXTENSION") or "0", where, "ECU_ADDRESS_EXTENSION")
        info.measurements[name] = A2lItem(name, _int(ecu_addr, where, "ECU_ADDRESS"), ext, dtype, _SIZES[dtype],
                                          _float(lo, where, "lower limit"), _float(hi, where, "upper limit"))
    for inst in mod.find("INSTANCE"):
        where = f"{p}: INSTANCE {inst.args[0] if inst.args else '?'} (line {inst.line})"
        if len(inst.args) < 4:
            raise A2lError(f"{where}: {len(inst.args)} fields, expected at least 4")
        dim = _int(inst.keyword("MATRIX_DIM") or "1", where, "MATRIX_DIM")
        ext = _int(inst.keyword("ECU_ADDRESS_EXTENSION") or "0", where, "ECU_ADDRESS_EXTENSION")
        info.instances[inst.args[0]] = (_int(inst.args[3], where, "address"), ext, dim)
    for xcp in (b for b in mod.find("IF_DATA") if b.args[:1] == ["XCP"]):
        for can in xcp.find("XCP_ON_CAN"):
            where = f"{p}: XCP_ON_CAN (line {can.line})"
            info.can_ids = (_int(can.keyword("CAN_ID_MASTER"), where, "CAN_ID_MASTER"),
                            _int(can.keyword("CAN_ID_SLAVE"), where, "CAN_ID_SLAVE"))
        for udp in xcp.find("XCP_ON_UDP_IP"):
            where = f"{p}: XCP_ON_UDP_IP (line {udp.line})"
            if len(udp.args) < 2:
                raise A2lError(f"{where}: no port")
            host = udp.keyword("ADDRESS") or udp.keyword("HOST_NAME") or '"127.0.0.1"'
            info.udp = (_unquote(host), _int(udp.args[1], where, "port"))
    return info
