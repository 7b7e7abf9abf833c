"""A HIL campaign on a loaded host keeps its benches (vcan suite; inside UML in CI): two C benches
(``mptsc-bench-c``) and two Python emulators on vcan0 and vcan1, the **shipped** timings of
``configs/hil_vcan.toml`` (lease 1.0 s, not scaled for the guest), one busy loop at nice 0 beside
it and foreign frames on both buses. The bench clients run in threads of the tuner (``[hil]
backend = "threads"``): the client and its keep-alive are the same code in a ray actor, and a
local ray start inside the one-CPU guest under this load would fail on ray's own start-up wait
(the raylet aborts when its Python helpers report later than 30 s) before the campaign began.

The heartbeat gaps are measured on the wire by a raw CAN socket of our own per bus, with kernel
receive timestamps (SO_TIMESTAMPNS) and the kernel's drop counter (SO_RXQ_OVFL): a listener
that drops frames could not vouch for the gaps, so it must report none dropped.
"""

from __future__ import annotations

import os
import random
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest

from hil.host.journal import Journal
from hil.protocol.codec import Codec, ErrorCode, Offset
from tests.hil.firmware_lib import make
from tests.hil.hil_helpers import REPO, VALVE_SIM, write_campaign

pytestmark = [pytest.mark.vcan, pytest.mark.slow]

#: the shipped [hil.retry] of configs/hil_vcan.toml
SHIPPED_RETRY = {"max_attempts": 3, "lease_s": 1.0, "reply_timeout_s": 0.25, "result_margin_s": 3.0,
                 "preflight_timeout_s": 5.0}
C_BASE, PY_BASE = 0x100, 0x140
#: linux/socket.h (x86-64 and the generic table): SO_TIMESTAMPNS (= SCM_TIMESTAMPNS), SO_RXQ_OVFL
SO_TIMESTAMPNS, SO_RXQ_OVFL = 35, 40
_FRAME = struct.Struct("=IB3x8s")
_WATCHED = (Offset.TAKE, Offset.RELEASE, Offset.HOST_HEARTBEAT, Offset.BENCH_HEARTBEAT, Offset.ERROR)


@dataclass
class WireLog:
    """Frames of one bus as a raw CAN socket saw them: (kernel time [s], base id, decoded frame)."""

    channel: str
    frames: list[tuple[float, int, object]] = field(default_factory=list)
    dropped: int = 0  # the kernel's SO_RXQ_OVFL counter for this socket


class WireListener:
    """A raw CAN socket on *channel* for the session frames of both benches, in a thread."""

    def __init__(self, channel: str) -> None:
        self.log = WireLog(channel)
        self.sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        flt = b"".join(struct.pack("=II", base + off, 0x7FF | socket.CAN_EFF_FLAG | socket.CAN_RTR_FLAG)
                       for base in (C_BASE, PY_BASE) for off in _WATCHED)
        self.sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, flt)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self.sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
        self.sock.bind((channel,))
        self.sock.settimeout(0.1)
        self.codecs = {C_BASE: Codec(C_BASE), PY_BASE: Codec(PY_BASE)}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        anc = socket.CMSG_SPACE(16) + socket.CMSG_SPACE(4)
        while not self._stop.is_set():
            try:
                data, cmsgs, _, _ = self.sock.recvmsg(_FRAME.size, anc)
            except TimeoutError:
                continue
            t = None
            for level, kind, payload in cmsgs:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                    sec, nsec = struct.unpack("=qq", payload[:16])
                    t = sec + 1e-9 * nsec
                elif level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL:
                    self.log.dropped = struct.unpack("=I", payload[:4])[0]
            can_id, dlc, payload = _FRAME.unpack(data)
            base = C_BASE if can_id < PY_BASE else PY_BASE
            msg = can.Message(arbitration_id=can_id, data=payload[:dlc], is_extended_id=False)
            try:
                fr = self.codecs[base].decode(msg)
            except Exception:  # noqa: BLE001 - a frame that does not decode is not logged
                continue
            self.log.frames.append((t if t is not None else time.time(), base, fr))

    def stop(self) -> WireLog:
        self._stop.set()
        self._thread.join(5.0)
        self.sock.close()
        return self.log


def heartbeat_gaps(log: WireLog, base: int) -> list[float]:
    """Gaps [s] between the host's consecutive HOST_HEARTBEATs to the bench at *base* while it
    held the bench: a session runs from its TAKE to its RELEASE (or to a bench heartbeat that
    shows another owner)."""
    gaps: list[float] = []
    last: dict[int, float] = {}
    for t, b, fr in log.frames:
        if b != base:
            continue
        if fr.offset is Offset.TAKE:
            last.pop(fr["session_id"], None)
        elif fr.offset is Offset.RELEASE:
            last.pop(fr["session_id"], None)
        elif fr.offset is Offset.HOST_HEARTBEAT:
            sid = fr["session_id"]
            if sid in last:
                gaps.append(t - last[sid])
            last[sid] = t
        elif fr.offset is Offset.BENCH_HEARTBEAT:
            for sid in [s for s in last if s != fr["session_owner"]]:
                last.pop(sid)
    return gaps


