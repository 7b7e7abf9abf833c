"""Frame vectors of PROTOCOL.md for any bench implementation (raw bytes, so invalid values
can be sent): a scripted conversation touching every frame and error code, and a seeded
random frame generator that mostly talks to one session with plausible values."""

from __future__ import annotations

import struct
from collections.abc import Iterator

import can
import numpy as np

from hil.protocol.params import BenchParams

BASE = 0x100
S1, S2 = 0x11111111, 0x22222222
#: a candidate that behaves, and its float32 digest (scenario 0)
GOOD = (3.0, 1e-5, 20.0, 0.8, 0.002, 0)
GOOD_DIGEST = BenchParams(*GOOD).as_float32().digest()


def raw(off: int, data: bytes, *, base: int = BASE, **kw: object) -> can.Message:
    return can.Message(arbitration_id=base + off, data=data, is_extended_id=False, dlc=len(data), **kw)


def take(sid: int, seq: int, lease_ms: int = 1000) -> can.Message:
    return raw(0x01, struct.pack("<IBBH", sid, seq, 0, lease_ms))


def cmd(off: int, sid: int, seq: int) -> can.Message:
    """ABORT, RELEASE, HOST_HEARTBEAT, IDENT_REQUEST (session, seq, reserved)."""
    return raw(off, struct.pack("<IB3x", sid, seq))


def param(idx: int, sid: int, value: float | int) -> can.Message:
    fmt = "<II" if idx == 5 else "<If"
    return raw(0x08 + idx, struct.pack(fmt, sid, value))


def param_bits(idx: int, sid: int, bits: int) -> can.Message:
    return raw(0x08 + idx, struct.pack("<II", sid, bits))


def start(sid: int, seq: int, digest: int) -> can.Message:
    return raw(0x03, struct.pack("<IBBH", sid, seq, 0, digest))


def upload_request(sid: int, base_block: int, mask: int) -> can.Message:
    return raw(0x06, struct.pack("<IHH", sid, base_block, mask))


def upload_done(sid: int, seq: int, verified: int = 1) -> can.Message:
    return raw(0x07, struct.pack("<IBBH", sid, seq, verified, 0))


def good_params(sid: int, values: tuple = GOOD) -> list[can.Message]:
    return [param(i, sid, v) for i, v in enumerate(values)]


