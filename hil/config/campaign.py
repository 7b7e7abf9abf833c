"""Campaign configuration: a tuning config (all of ``mptsc tune``'s sections) plus ``[hil]``.

``[hil]`` (validated here; tuning's schema never sees it)::

    [hil]
    backend = "ray"            # "ray": an actor per bench; "threads": benches in threads (virtual bus)
    screen = true              # simulate first; candidates hitting a limit are SCREENED_OUT
    log_frames = true          # every frame of the campaign to bus logs in the run directory (can/)
    log_format = "blf"         # "blf" | "asc" | "mf4" (mf4: asammdf, the mf4 extra), or a list of them
    measurement_format = "npz" # "npz" | "mf4" or ["npz", "mf4"]: experiments/<exp_id>.<format>
    [hil.bench_settings]       # limits / sensor of the benches (part of the config hash)
    [hil.retry]                # hil.host.runner.RetryPolicy fields (timeouts in s)
    [[hil.benches]]            # one table per bench
    name = "bench-a"
    interface = "socketcan"    # python-can interface (optional: environment / python-can config file)
    context = "bench_a"        # optional: section [bench_a] of ~/.canrc, CAN_INTERFACE_bench_a ...
    channel = "vcan0"
    base_id = 0x100
    bitrate = 1000000          # optional; other python-can keywords in bus_kwargs = { ... }
    node = "rig-a"             # optional, backend "ray" only: the actor runs on the ray node offering the
                               # resource bench:rig-a (ray start ... --resources '{"bench:rig-a": 1}');
                               # without node: on the driver's node
    [[hil.benches]]            # a bench over XCP (hil.host.xcp_backend; threads backend, pip install 'mptsc[xcp]')
    name = "bench-x"
    protocol = "xcp"           # default "mptsc-bench-1.0" (PROTOCOL.md)
    a2l = "bench.a2l"          # mptsc export --format a2l; relative to the working directory
    transport = "udp"          # "udp" (host, port; default the A2L's XCP_ON_UDP_IP) or "can" (the bus keys
    host = "127.0.0.1"         # above; ids from the A2L's XCP_ON_CAN or xcp_master_id / xcp_slave_id)
    port = 5555
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from importlib.util import find_spec
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator

from hil.config.ident import BenchSettings
from hil.protocol.bus import resolve_bus_config
from hil.protocol.codec import ID_SPAN
from mptsc.config_io import StrictModel, config_folders, read_toml, validate
from mptsc.errors import ConfigError
from tuning.search.config import TuneConfig, validate_config

__all__ = ["BenchEntry", "HilConfig", "RetryConfig", "check_placement", "load_campaign", "parse_campaign",
           "parse_hil_table", "resolve_benches"]


#: formats of [hil] log_format (python-can writers) and measurement_format
_FORMATS = {"log_format": ("blf", "asc", "mf4"), "measurement_format": ("npz", "mf4")}
#: a bench's ``node``: the suffix of the ray resource ``bench:<node>`` (a host-name-like word)
_NODE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,62}")


class BenchEntry(StrictModel):
    """One bench of a campaign. Bus keys left out come from the environment or python-can's
    configuration file (:mod:`hil.protocol.bus`); ``context`` names the file's section."""

    name: str = Field(min_length=1)
    interface: str | None = Field(default=None, min_length=1)
    channel: str | int | None = None
    context: str | None = Field(default=None, min_length=1)
    base_id: int = Field(default=0x100, ge=0, le=0x7E0)
    bitrate: int | None = Field(default=None, gt=0)
    bus_kwargs: dict[str, Any] = Field(default_factory=dict)
    protocol: Literal["mptsc-bench-1.0", "xcp"] = "mptsc-bench-1.0"
    a2l: str | None = Field(default=None, min_length=1)
    transport: Literal["udp", "can"] = "can"
    host: str | None = Field(default=None, min_length=1)
    port: int | None = Field(default=None, ge=1, le=65535)
    xcp_master_id: int | None = Field(default=None, ge=0, le=0x7FF)
    xcp_slave_id: int | None = Field(default=None, ge=0, le=0x7FF)
    node: str | None = None

    @field_validator("node")
    @classmethod
    def _node(cls, v: str | None) -> str | None:
        if v is not None and not _NODE.fullmatch(v):
            raise ValueError("expected the name of the ray resource bench:<node> of the bench's PC: 1 to 63 "
                             f"letters, digits, '.', '_' or '-', starting with a letter or digit; got {v!r}")
        return v

    @property
    def needs_bus(self) -> bool:
        """False for an XCP bench on UDP (no CAN bus to resolve)."""
        return not (self.protocol == "xcp" and self.transport == "udp")

    @model_validator(mode="after")
    def _xcp(self) -> BenchEntry:
        xcp_keys = [k for k in ("a2l", "host", "port", "xcp_master_id", "xcp_slave_id") if getattr(self, k) is not None]
        if self.protocol != "xcp" and xcp_keys:
            raise ValueError(f"{', '.join(xcp_keys)}: only for protocol = \"xcp\"")
        if self.protocol == "xcp" and self.a2l is None:
            raise ValueError("a2l: protocol = \"xcp\" needs the bench's A2L (mptsc export --format a2l)")
        return self

    @model_validator(mode="after")
    def _base(self) -> BenchEntry:
        if self.base_id % ID_SPAN:
            raise ValueError(f"base_id must be a multiple of 0x{ID_SPAN:X}, got 0x{self.base_id:X}")
        both = set(self.bus_kwargs) & {"interface", "channel", "bitrate", "context", "can_filters"}
        if both:
            raise ValueError(f"{', '.join(sorted(both))} in bus_kwargs: keys of the bench table itself "
                             "(can_filters: set by mptsc to the bench's id window)")
        return self

    def bus_config(self) -> dict[str, Any]:
        """The bench table's bus keys (python-can keywords and ``context``; unset ones left out,
        to be resolved by :func:`hil.protocol.bus.resolve_bus_config`)."""
        cfg: dict[str, Any] = {k: v for k, v in (("interface", self.interface), ("channel", self.channel),
                                                  ("bitrate", self.bitrate), ("context", self.context))
                               if v is not None}
        return {**cfg, **self.bus_kwargs}


