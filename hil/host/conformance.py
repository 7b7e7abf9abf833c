"""``mptsc bench conformance``: the rules of ``hil/protocol/PROTOCOL.md`` checked against whatever bench
answers on a bus (the Python emulator, the C bench, or a vendor's).

:func:`run_conformance` takes the bench (one session, random id), runs each rule once and
returns one :class:`RuleResult` per rule (pass / fail / why); it ends with the bench released
and IDLE. Frames are built from raw bytes where a rule needs a value the DBC's range checks
would refuse (NaN, zero lambda, a short frame). The experiment uses scenario 0 of the bench's
table with mild parameters (q11 1, q22 1e-5, zeta 10, lambda 0.9, t_p 2 ms). Times in s.
"""

from __future__ import annotations

import random
import struct
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import can

from hil.errors import ForeignFrame, FrameError
from hil.protocol.codec import (
    BenchState,
    Codec,
    ErrorCode,
    Frame,
    Offset,
    Outcome,
    dbc_hash,
)
from hil.protocol.params import BenchParams
from hil.protocol.session import new_session_id
from hil.protocol.upload import UploadReceiver

#: PROTOCOL.md: command reply (CMD_ACK/ERROR/PARAM_ACK) within 50 ms
REPLY_LIMIT_S = 0.05
MILD = BenchParams(1.0, 1e-5, 10.0, 0.9, 0.002, 0)


@dataclass(frozen=True)
class RuleResult:
    """One rule: its name, whether the bench passed it, and why (what was seen)."""

    rule: str
    passed: bool
    why: str

    def line(self) -> str:
        return f"{'PASS' if self.passed else 'FAIL'}  {self.rule}: {self.why}"


class ConformanceError(RuntimeError):
    """The check could not go on (no bench answering)."""


class _Host:
    """A minimal host: raw frames out, decoded frames of the bench in, reply latencies."""

    def __init__(self, bus: can.BusABC, base_id: int) -> None:
        self.bus = bus
        self.codec = Codec(base_id)
        self.sid = new_session_id()
        self.seq = 0
        self.heartbeats = True
        self.owning = False
        self._next_hb = 0.0
        self.latencies: list[float] = []
        self.inbox: list[tuple[float, Frame]] = []

    def raw(self, off: Offset, data: bytes) -> can.Message:
        return can.Message(arbitration_id=self.codec.base_id + int(off), data=data, is_extended_id=False, dlc=len(data))

    def next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFF
        return self.seq

    def send(self, msg: can.Message) -> float:
        self.bus.send(msg)
        return time.monotonic()

    def pump(self, timeout: float) -> list[tuple[float, Frame]]:
        """Frames of the bench heard within *timeout* (also kept in :attr:`inbox`; host
        heartbeats kept going while we own the bench)."""
        out: list[tuple[float, Frame]] = []
        end = time.monotonic() + timeout
        while True:
            now = time.monotonic()
            if self.owning and self.heartbeats and now >= self._next_hb:
                self.bus.send(self.raw(Offset.HOST_HEARTBEAT, struct.pack("<IB3x", self.sid, 0)))
                self._next_hb = now + 0.1
            left = end - now
            if left <= 0:
                return out
            msg = self.bus.recv(timeout=min(left, 0.02))
            if msg is None:
                continue
            try:
                fr = self.codec.decode(msg)
            except (ForeignFrame, FrameError):
                continue
            if fr.offset >= Offset.BENCH_HEARTBEAT:
                out.append((time.monotonic(), fr))
                self.inbox.append(out[-1])

    def wait(self, pred: Callable[[Frame], bool], timeout: float) -> tuple[float, Frame] | None:
        """The first frame (already heard or arriving within *timeout*) matching *pred*,
        taken out of the inbox."""
        end = time.monotonic() + timeout
        while True:
            for i, (t, fr) in enumerate(self.inbox):
                if pred(fr):
                    del self.inbox[i]
                    return t, fr
            if time.monotonic() >= end:
                return None
            self.pump(min(0.01, max(end - time.monotonic(), 0.0)))

    def request(self, msg: can.Message, timeout: float = 0.25, n: int = 1) -> list[Frame]:
        """Send *msg*; the first *n* replies to it (CMD_ACK/ERROR naming its offset,
        PARAM_ACK for a PARAM, IDENT after TAKE/IDENT_REQUEST, RESULT/UPLOAD_INFO after an
        UPLOAD_REQUEST for UPLOAD_INFO)."""
        off = msg.arbitration_id - self.codec.base_id

        def reply(fr: Frame) -> bool:
            if fr.offset in (Offset.CMD_ACK, Offset.ERROR):
                return fr["command"] == off
            if fr.offset is Offset.PARAM_ACK:
                return Offset.PARAM_Q11 <= off <= Offset.PARAM_SCENARIO
            if fr.offset is Offset.IDENT:
                return off in (Offset.TAKE, Offset.IDENT_REQUEST)
            return fr.offset in (Offset.RESULT, Offset.UPLOAD_INFO) and off == Offset.UPLOAD_REQUEST

        self.inbox = [(t, f) for t, f in self.inbox if f.offset is not Offset.BENCH_HEARTBEAT][-256:]
        t0 = self.send(msg)
        replies: list[Frame] = []
        end = t0 + timeout
        while len(replies) < n:
            got = self.wait(reply, max(end - time.monotonic(), 0.0))
            if got is None:
                break
            if not replies:
                self.latencies.append(got[0] - t0)
            replies.append(got[1])
        return replies


