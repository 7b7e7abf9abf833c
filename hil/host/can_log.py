"""Every frame of a campaign into bus logs in the run directory.

One listener bus per distinct (interface, channel) of the campaign - a separate socket sees the
frames of all other sockets, host and benches alike - with a ``can.Notifier`` feeding one
python-can writer per log format (``can.Logger`` picks it from the suffix: ``.blf`` BLFWriter,
``.asc`` ASCWriter, ``.mf4`` MF4Writer, which needs asammdf, the ``mf4`` extra):
``can/<interface>-<channel>-<n>.<format>``; ``n`` counts the starts, so a resumed campaign adds
files instead of rewriting them. Every format of one start gets the same frames.

Beside the logs, ``can/<bench>.dbc`` for every bench: the bench DBC with that bench's base id
applied (:mod:`hil.protocol.dbc_export`), so the logs decode in CANalyzer, CANape, asammdf or
``cantools decode``. An MF4 log carries the DBC of its bus as an attachment of its CAN frame
channel groups (python-can's ``MF4Writer(database=...)``): that bench's ``.dbc``, or for several
benches on one bus ``can/<interface>-<channel>.dbc`` joining them (frame names ``<BENCH>_<FRAME>``).

Each listener bus is opened with the acceptance filters of the bench windows on it
(:func:`hil.protocol.bus.open_bus`), and each frame is checked again before it is written
(:func:`hil.protocol.bus.in_windows`; the kernel filters let through what arrives while the
socket opens): frames of other windows never reach the writers. A
listener of one window needs no larger socket buffer than the host's own socket (the upload
window is sized for a default receive buffer, ``PROTOCOL.md``); a listener of *n* windows can
see *n* uploads at once, so it asks for *n* times its default buffer (``SO_RCVBUF``, capped by
the kernel at ``net.core.rmem_max``).

MF4Writer appends frame by frame into asammdf (about 11,000 frames/s measured on one idle core
vs 400,000 for BLF); the notifier's receive queue absorbs bursts above that, and
:meth:`FrameLogger.stop` writes what is still queued when the campaign ends.
"""

from __future__ import annotations

import copy
import re
import socket
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can

from hil.protocol.bus import in_windows, open_bus
from hil.protocol.dbc_export import write_bus_dbc, write_dbc

#: longest time :meth:`FrameLogger.stop` spends writing the frames still queued at a bus [s]
_DRAIN_S = 30.0
#: silence on a listener bus that ends that writing [s]
_QUIET_S = 0.05

#: log formats (file suffixes that ``can.Logger`` maps to python-can's writers)
LOG_FORMATS = ("blf", "asc", "mf4")


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


def _bus_key(cfg: dict[str, Any]) -> tuple[str, str]:
    return (str(cfg["interface"]), str(cfg.get("channel")))


def _scale_rcvbuf(bus: can.BusABC, n_windows: int) -> None:
    """*n_windows* times the socket's default receive buffer on a SocketCAN listener."""
    sock = getattr(bus, "socket", None)
    if n_windows < 2 or not isinstance(sock, socket.socket):
        return
    try:
        default = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) // 2  # Linux reports twice the set value
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, n_windows * default)
    except OSError:
        pass


def _channel_fits(channel: object) -> bool:
    """True if python-can's writers can store *channel*'s number: BLF and MF4 keep
    ``can.util.channel2int(channel)`` (the digits that end the name: ``vcan1`` -> 1) in 16 / 8
    bits and raise in the notifier thread otherwise (``virtual`` channels like ``camp-9d288081``)."""
    n = can.util.channel2int(channel if isinstance(channel, (int, str)) else str(channel))
    return n is None or 0 <= n <= 255


class _WindowFrames(can.Listener):
    """Hands every writer the frames of *windows* (:func:`hil.protocol.bus.in_windows`: the
    kernel filters pass foreign frames that arrive while the socket opens), without their
    channel if it does not fit the writers (:func:`_channel_fits`)."""

    def __init__(self, writers: list[Any], windows: Sequence[int], *, keep_channel: bool) -> None:
        self.writers = writers
        self.windows = frozenset(windows)
        self.keep_channel = keep_channel

    def on_message_received(self, msg: can.Message) -> None:
        if not in_windows(msg, self.windows):
            return
        if not self.keep_channel:
            msg = copy.copy(msg)
            msg.channel = None
        for w in self.writers:
            w.on_message_received(msg)

    def close(self) -> None:
        """Flush and close the writers (not :meth:`stop`, which ``can.Notifier.stop`` calls
        before :meth:`FrameLogger.stop` has written the frames still queued at the bus)."""
        for w in self.writers:
            w.stop()


