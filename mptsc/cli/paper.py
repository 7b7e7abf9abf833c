"""``mptsc paper``: the paper's linear benchmark, MPTSC against the LQR optimum (section II).

Tunes the MPTSC with a seeded differential evolution (default) or replays shipped parameters
(``--replay configs/paper_params.toml``), writes trajectory CSVs and PNG figures to ``--out``
and prints a table, or one JSON object per run with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import shlex
from typing import Any

from mptsc.cli import CliError


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``paper`` subcommand."""
    parser = subparsers.add_parser(
        "paper", help="linear benchmark of the paper: MPTSC vs LQR fit (tune or replay)"
    )
    parser.add_argument("--inputs", type=int, action="append", metavar="N_U",
                        help="number of equidistant inputs in [-1000, 1000] (repeatable; "
                             "default 71 and 21)")
    parser.add_argument("--input-set", choices=("equidistant", "adaptive"), default="equidistant",
                        help="candidate set per step: the paper's equidistant grid, or an adaptive "
                             "one (a coarse grid plus a fine grid around the previous input; "
                             "N_U candidates per step either way)")
    parser.add_argument("--json", action="store_true", help="one JSON object per line and run")
    parser.add_argument("--out", default="runs/paper", metavar="DIR",
                        help="directory of the CSVs and PNGs (default runs/paper)")
    parser.add_argument("--replay", metavar="FILE",
                        help="evaluate the parameters of FILE, a file or a shipped name (e.g. paper_params) "
                             "instead of tuning")
    parser.add_argument("--seed", type=int, default=1, help="GA seed (default 1)")
    parser.add_argument("--write-params", metavar="FILE",
                        help="after tuning, write the parameters and fits as TOML to FILE")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.set_defaults(func=run)


def _table(records: list[dict[str, Any]]) -> str:
    head = (f"{'scenario':<14}{'n_u':>5}{'fit %':>10}{'max|u|':>9}{'max|x2|':>9}{'max|x3|':>9}"
            "  params")
    lines = [head]
    for rec in records:
        p = rec["params"]
        text = (f"q={[format(v, '.4g') for v in p['q']]} r={p['r']:.4g} t_p={p['t_p']:g} "
                f"n_p={p['n_points']} sub={p['substeps']} zeta={p['zeta']:.4g} "
                f"lam={p['lam']:.4g}")
        if p.get("input_set") == "adaptive":
            text += f" adaptive(n_fine={p['n_fine']}, step={p['fine_step']:.4g})"
        lines.append(f"{rec['scenario']:<14}{rec['n_inputs']:>5}{rec['fit_pct']:>10.4f}"
                     f"{rec['max_abs_u_mptsc']:>9.1f}{rec['max_abs_x2']:>9.4f}"
                     f"{rec['max_abs_x3']:>9.4f}  {text}")
    first = records[0]
    lines.append(f"LQR: r_L = {first['r_L']:.6g}, max|u| = {first['lqr_max_abs_u']:.4f}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run the benchmark; returns the exit code."""
    import time

    from mptsc.shipped_configs import resolve_config
    from tuning import paper_params_toml, run_paper

    if args.replay is not None and args.write_params is not None:
        raise CliError("--write-params: only when tuning (not with --replay)")
    if args.replay is not None:
        args.replay = str(resolve_config(args.replay, what="--replay"))
    n_inputs = args.inputs if args.inputs else [71, 21]
    start = time.perf_counter()
    study = run_paper(n_inputs, args.out, replay=args.replay, seed=args.seed, input_set=args.input_set)
    figures: list[str] = []
    if not args.no_figures:
        from tuning import paper_figures

        figures = paper_figures(study, args.out)
    seconds = time.perf_counter() - start
    if args.write_params is not None:
        parts = ["python", "-m", "mptsc", "paper", "--seed", str(args.seed), "--out", args.out,
                 "--input-set", args.input_set]
        for n in n_inputs:
            parts += ["--inputs", str(n)]
        command = shlex.join(parts + ["--write-params", args.write_params])
        with open(args.write_params, "w", encoding="utf-8") as handle:
            handle.write(paper_params_toml(study.records, command))
    if args.json:
        for rec in study.records:
            print(json.dumps(rec))
    else:
        print(_table(study.records))
        print(f"{'tuned' if study.tuned else 'replayed'} in {seconds:.1f} s; "
              f"CSVs and {len(figures)} figures in {args.out}")
    return 0