def _percentile(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, max(0, -(-len(v) * q // 100) - 1))] if v else 0.0


def _spawn(cmd: list[str]) -> subprocess.Popen:
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    for _ in range(200):
        line = proc.stdout.readline()
        if "serving" in line:
            return proc
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f"bench did not start: {cmd}")


def _foreign(channels: list[str], stop: threading.Event, rate_hz: float = 50.0) -> None:
    """Random standard and extended ids outside both benches' windows, at *rate_hz* per bus."""
    rng = random.Random(23)
    buses = [can.Bus(interface="socketcan", channel=ch) for ch in channels]
    try:
        while not stop.is_set():
            for bus in buses:
                ident = rng.choice([rng.randrange(0, C_BASE), rng.randrange(PY_BASE + 0x40, 0x800),
                                    rng.randrange(0x800, 1 << 29)])
                msg = can.Message(arbitration_id=ident, is_extended_id=ident > 0x7FF,
                                  data=bytes(rng.randrange(256) for _ in range(rng.randrange(9))))
                try:
                    bus.send(msg)
                except can.CanError:
                    pass
            stop.wait(1.0 / rate_hz)
    finally:
        for bus in buses:
            bus.shutdown()


def test_campaign_keeps_its_benches_on_a_loaded_host(vcan_channel, tmp_path: Path) -> None:
    if subprocess.run(["ip", "link", "show", "vcan1"], capture_output=True).returncode != 0:
        pytest.fail("vcan1 missing (tests/uml/run_in_uml.sh creates it)")
    benches = [{"name": f"c{k}", "interface": "socketcan", "channel": ch, "base_id": C_BASE}
               for k, ch in enumerate(("vcan0", "vcan1"))]
    benches += [{"name": f"p{k}", "interface": "socketcan", "channel": ch, "base_id": PY_BASE}
                for k, ch in enumerate(("vcan0", "vcan1"))]
    camp = write_campaign(tmp_path, benches, backend="threads", pop=8, n_gen=2, retry=SHIPPED_RETRY, name="load",
                          base=VALVE_SIM)
    exe = make("pytest-vcan-load", "all", step="float", config=camp) / "mptsc-bench-c"
    procs = [_spawn([str(exe), "--channel", ch, "--base-id", hex(C_BASE)]) for ch in ("vcan0", "vcan1")]
    procs += [_spawn([sys.executable, "-m", "mptsc", "bench", "serve", "-i", "socketcan", "-c", ch, "--config",
                      str(camp), "--base-id", hex(PY_BASE)]) for ch in ("vcan0", "vcan1")]
    listeners = [WireListener(ch) for ch in ("vcan0", "vcan1")]
    busy = subprocess.Popen(["nice", "-n", "0", sys.executable, "-c", "while True: pass"])
    stop = threading.Event()
    spam = threading.Thread(target=_foreign, args=(["vcan0", "vcan1"], stop), daemon=True)
    spam.start()
    out = tmp_path / "run"
    try:
        t0 = time.monotonic()
        res = subprocess.run([sys.executable, "-m", "mptsc", "bench", "tune", str(camp), "--out", str(out),
                              "--quiet"], cwd=REPO, capture_output=True, text=True, timeout=1800,
                             env={**os.environ, "PYTHONPATH": str(REPO), "RAY_USAGE_STATS_ENABLED": "0"})
        duration = time.monotonic() - t0
    finally:
        stop.set()
        spam.join(5.0)
        busy.kill()
        busy.wait()
        logs = [ls.stop() for ls in listeners]
        for p in procs:
            p.terminate()
            p.communicate(timeout=60)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert (out / "front.csv").is_file()

    gaps = {(log.channel, base): heartbeat_gaps(log, base) for log in logs for base in (C_BASE, PY_BASE)}
    every = [g for v in gaps.values() for g in v]
    errors = [(log.channel, base, fr["error_code"]) for log in logs for _, base, fr in log.frames
              if fr.offset is Offset.ERROR]
    lost = [(log.channel, base, ErrorCode(fr["last_error"]).name) for log in logs for _, base, fr in log.frames
            if fr.offset is Offset.BENCH_HEARTBEAT
            and fr["last_error"] in (ErrorCode.LEASE_EXPIRED, ErrorCode.WATCHDOG)]
    print(f"\nloaded campaign, 4 benches, lease 1.0 s: {duration:.1f} s; host heartbeat gaps "
          f"max {1000 * max(every):.0f} ms, p99 {1000 * _percentile(every, 99):.0f} ms over {len(every)} gaps; "
          + ", ".join(f"{ch}/0x{b:03X} max {1000 * max(v, default=0):.0f} ms" for (ch, b), v in gaps.items())
          + f"; listener drops {[log.dropped for log in logs]}; bench errors {len(errors)}")
    assert all(log.dropped == 0 for log in logs), [log.dropped for log in logs]
    assert all(len(v) >= 20 for v in gaps.values()), {k: len(v) for k, v in gaps.items()}  # every bench held
    # the keep-alive pauses only when the campaign thread made no progress for half the lease
    # (hil/host/keepalive.py), so a gap stays below that plus a heartbeat period and scheduling
    # delay; before the keep-alive thread this scenario showed gaps of 2-4 s and lost sessions
    assert max(every) < 0.75 * SHIPPED_RETRY["lease_s"]
    assert lost == [], lost[:5]
    assert [e for e in errors if e[2] == ErrorCode.NO_RECORD] == []
    j = Journal(out)
    try:
        att = [a for a in j.attempts() if a.scenario_index >= 0]
        failed = [(a.exp_id, a.status, a.detail) for a in att if a.status in ("INTERRUPTED", "TIMEOUT")]
    finally:
        j.close()
    assert {a.bench for a in att} == {"c0", "c1", "p0", "p1"}
    assert failed == [], failed[:5]
