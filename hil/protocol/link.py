"""Bus glue: send with back-pressure retry, receive+decode with counters, upload drivers.

The protocol state machines are pure; these helpers connect them to a
``can.BusABC`` (python-can ``virtual`` bus in tests, ``socketcan`` on vcan or
real hardware).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass

import can

from hil.errors import ForeignFrame, FrameError, UploadError
from hil.protocol.codec import Codec, Frame, Offset
from hil.protocol.upload import UploadReceiver, UploadSender


@dataclass
class RxCounters:
    """Frames received and classified by :class:`FrameReader`."""

    frames: int = 0
    foreign: int = 0
    malformed: int = 0


def send_all(
    bus: can.BusABC, msgs: Iterable[can.Message], *, retry_s: float = 1.0, gap_s: float = 0.0
) -> int:
    """Send *msgs* in order; on a full TX queue (``CanOperationError``) retry for
    up to *retry_s* s per frame. *gap_s* (s) is an optional pause between frames.

    Returns:
        Number of frames sent.
    """
    n = 0
    for msg in msgs:
        deadline = time.monotonic() + retry_s
        while True:
            try:
                bus.send(msg)
                break
            except can.CanOperationError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.0005)
        n += 1
        if gap_s:
            time.sleep(gap_s)
    return n


class FrameReader:
    """Receive and decode this bench's frames; foreign and malformed frames are
    ignored and counted in :attr:`counters` (never raised)."""

    def __init__(self, bus: can.BusABC, codec: Codec) -> None:
        self.bus = bus
        self.codec = codec
        self.counters = RxCounters()
        self.last_error: str | None = None

    def read(self, timeout_s: float) -> Frame | None:
        """Next valid frame within *timeout_s* s, or ``None``."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = max(0.0, deadline - time.monotonic())
            msg = self.bus.recv(timeout=remaining)
            if msg is None:
                return None
            self.counters.frames += 1
            try:
                return self.codec.decode(msg)
            except ForeignFrame:
                self.counters.foreign += 1
            except FrameError as exc:
                self.counters.malformed += 1
                self.last_error = str(exc)
            if time.monotonic() >= deadline:
                return None


def fetch_upload(
    bus: can.BusABC, codec: Codec, receiver: UploadReceiver, *, timeout_s: float = 30.0,
    reader: FrameReader | None = None,
) -> bytes:
    """Run *receiver* on *bus* until the record is verified.

    Raises:
        UploadError: the receiver gave up or *timeout_s* (s) elapsed.
    """
    rd = reader or FrameReader(bus, codec)
    t_end = time.monotonic() + timeout_s
    send_all(bus, receiver.start(time.monotonic()))
    while not (receiver.done or receiver.failed):
        now = time.monotonic()
        if now > t_end:
            raise UploadError(f"upload not finished after {timeout_s} s ({receiver.stats})")
        frame = rd.read(min(0.02, receiver.timeout_s / 4))
        now = time.monotonic()
        if frame is not None:
            send_all(bus, receiver.feed(frame, now))
        send_all(bus, receiver.poll(now))
    return receiver.record()


class UploadServer:
    """Bench-side thread answering UPLOAD_REQUESTs of *session_id* from *sender*.

    A stand-in for :class:`hil.bench.endpoint.BenchEndpoint` in upload-only tests; use as
    a context manager.
    """

    def __init__(
        self, bus: can.BusABC, codec: Codec, sender: UploadSender, session_id: int,
        *, gap_s: float = 0.0,
    ) -> None:
        self.bus = bus
        self.codec = codec
        self.sender = sender
        self.session_id = session_id
        self.gap_s = gap_s
        self.reader = FrameReader(bus, codec)
        self.refused = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="upload-server", daemon=True)
        self.exception: BaseException | None = None

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                fr = self.reader.read(0.02)
                if fr is None or fr.offset is not Offset.UPLOAD_REQUEST:
                    continue
                if fr["session_id"] != self.session_id:
                    self.refused += 1
                    continue
                send_all(
                    self.bus, self.sender.handle_request(fr["base_block"], fr["block_mask"]),
                    gap_s=self.gap_s,
                )
        except BaseException as exc:  # noqa: BLE001 - re-raised by __exit__ in the caller's thread
            self.exception = exc

    def __enter__(self) -> UploadServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        if self.exception is not None:
            raise self.exception
