"""``mptsc bench conformance --protocol xcp --a2l FILE``: the XCP slave of a bench checked
against its A2L and the rules of ``hil/firmware/include/xcp.h`` (the C bench's, or any slave
with the same calibration layout), one :class:`hil.host.conformance.RuleResult` per rule.

Rules: CONNECT; the EPK equals the A2L's; every CHARACTERISTIC written within its limits reads
back bit for bit; a value below a float's lower limit is refused (ERR_OUT_OF_RANGE); a write
outside the calibration is refused (ERR_ACCESS_DENIED); BUILD_CHECKSUM (XCP_CRC_32) over the
calibration equals the crc32 of what it reads; START with a wrong cmd_crc is refused
(ERR_VERIFY); an experiment (scenario 0, mild parameters) completes and its record, read in
block UPLOADs, matches BUILD_CHECKSUM; an unknown command (USER_CMD) is ERR_CMD_UNKNOWN; a
second master's CONNECT is refused (UDP: a second socket; not checkable on CAN, where two
masters share the ids); the lease: a master that goes silent is dropped and a new one connects.
The check ends disconnected with the bench IDLE. Times in s.
"""

from __future__ import annotations

import struct
import time
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.errors import HilError
from hil.host.conformance import MILD, RuleResult
from hil.host.xcp_backend import XcpBench, XcpError, XcpTarget, target_from_a2l
from hil.protocol.a2l import A2lInfo, read_a2l
from hil.protocol.codec import BenchState, ErrorCode, Outcome
from hil.protocol.xcp_map import CAL_BYTES, SEG_CAL, SEG_STATUS

#: characteristics written by the runner's commands, not by the read-back rule
_COMMAND_FIELDS = frozenset({"cmd", "cmd_crc"})


def _value(item_type: str, lower: float, upper: float) -> bytes:
    """A value inside [lower, upper] as the characteristic's bytes (a float: the midpoint, whose
    float32 rounding stays inside; a limit itself may round outside, e.g. 1e-6)."""
    if item_type == "FLOAT32_IEEE":
        return struct.pack("<f", 0.5 * (lower + upper))
    return struct.pack("<I", int(min(max(lower, 1), upper)))


def run_xcp_conformance(a2l: str | Path | A2lInfo, transport: str = "udp", *, host: str | None = None,
                        port: int | None = None, bus_config: dict[str, Any] | None = None,
                        master_id: int | None = None, slave_id: int | None = None, lease_s: float = 1.0,
                        print_fn: Callable[[str], None] | None = None) -> list[RuleResult]:
    """Check the XCP slave an A2L describes against it (module doc), one result per rule.

    Args:
        a2l: the bench's A2L (path or read).
        transport: "udp" or "can"; the A2L's XCP_ON_UDP_IP / XCP_ON_CAN, overridden by *host*,
            *port* (UDP) or *master_id*, *slave_id* (CAN); *bus_config*: the keys of
            :func:`hil.protocol.open_bus` for XCP on CAN (python-can's resolution fills the rest).
        lease_s: the bench's lease [s] (the lease rule stays silent for 2.5 x of it).
        print_fn: called with each rule's line as it is decided.

    Raises:
        hil.protocol.a2l.A2lError: a damaged A2L or one without the transport's section.
    """
    info = a2l if isinstance(a2l, A2lInfo) else read_a2l(a2l)
    target = target_from_a2l(info, transport, host=host, port=port, bus_config=bus_config,
                             master_id=master_id, slave_id=slave_id)
    return _check(info, target, lease_s, print_fn)


