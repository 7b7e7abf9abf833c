"""Host side of the protocol: :class:`BenchClient` (one bench, one session), per PROTOCOL.md.

One campaign thread drives a client: every wait goes through :meth:`BenchClient.pump`, which
reads and dispatches frames in bounded slices (:data:`RX_SLICE` frames a call, so a receive
backlog never delays a command's resend; full slices are counted). HOST_HEARTBEAT goes out
every 100 ms while a session is held from a thread of its own (:class:`hil.host.keepalive.KeepAlive`),
on time whatever the campaign thread does, but only while that thread makes progress: stuck
for more than half the lease (blocked on a lock, an I/O that does not return) or stopped with
the whole process, the host stops heartbeating and the bench's watchdog takes the valve to the
safe state one lease later. Frames go out under one send lock (the keep-alive and the
campaign thread share the bus: python-can's buses allow one sender and one receiver thread at
a time, as ``can.ThreadSafeBus`` assumes).

Robustness (the bus may drop, duplicate, reorder or even bit-flip frames):

* commands are resent with the same ``seq`` after ``reply_timeout_s`` (the bench answers
  repeats from its reply cache); replies are matched by command, seq and session id;
* parameters are verified against the PARAM_ACK echo (float32 bit patterns) and resent
  until equal; START carries their digest;
* IDENT and RESULT are accepted only after two identical copies; the heartbeat's boot
  counter / owner / state only after two consecutive identical heartbeats;
* the upload is verified block by block and as a whole (:class:`hil.protocol.upload.UploadReceiver`).

Errors are :class:`HilError` subclasses; times in s.
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Unpack

import can

from hil.errors import (
    BenchBusy,
    BenchFault,
    BenchRefused,
    BenchReset,
    BenchTimeout,
    BenchUnreachable,
    ForeignFrame,
    FrameError,
    HashMismatch,
    UploadError,
)
from hil.host.keepalive import KeepAlive, KeepAliveStats
from hil.protocol.codec import (
    HEARTBEAT_S,
    PARAM_OFFSETS,
    PARAM_SIGNALS,
    BenchState,
    Codec,
    ErrorCode,
    Frame,
    Limit,
    Offset,
    Outcome,
    dbc_hash,
)
from hil.protocol.link import send_all
from hil.protocol.params import BenchParams
from hil.protocol.record import BYTES_PER_SAMPLE
from hil.protocol.session import new_session_id
from hil.protocol.upload import UploadOptions, UploadReceiver, UploadStats

_F32 = struct.Struct("<f")
#: socketcan error class bit "bus off" in an error frame's id (linux/can/error.h CAN_ERR_BUSOFF)
CAN_ERR_BUSOFF = 0x40
#: most frames one :meth:`BenchClient.pump` call dispatches (the rest wait for the next call)
RX_SLICE = 64
#: the campaign thread is stuck after this fraction of the lease without progress (heartbeats stop)
STALL_FRACTION = 0.5


def f32_bits(value: float) -> bytes:
    """float32 bit pattern of *value* (for exact echo comparison)."""
    return _F32.pack(value)


@dataclass
class BenchInfo:
    """What pre-flight found: confirmed heartbeat fields and hashes."""

    state: BenchState
    last_error: int
    boot_counter: int
    session_owner: int
    config_hash: int
    dbc_hash: int


@dataclass
class ResultInfo:
    """A confirmed RESULT."""

    outcome: Outcome
    limit: Limit
    duration_ms: int


@dataclass
class ClientCounters:
    """Frames seen by the client; ``rx_full_slices``: pump calls that left frames queued (a
    receive backlog)."""

    frames: int = 0
    foreign: int = 0
    malformed: int = 0
    error_frames: int = 0
    bus_off: int = 0
    resends: int = 0
    stale_replies: int = 0
    heartbeats_sent: int = 0
    limit_notifications: int = 0
    rx_full_slices: int = 0
    last_malformed: str = ""
    errors: dict[str, int] = field(default_factory=dict)


class BenchClient:
    """Host side of one bench.

    Args:
        bus: bus to the bench (not shut down by the client).
        base_id: the bench's id window.
        config_hash: the host's expected controller-configuration hash.
        session_id: session id (default: random non-zero).
        lease_s: lease requested at TAKE [s] (0.1 .. 60).
        reply_timeout_s: resend a command after this long without reply [s].
        max_resends: resends per command before :class:`BenchTimeout`.
        clock: monotonic clock [s].

    The keep-alive's statistics of the last held session are :attr:`keepalive_stats`.
    """

    def __init__(
        self, bus: can.BusABC, *, base_id: int = 0x100, config_hash: int, session_id: int | None = None,
        lease_s: float = 1.0, reply_timeout_s: float = 0.25, max_resends: int = 8,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 0.1 <= lease_s <= 60.0:
            raise ValueError(f"lease_s must be in 0.1..60 s, got {lease_s}")
        if reply_timeout_s <= 0 or max_resends < 0:
            raise ValueError("reply_timeout_s must be > 0 and max_resends >= 0")
        self.bus = bus
        self.codec = Codec(base_id)
        self.config_hash = config_hash
        self.dbc_hash = dbc_hash()
        self.session_id = session_id if session_id is not None else new_session_id()
        if not 0 < self.session_id <= 0xFFFFFFFF:
            raise ValueError(f"session_id must be a non-zero uint32, got {self.session_id}")
        self.lease_s = lease_s
        self.reply_timeout_s = reply_timeout_s
        self.max_resends = max_resends
        self.clock = clock
        self.counters = ClientCounters()
        self._send_lock = threading.Lock()
        self._hb_seq = 0
        self._keepalive = KeepAlive(self._send_heartbeat, period_s=HEARTBEAT_S,
                                    stall_s=max(STALL_FRACTION * lease_s, 2 * HEARTBEAT_S), clock=clock)
        self._held = False
        self._seq = 0
        self._replies: list[Frame] = []
        self._idents: list[tuple[int, int]] = []
        self._results: list[tuple[int, int, int]] = []
        self._hb_last: tuple[int, int, int, int] | None = None
        self._hb_confirmed: tuple[int, int, int, int] | None = None
        self._hb_confirmed_at = -float("inf")
        self.heartbeats = 0
        self.boot_at_take: int | None = None
        self._rx: UploadReceiver | None = None
        self.upload_stats: UploadStats | None = None

    # ------------------------------------------------------------------ session and keep-alive
    @property
    def held(self) -> bool:
        """Whether this client holds the bench (heartbeats go out while it does)."""
        return self._held

    @held.setter
    def held(self, value: bool) -> None:
        value = bool(value)
        if value and not self._held:
            self._keepalive.hold()
        elif not value:
            self._keepalive.release()
        self._held = value

    @property
    def keepalive_stats(self) -> KeepAliveStats:
        """Heartbeats of the current (or last) held session: sent, gaps, stalls."""
        return self._keepalive.stats

    @property
    def stall_s(self) -> float:
        """The campaign thread counts as stuck after this long without progress [s]."""
        return self._keepalive.stall_s

    def _send_heartbeat(self) -> None:
        self._hb_seq = (self._hb_seq + 1) & 0xFF
        msg = self.codec.encode(Offset.HOST_HEARTBEAT, session_id=self.session_id, seq=self._hb_seq)
        with self._send_lock:
            send_all(self.bus, [msg], retry_s=0.5 * HEARTBEAT_S)
        self.counters.heartbeats_sent += 1

    def _lost(self, what: str) -> str:
        """*what* (the bench dropped us), with the host's own stall if it explains it."""
        st = self._keepalive.stats
        stall = max(st.max_gap_s, st.longest_stall_s)
        if stall > self.lease_s:
            why = "its campaign thread made no progress" if st.longest_stall_s >= st.max_gap_s - HEARTBEAT_S \
                else "this process was not scheduled"
            return (f"{what}; the host stalled for {stall:.2f} s ({why}; the longest heartbeat gap on the "
                    f"host's clock was {st.max_gap_s:.2f} s against a lease of {self.lease_s:g} s)")
        return what

    # ------------------------------------------------------------------ low level
    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    def send(self, msgs: list[can.Message]) -> None:
        """Send frames in order (retrying a full TX queue briefly; ``can.CanOperationError``
        propagates), each under the send lock it shares with the keep-alive."""
        for msg in msgs:
            self._keepalive.progress()
            with self._send_lock:
                send_all(self.bus, [msg], retry_s=0.5)

    def pump(self, timeout: float) -> int:
        """Receive and dispatch frames for up to *timeout* s, returning early once something
        arrived (at most :data:`RX_SLICE` frames a call: a backlog waits for the next call,
        counted in ``counters.rx_full_slices``). Returns the number of frames dispatched."""
        ka = self._keepalive
        deadline = self.clock() + timeout
        while True:
            ka.progress()
            msg = self.bus.recv(timeout=max(0.0, min(deadline - self.clock(), 0.05)))
            n = 0
            while msg is not None:
                self._dispatch(msg)
                n += 1
                if n >= RX_SLICE:
                    self.counters.rx_full_slices += 1
                    break
                msg = self.bus.recv(timeout=0.0)
            ka.progress()
            if n or self.clock() >= deadline:
                return n

    def _dispatch(self, msg: can.Message) -> None:
        c = self.counters
        c.frames += 1
        if msg.is_error_frame:
            c.error_frames += 1
            if msg.arbitration_id & CAN_ERR_BUSOFF:
                c.bus_off += 1
            return
        try:
            fr = self.codec.decode(msg)
        except ForeignFrame:
            c.foreign += 1
            return
        except FrameError as exc:
            c.malformed += 1
            c.last_malformed = str(exc)
            return
        off = fr.offset
        now = self.clock()
        if off is Offset.BENCH_HEARTBEAT:
            self.heartbeats += 1
            key = (fr["state"], fr["last_error"], fr["boot_counter"], fr["session_owner"])
            if key == self._hb_last:
                self._hb_confirmed = key
                self._hb_confirmed_at = now
            self._hb_last = key
        elif off is Offset.IDENT:
            self._idents.append((fr["config_hash"], fr["dbc_hash"]))
        elif off is Offset.RESULT:
            if fr["session_id"] == self.session_id:
                self._results.append((fr["outcome"], fr["limit"], fr["duration_ms"]))
        elif off in (Offset.UPLOAD_INFO, Offset.UPLOAD_DATA, Offset.UPLOAD_BLOCK_CRC):
            if self._rx is not None:
                self.send(self._rx.feed(fr, now))
        elif off in (Offset.CMD_ACK, Offset.ERROR, Offset.PARAM_ACK):
            if off is Offset.ERROR and fr["error_code"] == ErrorCode.LIMIT and fr["session_id"] == self.session_id:
                self.counters.limit_notifications += 1  # the bench's fault notification (RESULT follows)
                return
            self._replies.append(fr)
            if len(self._replies) > 256:
                del self._replies[:128]
        # host->bench frames of other hosts on the bus: ignored

    # ------------------------------------------------------------------ confirmed state
    @property
    def confirmed_heartbeat(self) -> tuple[int, int, int, int] | None:
        """(state, last_error, boot_counter, session_owner) seen in two consecutive heartbeats."""
        return self._hb_confirmed

    def ident_round_trip(self, timeout_s: float = 1.0) -> bool:
        """Send one IDENT_REQUEST and pump until an IDENT answers it (or *timeout_s* passes);
        returns whether one did. A round trip through both sides that changes no state (what
        ``mptsc benchmark can`` times)."""
        seen = len(self._idents)
        self.send([self.codec.encode(Offset.IDENT_REQUEST, session_id=0, seq=0)])
        deadline = self.clock() + timeout_s
        while len(self._idents) == seen and self.clock() < deadline:
            self.pump(0.05)
        return len(self._idents) > seen

    def _confirmed_ident(self) -> tuple[int, int] | None:
        seen: dict[tuple[int, int], int] = {}
        for key in self._idents:
            seen[key] = seen.get(key, 0) + 1
            if seen[key] >= 2:
                return key
        return None

    def check_reset(self) -> None:
        """Raise :class:`BenchFault` if a confirmed heartbeat shows FAULT, :class:`BenchReset`
        if it shows another boot counter than at TAKE, or another owner while we hold the bench."""
        hb = self._hb_confirmed
        if hb is None or self.boot_at_take is None:
            return
        if hb[0] == BenchState.FAULT:
            self.held = False
            raise BenchFault(f"bench 0x{self.codec.base_id:03X} is in FAULT (last error {hb[1]}); it needs a reset")
        if hb[2] != self.boot_at_take:
            self.held = False
            raise BenchReset(f"bench rebooted: boot counter {self.boot_at_take} -> {hb[2]}")
        if self.held and hb[3] != self.session_id:
            self.held = False
            raise BenchReset(self._lost(f"bench lost our session 0x{self.session_id:08X} "
                                        f"(owner now 0x{hb[3]:08X}, last error {hb[1]})"))

    # ------------------------------------------------------------------ pre-flight
    def preflight(self, timeout_s: float = 5.0, *, require_idle: bool = True) -> BenchInfo:
        """Check the bench is reachable, free and IDLE, and that both hashes match, all within
        *timeout_s*. A bench held by another session (e.g. a tuner that just died: its lease
        runs out within ``lease_ms``) or not yet IDLE is watched until the deadline.

        Raises:
            BenchUnreachable: no confirmed heartbeat and IDENT within *timeout_s*.
            HashMismatch: config or DBC hash differs (names both values), at once.
            BenchBusy: still owned by another session / not IDLE at the deadline.
        """
        t0 = self.clock()
        deadline = t0 + timeout_s
        self._idents.clear()
        next_req = 0.0
        info = None
        while True:
            now = self.clock()
            if now >= deadline:
                break
            if now >= next_req and self._confirmed_ident() is None:
                self.send([self.codec.encode(Offset.IDENT_REQUEST, session_id=0, seq=self._next_seq())])
                next_req = now + self.reply_timeout_s
            self.pump(min(0.05, max(deadline - now, 0.0)))
            ident = self._confirmed_ident()
            hb = self._hb_confirmed
            if ident is None or hb is None:
                continue
            info = BenchInfo(BenchState(hb[0]) if hb[0] in BenchState._value2member_map_ else BenchState.FAULT,
                             hb[1], hb[2], hb[3], ident[0], ident[1])
            problems = []
            if info.config_hash != self.config_hash:
                problems.append(f"config hash: bench 0x{info.config_hash:08X}, host 0x{self.config_hash:08X}")
            if info.dbc_hash != self.dbc_hash:
                problems.append(f"DBC hash: bench 0x{info.dbc_hash:08X}, host 0x{self.dbc_hash:08X}")
            if problems:
                raise HashMismatch(f"bench 0x{self.codec.base_id:03X} does not match this host: " + "; ".join(problems))
            if info.state is BenchState.FAULT:
                raise BenchFault(f"bench 0x{self.codec.base_id:03X} is in FAULT; it needs a reset")
            free = info.session_owner in (0, self.session_id)
            idle = not require_idle or info.state is BenchState.IDLE or info.session_owner == self.session_id
            if free and idle:
                return info
        if info is None:
            got = "heartbeats" if self.heartbeats else "no heartbeat"
            raise BenchUnreachable(
                f"bench at base id 0x{self.codec.base_id:03X} not reachable within {timeout_s:g} s "
                f"({got}, {len(self._idents)} IDENT; frames seen {self.counters.frames})"
            )
        if info.session_owner not in (0, self.session_id):
            raise BenchBusy(f"bench 0x{self.codec.base_id:03X} is in use by session 0x{info.session_owner:08X} "
                            f"(still after {timeout_s:g} s)")
        raise BenchBusy(f"bench 0x{self.codec.base_id:03X} is {info.state.name}, not IDLE (after {timeout_s:g} s)")

    # ------------------------------------------------------------------ commands
    def _command(self, offset: Offset, accept: Callable[[Frame], bool] | None = None,
                 **signals: int) -> Frame:
        """Send a seq command, resend on timeout, return the matching CMD_ACK or ERROR."""
        seq = self._next_seq()
        msg = self.codec.encode(offset, session_id=self.session_id, seq=seq, **signals)
        self._replies.clear()
        for attempt in range(self.max_resends + 1):
            if attempt:
                self.counters.resends += 1
            self.send([msg])
            deadline = self.clock() + self.reply_timeout_s
            while self.clock() < deadline:
                self.pump(min(0.01, max(deadline - self.clock(), 0.0)))
                for fr in self._replies:
                    if fr.offset in (Offset.CMD_ACK, Offset.ERROR) and fr["command"] == int(offset) \
                            and fr["seq"] == seq and fr["session_id"] == self.session_id:
                        self._replies.remove(fr)
                        if fr.offset is Offset.ERROR:
                            code = ErrorCode(fr["error_code"]) if fr["error_code"] in ErrorCode._value2member_map_ \
                                else ErrorCode.INTERNAL
                            self.counters.errors[code.name] = self.counters.errors.get(code.name, 0) + 1
                            if accept is not None and accept(fr):
                                return fr
                            if self.held and code in (ErrorCode.NOT_TAKEN, ErrorCode.WRONG_SESSION):
                                self.held = False
                                raise BenchReset(self._lost(
                                    f"{offset.name}: bench no longer holds our session ({code.name})"))
                            raise BenchRefused(f"{offset.name} refused: {code.name}", code)
                        return fr
                self.check_reset()
        raise BenchTimeout(f"{offset.name}: no reply after {self.max_resends + 1} tries "
                           f"({self.reply_timeout_s:g} s each)")

    def take(self, busy_timeout_s: float | None = None) -> None:
        """TAKE the bench (and confirm IDENT again). A bench owned by another session is
        retried until *busy_timeout_s* (default lease + 0.5 s), then :class:`BenchBusy`."""
        deadline = self.clock() + (self.lease_s + 0.5 if busy_timeout_s is None else busy_timeout_s)
        while True:
            self._idents.clear()
            try:
                self._command(Offset.TAKE, lease_ms=int(round(self.lease_s * 1000)))
                break
            except BenchRefused as exc:
                if exc.code is not ErrorCode.WRONG_SESSION or self.clock() >= deadline:
                    if exc.code is ErrorCode.WRONG_SESSION:
                        raise BenchBusy(f"bench 0x{self.codec.base_id:03X} is in use by another session") from exc
                    raise
                self.pump(0.05)
        self.held = True
        # the boot counter at TAKE: wait for a confirmed heartbeat showing us as owner
        deadline = self.clock() + max(1.0, 4 * HEARTBEAT_S + self.reply_timeout_s)
        while self.clock() < deadline:
            hb = self._hb_confirmed
            if hb is not None and hb[3] == self.session_id:
                self.boot_at_take = hb[2]
                break
            self.pump(0.02)
        else:
            raise BenchTimeout("TAKE: no confirmed heartbeat showing our session")
        ident = self._confirmed_ident()
        if ident is None:
            for _ in range(self.max_resends + 1):
                self.send([self.codec.encode(Offset.IDENT_REQUEST, session_id=self.session_id, seq=self._next_seq())])
                self.pump(self.reply_timeout_s)
                ident = self._confirmed_ident()
                if ident is not None:
                    break
        if ident != (self.config_hash, self.dbc_hash):
            got = "no confirmed IDENT" if ident is None else f"config hash 0x{ident[0]:08X}, DBC hash 0x{ident[1]:08X}"
            self.release()
            raise HashMismatch(f"bench 0x{self.codec.base_id:03X} IDENT after TAKE: {got}; host expects "
                               f"config hash 0x{self.config_hash:08X}, DBC hash 0x{self.dbc_hash:08X}")

    def write_params(self, params: BenchParams) -> BenchParams:
        """Write the six parameters (float32) and verify every PARAM_ACK echo; returns the
        float32 set now held by the bench."""
        p32 = params.as_float32()
        values = p32.values()
        pending = set(range(len(PARAM_OFFSETS)))
        msgs = {
            i: self.codec.encode(PARAM_OFFSETS[i], session_id=self.session_id, **{PARAM_SIGNALS[i]: values[i]})
            for i in pending
        }
        self._replies.clear()
        for attempt in range(self.max_resends + 1):
            if attempt:
                self.counters.resends += len(pending)
            self.send([msgs[i] for i in sorted(pending)])
            deadline = self.clock() + self.reply_timeout_s
            while pending and self.clock() < deadline:
                self.pump(min(0.01, max(deadline - self.clock(), 0.0)))
                for fr in list(self._replies):
                    if fr.offset is Offset.PARAM_ACK:
                        self._replies.remove(fr)
                        i = fr["param_index"]
                        if i not in pending or i >= len(PARAM_SIGNALS):
                            continue
                        echo = fr.signals.get(PARAM_SIGNALS[i])
                        if echo is None:
                            continue
                        same = (echo == values[i]) if i == 5 else (f32_bits(float(echo)) == f32_bits(values[i]))
                        if same:
                            pending.discard(i)
                        else:
                            self.counters.stale_replies += 1
                    elif fr.offset is Offset.ERROR and fr["session_id"] == self.session_id \
                            and Offset.PARAM_Q11 <= fr["command"] <= Offset.PARAM_SCENARIO:
                        self._replies.remove(fr)
                        code = fr["error_code"]
                        if code == ErrorCode.BAD_VALUE:
                            raise BenchRefused(f"{Offset(fr['command']).name} refused: BAD_VALUE", ErrorCode.BAD_VALUE)
                        if code in (ErrorCode.NOT_TAKEN, ErrorCode.WRONG_SESSION):
                            self.check_reset()
                            raise BenchReset(self._lost(f"parameter write refused: {ErrorCode(code).name}"))
                self.check_reset()
            if not pending:
                return p32
        raise BenchTimeout(f"parameters {sorted(PARAM_SIGNALS[i] for i in pending)} not acknowledged "
                           f"after {self.max_resends + 1} tries")

    def start(self, params: BenchParams) -> None:
        """START with the digest of the float32 *params*. The bench state confirmed before it
        (e.g. UPLOADING of the previous experiment) is forgotten: what :meth:`wait_result`
        goes by comes from heartbeats received after this call."""
        self._results.clear()
        self._hb_last = None
        self._hb_confirmed = None
        self._hb_confirmed_at = -float("inf")
        self._command(Offset.START, param_digest=params.as_float32().digest())

    def abort(self) -> None:
        """ABORT the running experiment (safe state on the bench)."""
        self._command(Offset.ABORT, reason=0)

    def wait_result(self, timeout_s: float, poll_after_s: float | None = None) -> tuple[int, int, int]:
        """Wait for the first RESULT of our session (unconfirmed); raises BenchTimeout/BenchReset.

        A lost RESULT is asked for again (UPLOAD_REQUEST with mask 0, answered with RESULT +
        UPLOAD_INFO once the bench is UPLOADING) every ``reply_timeout_s`` while a heartbeat
        confirmed since START shows the bench UPLOADING for us, and - only when no heartbeat was
        confirmed for four heartbeat periods (the bus loses them too) - after *poll_after_s* [s]
        (the expected run time). A bench that is still RUNNING is never asked (it would answer
        NO_RECORD).
        """
        t0 = self.clock()
        deadline = t0 + timeout_s
        poll_from = t0 + (timeout_s if poll_after_s is None else poll_after_s)
        next_poll = float("inf")
        blind_s = 4 * HEARTBEAT_S + self.reply_timeout_s
        while not self._results or self._results[0][0] == Outcome.FAULT:
            now = self.clock()
            if now >= deadline:
                if self._results:
                    raise BenchFault("bench reported RESULT(FAULT)")
                raise BenchTimeout(f"no RESULT within {timeout_s:g} s")
            hb = self._hb_confirmed
            uploading = hb is not None and hb[0] == BenchState.UPLOADING and hb[3] == self.session_id
            blind = now >= poll_from and now - self._hb_confirmed_at > blind_s
            if not (uploading or blind):
                next_poll = float("inf")
            elif next_poll == float("inf"):
                next_poll = now
            if now >= next_poll:
                self.send([self.codec.encode(Offset.UPLOAD_REQUEST, session_id=self.session_id,
                                             base_block=0, block_mask=0)])
                next_poll = now + self.reply_timeout_s
            self.pump(min(0.02, max(min(deadline, next_poll) - now, 0.0)))
            self.check_reset()
        return self._results[0]

    def _confirmed_result(self) -> ResultInfo | None:
        seen: dict[tuple[int, int, int], int] = {}
        for key in self._results:
            seen[key] = seen.get(key, 0) + 1
            if seen[key] >= 2 and key[0] in Outcome._value2member_map_ and key[1] in Limit._value2member_map_:
                return ResultInfo(Outcome(key[0]), Limit(key[1]), key[2])
        return None

    def fetch(self, total_timeout_s: float = 30.0,
              **rx_kwargs: Unpack[UploadOptions]) -> tuple[bytes, int, ResultInfo]:
        """Fetch and verify the record; returns (record bytes, n_samples, confirmed RESULT).

        Raises:
            UploadError: the upload failed its checks; BenchTimeout, BenchReset.
        """
        rx = UploadReceiver(self.codec, self.session_id, **rx_kwargs)
        self._rx = rx
        deadline = self.clock() + total_timeout_s
        try:
            self.send(rx.start(self.clock()))
            while not (rx.done or rx.failed):
                if self.clock() > deadline:
                    raise BenchTimeout(f"upload not finished after {total_timeout_s:g} s ({rx.stats})")
                self.pump(min(0.01, rx.timeout_s / 4))
                self.send(rx.poll(self.clock()))
                self.check_reset()
            self.upload_stats = rx.stats
            record = rx.record()
            for _ in range(12):
                res = self._confirmed_result()
                if res is not None:
                    break
                self.send([self.codec.encode(Offset.UPLOAD_REQUEST, session_id=self.session_id,
                                             base_block=0, block_mask=0)])
                self.pump(self.reply_timeout_s / 2)
                self.check_reset()
            else:
                raise BenchTimeout("no two identical RESULT copies")
        finally:
            self._rx = None
        if len(record) != rx.n_samples * BYTES_PER_SAMPLE:
            raise UploadError("record length does not match UPLOAD_INFO")
        return record, rx.n_samples, res

    def upload_done(self) -> None:
        """UPLOAD_DONE(verified=1): the bench discards the record and goes IDLE."""
        self._command(Offset.UPLOAD_DONE, verified=1,
                      accept=lambda fr: fr["error_code"] == ErrorCode.BAD_STATE and fr["state"] == BenchState.IDLE)

    def release(self) -> None:
        """RELEASE the bench (a bench that already dropped us counts as released). Heartbeats
        stop first: RELEASE and its resends renew the lease themselves, and a heartbeat that
        crosses the acknowledgement would only be refused."""
        if not self.held:
            return
        self._keepalive.release()
        try:
            self._command(Offset.RELEASE,
                          accept=lambda fr: fr["error_code"] in (ErrorCode.NOT_TAKEN, ErrorCode.WRONG_SESSION))
        finally:
            self.held = False
