"""Bench protocol frames: the DBC, identifiers with a base offset, encode/decode.

All frames are classic CAN, 11-bit identifiers, 8-byte payloads. The DBC
(``hil/protocol/bench.dbc``) stores identifiers as *offsets*; the identifier on the bus
is ``base_id + offset`` with ``base_id`` a multiple of :data:`ID_SPAN` so that
several benches can share one bus. See ``hil/protocol/PROTOCOL.md``.
"""

from __future__ import annotations

import functools
import math
import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum
from importlib import resources
from typing import Any

import can
import cantools
from cantools.database.can import Database

from hil.errors import ForeignFrame, FrameError, ProtocolError
from mptsc.parameters import MPTSC_PARAMETERS

DBC_RESOURCE = "bench.dbc"
DEFAULT_BASE_ID = 0x100
ID_SPAN = 0x20  # offsets 0x00..0x1F belong to one bench
MAX_STD_ID = 0x7FF
PAYLOAD_LEN = 8
#: heartbeat period of both sides in s (PROTOCOL.md: timing)
HEARTBEAT_S = 0.1


class Offset(IntEnum):
    """Identifier offsets (DBC frame ids). Lower id = higher bus priority."""

    ABORT = 0x00
    TAKE = 0x01
    RELEASE = 0x02
    START = 0x03
    HOST_HEARTBEAT = 0x04
    IDENT_REQUEST = 0x05
    UPLOAD_REQUEST = 0x06
    UPLOAD_DONE = 0x07
    PARAM_Q11 = 0x08
    PARAM_Q22 = 0x09
    PARAM_ZETA = 0x0A
    PARAM_LAMBDA = 0x0B
    PARAM_TP = 0x0C
    PARAM_SCENARIO = 0x0D
    BENCH_HEARTBEAT = 0x10
    IDENT = 0x11
    CMD_ACK = 0x12
    ERROR = 0x13
    PARAM_ACK = 0x14
    RESULT = 0x15
    UPLOAD_INFO = 0x16
    UPLOAD_DATA = 0x18
    UPLOAD_BLOCK_CRC = 0x19


class BenchState(IntEnum):
    """Bench state machine states (BENCH_HEARTBEAT.state)."""

    IDLE = 0
    ARMED = 1
    RUNNING = 2
    UPLOADING = 3
    FAULT = 4


class ErrorCode(IntEnum):
    """Why a command was refused (ERROR.error_code, BENCH_HEARTBEAT.last_error)."""

    NONE = 0
    WRONG_SESSION = 1
    NOT_TAKEN = 2
    BAD_STATE = 3
    BAD_VALUE = 4
    PARAMS_INCOMPLETE = 5
    DIGEST_MISMATCH = 6
    LEASE_EXPIRED = 7
    WATCHDOG = 8
    LIMIT = 9
    NO_RECORD = 10
    INTERNAL = 11


class Outcome(IntEnum):
    """Experiment outcome (RESULT.outcome)."""

    COMPLETE = 0
    LIMIT_ABORT = 1
    WATCHDOG_ABORT = 2
    HOST_ABORT = 3
    FAULT = 4


class Limit(IntEnum):
    """Which limit ended an experiment (RESULT.limit)."""

    NONE = 0
    POSITION = 1
    CURRENT = 2
    INPUT = 3
    RATE = 4


PARAM_OFFSETS: tuple[Offset, ...] = (
    Offset.PARAM_Q11,
    Offset.PARAM_Q22,
    Offset.PARAM_ZETA,
    Offset.PARAM_LAMBDA,
    Offset.PARAM_TP,
    Offset.PARAM_SCENARIO,
)
#: parameter signal names, index = PARAM_ACK.param_index = offset - PARAM_Q11
PARAM_SIGNALS: tuple[str, ...] = (*MPTSC_PARAMETERS, "scenario_id")


@functools.lru_cache(maxsize=1)
def dbc_text() -> str:
    """The DBC file's text with line endings normalised to ``\\n``."""
    raw = resources.files("hil.protocol").joinpath(DBC_RESOURCE).read_bytes()
    return raw.decode("utf-8").replace("\r\n", "\n")


@functools.lru_cache(maxsize=1)
def load_database() -> Database:
    """Load ``hil/protocol/bench.dbc`` with ``strict=True`` (overlaps etc. are errors)."""
    db = cantools.database.load_string(dbc_text(), database_format="dbc", strict=True)
    if not isinstance(db, Database):  # pragma: no cover - dbc always gives a CAN db
        raise ProtocolError("bench.dbc did not load as a CAN database")
    return db


def dbc_hash() -> int:
    """32-bit hash of the DBC: ``zlib.crc32`` of its ``\\n``-normalised UTF-8 text."""
    return zlib.crc32(dbc_text().encode("utf-8"))


@dataclass(frozen=True)
class Frame:
    """A decoded protocol frame.

    Attributes:
        offset: identifier offset (the DBC frame id).
        signals: raw signal values (ints; floats for float32 signals).
        timestamp: receive time in s (python-can's clock), 0.0 if unknown.
    """

    offset: Offset
    signals: dict[str, Any]
    timestamp: float = 0.0

    @property
    def name(self) -> str:
        """The DBC message name."""
        return self.offset.name

    def __getitem__(self, key: str) -> Any:
        return self.signals[key]


_DATA_STRUCT = struct.Struct("<H6s")


