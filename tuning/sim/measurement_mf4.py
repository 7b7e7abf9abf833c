"""Measurements as ASAM MDF 4 (``.mf4``) files, for asammdf, CANape and other MDF tools.

One file holds one trace: a channel group with the channels ``x_ref``, ``x1``, ``u``, ``i_coil``
(float64, one sample per sample time, time master channel ``t`` in s from 0), each with its
unit, and identifying metadata (scenario, candidate, experiment ids ...) as ``common_properties``
of the file header comment (MDF 4 ``HDcomment`` XML: asammdf shows them in its file info).
Simulated traces (``mptsc simulate --format mf4``) and bench measurements (``[hil]
measurement_format = "mf4"``) are written by the same :func:`write_measurement`, so both open
side by side. Needs asammdf (the ``mf4`` extra), imported only when a file is written or read.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from types import ModuleType

import numpy as np

#: channel names, in file order
CHANNELS: tuple[str, ...] = ("x_ref", "x1", "u", "i_coil")
#: what each channel is (the channel comment)
DESCRIPTIONS: dict[str, str] = {
    "x_ref": "position reference",
    "x1": "valve spool position",
    "u": "controller output (valve input)",
    "i_coil": "solenoid coil current",
}
#: units of the valve's traces (simulated and bench: position and input in %, current in A)
VALVE_UNITS: dict[str, str] = {"x_ref": "%", "x1": "%", "u": "%", "i_coil": "A"}
#: MDF version written
MDF_VERSION = "4.10"


def _asammdf() -> ModuleType:
    try:
        import asammdf
    except ImportError:  # pragma: no cover - depends on the installation
        raise ImportError("MF4 files need asammdf: pip install 'mptsc[mf4]'") from None
    return asammdf


def _header_xml(metadata: Mapping[str, str], title: str) -> str:
    root = ET.Element("HDcomment")
    ET.SubElement(root, "TX").text = title
    common = ET.SubElement(root, "common_properties")
    for key, value in metadata.items():
        e = ET.SubElement(common, "e", name=str(key), type="string")
        e.text = str(value)
    return ET.tostring(root, encoding="unicode")


def write_measurement(path: str | Path, channels: Mapping[str, np.ndarray], dt: float, *,
                      units: Mapping[str, str], metadata: Mapping[str, str] | None = None,
                      title: str = "MPTSC measurement", start_time: datetime | None = None) -> Path:
    """Write one trace as MF4 (see module doc); returns the path.

    Args:
        path: the ``.mf4`` file to write (replaced if present; parent folders created).
        channels: ``x_ref``, ``x1``, ``u``, ``i_coil`` as 1-D arrays of equal length n (stored
            as float64).
        dt: sample time [s] (time channel ``t = k * dt``, k = 0..n-1).
        units: unit of every channel (e.g. ``{"x_ref": "%", ..., "i_coil": "A"}``).
        metadata: identifying key/value pairs (scenario, candidate ...), kept as text.
        title: the header comment's text.
        start_time: the measurement's start (UTC); default 1980-01-01 (a fixed value, so a
            simulated trace carries no wall-clock time).

    Raises:
        ValueError: missing or extra channel, unequal lengths, not 1-D, non-positive dt, a
            channel without unit.
        ImportError: asammdf is not installed.
    """
    if set(channels) != set(CHANNELS):
        raise ValueError(f"MF4 measurement needs channels {CHANNELS}, got {tuple(channels)}")
    missing = [c for c in CHANNELS if c not in units]
    if missing:
        raise ValueError(f"MF4 measurement: no unit for {missing}")
    if not (dt > 0.0 and np.isfinite(dt)):
        raise ValueError(f"MF4 measurement: sample time must be positive, got {dt}")
    arrays = {c: np.ascontiguousarray(channels[c], dtype=np.float64) for c in CHANNELS}
    n = arrays[CHANNELS[0]].shape[0]
    for c, a in arrays.items():
        if a.ndim != 1 or a.shape[0] != n:
            raise ValueError(f"MF4 measurement: {c} has shape {a.shape}, expected ({n},)")
    am = _asammdf()
    t = np.arange(n, dtype=np.float64) * dt
    mdf = am.MDF(version=MDF_VERSION)
    mdf.header.start_time = start_time or datetime(1980, 1, 1, tzinfo=UTC)
    mdf.header.comment = _header_xml(dict(metadata or {}), title)
    sigs = [am.Signal(samples=arrays[c], timestamps=t, name=c, unit=units[c], comment=DESCRIPTIONS[c])
            for c in CHANNELS]
    mdf.append(sigs, comment=title)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp.mf4")
    mdf.save(tmp, overwrite=True)
    mdf.close()
    tmp.replace(p)
    return p


def read_measurement(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, str], dict[str, str]]:
    """(channels, units, metadata) of a file written by :func:`write_measurement`; the channels
    as float64 arrays keyed by name, the time channel as ``t`` [s].

    Raises:
        ValueError: a channel is missing. ImportError: asammdf is not installed.
    """
    am = _asammdf()
    with am.MDF(str(path)) as mdf:
        names = set(mdf.channels_db)
        missing = [c for c in CHANNELS if c not in names]
        if missing:
            raise ValueError(f"{path}: no channel {missing}")
        out: dict[str, np.ndarray] = {}
        units: dict[str, str] = {}
        for c in CHANNELS:
            sig = mdf.get(c)
            out[c] = np.asarray(sig.samples, dtype=np.float64).copy()
            units[c] = sig.unit
            out["t"] = np.asarray(sig.timestamps, dtype=np.float64).copy()
        meta: dict[str, str] = {}
        try:
            root = ET.fromstring(mdf.header.comment)
        except ET.ParseError:
            root = None
        if root is not None:
            for e in root.iter("e"):
                if e.get("name"):
                    meta[e.get("name", "")] = e.text or ""
    return out, units, meta