def conversation() -> list[tuple[int, str, can.Message]]:
    """(advance_us, what, frame): the scripted conversation."""
    s: list[tuple[int, str, can.Message]] = []

    def add(what: str, msg: can.Message, dt_us: int = 1000) -> None:
        s.append((dt_us, what, msg))

    add("IDENT_REQUEST without a session", cmd(0x05, 0, 0))
    add("HOST_HEARTBEAT on a free bench: NOT_TAKEN", cmd(0x04, S1, 0))
    add("PARAM on a free bench: NOT_TAKEN", param(0, S1, 1.0))
    add("TAKE with session 0: BAD_VALUE", take(0, 1))
    add("TAKE with lease 99 ms: BAD_VALUE", take(S1, 1, 99))
    add("TAKE with lease 60001 ms: BAD_VALUE", take(S1, 1, 60001))
    add("TAKE: CMD_ACK + IDENT", take(S1, 2))
    add("TAKE repeated: from the reply cache", take(S1, 2))
    add("TAKE by a second host: WRONG_SESSION", take(S2, 1))
    add("HOST_HEARTBEAT of another session: WRONG_SESSION", cmd(0x04, S2, 0))
    add("HOST_HEARTBEAT of the owner: no reply", cmd(0x04, S1, 1))
    add("START before parameters: PARAMS_INCOMPLETE", start(S1, 3, 0))
    for what, msg in (("q11 < 0", param(0, S1, -1.0)), ("q11 NaN", param_bits(0, S1, 0x7FC00000)),
                      ("q22 +inf", param_bits(1, S1, 0x7F800000)), ("zeta 1e31", param(2, S1, 1e31)),
                      ("zeta float32(1e30) > 1e30", param(2, S1, 1e30)), ("lambda 0", param(3, S1, 0.0)),
                      ("lambda 1001", param(3, S1, 1001.0)), ("t_p 0", param(4, S1, 0.0)),
                      ("t_p 10.5", param(4, S1, 10.5)), ("scenario 7 (table of 7)", param(5, S1, 7)),
                      ("scenario 2**32-1", param(5, S1, 0xFFFFFFFF))):
        add(f"PARAM {what}: BAD_VALUE", msg)
    add("PARAM q11 = -0.0 accepted, echoed as stored", param(0, S1, -0.0))
    add("PARAM q22 subnormal accepted", param_bits(1, S1, 1))
    add("PARAM of another session: WRONG_SESSION", param(0, S2, 1.0))
    for i, msg in enumerate(good_params(S1)):
        add(f"PARAM {i} good: PARAM_ACK (ARMED after the sixth)", msg)
    add("PARAM in ARMED: stays ARMED", param(0, S1, GOOD[0]))
    add("START with a wrong digest: DIGEST_MISMATCH", start(S1, 4, GOOD_DIGEST ^ 1))
    add("START with a wrong digest repeated: cached", start(S1, 4, GOOD_DIGEST ^ 1))
    add("START: CMD_ACK, RUNNING", start(S1, 5, GOOD_DIGEST))
    add("START repeated: cached CMD_ACK", start(S1, 5, GOOD_DIGEST))
    add("START in RUNNING: BAD_STATE", start(S1, 6, GOOD_DIGEST))
    add("PARAM in RUNNING: BAD_STATE", param(0, S1, 1.0))
    add("UPLOAD_REQUEST in RUNNING: NO_RECORD", upload_request(S1, 0, 0))
    add("UPLOAD_DONE in RUNNING: BAD_STATE", upload_done(S1, 7))
    add("ABORT by another session: WRONG_SESSION", cmd(0x00, S2, 1))
    add("ABORT: CMD_ACK, RESULT(HOST_ABORT), UPLOAD_INFO", cmd(0x00, S1, 8))
    add("ABORT repeated: cached", cmd(0x00, S1, 8))
    add("UPLOAD_REQUEST mask 0: RESULT + UPLOAD_INFO", upload_request(S1, 0, 0))
    add("UPLOAD_REQUEST of another session: WRONG_SESSION", upload_request(S2, 0, 0))
    add("UPLOAD_REQUEST beyond the (empty) record: nothing", upload_request(S1, 0, 0xFFFF))
    add("UPLOAD_DONE: CMD_ACK, IDLE", upload_done(S1, 9))
    add("UPLOAD_DONE repeated: cached", upload_done(S1, 9))
    add("UPLOAD_DONE in IDLE: BAD_STATE", upload_done(S1, 10))
    add("ABORT in IDLE: CMD_ACK", cmd(0x00, S1, 11))
    add("START after UPLOAD_DONE (parameters discarded): PARAMS_INCOMPLETE", start(S1, 12, GOOD_DIGEST))
    # foreign and malformed frames: never a reply
    add("extended id in the window", can.Message(arbitration_id=BASE + 1, data=bytes(8), is_extended_id=True))
    add("remote frame in the window", can.Message(arbitration_id=BASE + 1, is_remote_frame=True, is_extended_id=False))
    add("TAKE with 7 bytes", raw(0x01, struct.pack("<IBBH", S1, 13, 0, 1000)[:7]))
    add("unassigned offset 0x0E", raw(0x0E, bytes(8)))
    add("unassigned offset 0x1F", raw(0x1F, bytes(8)))
    add("a bench frame (heartbeat) in our window", raw(0x10, bytes(8)))
    add("a TAKE in another bench's window", raw(0x01, struct.pack("<IBBH", S1, 14, 0, 1000), base=BASE + 0x20))
    # lease expiry
    add("lease runs out (1.5 s silence), then a heartbeat: NOT_TAKEN", cmd(0x04, S1, 15), 1_500_000)
    add("TAKE by the second host with a 200 ms lease", take(S2, 1, 200))
    for i, msg in enumerate(good_params(S2)):
        add(f"S2 PARAM {i}", msg)
    add("S2 START", start(S2, 2, GOOD_DIGEST))
    add("silent host for 300 ms while RUNNING, then IDENT_REQUEST: RESULT(WATCHDOG_ABORT) then IDENT",
        cmd(0x05, 0, 0), 300_000)
    add("after the watchdog: NOT_TAKEN", cmd(0x04, S2, 3))
    add("RELEASE on a free bench: NOT_TAKEN", cmd(0x02, S1, 1))
    add("TAKE again", take(S1, 16))
    for i, msg in enumerate(good_params(S1)):
        add(f"PARAM {i} again", msg)
    add("START again", start(S1, 17, GOOD_DIGEST))
    add("RELEASE while RUNNING: CMD_ACK only (experiment aborted, no upload)", cmd(0x02, S1, 18))
    add("RELEASE repeated after the release: NOT_TAKEN (the cache is per owner)", cmd(0x02, S1, 18))
    add("TAKE for the cache eviction", take(S1, 19))
    for seq in range(20, 40):  # 20 more cached commands push the TAKE(19) out of the 16-entry cache
        add(f"ABORT seq {seq}", cmd(0x00, S1, seq))
    add("TAKE(19) again: executed again (evicted), same replies", take(S1, 19))
    add("ABORT seq 39 again: still cached", cmd(0x00, S1, 39))
    add("RELEASE", cmd(0x02, S1, 40))
    return s