class RetryConfig(StrictModel):
    """``hil.host.runner.RetryPolicy`` in the config."""

    max_attempts: int = Field(default=3, ge=1, le=20)
    lease_s: float = Field(default=1.0, ge=0.1, le=60.0)
    reply_timeout_s: float = Field(default=0.25, gt=0.0)
    max_resends: int = Field(default=8, ge=0)
    result_margin_s: float = Field(default=2.0, gt=0.0)
    upload_timeout_s: float = Field(default=60.0, gt=0.0)
    preflight_timeout_s: float = Field(default=5.0, gt=0.0, le=5.0)
    upload_request_timeout_s: float = Field(default=0.2, gt=0.0)


class HilConfig(StrictModel):
    """``[hil]`` of a campaign config."""

    backend: Literal["ray", "threads"] = "ray"
    screen: bool = True
    log_frames: bool = True
    log_format: str | list[str] = "blf"
    measurement_format: str | list[str] = "npz"
    bench_settings: BenchSettings = Field(default_factory=BenchSettings)
    retry: RetryConfig = Field(default_factory=RetryConfig)
    benches: list[BenchEntry] = Field(min_length=1)

    @field_validator("log_format", "measurement_format")
    @classmethod
    def _formats(cls, v: str | list[str], info: ValidationInfo) -> str | list[str]:
        known = _FORMATS[info.field_name or ""]
        fmts = [v] if isinstance(v, str) else v
        if not fmts or len(set(fmts)) != len(fmts) or set(fmts) - set(known):
            raise ValueError(f"expected one of {', '.join(known)} or a list of distinct ones, got {v!r}")
        if "mf4" in fmts and find_spec("asammdf") is None:
            raise ValueError("mf4 needs asammdf: pip install 'mptsc[mf4]'")
        return v

    @property
    def log_formats(self) -> tuple[str, ...]:
        """``log_format`` as a tuple."""
        return (self.log_format,) if isinstance(self.log_format, str) else tuple(self.log_format)

    @property
    def measurement_formats(self) -> tuple[str, ...]:
        """``measurement_format`` as a tuple."""
        v = self.measurement_format
        return (v,) if isinstance(v, str) else tuple(v)

    @model_validator(mode="after")
    def _unique(self) -> HilConfig:
        names = [b.name for b in self.benches]
        if len(set(names)) != len(names):
            raise ValueError("benches: names must be unique")
        return self


