"""HIL tuning campaigns: tuning's NSGA-II driver, store and resume with the candidates run on
the benches of a campaign config (``configs/hil_vcan.toml``, ``configs/hil_pcan_example.toml``).

* :func:`make_evaluator` - the :class:`hil.host.evaluator.HilEvaluator` of a campaign: benches
  as ray actors (``[hil] backend = "ray"``; a bench's ``node`` pins its actor to the ray node
  offering ``bench:<node>``, without it the actor runs on the driver's node,
  :mod:`hil.host.ray_pool`) or threads (``"threads"``, e.g. python-can's
  in-process ``virtual`` bus), each bench's bus resolved once (command line > ``[[hil.benches]]``
  keys > environment > python-can config file, :mod:`hil.protocol.bus`) and filtered to its id
  window, screening, journal and bus logging in the run directory
  (both started lazily at the first evaluation, so the run directory is untouched until then).
* :func:`run_campaign` - pre-flight of every bench (a clear error before tuning starts),
  then ``tuning.search.driver.run_tune`` with that evaluator; ``resume`` continues a killed campaign
  as ``mptsc tune --resume`` does: the tuner is rebuilt by replaying the archive
  (:mod:`tuning.search.replay`; nothing is unpickled), attempts left ``STARTED`` are marked
  ``INTERRUPTED``, and the candidates the archive lacks reuse the journal's finished experiments.

Run directory additions: ``experiments.sqlite`` (every attempt), ``experiments/*.npz`` and / or
``*.mf4`` (every measurement, ``[hil] measurement_format``), ``can/*.blf|asc|mf4`` (every frame,
``[hil] log_format``) with ``can/<bench>.dbc`` (each bench's DBC with its base id applied).

A bench entry with ``protocol = "xcp"`` is run by :class:`hil.host.xcp_backend.XcpBench` (its
A2L, transport UDP or CAN), with the same runner, journal and evaluator (threads backend only).
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.config.campaign import (
    BenchEntry,
    HilConfig,
    check_placement,
    load_campaign,
    parse_hil_table,
    resolve_benches,
)
from hil.config.ident import ident_config_hash
from hil.host.can_log import FrameLogger
from hil.host.evaluator import HilEvaluator
from hil.host.journal import Journal
from hil.host.pool import ThreadBenchPool
from hil.host.ray_pool import RayBenchPool
from hil.host.runner import BenchRunner, RetryPolicy
from hil.host.xcp_backend import XcpBench, target_from_a2l
from hil.protocol.a2l import read_a2l
from mptsc.errors import ConfigError
from tuning.search.config import TuneConfig
from tuning.search.driver import run_tune
from tuning.search.parallel import start_ray, stop_ray
from tuning.search.run_dir import refuse_existing
from tuning.search.summary import RunSummary
from tuning.sim.sim_model import SimModel

#: files and folders of a run directory that belong to hil (removed by --force)
HIL_RUN_FILES = ("experiments.sqlite", "experiments.sqlite-wal", "experiments.sqlite-shm")
HIL_RUN_DIRS = ("experiments", "can")


@dataclass
class Campaign:
    """A loaded campaign: the tuning config and its ``[hil]`` section."""

    tuning: TuneConfig
    hil: HilConfig

    @classmethod
    def load(cls, path: str | Path) -> Campaign:
        """Read and validate a campaign file (ValueError naming the field)."""
        return cls(*load_campaign(path))

    @classmethod
    def from_parts(cls, tuning_cfg: TuneConfig, hil_table: dict) -> Campaign:
        """From a validated tuning config and the raw ``[hil]`` table (ConfigError naming
        ``hil.<field>``)."""
        return cls(tuning_cfg, parse_hil_table(hil_table))


def _policy(hil: HilConfig) -> RetryPolicy:
    return RetryPolicy(**hil.retry.model_dump())


def xcp_runner(b: BenchEntry, bus_config: dict[str, Any], config_hash: int, run_dir: str | None,
               policy: RetryPolicy, measurement_formats: tuple[str, ...]) -> BenchRunner:
    """The runner of an XCP bench entry (its A2L read here: a damaged one is a one-line error)."""
    if b.a2l is None:
        raise ConfigError(f"bench {b.name}: protocol xcp needs a2l")
    a2l = read_a2l(b.a2l)
    target = target_from_a2l(a2l, b.transport, host=b.host, port=b.port, bus_config=bus_config,
                             master_id=b.xcp_master_id, slave_id=b.xcp_slave_id)
    bench = XcpBench(b.name, a2l, target, config_hash=config_hash, lease_s=policy.lease_s,
                     timeout_s=max(policy.reply_timeout_s, 0.25))
    return BenchRunner(b.name, base_id=b.base_id, config_hash=config_hash, run_dir=run_dir, policy=policy,
                       measurement_formats=measurement_formats, backend=bench)


def make_evaluator(config: Campaign | str | Path, run_dir: str | Path | None = None, *,
                   bus_overrides: Mapping[str, Any] | None = None) -> HilEvaluator:
    """The evaluator of a campaign (see module doc). With ``backend = "ray"`` ray must be
    initialised (``tuning.search.parallel.start_ray``). *run_dir*: journal, measurements and bus
    logs go there. *bus_overrides*: bus keys of the command line, over every bench's keys
    (:func:`hil.config.campaign.resolve_benches`); each bench's bus is resolved here, once, and
    opened with that bench's id window as acceptance filter."""
    camp = config if isinstance(config, Campaign) else Campaign.load(config)
    tcfg, hil = camp.tuning, camp.hil
    check_placement(hil)  # a Campaign built from a HilConfig object did not pass parse_hil_table
    buses = resolve_benches(hil, bus_overrides)
    h = ident_config_hash(tcfg, hil.bench_settings)
    policy = _policy(hil)
    rd = None if run_dir is None else str(Path(run_dir).resolve())
    xcp = [b.name for b in hil.benches if b.protocol == "xcp"]
    if xcp and hil.backend == "ray":
        raise ConfigError(f"hil.backend: benches {xcp} speak XCP, which runs with backend = \"threads\" only")
    if hil.backend == "ray":
        pool: Any = RayBenchPool([(b.name, cfg, b.base_id, b.node) for b, cfg in zip(hil.benches, buses, strict=True)],
                                 config_hash=h, run_dir=rd, policy=policy,
                                 measurement_formats=hil.measurement_formats)
    else:
        pool = ThreadBenchPool([
            xcp_runner(b, cfg, h, rd, policy, hil.measurement_formats) if b.protocol == "xcp" else
            BenchRunner(b.name, base_id=b.base_id, config_hash=h, bus_config=cfg, run_dir=rd, policy=policy,
                        measurement_formats=hil.measurement_formats)
            for b, cfg in zip(hil.benches, buses, strict=True)
        ])
    logger: list[FrameLogger] = []

    def start_logging() -> None:
        if hil.log_frames and rd is not None:
            on_bus = [(b.name, b.base_id, cfg) for b, cfg in zip(hil.benches, buses, strict=True) if b.needs_bus]
            if on_bus:
                logger.append(FrameLogger(rd, on_bus, log_formats=hil.log_formats).start())

    ev = HilEvaluator(SimModel(tcfg, sensor_noise=hil.bench_settings.sensor_noise, run_seed=tcfg.algorithm.seed), pool,
                      settings=hil.bench_settings, screen=hil.screen, run_dir=rd, on_first_run=start_logging)
    ev.frame_loggers = logger  # close() stops them
    return ev


