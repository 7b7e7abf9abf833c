"""A bench over XCP (the C bench's XCP slave, ``hil/firmware/include/xcp.h``, or any slave with
the same A2L): :class:`XcpBench`, the ``protocol = "xcp"`` backend of
:class:`hil.host.runner.BenchRunner`. The master is pyxcp (the optional extra ``mptsc[xcp]``).

One experiment (:meth:`XcpBench.run_experiment`):

1. the EPK (GET_ID, type 5) equals the A2L's and the one of this campaign's config hash
   (:func:`hil.protocol.xcp_ids.xcp_epk`), checked once per connection;
2. the parameters are written by name (the A2L's CHARACTERISTICs) and read back (float32 bits);
3. ``generation`` is written, then ``cmd_crc`` + ``cmd`` = START in one DOWNLOAD, ``cmd_crc``
   being crc32 of the calibration bytes 0..27 as this host wrote them - the bench refuses to
   start on parameters it holds differently (ERR_VERIFY);
4. the status is polled (SHORT_UPLOAD) until the run ends, ``run_generation`` must be ours;
5. the record is read in block UPLOADs (the MTA set again before every chunk, so nothing between
   chunks can move it) and checked by BUILD_CHECKSUM (XCP_CRC_32) and the status' record_crc;
6. ``cmd`` = DONE.

Throughout, a :class:`hil.host.keepalive.KeepAlive` thread writes ``host_alive`` (the bench's
lease is renewed by any valid command, so it is the keep-alive; it stops with a stuck campaign
thread). Every XCP command of one master goes through one lock. pyxcp's error handling is
switched off (``General.disable_error_handling``: its retries and exits are not ours); its
errors become :mod:`hil.errors` with one-line messages naming the bench.

Transports: ``udp`` (host, port) and ``can``: pyxcp's CAN transport on a bus that
:func:`hil.protocol.bus.open_bus` opens (python-can's configuration resolution), one bus per
master, read by nothing else (pyxcp reads it in its own thread and drops what fails its filter
on the A2L's XCP_ON_CAN slave id, or ``xcp_slave_id``).
"""

from __future__ import annotations

import logging
import struct
import threading
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any, TypeVar

from hil.errors import (
    BenchBusy,
    BenchFault,
    BenchRefused,
    BenchTimeout,
    HashMismatch,
    HilError,
    InconsistentResult,
    WatchdogAbort,
)
from hil.host.experiment import Measurement
from hil.host.keepalive import KeepAlive
from hil.protocol.a2l import A2lError, A2lInfo, read_a2l
from hil.protocol.bus import open_bus, resolve_bus_config
from hil.protocol.codec import ID_SPAN, BenchState, ErrorCode, Limit, Outcome
from hil.protocol.params import BenchParams
from hil.protocol.record import BYTES_PER_SAMPLE, decode_record
from hil.protocol.xcp_ids import xcp_epk
from hil.protocol.xcp_map import (
    CAL_DIGEST_BYTES,
    CMD_DONE,
    SEG_RECORD,
    SEG_STATUS,
    STATUS_BYTES,
    STATUS_FIELDS,
    cal_field,
    command,
    start_command,
)

log = logging.getLogger(f"mptsc.{__name__}")
T = TypeVar("T")

#: XCP error codes (ASAM MCD-1 XCP) by name, as pyxcp reports them
XCP_ERR_VERIFY = "ERR_VERIFY"
XCP_ERR_ACCESS_DENIED = "ERR_ACCESS_DENIED"
XCP_ERR_OUT_OF_RANGE = "ERR_OUT_OF_RANGE"
#: GET_ID identification type of the EPK (XCPlite's and the C bench's)
ID_TYPE_EPK = 5
#: bytes per block UPLOAD (slave block mode)
UPLOAD_CHUNK = 255
#: the parameter names in the calibration segment, in BenchParams.values() order
PARAM_NAMES = ("q11", "q22", "zeta", "lambda", "t_p", "scenario_id")


