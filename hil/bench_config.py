"""Bench settings and the emulator's config file; the controller-configuration hash.

* :class:`BenchSettings` - what a bench enforces on its own side (limits) and whether its
  sensor is noisy; part of the configuration hash.
* :class:`EmulatorConfig` - ``configs/bench_emulator.toml``: ``[bench]`` with the tuning
  config whose plant/model/controller/observer/scenarios the emulator runs, the settings
  above and run-time options (base id, slice length, realtime pacing) that are not hashed;
  a campaign config can serve as emulator config too (:func:`load_emulator_config`).
* :func:`config_hash` - the IDENT ``config_hash``: the first 4 bytes (big-endian uint32) of
  SHA-256 over the canonical JSON (sorted keys, no whitespace) of the protocol version, the
  resolved controller configuration (:func:`hil.sim_adapter.canonical_controller_dict`, file
  contents rather than paths) and :class:`BenchSettings`. Host and bench compute it from
  their own files; a mismatch stops a campaign before any experiment.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from hil.protocol import DEFAULT_BASE_ID

PROTOCOL_VERSION = "mptsc-bench-1.0"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class BenchSettings(_Strict):
    """Bench-side safety limits and sensor choice (hashed).

    Attributes:
        position_limit_percent: |x1| above this [% stroke] aborts to the safe state.
        current_limit_A: |coil current| above this [A] aborts to the safe state.
        sensor_noise: False: the emulated position sensor has no noise (HIL == sim exactly).
    """

    position_limit_percent: float = Field(default=105.0, gt=0.0, le=163.0)
    current_limit_A: float = Field(default=2.6, gt=0.0, le=3.27)
    sensor_noise: bool = True


class EmulatorConfig(_Strict):
    """``[bench]`` of ``configs/bench_emulator.toml``.

    Attributes:
        tuning_config: tuning TOML (relative to this file's folder) the emulator runs.
        settings: limits and sensor (hashed).
        base_id: CAN id of offset 0 (multiple of 0x20).
        slice_ms: simulated time per loop slice [ms] (reaction time to ABORT/watchdog).
        safe_settle_ms: simulated time after an abort with the safe state held [ms].
        realtime: pace the loop to wall-clock time (default: as fast as possible).
        boot_counter: boot counter reported at start-up.
    """

    tuning_config: str
    settings: BenchSettings = Field(default_factory=BenchSettings)
    base_id: int = Field(default=DEFAULT_BASE_ID, ge=0, le=0x7E0)
    slice_ms: float = Field(default=5.0, gt=0.0, le=100.0)
    safe_settle_ms: float = Field(default=50.0, ge=0.0, le=1000.0)
    realtime: bool = False
    boot_counter: int = Field(default=1, ge=0, le=0xFFFF)


def load_emulator_config(path: str | Path) -> tuple[EmulatorConfig, object]:
    """Read an emulator config; returns it with the validated tuning config it runs.

    *path* is either an emulator config (``[bench]`` with ``tuning_config``) or a campaign
    config (``[hil]``, see :mod:`hil.campaign_config`): then the emulator runs the campaign's
    own controller configuration with its ``[hil.bench_settings]`` - host and bench hash the
    same file.

    Raises:
        ValueError: missing file, bad TOML or field (message names the field).
    """
    from hil.sim_adapter import load_tuning_config

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"bench config: file not found: {p}")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"bench config: {p} is not valid TOML: {exc}") from None
    if "bench" not in data and "hil" in data:
        from hil.campaign_config import parse_campaign

        tcfg, hil = parse_campaign(data, p.parent)
        return EmulatorConfig(tuning_config=str(p.resolve()), settings=hil.bench_settings,
                              base_id=hil.benches[0].base_id), tcfg
    if "bench" not in data:
        raise ValueError(f"bench config: {p} has neither [bench] nor [hil]")
    try:
        cfg = EmulatorConfig.model_validate(data["bench"])
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"])
        raise ValueError(f"bench.{loc}: {err['msg']}") from None
    tpath = Path(cfg.tuning_config)
    if not tpath.is_absolute():
        tpath = (p.parent / tpath) if (p.parent / tpath).exists() else tpath
    if not tpath.is_file():
        raise ValueError(f"bench.tuning_config: file not found: {cfg.tuning_config}")
    return cfg, load_tuning_config(tpath.resolve())


def canonical_json(obj: object) -> str:
    """JSON with sorted keys and no whitespace (floats as Python repr)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def config_hash(tuning_cfg: object, settings: BenchSettings) -> int:
    """The 32-bit controller-configuration hash (see module doc)."""
    from hil.sim_adapter import canonical_controller_dict

    doc = {
        "protocol": PROTOCOL_VERSION,
        "controller": canonical_controller_dict(tuning_cfg),
        "bench": settings.model_dump(mode="json"),
    }
    return int.from_bytes(hashlib.sha256(canonical_json(doc).encode("utf-8")).digest()[:4], "big")