def resolve_benches(hil: HilConfig, overrides: Mapping[str, Any] | None = None) -> list[dict[str, Any]]:
    """Each bench's python-can bus config (``hil.benches`` order), resolved by
    :func:`hil.protocol.bus.resolve_bus_config`: *overrides* (the command line) > the bench's
    keys > environment > python-can config file.

    Raises:
        ConfigError: a bench's bus is not configured (``hil.benches.N (NAME): ...``), or two
            benches resolve to the same interface, channel and base id.
    """
    out: list[dict[str, Any]] = []
    for i, b in enumerate(hil.benches):
        if not b.needs_bus:
            out.append({})  # XCP on UDP: no bus
            continue
        try:
            out.append(resolve_bus_config(b.bus_config(), overrides=overrides))
        except ConfigError as exc:
            raise ConfigError(f"hil.benches.{i} ({b.name}): {exc}") from None
    where = [(str(c.get("interface")), str(c.get("channel")), b.base_id) for c, b in zip(out, hil.benches, strict=True)]
    for i, w in enumerate(where):
        if not hil.benches[i].needs_bus:
            continue
        if w in where[:i]:
            j = where.index(w)
            raise ConfigError(f"hil.benches: {hil.benches[j].name} and {hil.benches[i].name} share interface "
                              f"{w[0]!r}, channel {w[1]!r} and base_id 0x{w[2]:X}")
    return out


def check_placement(hil: HilConfig) -> None:
    """A bench's ``node`` places its ray actor (``hil.host.ray_pool``); where no actor runs it
    cannot apply, and is an error rather than ignored.

    Raises:
        ConfigError: ``hil.benches.N (NAME).node: ...`` for a bench with ``node`` under
            ``backend = "threads"`` or with ``protocol = "xcp"`` (threads only).
    """
    for i, b in enumerate(hil.benches):
        if b.node is None:
            continue
        where = f"hil.benches.{i} ({b.name}).node"
        if b.protocol == "xcp":
            raise ConfigError(f"{where}: an XCP bench runs with backend = \"threads\" only, in the driver's "
                              "process; node (a ray actor's placement) does not apply")
        if hil.backend != "ray":
            raise ConfigError(f"{where}: places the bench's ray actor; backend = \"{hil.backend}\" runs every "
                              "bench in the driver's process (set backend = \"ray\" or remove node)")


def parse_hil_table(table: dict) -> HilConfig:
    """The ``[hil]`` table validated (ConfigError naming ``hil.<field>``; a misplaced ``node``:
    :func:`check_placement`)."""
    hil = validate(table, HilConfig, prefix="hil")
    check_placement(hil)
    return hil


def parse_campaign(data: dict, base: Path | Sequence[Path] | None) -> tuple[TuneConfig, HilConfig]:
    """(validated tuning config, HilConfig) from a parsed (``extends``-resolved) campaign dict.

    Raises:
        ConfigError: naming the field (``hil.benches.0.base_id: ...`` or tuning's dotted path).
    """
    data = dict(data)
    if "hil" not in data:
        raise ConfigError("hil: missing (a campaign config needs [hil] with at least one [[hil.benches]])")
    hil = parse_hil_table(data.pop("hil"))
    tcfg = validate_config(data, base)
    if tcfg.robustness.enabled:
        raise ConfigError("robustness.enabled: perturbed plants exist only in simulation; set it false for HIL")
    if tcfg.controller.kind != "mptsc" or tcfg.plant.kind != "valve":
        raise ConfigError("controller.kind / plant.kind: a bench runs the MPTSC on the valve")
    return tcfg, hil


def load_campaign(path: str | Path) -> tuple[TuneConfig, HilConfig]:
    """Read and validate a campaign config file (see :func:`parse_campaign`)."""
    p = Path(path)
    try:
        return parse_campaign(read_toml(p, what="campaign config"), config_folders(p))
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None