class XcpError(HilError):
    """An XCP error packet; ``code`` is its name (``ERR_VERIFY``, ...)."""

    def __init__(self, msg: str, code: str) -> None:
        super().__init__(msg)
        self.code = code


@dataclass(frozen=True)
class XcpTarget:
    """Where the slave is: ``transport`` "udp" (``host``, ``port``) or "can" (``bus_config``
    for pyxcp's python-can transport, ``master_id`` -> slave, ``slave_id`` -> master)."""

    transport: str
    host: str = "127.0.0.1"
    port: int = 5555
    bus_config: dict[str, Any] | None = None
    master_id: int = 0
    slave_id: int = 0


def target_from_a2l(a2l: A2lInfo, transport: str, *, host: str | None = None, port: int | None = None,
                    bus_config: dict[str, Any] | None = None, master_id: int | None = None,
                    slave_id: int | None = None) -> XcpTarget:
    """The target of a bench entry: the A2L's XCP_ON_UDP_IP / XCP_ON_CAN, overridden by the
    entry's own keys.

    Raises:
        hil.protocol.a2l.A2lError: the A2L lacks the transport's section and the entry its keys.
        ValueError: unknown transport.
    """
    if transport == "udp":
        if a2l.udp is None and (host is None or port is None):
            raise A2lError(f"{a2l.path}: no XCP_ON_UDP_IP (give host and port in the bench entry)")
        h, p = a2l.udp or ("127.0.0.1", 5555)
        return XcpTarget("udp", host=host or h, port=port or p)
    if transport == "can":
        if a2l.can_ids is None and (master_id is None or slave_id is None):
            raise A2lError(f"{a2l.path}: no XCP_ON_CAN (give xcp_master_id and xcp_slave_id in the bench entry)")
        m, s = a2l.can_ids or (0, 0)
        return XcpTarget("can", bus_config=bus_config or {}, master_id=m if master_id is None else master_id,
                         slave_id=s if slave_id is None else slave_id)
    raise ValueError(f"transport: expected 'udp' or 'can', got {transport!r}")


def _pyxcp_config(target: XcpTarget, timeout_s: float) -> SimpleNamespace:
    """pyxcp's configuration objects (``general``, ``transport``) for *target*."""
    from pyxcp.config import General, Transport
    from traitlets.config import Config

    c = Config()
    c.General.disable_error_handling = True  # no pyxcp retries / SystemExit: our errors, our retries
    c.General.diagnostics_on_failure = False  # one-line errors
    c.General.connect_retries = 0
    c.Transport.timeout = timeout_s
    if target.transport == "udp":
        c.Transport.layer = "ETH"
        c.Eth.host = target.host
        c.Eth.port = target.port
        c.Eth.protocol = "UDP"
    else:
        c.Transport.layer = "CAN"  # the bus itself is handed to pyxcp (XcpBench.connect)
        resolved = resolve_bus_config(target.bus_config)
        c.Can.interface = str(resolved.get("interface"))
        if resolved.get("channel") is not None:
            c.Can.channel = str(resolved["channel"])
        c.Can.can_id_master = target.master_id
        c.Can.can_id_slave = target.slave_id
        c.Can.max_dlc_required = True
    return SimpleNamespace(general=General(config=c), transport=Transport(config=c))


def _download(m: Any, address: int, ext: int, data: bytes) -> None:
    """SET_MTA, then *data* (at most 255 bytes) as one DOWNLOAD, in master block mode (DOWNLOAD +
    DOWNLOAD_NEXT) where it exceeds one packet: the slave writes the block at once. (Not pyxcp's
    ``push``: in 0.29.20 a block of one full packet plus a rest sends the rest as a second
    DOWNLOAD instead of a DOWNLOAD_NEXT.)"""
    room = int(m.slaveProperties.maxCto) - 2
    m.setMta(address, ext)
    if len(data) <= room:
        m.download(data)
        return
    m.download(data[:room], block_mode_length=len(data))
    sent = room
    while sent < len(data):
        chunk = data[sent:sent + room]
        remaining = len(data) - sent
        m.downloadNext(chunk, remaining_block_length=remaining, last=remaining == len(chunk))
        sent += len(chunk)