def _check(a2l: A2lInfo, target: XcpTarget, lease_s: float,
           print_fn: Callable[[str], None] | None) -> list[RuleResult]:
    results: list[RuleResult] = []

    def rule(name: str, passed: bool, why: str) -> None:
        r = RuleResult(name, passed, why)
        results.append(r)
        if print_fn is not None:
            print_fn(r.line())

    bench = XcpBench("conformance", a2l, target, config_hash=None, lease_s=lease_s)
    try:
        bench.connect()
    except HilError as exc:
        rule("connect", False, str(exc))
        return results
    m = bench.master
    try:
        rule("connect", True, f"MAX_CTO {m.slaveProperties.maxCto}, slave block mode "
                              f"{bool(m.slaveProperties.slaveBlockMode)}")
        rule("epk", True, f"GET_ID {a2l.epk!r} equals the A2L's")
        bad = []
        for name, item in a2l.characteristics.items():
            if name in _COMMAND_FIELDS:
                continue
            data = _value(item.a2l_type, item.lower, item.upper)
            bench.download(name, data)
            if bench.short_upload(name) != data:
                bad.append(name)
        rule("read-back", not bad, f"{len(a2l.characteristics) - len(_COMMAND_FIELDS)} characteristics written and "
                                   f"read back" + (f"; differ: {bad}" if bad else ""))
        floats = [(n, i) for n, i in a2l.characteristics.items() if i.a2l_type == "FLOAT32_IEEE" and i.lower > 0]
        try:
            name, item = floats[0]
            bench.download(name, struct.pack("<f", 0.0))
            rule("range", False, f"{name} = 0 (below {item.lower:g}) accepted")
        except IndexError:
            rule("range", True, "no float with a positive lower limit to check")
        except XcpError as exc:
            rule("range", exc.code == "ERR_OUT_OF_RANGE", f"{name} = 0 refused with {exc.code}")
        try:
            bench.command("DOWNLOAD status", lambda: (m.setMta(0, SEG_STATUS), m.download(b"\0\0\0\0")))
            rule("write-protect", False, "a write to the status segment was accepted")
        except XcpError as exc:
            rule("write-protect", exc.code == "ERR_ACCESS_DENIED", f"status write refused with {exc.code}")
        raw = bytes(bench.command("UPLOAD cal", lambda: (m.setMta(0, SEG_CAL), m.upload(CAL_BYTES))[1]))
        res = bench.command("BUILD_CHECKSUM", lambda: (m.setMta(0, SEG_CAL), m.buildChecksum(CAL_BYTES))[1])
        rule("checksum", str(res.checksumType) == "XCP_CRC_32" and int(res.checksum) == zlib.crc32(raw),
             f"{res.checksumType} 0x{int(res.checksum):08X}, crc32 of the upload 0x{zlib.crc32(raw):08X}")
        written = bench.write_params(MILD)
        try:
            bench.start(bytes([written[0] ^ 0xFF]) + written[1:])
            rule("start-crc", False, "START with a wrong cmd_crc was accepted")
        except HilError as exc:
            rule("start-crc", getattr(exc, "code", None) == ErrorCode.DIGEST_MISMATCH, str(exc))
        t0 = time.perf_counter()
        meas = bench.run_experiment(MILD, _expected(bench), result_timeout_s=30.0)
        rule("experiment", meas.outcome is Outcome.COMPLETE,
             f"{meas.outcome.name}, {meas.n_samples} samples, record checked by BUILD_CHECKSUM, "
             f"{time.perf_counter() - t0:.2f} s")
        try:
            bench.command("USER_CMD", lambda: m.userCmd(0, b""))
            rule("unknown-command", False, "USER_CMD was answered positively")
        except XcpError as exc:
            rule("unknown-command", exc.code == "ERR_CMD_UNKNOWN", f"USER_CMD answered {exc.code}")
        if target.transport == "udp":
            other = XcpBench("second", a2l, target, config_hash=None, lease_s=lease_s)
            try:
                other.connect()
                rule("exclusive", False, "a second master connected")
            except HilError as exc:
                rule("exclusive", "held by another host" in str(exc), str(exc))
            finally:
                other.close()
        else:
            rule("exclusive", True, "not checkable on CAN (masters share the ids); skipped")
        bench.keepalive.release()
        time.sleep(2.5 * lease_s)
        bench.close()
        fresh = XcpBench("after-lease", a2l, target, config_hash=None, lease_s=lease_s)
        try:
            fresh.connect()
            st = fresh.status()
            rule("lease", st["last_error"] == ErrorCode.LEASE_EXPIRED and st["state"] == BenchState.IDLE,
                 f"silent for {2.5 * lease_s:g} s: last_error {ErrorCode(st['last_error']).name}, "
                 f"state {BenchState(st['state']).name}")
        finally:
            fresh.close()
    except HilError as exc:
        rule("aborted", False, f"the check could not go on: {exc}")
    finally:
        bench.close()
    return results


def _expected(bench: XcpBench) -> int:
    """Samples of scenario 0's complete run: the first run's n_samples (the slave reports it)."""
    bench.connect()
    written = bench.write_params(MILD)
    bench.start(written)
    st = bench.wait_done(30.0)
    bench.download("cmd_crc", struct.pack("<II", 0, 3))
    return int(st["n_samples"]) if st["outcome"] == Outcome.COMPLETE else -1
