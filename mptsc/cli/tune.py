"""``mptsc tune [CONFIG...] [--sweep KEY=V1,V2,...]``: NSGA-II tuning of the controller parameters.

A CONFIG is a file or the name of a shipped config (``valve_sim``; ``mptsc config list``); without
one the default job runs, the shipped ``valve_sim`` (into ``runs/valve_sim`` under the working
directory). ``--override KEY=VALUE`` changes one dotted key of every job (e.g. a smaller budget:
``--override algorithm.n_gen=2``), the run name and directory stay.

Every config (or every value of the swept key) runs into its own run directory through
``tuning.tune`` (the same run from Python), all on the same ray instance (local by default,
started and stopped quietly; ``--ray-address`` joins a cluster); a summary table (front size,
hypervolume, knee point, wall time) ends the batch.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tuning.search import TuneConfig

#: the default job: a shipped config's name (:func:`mptsc.shipped_configs.resolve_config`)
DEFAULT_CONFIG = "valve_sim"


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("tune", help="tune controller parameters with NSGA-II (simulation)",
                              description=__doc__)
    p.add_argument("configs", nargs="*", metavar="CONFIG",
                   help=f"tuning config file(s) or shipped config name(s) (default: {DEFAULT_CONFIG}; "
                        "mptsc config list)")
    p.add_argument("--out",
                   help="run directory (one config) or parent of the run directories (batch); default runs/NAME")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run in its directory: the algorithm is rebuilt by replaying "
                        "its archive (evaluations.sqlite, checked bit for bit); nothing is unpickled")
    p.add_argument("--force", action="store_true", help="overwrite an existing run directory")
    p.add_argument("--workers", type=int, help="parallel workers (local ray CPUs); default from the config")
    p.add_argument("--chunk-size", type=int, help="candidates per compiled call / ray task")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--ray-address", help="join an existing ray cluster instead of starting a local one")
    p.add_argument("--serial", action="store_true", help="evaluate in-process, without ray")
    p.add_argument("--seed-params", metavar="FILE", help="TOML with a [params] table put into the first population")
    p.add_argument("--sweep", metavar="KEY=V1,V2,...", help="run one job per value of a dotted config key")
    p.add_argument("--override", metavar="KEY=VALUE", action="append", default=[],
                   help="set a dotted config key in every job, e.g. algorithm.n_gen=2 (repeatable; the run name "
                        "stays)")
    p.set_defaults(func=run)


def plan_jobs(args: argparse.Namespace) -> list[tuple[TuneConfig, Path]]:
    """(validated config, run directory) of every job; fails before anything is written."""
    from mptsc.config_io import parse_value
    from mptsc.errors import ConfigError
    from mptsc.shipped_configs import resolve_config
    from tuning.search import load_config, refuse_existing

    paths = [resolve_config(c) for c in args.configs] or [resolve_config(DEFAULT_CONFIG)]
    fixed: dict[str, object] = {}
    for item in args.override:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--override: expected KEY=VALUE, got {item!r}")
        fixed[key.strip()] = parse_value(value.strip())
    jobs = []
    sweep = []
    if args.sweep:
        if "=" not in args.sweep:
            raise ConfigError("--sweep: expected KEY=V1,V2,...")
        key, values = args.sweep.split("=", 1)
        sweep = [(key, parse_value(v.strip())) for v in values.split(",") if v.strip()]
        if not sweep:
            raise ConfigError("--sweep: no values")
        if key in fixed:
            raise ConfigError(f"--override: {key} is the swept key (--sweep)")
    for path in paths:
        variants = [(None, None)] if not sweep else sweep
        for key, value in variants:
            overrides = dict(fixed) if key is None else {**fixed, key: value}
            if args.workers is not None:
                overrides["parallel.workers"] = args.workers
            if args.chunk_size is not None:
                overrides["parallel.chunk_size"] = args.chunk_size
            if args.ray_address:
                overrides["parallel.ray_address"] = args.ray_address
            if args.serial:
                overrides["parallel.backend"] = "serial"
            if key is not None:
                name = load_config(path, fixed).run.name + f"-{key.split('.')[-1]}={value}"
                overrides["run.name"] = name
            cfg = load_config(path, overrides)
            jobs.append(cfg)
    single = len(jobs) == 1
    out = []
    names = set()
    for cfg in jobs:
        if cfg.run.name in names:
            raise ConfigError(f"run.name: two jobs of the batch are both named {cfg.run.name!r}")
        names.add(cfg.run.name)
        if args.out:
            d = Path(args.out) if single else Path(args.out) / cfg.run.name
        else:
            d = Path("runs") / cfg.run.name
        out.append((cfg, d))
    for _, d in out:  # existing directories: refuse before starting anything
        refuse_existing(d, args.resume, args.force)
    return out


def _campaign_config(args: argparse.Namespace) -> str | None:
    """The config path if this is a HIL campaign (a config with a [hil] table), else None."""
    from mptsc.config_io import read_toml
    from mptsc.shipped_configs import resolve_config

    if len(args.configs) != 1:
        return None
    path = resolve_config(args.configs[0])
    if "hil" not in read_toml(path):
        return None
    unsupported = [flag for flag, value in (("--sweep", args.sweep), ("--seed-params", args.seed_params),
                                            ("--ray-address", args.ray_address), ("--override", args.override))
                   if value]
    if unsupported:
        raise ValueError(f"{unsupported[0]}: not available for a HIL campaign ({args.configs[0]})")
    return str(path)


def run(args: argparse.Namespace) -> int:
    import os

    campaign_config = _campaign_config(args)
    if campaign_config is not None:  # the same tuner, store and resume, candidates run on the benches
        from mptsc.cli.bench import campaign

        return campaign(campaign_config, args.out, resume=args.resume, force=args.force, quiet=args.quiet)

    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")  # before numpy loads: tiny matrices, shared cores
    from tuning import InfrastructureError, tune
    from tuning.search import print_summary, start_ray, stop_ray

    jobs = plan_jobs(args)
    ray_jobs = [cfg for cfg, _ in jobs if cfg.parallel.backend == "ray"]
    started = False
    summaries = []
    try:
        if len(ray_jobs) > 1:  # one ray instance for the whole batch (tune() uses a running one)
            first = ray_jobs[0].parallel
            started = start_ray(first.workers, first.ray_address, quiet=True)
        for cfg, out in jobs:  # each job exactly as tuning.tune(cfg, out) runs it from Python
            try:
                summaries.append(tune(cfg, out, resume=args.resume, force=args.force, quiet=args.quiet,
                                      seed_params=args.seed_params).summary)
            except InfrastructureError as exc:
                print(f"error: {exc}\nthe run stopped; continue it with: mptsc tune ... --resume "
                      f"(run directory {out})", file=sys.stderr)
                return 3
    finally:
        if started:
            stop_ray()
    print_summary(summaries)
    return 0
