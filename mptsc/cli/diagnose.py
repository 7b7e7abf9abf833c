"""``mptsc diagnose CONFIG --params FILE [--out DIR]``: where prediction and estimation fail.

Per scenario: the model's prediction error at each prediction point l along the closed-loop
trace (the model run from the estimate with the applied inputs, and the controller's own held-
input trajectory), the observer's state and disturbance errors against the simulated plant's
true states, and the valve's static map (holding input vs position per pressure) against the
model's (:func:`tuning.front.diagnose_config`). Prints the figures and writes PNGs to ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("diagnose", help="prediction, observer and static-map errors of a controller",
                              description=__doc__)
    p.add_argument("config", help="tuning config, a file or a shipped config name (an MPTSC config with the observer)")
    p.add_argument("--params", metavar="FILE",
                   help="TOML with a [params] table (e.g. from mptsc front pick; default: centre of the bounds)")
    p.add_argument("--out", default="diagnose", metavar="DIR", help="directory of the PNGs (default: diagnose)")
    p.add_argument("--set", choices=("train", "validation", "all"), default="all",
                   help="which scenarios (default: all)")
    p.add_argument("--no-figures", action="store_true", help="print only")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import os

    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from mptsc.shipped_configs import resolve_config
    from tuning.front import diagnose_config, diagnosis_lines

    params, diag = diagnose_config(resolve_config(args.config), args.params, args.set)
    print("params: " + ", ".join(f"{k} = {v:.6g}" for k, v in params.items()))
    print("\n".join(diagnosis_lines(diag)))
    if not args.no_figures:
        from tuning.front import diagnosis_figures

        paths = diagnosis_figures(diag, Path(args.out))
        print(f"wrote {len(paths)} figures to {args.out}")
    return 0