def _err(frames: list[Frame]) -> str:
    if not frames:
        return "no reply"
    fr = frames[0]
    if fr.offset is Offset.ERROR:
        return f"ERROR({ErrorCode(fr['error_code']).name})"
    return fr.offset.name


def _is_error(frames: list[Frame], code: ErrorCode) -> bool:
    return bool(frames) and frames[0].offset is Offset.ERROR and frames[0]["error_code"] == code


def run_conformance(bus: can.BusABC, base_id: int = 0x100, *, params: BenchParams = MILD,
                    print_fn: Callable[[str], None] | None = None) -> list[RuleResult]:
    """Check the bench with identifier window *base_id* on *bus*; results in rule order.

    Raises:
        ConformanceError: no BENCH_HEARTBEAT heard (nothing to check).
    """
    h = _Host(bus, base_id)
    results: list[RuleResult] = []

    def rule(name: str, ok: bool, why: str) -> None:
        results.append(RuleResult(name, bool(ok), why))
        if print_fn:
            print_fn(results[-1].line())

    # heartbeat and IDENT
    hbs = [(t, f) for t, f in h.pump(0.35) if f.offset is Offset.BENCH_HEARTBEAT]
    if not hbs:
        raise ConformanceError(f"no BENCH_HEARTBEAT from a bench at base id 0x{base_id:03X} within 0.35 s")
    periods = [b[0] - a[0] for a, b in zip(hbs, hbs[1:], strict=False)]
    state = hbs[-1][1]
    rule("BENCH_HEARTBEAT every 100 ms", bool(periods) and all(0.05 <= p <= 0.2 for p in periods),
         f"{len(hbs)} heartbeats, periods {', '.join(f'{1000 * p:.0f}' for p in periods)} ms")
    if state["state"] != BenchState.IDLE or state["session_owner"] != 0:
        rule("bench free and IDLE at the start", False,
             f"state {BenchState(state['state']).name}, owner 0x{state['session_owner']:08X}; nothing else checked")
        return results
    rep = h.request(h.raw(Offset.IDENT_REQUEST, struct.pack("<IB3x", 0, h.next_seq())))
    ok = bool(rep) and rep[0].offset is Offset.IDENT
    rule("IDENT answers IDENT_REQUEST, DBC hash matches", ok and rep[0]["dbc_hash"] == dbc_hash(),
         f"config hash 0x{rep[0]['config_hash']:08X}, DBC hash 0x{rep[0]['dbc_hash']:08X} (ours 0x{dbc_hash():08X})"
         if ok else _err(rep))

    # session
    rep = h.request(h.raw(Offset.HOST_HEARTBEAT, struct.pack("<IB3x", h.sid, 0)))
    rule("a command on a free bench is NOT_TAKEN", _is_error(rep, ErrorCode.NOT_TAKEN), _err(rep))
    take = h.raw(Offset.TAKE, struct.pack("<IBBH", h.sid, h.next_seq(), 0, 1000))
    rep = h.request(take, n=2)
    ok = [f.offset for f in rep] == [Offset.CMD_ACK, Offset.IDENT]
    rule("TAKE: CMD_ACK then IDENT", ok, " + ".join(f.offset.name for f in rep) or "no reply")
    if not ok:
        return results
    h.owning = True
    rep2 = h.request(take, n=2)
    rule("reply cache: a repeated TAKE gets the same replies", [f.signals for f in rep2] == [f.signals for f in rep],
         " + ".join(f.offset.name for f in rep2) or "no reply")
    other = new_session_id()
    rep = h.request(h.raw(Offset.TAKE, struct.pack("<IBBH", other, 1, 0, 1000)))
    rule("a second host's TAKE is WRONG_SESSION", _is_error(rep, ErrorCode.WRONG_SESSION), _err(rep))
    rep = h.request(h.raw(Offset.PARAM_Q11, struct.pack("<If", other, 1.0)))
    rule("a second host's PARAM is WRONG_SESSION", _is_error(rep, ErrorCode.WRONG_SESSION), _err(rep))

    # values and states
    rep = h.request(h.raw(Offset.START, struct.pack("<IBBH", h.sid, h.next_seq(), 0, 0)))
    rule("START before all parameters is PARAMS_INCOMPLETE", _is_error(rep, ErrorCode.PARAMS_INCOMPLETE), _err(rep))
    bad = [("lambda = 0", Offset.PARAM_LAMBDA, struct.pack("<If", h.sid, 0.0)),
           ("q11 = NaN", Offset.PARAM_Q11, struct.pack("<II", h.sid, 0x7FC00000)),
           ("t_p = +inf", Offset.PARAM_TP, struct.pack("<II", h.sid, 0x7F800000)),
           ("q22 < 0", Offset.PARAM_Q22, struct.pack("<If", h.sid, -1.0)),
           ("scenario 2**32-1", Offset.PARAM_SCENARIO, struct.pack("<II", h.sid, 0xFFFFFFFF))]
    got = {what: _err(h.request(h.raw(off, data))) for what, off, data in bad}
    rule("out-of-range and non-finite PARAM values are BAD_VALUE", all(v == "ERROR(BAD_VALUE)" for v in got.values()),
         ", ".join(f"{k}: {v}" for k, v in got.items()))
    rep = h.request(h.raw(Offset.UPLOAD_DONE, struct.pack("<IBBH", h.sid, h.next_seq(), 1, 0)))
    rule("UPLOAD_DONE without a record is BAD_STATE", _is_error(rep, ErrorCode.BAD_STATE), _err(rep))
    rep = h.request(h.raw(Offset.UPLOAD_REQUEST, struct.pack("<IHH", h.sid, 0, 0)))
    rule("UPLOAD_REQUEST without a record is NO_RECORD", _is_error(rep, ErrorCode.NO_RECORD), _err(rep))
    for msg in (h.raw(Offset.TAKE, struct.pack("<IBBH", h.sid, 200, 0, 1000)[:7]), h.raw(Offset(0x05), b"\x00"),
                can.Message(arbitration_id=base_id + 0x0E, data=bytes(8), is_extended_id=False)):
        h.send(msg)
    stray = [f for _, f in h.pump(0.1) if f.offset is not Offset.BENCH_HEARTBEAT]
    rule("short frames and unassigned offsets get no reply", not stray, ", ".join(_err([f]) for f in stray) or "none")

    # parameters: float32 echoes, digest
    p = BenchParams(0.1, params.q22, params.zeta, params.lam, params.t_p, params.scenario_id)  # 0.1: not a float32
    sent = p.values()
    echoes = []
    for i, (off, v) in enumerate(zip((Offset.PARAM_Q11, Offset.PARAM_Q22, Offset.PARAM_ZETA, Offset.PARAM_LAMBDA,
                                      Offset.PARAM_TP, Offset.PARAM_SCENARIO), sent, strict=True)):
        fmt = "<II" if i == 5 else "<If"
        rep = h.request(h.raw(off, struct.pack(fmt, h.sid, v)))
        echoes.append(rep[0] if rep and rep[0].offset is Offset.PARAM_ACK else None)
    want = p.as_float32().values()
    got_v = [None if e is None else e.signals[("q11", "q22", "zeta", "lambda", "t_p", "scenario_id")[i]]
             for i, e in enumerate(echoes)]
    ok = all(g is not None and struct.pack("<f" if i < 5 else "<I", g) == struct.pack("<f" if i < 5 else "<I", w)
             for i, (g, w) in enumerate(zip(got_v, want, strict=True)))
    rule("PARAM_ACK echoes each value as stored (float32)", ok, f"sent {sent}, echoed {got_v}")
    rep = h.request(h.raw(Offset.START, struct.pack("<IBBH", h.sid, h.next_seq(), 0, p.as_float32().digest() ^ 0x5A5A)))
    rule("START with a wrong digest is DIGEST_MISMATCH", _is_error(rep, ErrorCode.DIGEST_MISMATCH), _err(rep))

    # experiment and upload
    start = h.raw(Offset.START, struct.pack("<IBBH", h.sid, h.next_seq(), 0, p.as_float32().digest()))
    rep = h.request(start)
    ok = bool(rep) and rep[0].offset is Offset.CMD_ACK and rep[0]["state"] == BenchState.RUNNING
    rule("START with the right digest: CMD_ACK, RUNNING", ok, _err(rep) + (f" state {rep[0]['state']}" if rep else ""))
    if ok:
        rep2 = h.request(start)
        rule("reply cache: a repeated START is answered, not executed again",
             bool(rep2) and rep2[0].offset is Offset.CMD_ACK and rep2[0]["state"] == BenchState.RUNNING, _err(rep2))
        _experiment(h, rule)

    # watchdog: a silent host
    _watchdog(h, p, rule)

    rule("command replies within 50 ms", bool(h.latencies) and max(h.latencies) <= REPLY_LIMIT_S,
         f"{len(h.latencies)} replies, slowest {1000 * max(h.latencies, default=0):.1f} ms")
    return results