def _clear_hil_files(out: Path) -> None:
    for name in HIL_RUN_FILES:
        (out / name).unlink(missing_ok=True)
    for name in HIL_RUN_DIRS:
        shutil.rmtree(out / name, ignore_errors=True)


def run_campaign(path: str | Path, out: str | Path | None = None, *, resume: bool = False, force: bool = False,
                 quiet: bool = True, bus_overrides: Mapping[str, Any] | None = None) -> RunSummary:
    """Run (or resume) a HIL campaign; returns tuning's RunSummary. *bus_overrides*: see
    :func:`make_evaluator`.

    Raises:
        ValueError: bad config / run directory; hil.errors.HilError: a bench failed pre-flight;
        tuning.errors.InfrastructureError: bench work failed beyond its retries (resume later).
    """
    camp = Campaign.load(path)
    tcfg, hil = camp.tuning, camp.hil
    out_dir = Path(out) if out is not None else Path("runs") / tcfg.run.name
    refuse_existing(out_dir, resume, force)
    started = start_ray(1, quiet=True) if hil.backend == "ray" else False
    ev = None
    try:
        ev = make_evaluator(camp, out_dir, bus_overrides=bus_overrides)
        ev.preflight()  # every bench reachable, IDLE, free, same hashes - before anything is written
        if force and out_dir.exists():
            _clear_hil_files(out_dir)
        if resume and (out_dir / "experiments.sqlite").exists():
            j = Journal(out_dir)
            ev.resumed_interrupted = j.close_stale()
            j.close()
        return run_tune(tcfg, out_dir, resume=resume, force=force, quiet=quiet, evaluator=ev)
    finally:
        if ev is not None:
            ev.close()
        if started:
            stop_ray(quiet=True)
