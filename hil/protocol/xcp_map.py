"""The C bench's XCP memory map (``hil/firmware/include/xcp.h``): segments by address
extension, the calibration and status layouts, the ``cmd`` codes and the parameter ranges the
bench accepts (PROTOCOL.md's PARAM_* ranges). The A2L export writes it, the A2L reader and the
XCP host backend read it; the C header is the bench's copy (``tests/hil/bench`` holds them equal).
"""

from __future__ import annotations

import struct
import zlib
from typing import NamedTuple

#: address extensions
SEG_CAL, SEG_STATUS, SEG_RECORD, SEG_ID = 0, 1, 2, 3


class Field(NamedTuple):
    """One field of a segment: byte offset, struct format (little endian), A2L data type."""

    name: str
    offset: int
    fmt: str
    a2l_type: str


#: calibration segment (ext 0), read / write; the first 28 bytes are what START's cmd_crc covers
CAL_FIELDS: tuple[Field, ...] = (
    Field("q11", 0, "<f", "FLOAT32_IEEE"), Field("q22", 4, "<f", "FLOAT32_IEEE"),
    Field("zeta", 8, "<f", "FLOAT32_IEEE"), Field("lambda", 12, "<f", "FLOAT32_IEEE"),
    Field("t_p", 16, "<f", "FLOAT32_IEEE"), Field("scenario_id", 20, "<I", "ULONG"),
    Field("generation", 24, "<I", "ULONG"), Field("cmd_crc", 28, "<I", "ULONG"),
    Field("cmd", 32, "<I", "ULONG"), Field("host_alive", 36, "<I", "ULONG"),
)
CAL_BYTES = 40
CAL_DIGEST_BYTES = 28
#: status segment (ext 1), read only
STATUS_FIELDS: tuple[Field, ...] = (
    Field("state", 0, "<B", "UBYTE"), Field("outcome", 1, "<B", "UBYTE"), Field("limit", 2, "<B", "UBYTE"),
    Field("last_error", 3, "<B", "UBYTE"), Field("n_samples", 4, "<I", "ULONG"),
    Field("boot_counter", 8, "<H", "UWORD"), Field("run_generation", 12, "<I", "ULONG"),
    Field("record_crc", 16, "<I", "ULONG"),
)
STATUS_BYTES = 20

#: cmd codes (written together with cmd_crc)
CMD_NONE, CMD_START, CMD_ABORT, CMD_DONE = 0, 1, 2, 3

#: [lower, upper] of each float parameter the bench accepts (as PROTOCOL.md's PARAM_* frames)
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "q11": (0.0, 1e30), "q22": (0.0, 1e30), "zeta": (0.0, 1e30), "lambda": (1e-6, 1000.0), "t_p": (1e-6, 10.0),
}


def cal_field(name: str) -> Field:
    """The calibration field *name* (KeyError if there is none)."""
    for f in CAL_FIELDS:
        if f.name == name:
            return f
    raise KeyError(name)


def start_command(digest_bytes: bytes) -> bytes:
    """The 8 bytes written at ``cmd_crc`` to START: crc32 of the calibration bytes 0..27 as the
    host wrote them, then CMD_START."""
    if len(digest_bytes) != CAL_DIGEST_BYTES:
        raise ValueError(f"START digest over {len(digest_bytes)} bytes, expected {CAL_DIGEST_BYTES}")
    return struct.pack("<II", zlib.crc32(digest_bytes), CMD_START)


def command(code: int) -> bytes:
    """The 8 bytes written at ``cmd_crc`` for ABORT / DONE (cmd_crc 0)."""
    return struct.pack("<II", 0, code)
