"""``mptsc export PARAMS --format c-header|json [--simulink]``: the tuned controller for a real-time target (with
``--simulink`` also its Simulink C API and Legacy Code Tool script, :mod:`mptsc.simulink`);
``mptsc export --format bench-c --config CONFIG --out DIR``: the C bench's compiled-in
configuration (``hil/firmware``; no PARAMS: the bench receives the parameters over CAN);
``mptsc export --format a2l --config CONFIG --out DIR``: the A2L of that bench build's XCP slave
(:func:`hil.bench.write_a2l`)."""

from __future__ import annotations

import argparse
import re
from pathlib import Path


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "export", help="write the controller as float32 tables (C header or JSON) after a float32 check"
    )
    parser.add_argument("params", metavar="PARAMS", nargs="?",
                        help="parameter file (from mptsc front pick); not with --format bench-c")
    parser.add_argument("--format", choices=("c-header", "json", "bench-c", "a2l"), default="c-header",
                        help="c-header: the picked controller as one C99 header (the shared C controller "
                             "unit, float32, with its tables and loop constants); "
                             "json: the same tables as JSON; bench-c: bench_config.h for hil/firmware from "
                             "a bench or campaign config; a2l: DIR/mptsc_bench.a2l, the A2L of that bench "
                             "build's XCP slave (default c-header)")
    parser.add_argument("--config", metavar="CONFIG",
                        help="tuning config, a file or a shipped config name (default: the config.toml of the run "
                             "named in PARAMS)")
    parser.add_argument("--out", metavar="FILE",
                        help="output file (default: PARAMS with .h or .json); bench-c: output folder")
    parser.add_argument("--prefix", default="mptsc", help="C identifier prefix (default mptsc)")
    parser.add_argument("--simulink", action="store_true",
                        help="with --format c-header: also write PREFIX_simulink.h/.c (PREFIX_init(&s), "
                             "PREFIX_update(&s, x1, x_ref) -> u, every state in the caller's struct) and "
                             "PREFIX_simulink.m (the Legacy Code Tool block), beside the header")
    parser.add_argument("--max-mismatch", type=float, default=0.01, metavar="SHARE",
                        help="refuse to write if float32 and float64 choices differ on more than this "
                             "share of validation samples (default 0.01)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.simulink and args.format != "c-header":
        raise ValueError(f"--simulink: needs --format c-header, not {args.format}")
    if args.format == "bench-c":
        return run_bench_c(args)
    if args.format == "a2l":
        return run_a2l(args)
    if not args.params:
        raise ValueError(f"PARAMS: --format {args.format} needs a parameter file")
    from mptsc.export import c_header, json_export, operation_counts
    from mptsc.shipped_configs import resolve_config
    from tuning import read_params_file
    from tuning.front import check_export
    from tuning.search import load_config

    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", args.prefix):
        raise ValueError(f"--prefix: not a C identifier: {args.prefix!r}")
    if args.simulink:
        from mptsc.simulink import check_simulink_prefix

        check_simulink_prefix(args.prefix)
    params, provenance = read_params_file(args.params)
    if args.config:
        config_path = resolve_config(args.config, what="--config")
    elif provenance.get("run"):
        config_path = Path(str(provenance["run"])) / "config.toml"
    else:
        raise ValueError("--config: PARAMS names no run; give the tuning config")
    if not config_path.is_file():
        raise ValueError(f"--config: file not found: {config_path}")
    cfg = load_config(config_path)
    check = check_export(cfg, params)
    counts = operation_counts(check.tables)
    print(f"float32 check on {', '.join(check.scenarios)}: {check.samples} controller steps, "
          f"choices differ in {100 * check.mismatch_rate:.3f} %")
    print(f"operations per step: {counts['mul']} mul, {counts['add']} add, {counts['compare']} compare "
          f"({counts['total']} in all)")
    runtime = [name for name, on in (("adaptive input set", check.loop.pattern[0] > 0),
                                     ("bounds moved by the disturbance estimate", check.loop.shift_bounds)) if on]
    print(f"run-time options: {', '.join(runtime) or 'none'} (float64 replay reproduces the loop "
          f"within {check.replay_error:.3g}); observer: {cfg.observer.kind} gain, "
          f"{check.loop.obs_phi.shape[0]} states")
    if check.tables.n_models > 1:
        thresholds = ", ".join(f"{t:g}" for t in check.tables.thresholds)
        use = ", ".join(f"model {m}: {n}" for m, n in enumerate(check.model_use))
        print(f"local models: {check.tables.n_models}, scheduled by |x_ref - x_hat1| against {thresholds} "
              f"(samples {use})")
    if check.mismatch_rate > args.max_mismatch:
        raise ValueError(f"--max-mismatch: float32 choices differ on {100 * check.mismatch_rate:.2f} % "
                         f"of samples (limit {100 * args.max_mismatch:.2f} %); nothing written")
    provenance = {**provenance, "params": params, "config": str(config_path.resolve())}
    suffix = ".h" if args.format == "c-header" else ".json"
    out = Path(args.out) if args.out else Path(args.params).with_suffix(suffix)
    text = (c_header(check.tables, args.prefix, provenance, check.loop)
            if args.format == "c-header" else json_export(check.tables, provenance, check.loop))
    beside: tuple[tuple[str, str], ...] = ()
    if args.simulink:
        from mptsc.simulink import simulink_files

        beside = simulink_files(out.name, args.prefix, check.loop, check.tables.models[0],
                                f"Provenance: params {args.params}, config {config_path.name}").items()
    out.parent.mkdir(parents=True, exist_ok=True)  # --out into a folder that does not exist yet
    out.write_text(text, encoding="utf-8")
    print(f"wrote {out}")
    for name, body in beside:
        (out.parent / name).write_text(body, encoding="utf-8")
        print(f"wrote {out.parent / name}")
    return 0


def run_bench_c(args: argparse.Namespace) -> int:
    from hil.bench import write_bench_c_config
    from mptsc.shipped_configs import resolve_config

    if args.params:
        raise ValueError("PARAMS: --format bench-c takes no parameter file (the bench receives them over CAN)")
    if not args.config or not args.out:
        raise ValueError("--format bench-c needs --config CONFIG (bench or campaign config) and --out DIR")
    for path in write_bench_c_config(resolve_config(args.config, what="--config"), args.out):
        print(f"wrote {path}")
    return 0


def run_a2l(args: argparse.Namespace) -> int:
    from hil.bench import write_a2l
    from mptsc.shipped_configs import resolve_config

    if args.params:
        raise ValueError("PARAMS: --format a2l takes no parameter file (the host writes them over XCP)")
    if not args.config or not args.out:
        raise ValueError("--format a2l needs --config CONFIG (bench or campaign config) and --out DIR")
    print(f"wrote {write_a2l(resolve_config(args.config, what='--config'), args.out)}")
    return 0
