"""Recorded channels onto one raster: the part of reading a measurement (MF4, .mat) that does not
depend on the file format.

A reader (:mod:`.trace_mf4`, :mod:`.trace_mat`) gives each signal of the trace (``u``, ``x1``) as a
:class:`Channel`: its own time base [s] and samples, as recorded (two channels may have different
rates). :func:`channels_to_recording` checks each one (finite samples, a strictly increasing
time base) and resamples them onto one raster:

* the raster is ``raster_s`` when given, otherwise ``x1``'s own (its median sample step; ``x1``
  must then be uniformly sampled, every step within 1 % of the median: its own time stamps are
  the raster, or a regular one of the median step when they jitter by more than 1e-6 of a step),
  over the time both channels cover;
* ``u`` (the controller output, held between its samples) is resampled by sample-and-hold (the
  last sample at or before each raster time), ``x1`` (a measured position) by linear
  interpolation; a channel whose time base is the raster keeps its samples unchanged.

Every error is one line naming the file, the signal and the channel.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plant_models.errors import PlantModelError

__all__ = ["SIGNALS", "Channel", "Recording", "channels_to_recording", "parse_signals"]

#: the signals of an identification trace and how each is resampled
SIGNALS: dict[str, str] = {"u": "hold", "x1": "linear"}
#: relative spread of the sample steps that still counts as one uniform raster
UNIFORM_TOLERANCE = 0.01


@dataclass(frozen=True)
class Channel:
    """One recorded signal: *name* in the file, time base *t* [s] and *values* (float64 ``(n,)``
    each), *unit* as recorded (``""`` when the file has none)."""

    name: str
    t: np.ndarray
    values: np.ndarray
    unit: str = ""


@dataclass(frozen=True)
class Recording:
    """A measurement on one raster: :attr:`trace` (``t`` [s], ``u`` [%], ``x1`` [%], float64
    ``(n,)``, as :func:`plant_models.identification.load_trace` gives), :attr:`sample_time_s` (the
    raster [s]), :attr:`source` (the file), :attr:`channels` (signal -> channel name in the file),
    :attr:`rasters_s` (signal -> the channel's own median sample step [s]) and :attr:`resampled`
    (the signals whose samples were interpolated or held onto the raster)."""

    trace: dict[str, np.ndarray]
    sample_time_s: float
    source: str
    channels: dict[str, str] = field(default_factory=dict)
    rasters_s: dict[str, float] = field(default_factory=dict)
    resampled: tuple[str, ...] = ()

    def summary(self) -> str:
        """One line: samples, sample time and which channel was resampled from which raster."""
        parts = []
        for sig, name in self.channels.items():
            own = self.rasters_s.get(sig)
            how = f"resampled from {_us(own)}" if sig in self.resampled and own else "as recorded"
            parts.append(f"{sig} = {name!r} ({how})")
        return (f"{self.source}: {self.trace['t'].size} samples at {_us(self.sample_time_s)}"
                + (f"; {', '.join(parts)}" if parts else ""))


def _us(seconds: float | None) -> str:
    return "?" if seconds is None else f"{seconds * 1e6:.6g} µs"


def parse_signals(spec: str | Mapping[str, str] | None) -> dict[str, str]:
    """The channel name of each signal of :data:`SIGNALS`: ``"u=NAME,x1=NAME"`` or a mapping;
    a signal not named keeps its own name (``u``, ``x1``).

    Raises:
        PlantModelError: an unknown signal, an empty name or an item without ``=``.
    """
    out = {sig: sig for sig in SIGNALS}
    if spec is None:
        return out
    items = spec.items() if isinstance(spec, Mapping) else [
        tuple(part.split("=", 1)) if "=" in part else (part, None) for part in spec.split(",") if part.strip()]
    for key, name in items:
        key = str(key).strip()
        if name is None:
            raise PlantModelError(f"--signals: {key!r} has no '=' (expected u=NAME,x1=NAME)")
        if key not in SIGNALS:
            raise PlantModelError(f"--signals: unknown signal {key!r} (signals: {', '.join(SIGNALS)})")
        if not str(name).strip():
            raise PlantModelError(f"--signals: empty channel name for {key!r}")
        out[key] = str(name).strip()
    return out


def _checked(source: str, signal: str, ch: Channel) -> tuple[np.ndarray, np.ndarray]:
    where = f"{source}: channel {ch.name!r} ({signal})"
    t = np.asarray(ch.t, dtype=float).ravel()
    v = np.asarray(ch.values, dtype=float).ravel()
    if t.size != v.size:
        raise PlantModelError(f"{where}: {v.size} samples but {t.size} time stamps")
    if v.size < 2:
        raise PlantModelError(f"{where}: {v.size} samples, needs at least 2")
    bad = ~np.isfinite(v)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise PlantModelError(f"{where}: {int(bad.sum())} NaN/inf samples (gap), the first at t = {t[k]:.9g} s "
                              f"(sample {k})")
    if not np.all(np.isfinite(t)):
        raise PlantModelError(f"{where}: time base has NaN/inf")
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        k = int(np.argmax(steps <= 0.0))
        raise PlantModelError(f"{where}: time base not strictly increasing at sample {k + 1} "
                              f"(t = {t[k]:.9g} s, then {t[k + 1]:.9g} s)")
    return t, v


def _uniform(steps: np.ndarray) -> bool:
    dt = float(np.median(steps))
    return bool(np.max(np.abs(steps - dt)) <= UNIFORM_TOLERANCE * dt)


def channels_to_recording(channels: Mapping[str, Channel], source: str | Path,
                          raster_s: float | None = None) -> Recording:
    """Check the :data:`SIGNALS` channels and resample them onto one raster (module doc).

    Parameters
    ----------
    channels: signal (``u``, ``x1``) -> its recorded :class:`Channel`.
    source: the file (named in messages).
    raster_s: the raster [s]; None: ``x1``'s own.

    Raises:
        PlantModelError: a missing signal, NaN/inf samples, a time base that is not strictly
            increasing, ``x1`` not uniformly sampled without ``raster_s``, channels that do not
            overlap in time, a bad ``raster_s`` (each names the file and the channel).
    """
    src = str(source)
    missing = [s for s in SIGNALS if s not in channels]
    if missing:
        raise PlantModelError(f"{src}: no channel for signal(s) {', '.join(missing)}")
    data = {s: _checked(src, s, channels[s]) for s in SIGNALS}
    own = {s: float(np.median(np.diff(t))) for s, (t, _) in data.items()}
    t_x1 = data["x1"][0]
    t0 = max(t[0] for t, _ in data.values())
    t1 = min(t[-1] for t, _ in data.values())
    if not t1 > t0:
        raise PlantModelError(f"{src}: channels {channels['u'].name!r} (u) and {channels['x1'].name!r} (x1) "
                              f"do not overlap in time")
    if raster_s is None:
        if not _uniform(np.diff(t_x1)):
            raise PlantModelError(f"{src}: channel {channels['x1'].name!r} (x1) is not uniformly sampled "
                                  f"(steps {np.min(np.diff(t_x1)):.6g} .. {np.max(np.diff(t_x1)):.6g} s): "
                                  f"give --raster")
        dt = own["x1"]
        grid = t_x1[(t_x1 >= t0 - 1e-9 * dt) & (t_x1 <= t1 + 1e-9 * dt)]
        if np.max(np.abs(np.diff(grid) - dt), initial=0.0) > 1e-6 * dt:  # jitter: onto a regular raster
            grid = t0 + np.arange(int(np.floor((t1 - t0) / dt * (1 + 1e-12))) + 1) * dt
    else:
        dt = float(raster_s)
        if not (np.isfinite(dt) and dt > 0.0):
            raise PlantModelError(f"--raster: must be a positive number of seconds, got {raster_s!r}")
        n = int(np.floor((t1 - t0) / dt * (1 + 1e-12))) + 1
        if n < 2:
            raise PlantModelError(f"{src}: --raster {dt:g} s is longer than the recording ({t1 - t0:.6g} s)")
        grid = t0 + np.arange(n) * dt
    out = {"t": grid.copy()}
    resampled = []
    for sig, (t, v) in data.items():
        same = t.size == grid.size and np.allclose(t, grid, rtol=0.0, atol=1e-9 * dt)
        if same:
            out[sig] = v.copy()
            continue
        if SIGNALS[sig] == "hold":
            k = np.searchsorted(t, grid + 1e-9 * dt, side="right") - 1
            out[sig] = v[np.clip(k, 0, v.size - 1)]
        else:
            out[sig] = np.interp(grid, t, v)
        resampled.append(sig)
    return Recording(trace=out, sample_time_s=dt, source=src,
                     channels={s: channels[s].name for s in SIGNALS}, rasters_s=own, resampled=tuple(resampled))