def _route_pyxcp_logs() -> None:
    """pyxcp's loggers into ours: its own handlers off, records propagated to the root's."""
    for name in ("pyxcp", "pyxcp.master", "pyxcp.transport"):
        lg = logging.getLogger(name)
        lg.handlers.clear()
        lg.propagate = True
        lg.setLevel(logging.WARNING)


class XcpBench:
    """One bench over XCP (see module doc).

    Args:
        name: bench name (in errors and logs).
        a2l: the A2L (path or :class:`A2lInfo`).
        target: where the slave is (:func:`target_from_a2l`).
        config_hash: this campaign's IDENT config hash (the EPK must be ``xcp_epk`` of it);
            None: the EPK is checked against the A2L only (``bench conformance``).
        lease_s: the bench's lease [s] (the keep-alive period is a tenth of it, the campaign
            thread counts as stuck after half of it).
        timeout_s: reply timeout of one command [s].
        poll_s: status polling period while the experiment runs [s].
    """

    def __init__(self, name: str, a2l: str | Path | A2lInfo, target: XcpTarget, *, config_hash: int | None,
                 lease_s: float = 1.0, timeout_s: float = 0.5, poll_s: float = 0.02) -> None:
        self.name = name
        self.a2l = a2l if isinstance(a2l, A2lInfo) else read_a2l(a2l)
        self.target = target
        self.config_hash = config_hash
        self.timeout_s = timeout_s
        self.poll_s = poll_s
        missing = [n for n in (*PARAM_NAMES, "generation", "cmd_crc", "cmd", "host_alive")
                   if n not in self.a2l.characteristics]
        if missing:
            raise A2lError(f"{self.a2l.path}: no CHARACTERISTIC {missing[0]} (bench {name})")
        self._lock = threading.Lock()
        self._master: Any = None
        self._bus: Any = None
        self._generation = int(time.time()) & 0xFFFF0000  # distinct from a previous host's
        self._alive = 0
        self.keepalive = KeepAlive(self._host_alive, period_s=lease_s / 10, stall_s=lease_s / 2)
        self.held = False
        self.epk_checked = False

    # ------------------------------------------------------------------ plumbing
    @property
    def master(self) -> Any:
        """The connected pyxcp master (None before :meth:`connect`); call it through :meth:`command`."""
        return self._master

    def command(self, what: str, fn: Callable[[], T]) -> T:
        """*fn* (pyxcp calls on :attr:`master`) under the one lock, its errors as :mod:`hil.errors`
        (a refusal as :class:`XcpError` with the XCP error code, no answer as BenchTimeout)."""
        from pyxcp.types import XcpResponseError, XcpTimeoutError

        if self._master is None:
            raise BenchTimeout(f"bench {self.name}: not connected over XCP")
        self.keepalive.progress()
        try:
            with self._lock:
                return fn()
        except XcpTimeoutError:
            raise BenchTimeout(f"bench {self.name}: no XCP answer to {what} within {self.timeout_s:g} s") from None
        except XcpResponseError as exc:
            code = str(exc.get_error_code())
            raise XcpError(f"bench {self.name}: {what} refused with {code}", code) from None
        except OSError as exc:
            raise BenchTimeout(f"bench {self.name}: {what}: {exc}") from None
        finally:
            self.keepalive.progress()

    def download(self, name: str, data: bytes) -> None:
        """Write *data* (the characteristic's bytes, little-endian) to the A2L's *name*."""
        item = self.a2l.characteristics[name]
        if len(data) != item.size and name != "cmd_crc":
            raise ValueError(f"{name}: {len(data)} bytes for a {item.a2l_type}")
        m = self._master
        self.command(f"DOWNLOAD {name}", lambda: _download(m, item.address, item.ext, data))

    def short_upload(self, name: str) -> bytes:
        """The bytes of the A2L's characteristic *name* as the slave holds them."""
        item = self.a2l.characteristics[name]
        m = self._master
        return bytes(self.command(f"SHORT_UPLOAD {name}", lambda: m.shortUpload(item.size, item.address, item.ext)))

    def _shutdown_bus(self) -> None:
        if self._bus is not None:
            self._bus.shutdown()
        self._bus = None

    def _host_alive(self) -> None:
        self._alive = (self._alive + 1) & 0xFFFFFFFF
        self.download("host_alive", struct.pack("<I", self._alive))

    # ------------------------------------------------------------------ session
    def connect(self) -> None:
        """CONNECT (exclusive on the bench), EPK check, keep-alive started.

        Raises:
            BenchBusy: the bench is held by another host (XCP or PROTOCOL.md).
            HashMismatch: the EPK differs from the A2L's or from this campaign's config.
            BenchTimeout: no answer.
        """
        from pyxcp.master import Master

        if self.held:
            return
        _route_pyxcp_logs()
        bus = None
        if self.target.transport == "can":  # one bus for this master, filtered to the slave id's window
            bus = open_bus(self.target.bus_config, windows=[self.target.slave_id & ~(ID_SPAN - 1)])
        self._bus = bus
        try:
            master = Master("eth" if bus is None else "can", config=_pyxcp_config(self.target, self.timeout_s),
                            transport_layer_interface=bus)
        except BaseException:
            self._shutdown_bus()
            raise
        try:
            master.transport.connect()
        except OSError as exc:
            master.close()
            self._shutdown_bus()
            raise BenchTimeout(f"bench {self.name}: cannot open XCP transport: {exc}") from None
        self._master = master
        try:
            self.command("CONNECT", master.connect)
        except XcpError as exc:
            self.close()
            raise BenchBusy(f"bench {self.name}: CONNECT refused ({exc.code}): held by another host") from None
        except BenchTimeout:
            self.close()
            raise
        self.command("GET_COMM_MODE_INFO", master.getCommModeInfo)  # the slave's master block mode
        self.held = True
        self.check_epk()
        self.keepalive.hold()

    def check_epk(self) -> str:
        """The bench's EPK, checked against the A2L and the campaign's config hash."""
        m = self._master
        gid = self.command("GET_ID", lambda: m.getId(ID_TYPE_EPK))
        epk = bytes(self.command("UPLOAD EPK", lambda: m.upload(gid.length))).decode("ascii", "replace")
        if epk != self.a2l.epk:
            self.close()
            raise HashMismatch(f"bench {self.name}: EPK {epk!r} differs from {self.a2l.epk!r} of {self.a2l.path}")
        want = epk if self.config_hash is None else xcp_epk(self.config_hash)
        if epk != want:
            self.close()
            raise HashMismatch(f"bench {self.name}: EPK {epk!r} is not this campaign's {want!r} "
                               f"(the bench was built for another configuration)")
        self.epk_checked = True
        return epk

    def status(self) -> dict[str, int]:
        """The status segment by field name."""
        m = self._master
        if m.slaveProperties.maxCto - 1 >= STATUS_BYTES:
            raw = bytes(self.command("SHORT_UPLOAD status", lambda: m.shortUpload(STATUS_BYTES, 0, SEG_STATUS)))
        else:  # CAN: one UPLOAD in slave block mode, so the status is one snapshot
            raw = bytes(self.command("UPLOAD status", lambda: (m.setMta(0, SEG_STATUS), m.upload(STATUS_BYTES))[1]))
        if len(raw) < STATUS_BYTES:
            raise BenchTimeout(f"bench {self.name}: status of {len(raw)} bytes")
        return {f.name: struct.unpack_from(f.fmt, raw, f.offset)[0] for f in STATUS_FIELDS}

    def preflight(self) -> dict[str, Any]:
        """Connect, EPK, status IDLE or a finished run (the bench is ours now)."""
        self.connect()
        st = self.status()
        if st["state"] == BenchState.FAULT:
            raise BenchFault(f"bench {self.name}: in FAULT (needs a reset)")
        return {"bench": self.name, "state": BenchState(st["state"]).name, "boot_counter": st["boot_counter"],
                "epk": self.a2l.epk, "protocol": "xcp", "transport": self.target.transport}

    def abort(self) -> None:
        """cmd = ABORT (a running experiment stops, HOST_ABORT)."""
        if self.held:
            self.download("cmd_crc", command(2))

    def release(self) -> None:
        """DISCONNECT (a running experiment is aborted by the bench), keep-alive stopped."""
        self.keepalive.release()
        if self._master is not None and self.held:
            m = self._master
            try:
                self.command("DISCONNECT", m.disconnect)
            finally:
                self.held = False
        self.held = False

    def close(self) -> None:
        """Release and close the transport."""
        try:
            self.release()
        except HilError:
            pass
        finally:
            self.keepalive.release()
            if self._master is not None:
                self._master.close()
            self._master = None
            self._shutdown_bus()
            self.held = False
            self.epk_checked = False

    # ------------------------------------------------------------------ experiment
    def write_params(self, params: BenchParams) -> bytes:
        """Write the float32 parameter set by name and read it back; returns the 28 calibration
        bytes (parameters, scenario, generation) as written, the START digest's input."""
        p32 = params.as_float32()
        values = p32.values()
        written = b""
        for name, v in zip(PARAM_NAMES, values, strict=True):
            f = cal_field(name)
            data = struct.pack(f.fmt, v)
            item = self.a2l.characteristics[name]
            if name != "scenario_id" and not item.lower <= float(v) <= item.upper:
                raise BenchRefused(f"bench {self.name}: {name} = {v!r} outside the A2L's "
                                   f"[{item.lower:g}, {item.upper:g}]", ErrorCode.BAD_VALUE)
            try:
                self.download(name, data)
            except XcpError as exc:
                raise BenchRefused(f"{exc} (value {v!r})", ErrorCode.BAD_VALUE) from None
            back = self.short_upload(name)
            if back != data:
                raise InconsistentResult(f"bench {self.name}: {name} reads back {back.hex()} after writing "
                                         f"{data.hex()}")
            written += data
        self._generation = (self._generation + 1) & 0xFFFFFFFF
        gen = struct.pack("<I", self._generation)
        self.download("generation", gen)
        if self.short_upload("generation") != gen:
            raise InconsistentResult(f"bench {self.name}: generation does not read back")
        written += gen
        if len(written) != CAL_DIGEST_BYTES:
            raise InconsistentResult(f"bench {self.name}: the A2L's calibration is not the C bench's layout")
        return written

    def start(self, digest_input: bytes) -> None:
        """cmd_crc + cmd = START in one DOWNLOAD.

        Raises:
            BenchRefused: DIGEST_MISMATCH (ERR_VERIFY: the bench holds other parameters than
                this host wrote), BAD_VALUE / BAD_STATE (its other refusals).
        """
        try:
            self.download("cmd_crc", start_command(digest_input))
        except XcpError as exc:
            code = {XCP_ERR_VERIFY: ErrorCode.DIGEST_MISMATCH, XCP_ERR_OUT_OF_RANGE: ErrorCode.BAD_VALUE
                    }.get(exc.code, ErrorCode.BAD_STATE)
            why = ("the bench's calibration CRC differs from what this host wrote"
                   if code is ErrorCode.DIGEST_MISMATCH else exc.code)
            raise BenchRefused(f"bench {self.name}: START refused: {why}", code) from None

    def wait_done(self, timeout_s: float) -> dict[str, int]:
        """Poll the status every ``poll_s`` until the bench leaves RUNNING (BenchTimeout after
        *timeout_s* [s]); the last status."""
        t_end = time.monotonic() + timeout_s
        while True:
            st = self.status()
            if st["state"] != BenchState.RUNNING:
                return st
            if time.monotonic() > t_end:
                raise BenchTimeout(f"bench {self.name}: still RUNNING after {timeout_s:g} s")
            time.sleep(self.poll_s)

    def upload_record(self, n_bytes: int) -> bytes:
        """The first *n_bytes* of the record: block UPLOADs, the MTA set again per chunk."""
        m = self._master
        out = bytearray()
        while len(out) < n_bytes:
            k = min(UPLOAD_CHUNK, n_bytes - len(out))
            addr = len(out)

            def chunk(addr: int = addr, k: int = k) -> bytes:
                m.setMta(addr, SEG_RECORD)  # again per chunk: nothing between chunks can move the MTA
                return bytes(m.upload(k))

            out += self.command("UPLOAD record", chunk)[:k]
        return bytes(out)

    def checksum(self, n_bytes: int) -> int:
        """BUILD_CHECKSUM (XCP_CRC_32) over the first *n_bytes* of the record."""
        m = self._master
        res = self.command("BUILD_CHECKSUM record", lambda: (m.setMta(0, SEG_RECORD), m.buildChecksum(n_bytes))[1])
        if str(res.checksumType) != "XCP_CRC_32":
            raise InconsistentResult(f"bench {self.name}: checksum type {res.checksumType}, expected XCP_CRC_32")
        return int(res.checksum)

    def run_experiment(self, params: BenchParams, expected_samples: int, *, result_timeout_s: float) -> Measurement:
        """One experiment (module doc); raises on anything the host cannot trust."""
        t0 = time.perf_counter()
        self.connect()
        digest_input = self.write_params(params)
        self.start(digest_input)
        t_params = time.perf_counter()
        st = self.wait_done(result_timeout_s)
        t_run = time.perf_counter()
        if st["run_generation"] != self._generation:
            raise InconsistentResult(f"bench {self.name}: the run is of generation {st['run_generation']}, "
                                     f"this host started {self._generation}")
        if st["state"] == BenchState.FAULT:
            raise BenchFault(f"bench {self.name}: FAULT during the experiment")
        outcome, limit, n = Outcome(st["outcome"]), Limit(st["limit"]), st["n_samples"]
        if outcome is Outcome.WATCHDOG_ABORT:
            raise WatchdogAbort(f"bench {self.name}: watchdog aborted the experiment (host_alive missing)")
        if outcome is Outcome.HOST_ABORT:
            raise InconsistentResult(f"bench {self.name}: HOST_ABORT but this host did not abort")
        if st["state"] != BenchState.UPLOADING:
            raise InconsistentResult(f"bench {self.name}: state {BenchState(st['state']).name} after the run")
        if outcome is Outcome.COMPLETE and (n != expected_samples or limit is not Limit.NONE):
            raise InconsistentResult(f"bench {self.name}: COMPLETE with {n} samples (expected {expected_samples})")
        if outcome is Outcome.LIMIT_ABORT and (limit is Limit.NONE or n > expected_samples):
            raise InconsistentResult(f"bench {self.name}: LIMIT_ABORT with limit {limit.name} and {n} samples")
        n_bytes = n * BYTES_PER_SAMPLE
        record = self.upload_record(n_bytes)
        crc = zlib.crc32(record)
        if n_bytes and self.checksum(n_bytes) != crc:
            raise InconsistentResult(f"bench {self.name}: BUILD_CHECKSUM of the record differs from the upload")
        if crc != st["record_crc"] and n_bytes:
            raise InconsistentResult(f"bench {self.name}: record_crc 0x{st['record_crc']:08X} differs from the "
                                     f"upload's 0x{crc:08X}")
        self.download("cmd_crc", command(CMD_DONE))
        t_up = time.perf_counter()
        return Measurement(outcome, limit, decode_record(record, n), record, n,
                           {"params_s": t_params - t0, "run_s": t_run - t_params, "upload_s": t_up - t_run,
                            "total_s": t_up - t0})


__all__ = ["XcpBench", "XcpError", "XcpTarget", "target_from_a2l"]