def _experiment(h: _Host, rule: Callable[[str, bool, str], None]) -> None:
    res = h.wait(lambda f: f.offset is Offset.RESULT, 15.0)
    if res is None:
        rule("the experiment ends with RESULT and UPLOAD_INFO", False, "no RESULT within 15 s")
        return
    result = res[1]
    rx = UploadReceiver(h.codec, h.sid)
    rng = random.Random(1)
    out = rx.start(time.monotonic())
    dropped = repeated = 0
    t_end = time.monotonic() + 20.0
    while not (rx.done or rx.failed) and time.monotonic() < t_end:
        for m in out:
            h.send(m)
        out = []
        for _, fr in h.pump(0.02):
            if fr.offset not in (Offset.UPLOAD_INFO, Offset.UPLOAD_DATA, Offset.UPLOAD_BLOCK_CRC):
                continue
            if fr.offset is Offset.UPLOAD_DATA and rng.random() < 0.01:
                dropped += 1  # lost on the way: the block must be requested again
                continue
            out += rx.feed(fr, time.monotonic())
            if fr.offset is Offset.UPLOAD_DATA and rng.random() < 0.01:
                repeated += 1  # a duplicate: harmless
                out += rx.feed(fr, time.monotonic())
        out += rx.poll(time.monotonic())
    ok = rx.done
    n = rx.n_samples
    rule("upload with dropped and repeated frames completes (selective repeat)", ok,
         f"{n} samples, {rx.stats.requests} requests, {dropped} frames dropped, {repeated} repeated"
         if ok else str(rx.error or "timed out"))
    if ok:
        rec = rx.record()
        rule("block CRCs and the record CRC match", rx.stats.block_crc_errors == 0 and zlib.crc32(rec) == rx.record_crc,
             f"{rx.stats.blocks_ok} blocks, record CRC 0x{rx.record_crc:08X}")
        outcome = Outcome(result["outcome"])
        rule("RESULT agrees with the record", result["duration_ms"] == round(n / 10) and outcome in tuple(Outcome),
             f"{outcome.name}, {result['duration_ms']} ms for {n} samples")
    rep = h.request(h.raw(Offset.UPLOAD_DONE, struct.pack("<IBBH", h.sid, h.next_seq(), 1, 0)))
    rule("UPLOAD_DONE: CMD_ACK, IDLE",
         bool(rep) and rep[0].offset is Offset.CMD_ACK and rep[0]["state"] == BenchState.IDLE, _err(rep))