def random_frames(seed: int, n: int) -> Iterator[tuple[int, can.Message]]:
    """(advance_us, frame): seeded random traffic, mostly for session S1 with values that are
    often valid (and START digests of the last good values sent), so that the whole state
    machine is reached; the rest is another session, session 0, foreign and malformed frames."""
    rng = np.random.default_rng(seed)
    good = list(GOOD)
    offsets = [0x00, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07] + list(range(0x08, 0x0E)) * 2
    for _ in range(n):
        dt = int(min(rng.exponential(15_000), 65_535))
        r = rng.random()
        if r < 0.04:
            yield dt, can.Message(arbitration_id=int(rng.integers(0, 0x800)),
                                  data=bytes(rng.integers(0, 256, 8, dtype=np.uint8)), is_extended_id=False)
            continue
        if r < 0.06:
            yield dt, can.Message(arbitration_id=int(rng.integers(0, 1 << 29)), data=bytes(8), is_extended_id=True)
            continue
        if r < 0.09:
            k = int(rng.integers(0, 8))
            yield dt, raw(int(rng.integers(0, 0x20)), bytes(rng.integers(0, 256, k, dtype=np.uint8)))
            continue
        if r < 0.10:
            yield dt, raw(int(rng.integers(0, 0x20)), bytes(rng.integers(0, 256, 8, dtype=np.uint8)))
            continue
        sid = [S1] * 8 + [S2, 0, int(rng.integers(1, 1 << 32))]
        sid = sid[int(rng.integers(0, len(sid)))]
        seq = int(rng.integers(0, 4))
        off = offsets[int(rng.integers(0, len(offsets)))]
        if off == 0x01:  # mostly S1 (another host holding the bench long would block the rest)
            sid = S1 if rng.random() < 0.9 else sid
            leases = [50, 100, 150, 1000, 1000, 60000, 65535] if sid == S1 else [50, 100, 150, 300]
            yield dt, take(sid, seq, leases[int(rng.integers(0, len(leases)))])
        elif off == 0x03:
            digest = BenchParams(*good).as_float32().digest() if rng.random() < 0.7 else int(rng.integers(0, 1 << 16))
            yield dt, start(sid, seq, digest)
        elif off == 0x06:
            yield dt, upload_request(sid, int(rng.integers(0, 4)),
                                     int(rng.integers(0, 1 << 16)) if rng.random() < 0.5 else 0)
        elif off == 0x07:
            yield dt, upload_done(sid, seq, int(rng.integers(0, 2)))
        elif off >= 0x08:
            idx = off - 0x08
            if rng.random() < 0.7:
                if idx == 5:
                    v: float | int = int(rng.integers(0, 7))
                else:
                    v = float(np.float32(GOOD[idx] * rng.uniform(0.5, 1.2)))
                good[idx] = v
                yield dt, param(idx, sid, v)
            else:
                yield dt, param_bits(idx, sid, int(rng.integers(0, 1 << 32)))
        else:
            yield dt, cmd(off, sid, seq)
