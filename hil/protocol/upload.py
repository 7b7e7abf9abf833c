"""Upload of a measurement record in CRC-protected blocks with selective repeat.

Pure state machines (no bus, clock passed in):

* :class:`UploadSender` (bench side) answers UPLOAD_REQUEST frames.
* :class:`UploadReceiver` (host side) requests windows of blocks, verifies the
  CRC-32 of every block and of the whole record, and requests missing or
  corrupt blocks again until done or a retry budget is exhausted.

Record bytes are cut into UPLOAD_DATA frames of 6 bytes (``frame_no`` global,
last frame zero padded); 32 frames form a block (192 bytes, last block
shorter). After a block's data frames the bench sends UPLOAD_BLOCK_CRC with
``zlib.crc32`` of the block's record bytes. UPLOAD_INFO carries the sample
count and ``zlib.crc32`` of the whole record; the receiver accepts it only
after two identical copies.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from enum import Enum
from typing import TypedDict

import can

from hil.errors import UploadError
from hil.protocol.codec import Codec, Frame, Offset
from hil.protocol.record import BYTES_PER_SAMPLE, MAX_SAMPLES

BYTES_PER_FRAME = 6
FRAMES_PER_BLOCK = 32
BLOCK_BYTES = BYTES_PER_FRAME * FRAMES_PER_BLOCK
MAX_MASK_BLOCKS = 16


def n_blocks_for(n_bytes: int) -> int:
    """Number of blocks for a record of *n_bytes* bytes."""
    return -(-n_bytes // BLOCK_BYTES)


def block_slice(n_bytes: int, block: int) -> slice:
    """Record byte range of *block*."""
    return slice(block * BLOCK_BYTES, min((block + 1) * BLOCK_BYTES, n_bytes))


def frames_in_block(n_bytes: int, block: int) -> int:
    """Number of UPLOAD_DATA frames in *block*."""
    s = block_slice(n_bytes, block)
    return -(-(s.stop - s.start) // BYTES_PER_FRAME)


class UploadSender:
    """Bench side: serves blocks of *record* (bytes) holding *n_samples* samples."""

    def __init__(self, codec: Codec, record: bytes, n_samples: int) -> None:
        if len(record) != n_samples * BYTES_PER_SAMPLE or not 0 <= n_samples <= MAX_SAMPLES:
            raise ValueError(f"record of {len(record)} bytes does not hold {n_samples} samples")
        self.codec = codec
        self.record = bytes(record)
        self.n_samples = n_samples
        self.n_blocks = n_blocks_for(len(self.record))
        self.record_crc = zlib.crc32(self.record)
        self.blocks_sent = 0

    def info_frame(self) -> can.Message:
        """UPLOAD_INFO (sample count, record CRC)."""
        return self.codec.encode(
            Offset.UPLOAD_INFO, n_samples=self.n_samples, record_crc=self.record_crc
        )

    def block_frames(self, block: int) -> list[can.Message]:
        """UPLOAD_DATA frames of *block* followed by its UPLOAD_BLOCK_CRC."""
        s = block_slice(len(self.record), block)
        data = self.record[s]
        first = block * FRAMES_PER_BLOCK
        out = [
            self.codec.encode_upload_data(first + i, data[j : j + BYTES_PER_FRAME])
            for i, j in enumerate(range(0, len(data), BYTES_PER_FRAME))
        ]
        out.append(
            self.codec.encode(
                Offset.UPLOAD_BLOCK_CRC, block=block, n_frames=len(out), crc=zlib.crc32(data)
            )
        )
        self.blocks_sent += 1
        return out

    def handle_request(self, base_block: int, block_mask: int) -> list[can.Message]:
        """Frames answering UPLOAD_REQUEST(base_block, block_mask).

        Mask 0 requests UPLOAD_INFO; blocks beyond the record are ignored.
        """
        if block_mask == 0:
            return [self.info_frame()]
        out: list[can.Message] = []
        for i in range(MAX_MASK_BLOCKS):
            b = base_block + i
            if block_mask >> i & 1 and b < self.n_blocks:
                out.extend(self.block_frames(b))
        return out


class RxState(Enum):
    """Receiver progress."""

    WAIT_INFO = "wait_info"
    RECEIVING = "receiving"
    DONE = "done"
    FAILED = "failed"


@dataclass
class UploadStats:
    """Counters of one transfer (for diagnostics and tests)."""

    data_frames: int = 0
    crc_frames: int = 0
    requests: int = 0
    timeouts: int = 0
    blocks_ok: int = 0
    block_crc_errors: int = 0
    blocks_incomplete: int = 0
    stray_frames: int = 0
    info_conflicts: int = 0
    record_restarts: int = 0
    attempts: dict[int, int] = field(default_factory=dict)


class UploadOptions(TypedDict, total=False):
    """The keyword options of :class:`UploadReceiver`, passed on as ``**options``."""

    window_blocks: int
    timeout_s: float
    max_attempts: int
    max_record_restarts: int


class UploadReceiver:
    """Host side of an upload (pure: feed frames, call :meth:`poll` with the time).

    Args:
        codec: frame codec of the bench.
        session_id: session sending the UPLOAD_REQUESTs.
        window_blocks: blocks requested at once (1..16); keep the window small
            enough for the receiver's socket buffer (about 33 frames per block).
        timeout_s: time in s without progress after which a request is repeated.
        max_attempts: requests per block (and for UPLOAD_INFO) before failing.
        max_record_restarts: full restarts after a whole-record CRC mismatch.
    """

    def __init__(
        self,
        codec: Codec,
        session_id: int,
        *,
        window_blocks: int = 4,
        timeout_s: float = 0.2,
        max_attempts: int = 12,
        max_record_restarts: int = 1,
    ) -> None:
        if not 1 <= window_blocks <= MAX_MASK_BLOCKS:
            raise ValueError(f"window_blocks must be in 1..{MAX_MASK_BLOCKS}, got {window_blocks}")
        if timeout_s <= 0 or max_attempts < 1 or max_record_restarts < 0:
            raise ValueError("timeout_s must be > 0, max_attempts >= 1, max_record_restarts >= 0")
        self.codec = codec
        self.session_id = session_id
        self.window_blocks = window_blocks
        self.timeout_s = timeout_s
        self.max_attempts = max_attempts
        self.max_record_restarts = max_record_restarts
        self.stats = UploadStats()
        self.error: UploadError | None = None
        self._record: bytes | None = None
        self._reset()

    # ------------------------------------------------------------ state
    def _reset(self) -> None:
        self.state = RxState.WAIT_INFO
        self.n_samples = 0
        self.record_crc = 0
        self._info_seen: dict[tuple[int, int], int] = {}
        self._info_attempts = 0
        self._n_bytes = 0
        self._n_blocks = 0
        self._frames: dict[int, dict[int, bytes]] = {}
        self._good: dict[int, bytes] = {}
        self._pending: set[int] = set()
        self._deadline = 0.0
        self.stats.attempts = {}

    @property
    def done(self) -> bool:
        """True when the record is verified."""
        return self.state is RxState.DONE

    @property
    def failed(self) -> bool:
        """True when the transfer gave up (see :attr:`error`)."""
        return self.state is RxState.FAILED

    def record(self) -> bytes:
        """The verified record bytes.

        Raises:
            UploadError: the transfer failed or is not finished.
        """
        if self.error is not None:
            raise self.error
        if self._record is None:
            raise UploadError("upload not finished")
        return self._record

    def _fail(self, why: str) -> list[can.Message]:
        self.state = RxState.FAILED
        self.error = UploadError(why)
        return []

    # ------------------------------------------------------------ requests
    def _request(self, base: int, mask: int, now: float) -> can.Message:
        self.stats.requests += 1
        self._deadline = now + self.timeout_s
        return self.codec.encode(
            Offset.UPLOAD_REQUEST, session_id=self.session_id, base_block=base, block_mask=mask
        )

    def _request_info(self, now: float) -> list[can.Message]:
        self._info_attempts += 1
        if self._info_attempts > self.max_attempts:
            return self._fail(
                f"no two matching UPLOAD_INFO frames after {self.max_attempts} requests"
            )
        return [self._request(0, 0, now)]

    def _next_window(self, now: float) -> list[can.Message]:
        missing = [b for b in range(self._n_blocks) if b not in self._good]
        if not missing:
            return self._finish(now)
        base = missing[0]
        mask = 0
        chosen: list[int] = []
        for b in missing:
            if b - base >= MAX_MASK_BLOCKS or len(chosen) >= self.window_blocks:
                break
            mask |= 1 << (b - base)
            chosen.append(b)
        for b in chosen:
            n = self.stats.attempts.get(b, 0) + 1
            if n > self.max_attempts:
                return self._fail(
                    f"block {b}/{self._n_blocks} not received intact after {self.max_attempts} "
                    f"requests (crc errors {self.stats.block_crc_errors}, "
                    f"incomplete {self.stats.blocks_incomplete}, timeouts {self.stats.timeouts})"
                )
            self.stats.attempts[b] = n
        self._pending = set(chosen)
        return [self._request(base, mask, now)]

    def _finish(self, now: float) -> list[can.Message]:
        data = b"".join(self._good[b] for b in range(self._n_blocks))
        if len(data) != self._n_bytes or zlib.crc32(data) != self.record_crc:
            if self.stats.record_restarts >= self.max_record_restarts:
                return self._fail(
                    f"record CRC mismatch: got 0x{zlib.crc32(data):08X}, "
                    f"UPLOAD_INFO says 0x{self.record_crc:08X}"
                )
            self.stats.record_restarts += 1
            self._reset()
            return self._request_info(now)
        self._record = data
        self.state = RxState.DONE
        return []

    # ------------------------------------------------------------ API
    def start(self, now: float) -> list[can.Message]:
        """Frames to send to begin (the first UPLOAD_INFO request)."""
        return self._request_info(now)

    def feed(self, frame: Frame, now: float) -> list[can.Message]:
        """Process a received frame; returns frames to send (next request)."""
        if self.state in (RxState.DONE, RxState.FAILED):
            return []
        off = frame.offset
        if off is Offset.UPLOAD_INFO:
            return self._on_info(frame, now)
        if self.state is not RxState.RECEIVING:
            if off in (Offset.UPLOAD_DATA, Offset.UPLOAD_BLOCK_CRC):
                self.stats.stray_frames += 1
            return []
        if off is Offset.UPLOAD_DATA:
            self._on_data(frame)
        elif off is Offset.UPLOAD_BLOCK_CRC:
            return self._on_block_crc(frame, now)
        return []

    def poll(self, now: float) -> list[can.Message]:
        """Call periodically: repeats a request that saw no answer in time."""
        if self.state in (RxState.DONE, RxState.FAILED) or now < self._deadline:
            return []
        self.stats.timeouts += 1
        if self.state is RxState.WAIT_INFO:
            return self._request_info(now)
        return self._next_window(now)

    # ------------------------------------------------------------ handlers
    def _on_info(self, frame: Frame, now: float) -> list[can.Message]:
        if self.state is not RxState.WAIT_INFO:
            key = (frame["n_samples"], frame["record_crc"])
            if key != (self.n_samples, self.record_crc):
                self.stats.info_conflicts += 1
            return []
        key = (frame["n_samples"], frame["record_crc"])
        if key[0] > MAX_SAMPLES:
            self.stats.info_conflicts += 1
            return []
        self._info_seen[key] = self._info_seen.get(key, 0) + 1
        if self._info_seen[key] < 2:
            return self._request_info(now)  # ask for a confirming copy
        self.n_samples, self.record_crc = key
        self._n_bytes = self.n_samples * BYTES_PER_SAMPLE
        self._n_blocks = n_blocks_for(self._n_bytes)
        self.state = RxState.RECEIVING
        return self._next_window(now)

    def _on_data(self, frame: Frame) -> None:
        self.stats.data_frames += 1
        frame_no = frame["frame_no"]
        block, idx = divmod(frame_no, FRAMES_PER_BLOCK)
        if block >= self._n_blocks or idx >= frames_in_block(self._n_bytes, block):
            self.stats.stray_frames += 1
            return
        if block in self._good:
            return  # late duplicate of a verified block
        self._frames.setdefault(block, {})[idx] = frame["chunk"]

    def _on_block_crc(self, frame: Frame, now: float) -> list[can.Message]:
        self.stats.crc_frames += 1
        block = frame["block"]
        if block >= self._n_blocks or block in self._good:
            self.stats.stray_frames += 1
        else:
            n = frames_in_block(self._n_bytes, block)
            got = self._frames.pop(block, {})
            if frame["n_frames"] != n or len(got) != n:
                self.stats.blocks_incomplete += 1
            else:
                s = block_slice(self._n_bytes, block)
                data = b"".join(got[i] for i in range(n))[: s.stop - s.start]
                if zlib.crc32(data) == frame["crc"]:
                    self._good[block] = data
                    self.stats.blocks_ok += 1
                else:
                    self.stats.block_crc_errors += 1
        self._pending.discard(block)
        if not self._pending:
            return self._next_window(now)
        return []