def _watchdog(h: _Host, p: BenchParams, rule: Callable[[str, bool, str], None]) -> None:
    """Re-take with the shortest lease, arm, start, go silent: the bench must end the session
    within the lease (watchdog if still RUNNING) and show IDLE, owner 0."""
    rep = h.request(h.raw(Offset.TAKE, struct.pack("<IBBH", h.sid, h.next_seq(), 0, 100)), n=2)
    for i, (off, v) in enumerate(zip((Offset.PARAM_Q11, Offset.PARAM_Q22, Offset.PARAM_ZETA, Offset.PARAM_LAMBDA,
                                      Offset.PARAM_TP, Offset.PARAM_SCENARIO), p.values(), strict=True)):
        h.request(h.raw(off, struct.pack("<II" if i == 5 else "<If", h.sid, v)))
    h.heartbeats = False
    t0 = h.send(h.raw(Offset.START, struct.pack("<IBBH", h.sid, h.next_seq(), 0, p.as_float32().digest())))
    h.inbox.clear()
    seen = h.pump(0.6)
    h.owning = False
    h.heartbeats = True
    results = [(t, f) for t, f in seen if f.offset is Offset.RESULT]
    idle = [(t, f) for t, f in seen if f.offset is Offset.BENCH_HEARTBEAT and f["state"] == BenchState.IDLE
            and f["session_owner"] == 0]
    wd = [t for t, f in results if f["outcome"] == Outcome.WATCHDOG_ABORT]
    if wd:
        ok, why = wd[0] - t0 <= 0.1 + 0.06, f"RESULT(WATCHDOG_ABORT) {1000 * (wd[0] - t0):.0f} ms after the last frame"
    elif results:
        ok, why = True, f"the run ended first ({Outcome(results[0][1]['outcome']).name}); lease then expired"
    else:
        ok, why = False, "no RESULT after the host went silent"
    free = idle[0][0] - t0 if idle else None
    ok = ok and free is not None and free <= 0.1 + 0.25
    last = [f for _, f in seen if f.offset is Offset.BENCH_HEARTBEAT][-1:] or None
    why += f"; free and IDLE after {1000 * free:.0f} ms" if free is not None else (
        f"; heartbeat state {BenchState(last[0]['state']).name} owner 0x{last[0]['session_owner']:08X}" if last
        else "; no heartbeat")
    rule("watchdog: a silent host loses the bench within its lease (100 ms)", ok, why)
    if last:
        err = ErrorCode(last[0]["last_error"])
        rule("last_error after the silent host is WATCHDOG or LEASE_EXPIRED",
             err in (ErrorCode.WATCHDOG, ErrorCode.LEASE_EXPIRED), err.name)
    # a fresh session, then the release: the bench is left free and IDLE
    h.sid = new_session_id()
    rep = h.request(h.raw(Offset.TAKE, struct.pack("<IBBH", h.sid, h.next_seq(), 0, 1000)), n=2)
    h.owning = bool(rep) and rep[0].offset is Offset.CMD_ACK
    rep = h.request(h.raw(Offset.RELEASE, struct.pack("<IB3x", h.sid, h.next_seq())))
    h.owning = False
    hb = h.wait(lambda f: f.offset is Offset.BENCH_HEARTBEAT, 0.3)
    ok = bool(rep) and rep[0].offset is Offset.CMD_ACK and hb is not None and hb[1]["session_owner"] == 0 \
        and hb[1]["state"] == BenchState.IDLE
    rule("RELEASE frees the bench (IDLE, no owner)", ok, _err(rep))
