"""Bench side of the protocol: :class:`BenchEndpoint`, the state machine of ``PROTOCOL.md``.

The endpoint is handed a ``can.BusABC`` and an experiment engine (the emulator's
:class:`hil.bench.emulator.ValveBenchEngine`, or anything with its methods) and runs one loop
(:meth:`BenchEndpoint.step`, or :meth:`serve` / a thread via the context manager):

* frames are classified by :class:`hil.protocol.link.FrameReader`-like counting: foreign frames
  (other windows, extended ids, error/remote frames) and malformed ones (wrong length,
  unknown offset, undecodable) are counted and never raise;
* commands with a ``seq`` (TAKE, RELEASE, START, ABORT, UPLOAD_DONE) whose bytes repeat the
  last executed copy are answered from a reply cache (duplicates and host resends are
  idempotent, PROTOCOL.md "resend with the same seq");
* while RUNNING the engine advances in slices (``slice_s`` of simulated time); between
  slices pending frames are handled, so ABORT and the lease watchdog act within one slice;
* a limit hit or a divergence aborts to the safe state (coil current 0) and ends with
  RESULT(LIMIT_ABORT, limit) and ``last_error = LIMIT``; a lease expiry while RUNNING is the
  watchdog: safe state, RESULT(WATCHDOG_ABORT), ``last_error = WATCHDOG``, IDLE;
* an internal error (exception in the engine, unencodable record) puts the bench into FAULT
  (safe state, only heartbeats and IDENT), left only by :meth:`reset` (boot counter + 1).

Upload answers follow PROTOCOL.md; an UPLOAD_REQUEST with ``block_mask = 0`` is answered with
RESULT followed by UPLOAD_INFO, so the host can confirm both by identical copies.
Times in s (``clock``: ``time.monotonic`` by default).

Log (logger ``mptsc.hil.bench.endpoint``, no handler configured here): INFO for sessions taken
and released, experiments started and finished, reboots; WARNING for lease expiries, watchdog
and limit aborts and the first of a run of send errors; ERROR for a FAULT; DEBUG for refused
commands.
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can

from hil.errors import ForeignFrame, FrameError, RecordError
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
from hil.protocol.record import SAMPLE_RATE_HZ, encode_record
from hil.protocol.session import Lease
from hil.protocol.upload import UploadSender

#: commands carrying a seq whose replies are cached for idempotent repeats
_SEQ_COMMANDS = frozenset({Offset.TAKE, Offset.RELEASE, Offset.START, Offset.ABORT, Offset.UPLOAD_DONE})
_HOST_OFFSETS = frozenset(o for o in Offset if o < Offset.BENCH_HEARTBEAT)
_F32 = struct.Struct("<f")

log = logging.getLogger(f"mptsc.{__name__}")


@dataclass
class BenchCounters:
    """What the endpoint received, refused and did (for ``mptsc bench status`` and tests)."""

    frames: int = 0
    foreign: int = 0
    malformed: int = 0
    unexpected: int = 0  # our window but a bench->host frame (another bench with our base id?)
    refused: int = 0  # ERROR replies sent
    duplicates: int = 0  # answered from the reply cache
    experiments: int = 0
    limit_aborts: int = 0
    watchdog_aborts: int = 0
    host_aborts: int = 0
    uploads: int = 0
    send_errors: int = 0
    last_send_error: str = ""
    last_malformed: str = ""
    errors: dict[str, int] = field(default_factory=dict)


def _f32(value: float) -> float:
    return _F32.unpack(_F32.pack(value))[0]


class BenchEndpoint:
    """The bench's CAN node.

    Args:
        bus: the bus (virtual, socketcan, ...); not shut down by the endpoint.
        engine: experiment engine (``check``, ``begin``, ``advance``, ``abort``, ``record``,
            ``discard``, ``expected_samples``, ``n_scenarios``).
        config_hash: this bench's controller-configuration hash (IDENT).
        base_id: CAN id of offset 0.
        boot_counter: boot counter reported in BENCH_HEARTBEAT.
        slice_s: simulated time per engine slice [s].
        realtime: pace the engine to wall-clock time (else as fast as possible).
        clock: monotonic clock [s].
        upload_gap_s: pause between upload frames [s] (0 = none).
    """

    def __init__(
        self, bus: can.BusABC, engine: Any, *, config_hash: int, base_id: int = 0x100,
        boot_counter: int = 1, slice_s: float = 0.005, realtime: bool = False,
        clock: Callable[[], float] = time.monotonic, upload_gap_s: float = 0.0,
    ) -> None:
        if not 0 <= config_hash <= 0xFFFFFFFF:
            raise ValueError(f"config_hash must be a uint32, got {config_hash}")
        if not slice_s > 0:
            raise ValueError(f"slice_s must be > 0 s, got {slice_s}")
        self.bus = bus
        self.engine = engine
        self.codec = Codec(base_id)
        self.config_hash = config_hash
        self.dbc_hash = dbc_hash()
        self.boot_counter = boot_counter & 0xFFFF
        self.slice_s = slice_s
        self.realtime = realtime
        self.clock = clock
        self.upload_gap_s = upload_gap_s
        self.counters = BenchCounters()
        self.exception: BaseException | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._reset_requested = False
        self._thread: threading.Thread | None = None
        self._init_state()

    # ------------------------------------------------------------------ state
    def _init_state(self) -> None:
        self.state = BenchState.IDLE
        self.last_error = ErrorCode.NONE
        self.lease = Lease()
        self._params: list[float | int | None] = [None] * len(PARAM_OFFSETS)
        self._cache: OrderedDict[tuple[int, bytes], list[can.Message]] = OrderedDict()
        self._sender: UploadSender | None = None
        self._result: can.Message | None = None
        self._next_hb = 0.0
        self._run_t0 = 0.0
        self._run_sim_s = 0.0
        self.last_outcome: Outcome | None = None
        self.last_limit: Limit = Limit.NONE
        self._run_owner = 0
        self._run_seq = 0
        self.fault_reason = ""

    @property
    def session_owner(self) -> int:
        """Current owner's session id (0 = free)."""
        return self.lease.owner

    def reset(self) -> None:
        """Simulated reboot (thread-safe): safe state, everything forgotten, boot counter + 1.
        Takes effect in the endpoint's loop."""
        with self._lock:
            self._reset_requested = True

    def _do_reset(self) -> None:
        self.engine.abort()
        self.engine.discard()
        self.boot_counter = (self.boot_counter + 1) & 0xFFFF
        self._init_state()
        log.info("reboot: safe state, boot counter %d", self.boot_counter)

    # ------------------------------------------------------------------ sending
    def _send(self, msgs: list[can.Message]) -> None:
        """Send; a bus that refuses (bus off, TX queue full beyond the retry) is counted, never
        fatal - the host's resends and the watchdog cover lost frames."""
        try:
            send_all(self.bus, msgs, gap_s=self.upload_gap_s)
        except can.CanError as exc:
            if self.counters.last_send_error != str(exc):  # once per kind, not per frame
                log.warning("send error: %s (counted in send_errors)", exc)
            self.counters.send_errors += 1
            self.counters.last_send_error = str(exc)

    def _heartbeat(self) -> can.Message:
        return self.codec.encode(
            Offset.BENCH_HEARTBEAT, state=int(self.state), last_error=int(self.last_error),
            boot_counter=self.boot_counter, session_owner=self.lease.owner,
        )

    def _ident(self) -> can.Message:
        return self.codec.encode(Offset.IDENT, config_hash=self.config_hash, dbc_hash=self.dbc_hash)

    def _ack(self, fr: Frame, session_id: int) -> can.Message:
        return self.codec.encode(
            Offset.CMD_ACK, session_id=session_id, command=int(fr.offset),
            seq=int(fr.signals.get("seq", 0)), state=int(self.state),
        )

    def _error(self, fr: Frame, code: ErrorCode) -> can.Message:
        self.counters.refused += 1
        self.counters.errors[code.name] = self.counters.errors.get(code.name, 0) + 1
        log.debug("refused %s of session %d: %s", fr.offset.name, int(fr.signals.get("session_id", 0)), code.name)
        return self.codec.encode(
            Offset.ERROR, session_id=int(fr.signals.get("session_id", 0)), command=int(fr.offset),
            seq=int(fr.signals.get("seq", 0)), error_code=int(code), state=int(self.state),
        )

    # ------------------------------------------------------------------ receiving
    def _classify(self, msg: can.Message) -> Frame | None:
        self.counters.frames += 1
        try:
            fr = self.codec.decode(msg)
        except ForeignFrame:
            self.counters.foreign += 1
            return None
        except FrameError as exc:
            self.counters.malformed += 1
            self.counters.last_malformed = str(exc)
            return None
        if fr.offset not in _HOST_OFFSETS:
            self.counters.unexpected += 1
            return None
        return fr

    def _check_lease(self, now: float) -> None:
        if self.lease.owner and now >= self.lease.expires_at:
            was_running = self.state is BenchState.RUNNING
            owner = self.lease.owner
            self.lease.expire(now)
            if self.state is BenchState.FAULT:  # PROTOCOL.md: FAULT is left only by a reset
                log.warning("lease of session %d expired (bench in FAULT)", owner)
                return
            log.warning("lease of session %d expired%s", owner, " while running: watchdog abort" if was_running else "")
            if was_running:
                self.engine.abort()
                self.counters.watchdog_aborts += 1
                self._send([self.codec.encode(
                    Offset.RESULT, session_id=owner, outcome=int(Outcome.WATCHDOG_ABORT),
                    limit=int(Limit.NONE), duration_ms=self._duration_ms(),
                )])
                self.last_outcome = Outcome.WATCHDOG_ABORT
                self.last_error = ErrorCode.WATCHDOG
            else:
                self.last_error = ErrorCode.LEASE_EXPIRED
            self._to_idle()

    def _to_idle(self) -> None:
        self.state = BenchState.IDLE
        self._params = [None] * len(PARAM_OFFSETS)
        self._sender = None
        self._result = None
        self.engine.discard()

    def _arrival(self, msg: can.Message) -> float:
        """When *msg* arrived, on :attr:`clock`: frames that queued up while the bench was
        busy renew the lease as of their arrival, so a stall of the bench itself is never
        taken for a silent host."""
        now = self.clock()
        if msg.timestamp:
            age = time.time() - msg.timestamp
            if 0.0 < age < 5.0:
                return now - age
        return now

    def handle(self, msg: can.Message) -> None:
        """Process one received frame (never raises for bad frames)."""
        fr = self._classify(msg)
        if fr is None:
            return
        now = self._arrival(msg)
        self._check_lease(now)
        if self.state is BenchState.FAULT:
            if fr.offset is Offset.IDENT_REQUEST:
                self._send([self._ident()])
            else:
                self._send([self._error(fr, ErrorCode.INTERNAL)])
            return
        key = (int(fr.offset), bytes(msg.data))
        if fr.offset in _SEQ_COMMANDS and key in self._cache and self.lease.owner == fr["session_id"] != 0:
            self.counters.duplicates += 1
            self.lease.check(fr["session_id"], now)
            self._send(self._cache[key])
            return
        replies = self._dispatch(fr, now)
        if fr.offset in _SEQ_COMMANDS:
            self._cache[key] = replies
            while len(self._cache) > 16:
                self._cache.popitem(last=False)
        self._send(replies)

    def _dispatch(self, fr: Frame, now: float) -> list[can.Message]:
        off = fr.offset
        if off is Offset.IDENT_REQUEST:
            return [self._ident()]
        sid = int(fr["session_id"])
        if off is Offset.TAKE:
            before = self.lease.owner
            err = self.lease.take(sid, fr["lease_ms"] / 1000.0, now)
            if err is not ErrorCode.NONE:
                return [self._error(fr, err)]
            if before != sid:
                log.info("session %d took the bench (lease %d ms)", sid, int(fr["lease_ms"]))
            self.last_error = ErrorCode.NONE
            return [self._ack(fr, sid), self._ident()]
        err = self.lease.check(sid, now)
        if err is not ErrorCode.NONE:
            return [self._error(fr, err)]
        if off is Offset.HOST_HEARTBEAT:
            return []
        if off is Offset.RELEASE:
            if self.state is BenchState.RUNNING:
                self._abort(Outcome.HOST_ABORT)
            self._to_idle()
            self.lease.owner = 0
            log.info("session %d released the bench", sid)
            return [self._ack(fr, sid)]
        if off in PARAM_OFFSETS:
            return self._on_param(fr, sid)
        if off is Offset.START:
            return self._on_start(fr, sid, now)
        if off is Offset.ABORT:
            if self.state is BenchState.RUNNING:
                out = [self._ack(fr, sid)]
                out += self._abort(Outcome.HOST_ABORT)
                return out
            return [self._ack(fr, sid)]
        if off is Offset.UPLOAD_REQUEST:
            if self.state is not BenchState.UPLOADING or self._sender is None:
                return [self._error(fr, ErrorCode.NO_RECORD)]
            out = self._sender.handle_request(int(fr["base_block"]), int(fr["block_mask"]))
            if int(fr["block_mask"]) == 0 and self._result is not None:
                out.insert(0, self._result)
            return out
        if off is Offset.UPLOAD_DONE:
            if self.state is not BenchState.UPLOADING:
                return [self._error(fr, ErrorCode.BAD_STATE)]
            self.counters.uploads += 1
            self._to_idle()
            return [self._ack(fr, sid)]
        return [self._error(fr, ErrorCode.BAD_STATE)]  # pragma: no cover - all host offsets handled

    def _on_param(self, fr: Frame, sid: int) -> list[can.Message]:
        if self.state not in (BenchState.IDLE, BenchState.ARMED):
            return [self._error(fr, ErrorCode.BAD_STATE)]
        idx = PARAM_OFFSETS.index(fr.offset)
        name = PARAM_SIGNALS[idx]
        raw = fr[name]
        if name == "scenario_id":
            value: float | int = int(raw)
            ok = 0 <= value < self.engine.n_scenarios
        else:
            value = _f32(float(raw))
            lo, hi = {"lambda": (1e-6, 1000.0), "t_p": (1e-6, 10.0)}.get(name, (0.0, 1e30))
            ok = math.isfinite(value) and lo <= value <= hi
        if not ok:
            return [self._error(fr, ErrorCode.BAD_VALUE)]
        self._params[idx] = value
        if all(v is not None for v in self._params):
            self.state = BenchState.ARMED
        return [self.codec.encode(Offset.PARAM_ACK, param_index=idx, **{name: value})]

    def _bench_params(self) -> BenchParams:
        written = [v for v in self._params if v is not None]
        assert len(written) == len(self._params)  # ARMED: every parameter written
        q11, q22, zeta, lam, t_p, sc = written
        return BenchParams(float(q11), float(q22), float(zeta), float(lam), float(t_p), int(sc))

    def _on_start(self, fr: Frame, sid: int, now: float) -> list[can.Message]:
        if self.state is BenchState.IDLE:
            return [self._error(fr, ErrorCode.PARAMS_INCOMPLETE)]
        if self.state is not BenchState.ARMED:
            return [self._error(fr, ErrorCode.BAD_STATE)]
        params = self._bench_params()
        if params.digest() != int(fr["param_digest"]):
            return [self._error(fr, ErrorCode.DIGEST_MISMATCH)]
        try:
            self.engine.begin(params)
        except ValueError:
            return [self._error(fr, ErrorCode.BAD_VALUE)]
        self.state = BenchState.RUNNING
        self._run_owner = sid
        self._run_seq = int(fr["seq"])
        self._run_t0 = self.clock()
        self._run_sim_s = 0.0
        self.counters.experiments += 1
        log.info("experiment %d of session %d: scenario %d, q11 %.6g, q22 %.6g, zeta %.6g, lambda %.6g, t_p %.6g",
                 self.counters.experiments, sid, params.scenario_id, params.q11, params.q22, params.zeta,
                 params.lam, params.t_p)
        self.last_outcome = None
        self.last_limit = Limit.NONE
        return [self._ack(fr, sid)]

    # ------------------------------------------------------------------ experiment
    def _duration_ms(self) -> int:
        return min(int(round(self.engine.n_recorded * 1000.0 / SAMPLE_RATE_HZ)), 0xFFFF)

    def _abort(self, outcome: Outcome) -> list[can.Message]:
        self.engine.abort()
        if outcome is Outcome.HOST_ABORT:
            self.counters.host_aborts += 1
        return self._finish(outcome, Limit.NONE)

    def _finish(self, outcome: Outcome, limit: Limit) -> list[can.Message]:
        """End of a run: RESULT, UPLOAD_INFO, state UPLOADING (FAULT if the record is bad)."""
        self.last_outcome = outcome
        self.last_limit = limit
        level = logging.WARNING if outcome is Outcome.LIMIT_ABORT else logging.INFO
        log.log(level, "experiment %d finished: %s%s after %d ms", self.counters.experiments, outcome.name,
                f" ({limit.name})" if limit is not Limit.NONE else "", self._duration_ms())
        if outcome is Outcome.LIMIT_ABORT:
            self.counters.limit_aborts += 1
            self.last_error = ErrorCode.LIMIT
        try:
            rec = self.engine.record()
            n = len(rec["x1"])
            sender = UploadSender(self.codec, encode_record(rec), n)
        except (RecordError, ValueError) as exc:
            return self._fault(f"record: {exc}")
        self._sender = sender
        self._result = self.codec.encode(
            Offset.RESULT, session_id=self._run_owner, outcome=int(outcome), limit=int(limit),
            duration_ms=self._duration_ms(),
        )
        self.state = BenchState.UPLOADING
        out = [self._result, sender.info_frame()]
        if outcome is Outcome.LIMIT_ABORT:  # fault notification: ERROR(LIMIT) against the START
            out.insert(0, self.codec.encode(
                Offset.ERROR, session_id=self._run_owner, command=int(Offset.START), seq=self._run_seq,
                error_code=int(ErrorCode.LIMIT), state=int(BenchState.UPLOADING),
            ))
        return out

    def _fault(self, why: str) -> list[can.Message]:
        self.engine.abort()
        self.state = BenchState.FAULT
        self.last_error = ErrorCode.INTERNAL
        self.fault_reason = why
        self._sender = None
        log.error("FAULT: %s (safe state; left only by a reboot)", why)
        out = []
        if self.lease.owner:
            out.append(self.codec.encode(
                Offset.RESULT, session_id=self.lease.owner, outcome=int(Outcome.FAULT),
                limit=int(Limit.NONE), duration_ms=self._duration_ms(),
            ))
        return out

    def _run_slice(self) -> None:
        if self.realtime:
            ahead = self._run_sim_s - (self.clock() - self._run_t0)
            if ahead > 0:
                return  # the loop waits (reading frames) until wall time catches up
        try:
            res = self.engine.advance(self.slice_s)
        except Exception as exc:  # noqa: BLE001 - any engine failure is the bench's FAULT
            self._send(self._fault(f"engine: {type(exc).__name__}: {exc}"))
            return
        self._run_sim_s += res.sim_s
        if res.finished:
            self._send(self._finish(res.outcome, res.limit))

    # ------------------------------------------------------------------ loop
    def step(self, timeout: float = 0.05) -> None:
        """One loop iteration: heartbeat if due, frames, lease, one slice if RUNNING.

        *timeout* [s] bounds the wait for a frame when idle.
        """
        with self._lock:
            reset, self._reset_requested = self._reset_requested, False
        if reset:
            self._do_reset()
        now = self.clock()
        if now >= self._next_hb:
            self._send([self._heartbeat()])
            self._next_hb = now + HEARTBEAT_S
        running = self.state is BenchState.RUNNING
        wait = 0.0 if running and not self.realtime else min(timeout, max(self._next_hb - now, 0.0))
        if running and self.realtime:
            wait = min(wait, max(self._run_sim_s - (now - self._run_t0), 0.0))
        msg = self.bus.recv(timeout=wait)
        while msg is not None:
            self.handle(msg)
            msg = self.bus.recv(timeout=0.0)
        self._check_lease(self.clock())
        if self.state is BenchState.RUNNING:
            self._run_slice()

    def serve(self, stop: threading.Event | None = None) -> None:
        """Run :meth:`step` until *stop* (or :meth:`stop`) is set."""
        ev = stop or self._stop
        try:
            while not ev.is_set() and not self._stop.is_set():
                self.step()
        except BaseException as exc:  # reported by __exit__ / stop()
            self.exception = exc
            raise

    def start(self) -> BenchEndpoint:
        """Serve in a daemon thread."""
        self._thread = threading.Thread(target=self._serve_quiet, name="bench-endpoint", daemon=True)
        self._thread.start()
        return self

    def _serve_quiet(self) -> None:
        try:
            self.serve()
        except BaseException:  # noqa: BLE001 - kept in self.exception
            pass

    def stop(self) -> None:
        """Stop the thread; re-raises an exception of the loop."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        if self.exception is not None:
            raise self.exception

    def __enter__(self) -> BenchEndpoint:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
