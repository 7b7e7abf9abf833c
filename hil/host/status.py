"""``mptsc bench status``: the benches on a bus (heartbeat state, owner, hashes)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import can

from hil.errors import ProtocolError
from hil.protocol.codec import ID_SPAN, BenchState, Codec, ErrorCode, Offset, dbc_hash


@dataclass
class BenchSeen:
    """What was heard from one bench window."""

    base_id: int
    heartbeats: list[float] = field(default_factory=list)
    state: int = 0
    last_error: int = 0
    boot_counter: int = 0
    session_owner: int = 0
    config_hash: int | None = None
    dbc_hash: int | None = None

    @property
    def period_ms(self) -> float | None:
        """Median heartbeat period [ms] (None with fewer than 2 heartbeats)."""
        h = sorted(self.heartbeats)
        if len(h) < 2:
            return None
        d = sorted(b - a for a, b in zip(h, h[1:], strict=False))
        return 1000.0 * d[len(d) // 2]


def scan(bus: can.BusABC, listen_s: float = 0.5) -> list[BenchSeen]:
    """Listen for BENCH_HEARTBEATs in every window, ask each bench for IDENT."""
    seen: dict[int, BenchSeen] = {}
    asked: set[int] = set()
    t_end = time.monotonic() + listen_s
    while True:
        now = time.monotonic()
        if now >= t_end:
            break
        msg = bus.recv(timeout=t_end - now)
        if msg is None or msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame or msg.dlc != 8:
            continue
        base, off = msg.arbitration_id - msg.arbitration_id % ID_SPAN, msg.arbitration_id % ID_SPAN
        if off not in (Offset.BENCH_HEARTBEAT, Offset.IDENT):
            continue
        codec = Codec(base)
        try:
            fr = codec.decode(msg)
        except ProtocolError:  # not a bench frame after all
            continue
        b = seen.setdefault(base, BenchSeen(base))
        if fr.offset is Offset.BENCH_HEARTBEAT:
            b.heartbeats.append(msg.timestamp or now)
            b.state, b.last_error = fr["state"], fr["last_error"]
            b.boot_counter, b.session_owner = fr["boot_counter"], fr["session_owner"]
            if base not in asked:
                asked.add(base)
                bus.send(codec.encode(Offset.IDENT_REQUEST, session_id=0, seq=0))
                t_end = max(t_end, now + 0.25)
        else:
            b.config_hash, b.dbc_hash = fr["config_hash"], fr["dbc_hash"]
    return [seen[k] for k in sorted(seen)]


def _name(enum: type, value: int) -> str:
    try:
        return enum(value).name
    except ValueError:
        return str(value)


def format_table(benches: list[BenchSeen], channel: str) -> str:
    """A plain-text table of :func:`scan`'s result."""
    if not benches:
        return f"no bench heartbeat heard on {channel}"
    own = dbc_hash()
    rows = [("base", "state", "last error", "boot", "owner", "heartbeat", "config hash", "DBC hash")]
    for b in benches:
        rows.append((
            f"0x{b.base_id:03X}", _name(BenchState, b.state), _name(ErrorCode, b.last_error), str(b.boot_counter),
            "free" if b.session_owner == 0 else f"0x{b.session_owner:08X}",
            "-" if b.period_ms is None else f"{b.period_ms:.0f} ms",
            "?" if b.config_hash is None else f"0x{b.config_hash:08X}",
            "?" if b.dbc_hash is None else f"0x{b.dbc_hash:08X}" + (" (ours)" if b.dbc_hash == own else " (DIFFERS)"),
        ))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows)