class Codec:
    """Encode/decode the bench frames for one bench (one ``base_id``).

    Args:
        base_id: identifier of offset 0; a multiple of ``0x20`` with
            ``base_id + 0x1F <= 0x7FF``.
    """

    def __init__(self, base_id: int = DEFAULT_BASE_ID) -> None:
        if not isinstance(base_id, int) or isinstance(base_id, bool):
            raise TypeError(f"base_id must be int, got {type(base_id).__name__}")
        if base_id < 0 or base_id % ID_SPAN or base_id + ID_SPAN - 1 > MAX_STD_ID:
            raise ValueError(
                f"base_id must be a multiple of 0x{ID_SPAN:X} in 0..0x{MAX_STD_ID - ID_SPAN + 1:X}, "
                f"got 0x{base_id:X}"
            )
        self.base_id = base_id
        self.db = load_database()
        self._by_offset = {Offset(m.frame_id): m for m in self.db.messages}
        missing = set(Offset) - set(self._by_offset)
        if missing:
            raise ProtocolError(f"bench.dbc lacks frames {sorted(o.name for o in missing)}")

    # ---------------------------------------------------------------- ids
    def can_id(self, offset: Offset) -> int:
        """Bus identifier of *offset* for this bench."""
        return self.base_id + int(offset)

    def owns(self, arbitration_id: int) -> bool:
        """True if *arbitration_id* is in this bench's identifier window."""
        return self.base_id <= arbitration_id < self.base_id + ID_SPAN

    # ------------------------------------------------------------- encode
    def encode(self, offset: Offset, **signals: Any) -> can.Message:
        """Build the frame *offset* from signal values (range-checked, strict).

        Signals named ``reserved`` default to 0. Float signals must be finite.

        Raises:
            FrameError: unknown/missing signal, out of range or non-finite value.
        """
        msg_def = self._by_offset[Offset(offset)]
        values: dict[str, Any] = {}
        for sig in msg_def.signals:
            if sig.name == "reserved" and sig.name not in signals:
                values["reserved"] = 0
        values.update(signals)
        for name, val in values.items():
            if isinstance(val, float) and not math.isfinite(val):
                raise FrameError(f"{msg_def.name}: signal {name} must be finite, got {val}")
        try:
            data = msg_def.encode(values, scaling=False, strict=True)
        except Exception as exc:  # cantools raises EncodeError/KeyError/...
            raise FrameError(f"cannot encode {msg_def.name}: {exc}") from exc
        return can.Message(
            arbitration_id=self.can_id(Offset(offset)),
            data=data,
            is_extended_id=False,
            dlc=PAYLOAD_LEN,
        )

    def encode_upload_data(self, frame_no: int, chunk: bytes) -> can.Message:
        """Fast path for UPLOAD_DATA: record bytes ``chunk`` (<= 6, zero padded)."""
        if not 0 <= frame_no <= 0xFFFF or len(chunk) > 6:
            raise FrameError(f"UPLOAD_DATA: bad frame_no {frame_no} or chunk length {len(chunk)}")
        return can.Message(
            arbitration_id=self.base_id + Offset.UPLOAD_DATA,
            data=_DATA_STRUCT.pack(frame_no, chunk),
            is_extended_id=False,
            dlc=PAYLOAD_LEN,
        )

    # ------------------------------------------------------------- decode
    def check_frame(self, msg: can.Message) -> Offset:
        """Validate framing of *msg* and return its offset.

        Raises:
            ForeignFrame: not in this bench's window (or an error/remote frame
                or extended id, which the protocol never uses).
            FrameError: in our window but unknown offset or wrong length.
        """
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame or msg.is_fd:
            raise ForeignFrame(f"not a classic 11-bit data frame: id 0x{msg.arbitration_id:X}")
        if not self.owns(msg.arbitration_id):
            raise ForeignFrame(f"id 0x{msg.arbitration_id:X} outside window 0x{self.base_id:X}+0x1F")
        off_int = msg.arbitration_id - self.base_id
        try:
            offset = Offset(off_int)
        except ValueError:
            raise FrameError(
                f"id 0x{msg.arbitration_id:X}: offset 0x{off_int:02X} is not a bench frame"
            ) from None
        if msg.dlc != PAYLOAD_LEN or len(msg.data) != PAYLOAD_LEN:
            raise FrameError(
                f"{offset.name} (id 0x{msg.arbitration_id:X}): expected {PAYLOAD_LEN} data bytes, "
                f"got dlc={msg.dlc} len={len(msg.data)}"
            )
        return offset

    def decode(self, msg: can.Message) -> Frame:
        """Decode *msg* into a :class:`Frame` (raw values, no choice names).

        Raises:
            ForeignFrame, FrameError: see :meth:`check_frame`; also a payload
                that does not decode.
        """
        offset = self.check_frame(msg)
        if offset is Offset.UPLOAD_DATA:
            frame_no, chunk = _DATA_STRUCT.unpack(bytes(msg.data))
            return Frame(offset, {"frame_no": frame_no, "chunk": chunk}, msg.timestamp)
        msg_def = self._by_offset[offset]
        try:
            sig = msg_def.decode(bytes(msg.data), decode_choices=False, scaling=False)
        except Exception as exc:
            raise FrameError(f"cannot decode {offset.name}: {exc}") from exc
        assert isinstance(sig, dict)  # decode_containers=False (and the bench's DBC has no container)
        return Frame(offset, dict(sig), msg.timestamp)