class FrameLogger:
    """Logging of the buses of a campaign's benches in *log_formats* (see module doc); use as a
    context manager.

    Args:
        run_dir: the run directory (logs and DBCs go to its ``can/``).
        benches: ``(name, base_id, bus_config)`` per bench, bus configs resolved
            (:func:`hil.config.campaign.resolve_benches`): one listener per distinct (interface,
            channel), filtered to the windows of its benches; their DBCs are written at
            :meth:`start` and attached to the MF4 logs of their bus.
        log_formats: any of :data:`LOG_FORMATS`, each written for every bus.

    Raises:
        ValueError: no bench; unknown or repeated format, no format.
    """

    def __init__(self, run_dir: str | Path, benches: Sequence[tuple[str, int, dict[str, Any]]], *,
                 log_formats: Sequence[str] = ("blf",)) -> None:
        fmts = tuple(log_formats)
        bad = [f for f in fmts if f not in LOG_FORMATS]
        if bad or not fmts or len(set(fmts)) != len(fmts):
            raise ValueError(f"log formats must be distinct ones of {LOG_FORMATS}, got {list(fmts)}")
        if not benches:
            raise ValueError("FrameLogger needs at least one bench")
        self.formats = fmts
        self.dir = Path(run_dir) / "can"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.benches = list(benches)
        self.configs: list[dict[str, Any]] = []
        self.windows: dict[tuple[str, str], list[int]] = {}
        for _name, base_id, cfg in self.benches:
            key = _bus_key(cfg)
            if key not in self.windows:
                self.configs.append(cfg)
                self.windows[key] = []
            self.windows[key].append(base_id)
        self.paths: list[Path] = []
        self.dbc_paths: dict[str, Path] = {}
        self._parts: list[tuple[can.BusABC, can.Notifier, _WindowFrames]] = []

    def _write_dbcs(self) -> dict[tuple[str, str], Path]:
        """``can/<bench>.dbc`` per bench; returns the DBC to attach per bus key."""
        on_bus: dict[tuple[str, str], list[tuple[str, int]]] = {}
        for name, base_id, cfg in self.benches:
            self.dbc_paths[name] = write_dbc(self.dir / f"{_safe(name)}.dbc", base_id)
            on_bus.setdefault(_bus_key(cfg), []).append((name, base_id))
        per_bus = {}
        for key, members in on_bus.items():
            if len(members) == 1:
                per_bus[key] = self.dbc_paths[members[0][0]]
            else:
                per_bus[key] = write_bus_dbc(self.dir / f"{_safe(key[0])}-{_safe(key[1])}.dbc", members)
        return per_bus

    def _next_start(self, stem: str) -> int:
        ns = [int(m.group(1)) for p in self.dir.iterdir()
              if (m := re.fullmatch(re.escape(stem) + r"-(\d+)\.(?:blf|asc|mf4)", p.name))]
        return 1 + max(ns, default=0)

    def start(self) -> FrameLogger:
        """Write the DBCs, open the listener buses and start writing."""
        dbc_of_bus = self._write_dbcs()
        for cfg in self.configs:
            stem = "-".join(_safe(k) for k in _bus_key(cfg))
            n = self._next_start(stem)
            windows = self.windows[_bus_key(cfg)]
            bus = open_bus(cfg, windows=windows)
            _scale_rcvbuf(bus, len(set(windows)))
            writers: list[Any] = []
            try:
                for fmt in self.formats:
                    path = self.dir / f"{stem}-{n}.{fmt}"
                    kw: dict[str, Any] = {}
                    if fmt == "mf4" and _bus_key(cfg) in dbc_of_bus:
                        kw["database"] = dbc_of_bus[_bus_key(cfg)]
                    writers.append(can.Logger(path, **kw))
                    self.paths.append(path)
            except Exception:
                for w in writers:
                    w.stop()
                bus.shutdown()
                raise
            forward = _WindowFrames(writers, windows, keep_channel=_channel_fits(cfg.get("channel")))
            notifier = can.Notifier(bus, [forward], timeout=0.1)
            self._parts.append((bus, notifier, forward))
        return self

    def stop(self) -> None:
        """Stop the notifiers, write the frames still queued at each listener bus (a notifier
        that fell behind, e.g. behind the MF4 writer on a loaded machine, stops reading when it
        is stopped), then close the files and the buses."""
        for bus, notifier, forward in self._parts:
            notifier.stop()
            # recv(0) would return None at the first frame a software filter rejects (python-can
            # reads one frame per call without a timeout left), leaving the rest queued; a short
            # timeout skips those and ends after _QUIET_S without a frame of the windows
            deadline = time.monotonic() + _DRAIN_S
            while time.monotonic() < deadline and (msg := bus.recv(timeout=_QUIET_S)) is not None:
                forward.on_message_received(msg)
            forward.close()
            bus.shutdown()
        self._parts = []

    def __enter__(self) -> FrameLogger:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
