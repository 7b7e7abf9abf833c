"""Compute per sample of each run's knee on the valve: MPTSC's step against the MPC's DAQP solve.

``mptsc benchmark knee RUN [RUN ...]`` (runs of ``mptsc tune`` with ``controller.kind`` "mptsc"
or "mpc"): the knee's closed loop on the run's own config and training scenarios, the controller's
choice per sample timed (:mod:`tuning.benchmark.knee_timing`); median, p99 and max in µs, and the
ratios of every run's figures to the first run's step.
"""

from __future__ import annotations

import argparse
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run directories (MPTSC and / or MPC runs)")
    parser.add_argument("--seconds", type=float, default=0.2,
                        help="minimum timing of MPTSC's compiled replay per local model (default 0.2 s)")
    parser.add_argument("--json", action="store_true", help="one JSON object per run")


def run(args: argparse.Namespace) -> int:
    from tuning.benchmark import knee_compute

    results = [knee_compute(r, args.seconds) for r in args.runs]
    if args.json:
        for res in results:
            print(json.dumps({"run": res.run, "kind": res.kind, "knee": res.knee, "samples": res.samples,
                              **{f"{label.replace(' ', '_')}_{k}_us": v for label, fig in res.figures.items()
                                 for k, v in fig.items()}}))
        return 0
    base = results[0].figures.get("step") or results[0].figures["solve"]
    print(f"controller choice per 10 kHz sample of each run's knee (its training scenarios, one lane); µs; "
          f"ratio: median against {results[0].run}'s {'step' if 'step' in results[0].figures else 'solve'}")
    print(f"{'run':<20} {'kind':<6} {'knee':>9} {'samples':>8} {'figure':<12} {'median':>9} {'p99':>9} {'max':>9}"
          f" {'ratio':>7}")
    for res in results:
        for label, fig in res.figures.items():
            print(f"{res.run:<20} {res.kind:<6} {res.knee:>9} {res.samples:>8} {label:<12} {fig['median']:>9.3f}"
                  f" {fig['p99']:>9.3f} {fig['max']:>9.2f} {fig['median'] / base['median']:>7.1f}")
    print("MPTSC step: adaptive set + select_index between two clock reads; in loop: mean of the compiled replay;"
          " MPC solve: DAQP's own solve time; python call: one call per sample from Python")
    return 0
