"""``mptsc simulate CONFIG [--params FILE] [--out DIR]``: the closed loop (MPTSC or PID) on the
config's scenarios: traces (npz and CSV), a metrics table (CSV and printed) and PNG plots
(position and reference, input u, coil current, estimated vs true states). Two runs with the
same inputs write identical files.

``--format mf4`` (valve plant; asammdf, the ``mf4`` extra) adds ``<scenario>.mf4`` beside each
``<scenario>.npz``: channels ``x_ref`` (the npz's ``reference``), ``x1`` (true position),
``u``, ``i_coil`` (the npz's ``aux``), float64 and equal to the npz arrays, with units and the
scenario and candidate as metadata - the layout of the bench measurements
(``[hil] measurement_format = "mf4"``), so both open side by side in asammdf or CANape. An MF4
file records when it was written, so it is not byte-identical between runs.

``--format mat`` adds ``<scenario>.mat`` (MATLAB v5) beside each npz: variables ``t`` [s],
``x_ref``, ``x1``, ``u`` (column vectors, equal to the npz arrays) and a ``units`` struct.
"""

from __future__ import annotations

import argparse


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("simulate", help="simulate the closed loop on a config's scenarios",
                              description=__doc__)
    p.add_argument("config", nargs="?",
                   help="tuning config file or shipped config name (default: valve_sim; mptsc config list)")
    p.add_argument("--params", metavar="FILE",
                   help="TOML with a [params] table of the decision variables (default: centre of the bounds)")
    p.add_argument("--out", default="sim", help="output directory (default: sim)")
    p.add_argument("--set", choices=("train", "validation", "all"), default="all",
                   help="which scenarios (default: all)")
    p.add_argument("--format", choices=("npz", "mf4", "mat"), default="npz",
                   help="trace files: npz (default), mf4 (also <scenario>.mf4 beside each npz; valve plant) "
                        "or mat (also <scenario>.mat for MATLAB)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import os

    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from mptsc.cli.tune import DEFAULT_CONFIG
    from mptsc.shipped_configs import resolve_config
    from tuning import simulate

    res = simulate(resolve_config(args.config or DEFAULT_CONFIG), args.params, out=args.out, which=args.set,
                   fmt=args.format)
    print("params: " + ", ".join(f"{k} = {v:.6g}" for k, v in res.params.items()))
    header = f"{'scenario':<34} {'rise ms':>8} {'settle ms':>9} {'OS %':>7} {'sse':>8} {'LC':>8} {'chatter':>9}"
    print(header)
    for name, m, st in zip(res.scenarios, res.metrics, res.statuses, strict=True):
        print(f"{name:<34} {m[0] * 1e3:8.2f} {m[1] * 1e3:9.2f} {m[2]:7.2f} {m[3]:8.4f} {m[4]:8.4f} {m[5]:9.3g}"
              + ("" if st == "ok" else "  FAULT"))
    kinds = "npz, csv, png" if args.format == "npz" else f"npz, {args.format}, csv, png"
    print(f"wrote {len(res.scenarios)} traces ({kinds}) and metrics.csv to {res.out}")
    return 0
