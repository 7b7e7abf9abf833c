"""The C bench's XCP slave (hil/firmware/src/xcp.c) on CAN, in process through ctypes: frames on
the generated ids through bench_t's foreign-frame hook, replies through the HAL's can_send;
exclusivity against a PROTOCOL.md session both ways, slave and master block mode, the ids
refused inside the bench's window, the lease watchdog on the bench's clock, and 20,000 random
command packets each answered by a valid packet (or, not connected, by none)."""

from __future__ import annotations

import ctypes as C
import struct
import zlib

import numpy as np
import pytest

from hil.protocol.codec import BenchState, ErrorCode, Offset, Outcome
from hil.protocol.params import BenchParams
from hil.protocol.xcp_map import CAL_DIGEST_BYTES, SEG_CAL, start_command
from tests.hil import protocol_vectors as pv
from tests.hil.firmware_lib import CBench
from tests.hil.xcp_lib import ERR_CODES, LEASE_US, MASTER, SLAVE, TL_CAN, XcpOnCan, load_xcp


@pytest.fixture(scope="module")
def lib():
    return load_xcp()


def test_ids_inside_the_window_are_refused(lib) -> None:
    c = CBench(lib)
    x = C.create_string_buffer(lib.xcp_sizeof())
    lib.xcp_init(x, c._bench, TL_CAN, LEASE_US)
    assert lib.xcp_attach_can(x, pv.BASE + 0x1E, SLAVE) == -1 and lib.xcp_attach_can(x, MASTER, MASTER) == -1


def test_connect_block_modes_and_exclusivity(lib) -> None:
    b = XcpOnCan(lib)
    assert b.cto(0xFD) == []  # not connected: only CONNECT is answered
    r = b.ok(0xFF, 0)
    assert r[1:4] == bytes([0x01, 0xC0, 8])  # CAL/PAG; Intel, byte granularity, slave block mode; MAX_CTO 8
    # PROTOCOL.md's TAKE is refused while XCP holds the bench
    (err,) = [m for m in b.c.handle(pv.take(pv.S1, 1)) if m.arbitration_id == pv.BASE + Offset.ERROR]
    assert err.data[6] == ErrorCode.WRONG_SESSION
    # GET_ID (EPK) then a slave-block UPLOAD of it: 14 bytes in 2 frames
    gid = b.ok(0xFA, 5)
    n = struct.unpack_from("<I", gid, 4)[0]
    frames = b.cto(0xF5, n)
    epk = b"".join(f[1:] for f in frames)[:n]
    assert len(frames) == 2 and all(f[0] == 0xFF for f in frames) and epk.startswith(b"MPTSC-")
    # master block mode: 28 bytes of calibration in one DOWNLOAD + 4 DOWNLOAD_NEXT, one reply
    p = BenchParams(*pv.GOOD).as_float32()
    cal = struct.pack("<5fII", *p.values(), 7)
    b.set_mta(0, SEG_CAL)
    assert b.download(cal) == [bytes([0xFF] + [0] * 7)]
    b.set_mta(0, SEG_CAL)
    assert b.ok(0xF3, 0, 0, 0, *struct.pack("<I", CAL_DIGEST_BYTES))[4:8] == struct.pack("<I", zlib.crc32(cal))
    # a DOWNLOAD_NEXT out of sequence
    assert b.cto(0xEF, 3, 1, 2, 3)[0][:2] == bytes([0xFE, 0x29])
    b.ok(0xFE)  # DISCONNECT: PROTOCOL.md may take the bench again
    assert any(m.arbitration_id == pv.BASE + Offset.CMD_ACK for m in b.c.handle(pv.take(pv.S1, 2)))
    # ... and now XCP's CONNECT is refused
    assert b.cto(0xFF, 0) == [bytes([0xFE, 0x24] + [0] * 6)]


def test_experiment_and_the_lease_watchdog(lib) -> None:
    b = XcpOnCan(lib)
    b.ok(0xFF, 0)
    p = BenchParams(*pv.GOOD).as_float32()
    cal = struct.pack("<5fII", *p.values(), 1)
    b.set_mta(0, SEG_CAL)
    b.download(cal)
    b.set_mta(28, SEG_CAL)
    assert b.download(start_command(cal)) == [bytes([0xFF] + [0] * 7)]
    assert lib.xcp_running(b.x)
    for _ in range(50):
        lib.xcp_sample(b.x)
    b.c.now_us += LEASE_US + 1  # no command for a lease: the watchdog
    lib.xcp_poll(b.x)
    assert not lib.xcp_running(b.x)
    assert b.cto(0xFD) == []  # disconnected
    b.ok(0xFF, 0)
    st = b.status()
    assert st[0] == BenchState.IDLE and st[1] == Outcome.WATCHDOG_ABORT and st[3] == ErrorCode.WATCHDOG
    # a complete run, its record read back in slave block mode and checked
    b.set_mta(0, SEG_CAL)
    b.download(cal)
    b.set_mta(28, SEG_CAL)
    b.download(start_command(cal))
    b.run()
    st = b.status()
    n = struct.unpack_from("<I", st, 4)[0]
    assert st[0] == BenchState.UPLOADING and st[1] == Outcome.COMPLETE and n == 2000
    record = b""
    while len(record) < 800:
        b.set_mta(len(record), 2)
        record += b"".join(f[1:] for f in b.cto(0xF5, 255))[:255]
    b.set_mta(0, 2)
    crc = b.ok(0xF3, 0, 0, 0, *struct.pack("<I", 800))[4:8]
    assert crc == struct.pack("<I", zlib.crc32(record[:800]))


def test_random_command_packets_get_valid_answers(lib) -> None:
    rng = np.random.default_rng(26)
    b = XcpOnCan(lib)
    connected = False
    for _ in range(20_000):
        n = int(rng.integers(1, 9))
        data = rng.integers(0, 256, n).astype(int).tolist()
        if rng.random() < 0.5:  # commands the slave knows, with random arguments
            data[0] = int(rng.choice([0xFF, 0xFE, 0xFD, 0xFC, 0xFB, 0xFA, 0xF6, 0xF5, 0xF4, 0xF3, 0xF0, 0xEF]))
        if data[0] == 0xFF:
            data = [0xFF, 0] if rng.random() < 0.9 else data
        replies = b.cto(*data, dt_us=100)
        if not connected and data[0] != 0xFF:
            assert replies == []
        if data[0] == 0xFF:
            connected = bool(replies) and replies[0][0] == 0xFF
        elif data[0] == 0xFE and replies and replies[0][0] == 0xFF:
            connected = False
        for r in replies:
            assert r[0] in (0xFF, 0xFE) and (r[0] == 0xFF or r[1] in ERR_CODES), (data, r.hex())
        if lib.xcp_running(b.x):
            b.run()
    assert b.c.counters.faults == 0
