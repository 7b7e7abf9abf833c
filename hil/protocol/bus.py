"""The one way this project opens a CAN bus (bench emulator, host runners, frame logs, CLI).

Code that talks over CAN is handed a :class:`can.BusABC`; code in other processes (ray actors)
gets a bus config (python-can's keyword names: ``interface``, ``channel``, ``bitrate``, ...,
plus ``context``) and opens its own bus here.

Where the settings come from - python-can's own resolution (:func:`can.util.load_config`), the
first source that has a key wins, key by key:

1. *overrides*: the command line (``can.cli.add_bus_arguments``' ``-i/-c/-b/--bus-kwargs ...``
   and ``--context``);
2. *bus_config*: a bench's ``[[hil.benches]]`` keys (``interface``, ``channel``, ``bitrate``,
   ``context``, ``bus_kwargs``; all optional);
3. the environment: ``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``, ``CAN_CONFIG`` (JSON);
   with a context ``NAME``, ``CAN_INTERFACE_NAME`` ... first;
4. python-can's configuration file (Linux / macOS: ``~/can.conf``, ``/etc/can.conf``, ``~/.can``,
   ``~/.canrc``; Windows: ``can.ini``): section ``[NAME]`` for a context, then ``[default]``.

Acceptance filters: every bus is opened with ``can_filters`` for the id windows it serves (one
filter per bench window: ``base_id .. base_id + 0x1F``, standard ids only; or
:data:`EVERY_WINDOW`, all standard ids, for ``bench status``), so frames of other windows and
extended-id frames never reach the handlers. Error frames pass on SocketCAN through the raw
socket's error mask, which python-can enables independently of the id filters; interfaces that
filter in software (``BusABC._matches_filters``, e.g. ``virtual``) match error frames by id
like any other frame. ``can_filters`` of any source are replaced by the windows' filters.

The kernel filters are not airtight at the open: python-can's SocketCAN bus binds its socket
before it sets ``CAN_RAW_FILTER``, so frames arriving in between are queued unfiltered and handed
on as filtered. :func:`open_bus` therefore empties a new SocketCAN bus's receive queue once its
filters are set (at most :data:`_DRAIN_LIMIT` frames): what it drops arrived before the bus was
handed to anyone, and the frame logs also check each frame with :func:`in_windows`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import can
import can.util

from hil.protocol.codec import ID_SPAN, MAX_STD_ID, Codec
from mptsc.errors import ConfigError

__all__ = ["EVERY_WINDOW", "WINDOW_MASK", "in_windows", "open_bus", "resolve_bus_config", "window_filters"]

#: mask of a bench window's filter: the id bits above the 32 offsets of a window
WINDOW_MASK = MAX_STD_ID & ~(ID_SPAN - 1)
#: the base ids of every bench window of the 11-bit id space (``bench status`` listens on all)
EVERY_WINDOW: tuple[int, ...] = tuple(range(0, MAX_STD_ID + 1, ID_SPAN))

#: most frames :func:`open_bus` drops from a new SocketCAN bus's queue (frames queued before its
#: filters were set; a full default receive buffer holds a few hundred)
_DRAIN_LIMIT = 4096

#: where an unresolved interface can be given (for the error message)
_SOURCES = ("-i/--interface on the command line, `interface` in the bench's [[hil.benches]] table, "
            "CAN_INTERFACE in the environment, or `interface` in python-can's configuration file "
            "(~/.canrc or ~/can.conf; section [default], or [NAME] with context NAME)")


def window_filters(windows: Sequence[int]) -> list[dict[str, Any]]:
    """python-can ``can_filters`` passing exactly the standard-id frames of *windows* (base ids).

    All 64 windows give one filter (every standard id). Raises ValueError for no window or a
    base id that is not a window start (:class:`hil.protocol.codec.Codec`'s check).
    """
    bases = sorted(set(int(b) for b in windows))
    if not bases:
        raise ValueError("a bus needs at least one id window (base id)")
    for b in bases:
        Codec(b)
    if bases == list(EVERY_WINDOW):
        return [{"can_id": 0, "can_mask": 0, "extended": False}]
    return [{"can_id": b, "can_mask": WINDOW_MASK, "extended": False} for b in bases]


def in_windows(msg: can.Message, windows: frozenset[int]) -> bool:
    """Whether *msg* passes the filters of :func:`window_filters` for the base ids *windows*:
    a standard-id frame inside one of the windows, or an error frame (which the SocketCAN error
    mask passes beside the id filters)."""
    if msg.is_error_frame:
        return True
    return not msg.is_extended_id and (msg.arbitration_id & WINDOW_MASK) in windows


def _given(config: Mapping[str, Any] | None) -> dict[str, Any]:
    """A bus-config mapping without unset keys, ``bus_kwargs`` flattened (as can.cli does)."""
    out: dict[str, Any] = {}
    for k, v in (config or {}).items():
        if k == "bus_kwargs":
            out.update({kk: vv for kk, vv in dict(v or {}).items() if vv is not None})
        elif v is not None:
            out[k] = v
    return out


def resolve_bus_config(bus_config: Mapping[str, Any] | None = None, *,
                       overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The python-can keyword arguments of a bus: *overrides* > *bus_config* > environment >
    python-can config file (module doc), by :func:`can.util.load_config`.

    Args:
        bus_config: python-can keywords, optionally ``context`` (a named section of the
            config file / suffix of the environment variables) and ``bus_kwargs`` (merged).
        overrides: the same keys from the command line; they win over *bus_config*.

    Returns:
        ``interface``, ``channel`` and whatever else the sources set (no ``context``).

    Raises:
        ConfigError: no interface in any source, or an unknown one.
    """
    given = {**_given(bus_config), **_given(overrides)}
    context = given.pop("context", None)
    try:
        return dict(can.util.load_config(config=given, context=context))
    except can.CanInterfaceNotImplementedError as exc:
        if not _interface_anywhere(given, context):
            where = f" (context {context!r})" if context else ""
            raise ConfigError(f"no CAN interface configured{where}: give {_SOURCES}") from None
        raise ConfigError(f"CAN bus: {exc}") from None
    except (ValueError, TypeError) as exc:  # python-can's checks of port, state, bit timing ...
        raise ConfigError(f"CAN bus {given}: {exc}") from None


def _interface_anywhere(given: Mapping[str, Any], context: str | None) -> bool:
    """Whether any source of :func:`can.util.load_config` names an interface (error message only)."""
    sources = [given, can.rc, can.util.load_environment_config(context), can.util.load_environment_config(),
               can.util.load_file_config(None, context or "default"), can.util.load_file_config()]
    return any(src.get("interface") or src.get("bustype") for src in sources)


def open_bus(bus_config: Mapping[str, Any] | None = None, *, windows: Sequence[int],
             overrides: Mapping[str, Any] | None = None) -> can.BusABC:
    """Open the bus of :func:`resolve_bus_config` with the acceptance filters of *windows*.

    Args:
        bus_config: see :func:`resolve_bus_config` (an already resolved config opens the same bus).
        windows: base ids of the bench windows this bus serves (:data:`EVERY_WINDOW`: all).
        overrides: command-line keys (win over *bus_config*).

    A SocketCAN bus comes with an empty receive queue (see the module doc).

    Raises:
        ConfigError: the bus is not configured or does not open (names the resolved config).
    """
    filters = window_filters(windows)
    cfg = resolve_bus_config(bus_config, overrides=overrides)
    cfg["can_filters"] = filters
    try:
        bus = can.Bus(**cfg, ignore_config=True)
    except Exception as exc:  # noqa: BLE001 - python-can raises many types
        shown = {k: v for k, v in cfg.items() if k != "can_filters"}
        raise ConfigError(f"cannot open CAN bus {shown}: {type(exc).__name__}: {exc}") from None
    if cfg.get("interface") == "socketcan":
        _drop_queued(bus)
    return bus


def _drop_queued(bus: can.BusABC) -> None:
    """Empty the receive queue of a just-opened bus: on SocketCAN it may hold frames that
    arrived between bind and ``CAN_RAW_FILTER`` (module doc), which the filters never saw."""
    for _ in range(_DRAIN_LIMIT):
        if bus.recv(timeout=0.0) is None:
            return
