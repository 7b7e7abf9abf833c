"""Test helpers for the C bench's XCP slave on CAN (hil/firmware/src/xcp.c) through ctypes:
:class:`XcpOnCan` (a C bench with its XCP slave attached to the generated ids) and
:class:`CanBridge` (that bench answering on a python-can bus from a thread of its own)."""

from __future__ import annotations

import ctypes as C
import struct
import threading
import time
from pathlib import Path

import can

from hil.protocol.xcp_ids import xcp_can_ids
from hil.protocol.xcp_map import SEG_STATUS
from tests.hil import protocol_vectors as pv
from tests.hil.firmware_lib import DEFAULT_CONFIG, CBench, load

MASTER, SLAVE = xcp_can_ids(pv.BASE)
LEASE_US = 300_000
TL_CAN = 1
ERR_CODES = {0x00, 0x10, 0x20, 0x21, 0x22, 0x23, 0x24, 0x25, 0x29, 0x31, 0x32}


def load_xcp(build: str = "pytest-double", step: str = "double", config: Path = DEFAULT_CONFIG) -> C.CDLL:
    """The C bench's shared library with the XCP slave's functions typed."""
    lib = load(build, step, config)
    lib.xcp_sizeof.restype = C.c_size_t
    lib.xcp_init.argtypes = [C.c_void_p, C.c_void_p, C.c_int, C.c_uint64]
    lib.xcp_attach_can.argtypes = [C.c_void_p, C.c_uint32, C.c_uint32]
    for name in ("xcp_poll", "xcp_sample", "xcp_running"):
        getattr(lib, name).argtypes = [C.c_void_p]
    return lib


class XcpOnCan:
    """A C bench with its XCP slave on CAN: cto() sends one command packet, returns the replies."""

    def __init__(self, lib: C.CDLL, lease_us: int = LEASE_US) -> None:
        self.c = CBench(lib)
        self.lib = lib
        self.x = C.create_string_buffer(lib.xcp_sizeof())
        lib.xcp_init(self.x, self.c._bench, TL_CAN, lease_us)
        assert lib.xcp_attach_can(self.x, MASTER, SLAVE) == 0

    def cto(self, *data: int, dt_us: int = 1000) -> list[bytes]:
        self.c.now_us += dt_us
        sent = self.c.handle(can.Message(arbitration_id=MASTER, data=bytes(data), is_extended_id=False))
        assert all(m.arbitration_id == SLAVE and m.dlc == 8 for m in sent)
        return [bytes(m.data) for m in sent]

    def ok(self, *data: int) -> bytes:
        (r,) = self.cto(*data)
        assert r[0] == 0xFF, r.hex()
        return r

    def set_mta(self, addr: int, ext: int) -> None:
        self.ok(0xF6, 0, 0, ext, *struct.pack("<I", addr))

    def download(self, data: bytes) -> list[bytes]:
        """DOWNLOAD (+ DOWNLOAD_NEXT: master block mode) of *data* at the MTA."""
        out = self.cto(0xF0, len(data), *data[:6])
        rest = data[6:]
        while rest:
            assert out == []  # no reply before the block's last packet
            out = self.cto(0xEF, len(rest), *rest[:6])
            rest = rest[6:]
        return out

    def status(self) -> bytes:
        r = [self.ok(0xF4, n, 0, SEG_STATUS, *struct.pack("<I", off))[1:1 + n] for off, n in ((0, 7), (7, 7), (14, 6))]
        return b"".join(r)

    def run(self) -> None:
        for _ in range(100_000):
            if not self.lib.xcp_running(self.x):
                return
            self.lib.xcp_sample(self.x)
            self.c.now_us += 100




class CanBridge:
    """*bench* answering on *bus* from a thread: frames in, replies out, samples run on the
    bench clock set from the host's monotonic clock (so the lease is real time)."""

    def __init__(self, bench: XcpOnCan, bus: can.BusABC) -> None:
        self.bench, self.bus = bench, bus
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="xcp-can-bridge", daemon=True)

    def __enter__(self) -> CanBridge:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _run(self) -> None:
        b, lib = self.bench, self.bench.lib
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.001)
            b.c.now_us = int(time.monotonic() * 1e6)
            if msg is not None:
                for reply in b.c.handle(msg):
                    self.bus.send(reply)
            lib.xcp_poll(b.x)
            for _ in range(500):  # 50 ms of samples per turn while a run is due
                if not lib.xcp_running(b.x):
                    break
                lib.xcp_sample(b.x)
