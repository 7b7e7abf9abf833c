"""Identification traces from ASAM MDF 4 files (``.mf4``: CANape, INCA, ControlDesk, asammdf,
``mptsc simulate --format mf4``), read with asammdf (the ``mf4`` extra).

Each signal is one channel found by its name (``--signals u=NAME,x1=NAME``), read as physical
values (the channel's conversion applied) with the time stamps of its own channel group, so
channels of groups recorded at different rates are fine: :mod:`.trace_channels` resamples them.
A name that occurs in several channel groups is refused (the message lists the groups).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import ModuleType

import numpy as np

from plant_models.errors import PlantModelError
from plant_models.identification.trace_channels import Channel, Recording, channels_to_recording, parse_signals

__all__ = ["read_mf4_trace"]


def _asammdf() -> ModuleType:
    try:
        import asammdf  # optional heavy dependency: only MF4 files need it
    except ImportError:
        raise ImportError("MF4 recordings need asammdf: pip install 'mptsc[mf4]'") from None
    return asammdf


def _suggest(name: str, names: list[str]) -> str:
    close = [n for n in names if n.lower() == name.lower() or name.lower() in n.lower()]
    shown = close or names
    more = "" if len(shown) <= 8 else f" and {len(shown) - 8} more"
    return f"{'similar' if close else 'channels'}: {', '.join(repr(n) for n in shown[:8])}{more}"


def read_mf4_trace(path: str | Path, signals: str | Mapping[str, str] | None = None,
                   raster_s: float | None = None) -> Recording:
    """The ``u`` and ``x1`` channels of an MF4 file on one raster.

    Parameters
    ----------
    path: the ``.mf4`` file.
    signals: channel names, ``"u=NAME,x1=NAME"`` or a mapping (default: channels ``u``, ``x1``).
    raster_s: the raster [s] (default: the ``x1`` channel's own).

    Raises:
        PlantModelError: missing file, unknown or ambiguous channel name, NaN gaps, a time base
            that is not increasing (one line naming the file and the channel).
        ImportError: asammdf is not installed.
    """
    names = parse_signals(signals)
    p = Path(path)
    if not p.is_file():
        raise PlantModelError(f"{p}: no such file")
    am = _asammdf()
    channels = {}
    try:
        mdf = am.MDF(str(p))
    except Exception as exc:  # noqa: BLE001 - asammdf raises many types for a file it cannot read
        raise PlantModelError(f"{p}: not a readable MDF file ({exc})") from None
    with mdf:
        known = [n for n in mdf.channels_db if n]
        for sig, name in names.items():
            where = mdf.channels_db.get(name)
            if not where:
                raise PlantModelError(f"{p}: no channel {name!r} for {sig} ({_suggest(name, known)})")
            groups = sorted({g for g, _ in where})
            if len(groups) > 1:
                raise PlantModelError(f"{p}: channel {name!r} ({sig}) is in several channel groups {groups}")
            group, index = where[0]
            sig_obj = mdf.get(name, group=group, index=index)
            unit = sig_obj.unit if isinstance(sig_obj.unit, str) else ""
            channels[sig] = Channel(name, np.asarray(sig_obj.timestamps, float), np.asarray(sig_obj.samples, float),
                                    unit)
    return channels_to_recording(channels, p, raster_s)
