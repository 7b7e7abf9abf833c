"""HIL configuration: bench settings and the IDENT config hash (:mod:`.ident`), the emulator's
config file (:mod:`.emulator`), the ``[hil]`` table of a campaign config (:mod:`.campaign`).

Published (loaded lazily): :class:`BenchSettings` and :func:`ident_config_hash`,
:class:`EmulatorConfig`, :func:`resolved_config` (any config file of the project resolved, as
``mptsc config show`` prints it) and :func:`json_schema` (``mptsc config schema``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mptsc.lazy_names import lazy_names

#: published name -> "module" (the same name there) or "module:name"
_LAZY = {
    "BenchSettings": "hil.config.ident",
    "ident_config_hash": "hil.config.ident",
    "EmulatorConfig": "hil.config.emulator",
    "resolved_config": "hil.config.files",
    "json_schema": "hil.config.files",
}

__all__ = [
    "BenchSettings",
    "EmulatorConfig",
    "ident_config_hash",
    "json_schema",
    "resolved_config",
    # sub-modules
    "campaign", "emulator", "files", "ident",
]

if TYPE_CHECKING:  # pragma: no cover
    from hil.config.emulator import EmulatorConfig
    from hil.config.files import json_schema, resolved_config
    from hil.config.ident import BenchSettings, ident_config_hash


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
