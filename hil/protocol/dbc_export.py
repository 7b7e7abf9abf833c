"""The bench DBC with absolute identifiers, for tools that decode a bus log (CANalyzer, CANape,
asammdf, ``cantools decode``).

``hil/protocol/bench.dbc`` keeps identifier *offsets* (``BO_ 0 ABORT``); a bench at ``base_id`` sends and
receives ``base_id + offset``. :func:`absolute_database` gives the same database with every frame
id moved by ``base_id`` (signals, value types, nodes and comments unchanged); :func:`write_dbc`
writes it. The ``dbc_hash`` a bench reports in IDENT stays defined on the offset DBC
(``hil/protocol/PROTOCOL.md``): an exported file is a view for logs, never what a bench is checked against.

For several benches on one bus, :func:`bus_database` joins their databases into one (frame names
prefixed with the bench name, since every bench has an ``ABORT`` ...).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import cantools
from cantools.database.can import Bus, Database

from hil.errors import ProtocolError
from hil.protocol.codec import Codec, dbc_text


def _check_base_id(base_id: int) -> None:
    Codec(base_id)  # the codec's own check: int, multiple of 0x20, window inside 11 bits


def absolute_database(base_id: int) -> Database:
    """The bench database with frame ids ``base_id + offset``.

    Raises:
        TypeError, ValueError: *base_id* is not an int / not a multiple of 0x20 in 0..0x7E0.
    """
    _check_base_id(base_id)
    db = cantools.database.load_string(dbc_text(), database_format="dbc", strict=True)
    if not isinstance(db, Database):  # pragma: no cover - dbc always gives a CAN db
        raise ProtocolError("bench.dbc did not load as a CAN database")
    for msg in db.messages:
        msg.frame_id = base_id + msg.frame_id
    _set_comment(db, f"MPTSC test-bench protocol for the bench at base id 0x{base_id:X}: frame ids are absolute "
                     "(base id + offset; written from hil/protocol/bench.dbc, whose ids are offsets). "
                     "See hil/protocol/PROTOCOL.md.")
    db.refresh()
    return db


def _set_comment(db: Database, text: str) -> None:
    """The database comment (DBC: ``CM_ "..."``), kept by cantools on its buses."""
    for i, bus in enumerate(db.buses):
        db.buses[i] = Bus(bus.name, comment=text, baudrate=bus.baudrate, fd_baudrate=bus.fd_baudrate)


def _text(db: Database) -> str:
    """DBC text (cantools' DBC writer) with lines ending in ``\\n``."""
    return db.as_dbc_string().replace("\r\n", "\n")


def _write(path: str | Path, text: str) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(text.encode("utf-8"))
    return p


def absolute_dbc_text(base_id: int) -> str:
    """DBC text of :func:`absolute_database`, lines ending in ``\\n``."""
    return _text(absolute_database(base_id))


def write_dbc(path: str | Path, base_id: int) -> Path:
    """Write the bench DBC for *base_id* to *path* (parent folders created); returns the path."""
    return _write(path, absolute_dbc_text(base_id))


def write_bus_dbc(path: str | Path, benches: Sequence[tuple[str, int]]) -> Path:
    """Write :func:`bus_database` of *benches* ``(name, base_id)`` to *path*; returns the path."""
    return _write(path, _text(bus_database(benches)))


def _ident(name: str) -> str:
    """*name* as a DBC identifier (letters, digits, ``_``; not starting with a digit)."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return s if s and not s[0].isdigit() else f"B_{s}"


def bus_database(benches: Sequence[tuple[str, int]]) -> Database:
    """One database for all *benches* ``(name, base_id)`` on a bus: one bench's database as is,
    several joined with frame names ``<NAME>_<FRAME>``.

    Raises:
        ValueError: no bench, or two benches with the same base id.
    """
    if not benches:
        raise ValueError("bus_database: no bench")
    bases = [b for _, b in benches]
    if len(set(bases)) != len(bases):
        raise ValueError(f"bus_database: two benches share a base id ({[hex(b) for b in bases]})")
    if len(benches) == 1:
        return absolute_database(benches[0][1])
    out = absolute_database(benches[0][1])
    out.messages.clear()
    for name, base_id in benches:
        for msg in absolute_database(base_id).messages:
            msg.name = f"{_ident(name)}_{msg.name}"
            out.messages.append(msg)
    where = ", ".join(f"{_ident(n)} at 0x{b:X}" for n, b in benches)
    _set_comment(out, f"MPTSC test-bench protocol for the benches {where}: frame ids are absolute (base id + "
                      f"offset), frame names <BENCH>_<FRAME>. See hil/protocol/PROTOCOL.md.")
    out.refresh()
    return out
