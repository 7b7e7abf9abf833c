"""The CAN bench protocol (``PROTOCOL.md``, ``bench.dbc`` beside this file): codec, parameter
sets, the int16 record, the selective-repeat upload, sessions, links, the one bus opener and the DBC
with absolute ids (``dbc_export``).

Published (loaded lazily): :func:`open_bus` and :data:`EVERY_WINDOW` (the one bus opener and its
"all bench windows" filter), :class:`BenchParams` (one parameter set), :class:`Codec` and
:class:`Offset` (frames by their offset from a bench's base id), :func:`absolute_dbc_text` and
:func:`write_dbc` (the DBC with a base id applied).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mptsc.lazy_names import lazy_names

#: published name -> "module" (the same name there) or "module:name"
_LAZY = {
    "open_bus": "hil.protocol.bus",
    "EVERY_WINDOW": "hil.protocol.bus",
    "BenchParams": "hil.protocol.params",
    "Codec": "hil.protocol.codec",
    "Offset": "hil.protocol.codec",
    "absolute_dbc_text": "hil.protocol.dbc_export",
    "write_dbc": "hil.protocol.dbc_export",
}

__all__ = [
    "EVERY_WINDOW",
    "BenchParams",
    "Codec",
    "Offset",
    "absolute_dbc_text",
    "open_bus",
    "write_dbc",
    # sub-modules
    "bus", "codec", "dbc_export", "link", "params", "record", "session", "upload",
]

if TYPE_CHECKING:  # pragma: no cover
    from hil.protocol.bus import EVERY_WINDOW, open_bus
    from hil.protocol.codec import Codec, Offset
    from hil.protocol.dbc_export import absolute_dbc_text, write_dbc
    from hil.protocol.params import BenchParams


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
