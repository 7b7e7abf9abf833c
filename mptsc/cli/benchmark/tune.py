"""evals/s of a fixed tuning job with 1 and 2 workers, per-generation overhead, HV vs random search.

Runs the same job (default: the shipped valve_sim, smaller budget with --pop-size, --n-gen) three times in
one process on one local ray instance: with 1 worker, with 2 workers (speed-up; target >= 1.7x),
and reports the time per generation spent outside evaluation (target < 10 %); then random search
with the same evaluation budget and the hypervolume of both fronts against the run's reference point
(:func:`tuning.benchmark.tune_benchmark`).
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from mptsc.cli.tune import DEFAULT_CONFIG

    parser.add_argument("config", nargs="?", default=DEFAULT_CONFIG,
                        help=f"tuning config file or shipped config name (default {DEFAULT_CONFIG})")
    parser.add_argument("--pop-size", type=int, default=None, help="override algorithm.pop_size")
    parser.add_argument("--n-gen", type=int, default=None, help="override algorithm.n_gen")
    parser.add_argument("--chunk-size", type=int, default=None, help="override parallel.chunk_size")


def run(args: argparse.Namespace) -> int:
    import os

    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")

    from mptsc.shipped_configs import resolve_config
    from tuning.benchmark import tune_benchmark

    overrides: dict[str, object] = {}
    if args.pop_size:
        overrides["algorithm.pop_size"] = args.pop_size
    if args.n_gen:
        overrides["algorithm.n_gen"] = args.n_gen
    if args.chunk_size:
        overrides["parallel.chunk_size"] = args.chunk_size
    args.config = str(resolve_config(args.config))
    result = tune_benchmark(args.config, overrides)
    cfg, r1, r2, rs = result.config, result.one, result.two, result.random
    s2 = r2.summary
    print(f"job: {args.config}  pop {cfg.algorithm.pop_size} x {cfg.algorithm.n_gen} gen = {s2.n_evals} evaluations, "
          f"chunk {cfg.parallel.chunk_size}")
    print(f"1 worker : {r1.rate:8.1f} evals/s  "
          f"(evaluation {r1.evaluation_s:.2f} s of {r1.generation_s:.2f} s in generations)")
    print(f"2 workers: {r2.rate:8.1f} evals/s  "
          f"(evaluation {r2.evaluation_s:.2f} s of {r2.generation_s:.2f} s in generations)")
    print(f"speed-up 2 vs 1 workers: {result.speedup:.2f}x  (target >= 1.7x)")
    print(f"per-generation overhead outside evaluation (2 workers): {result.overhead_percent:.1f} %  (target < 10 %)")
    print(f"hypervolume NSGA-II {s2.hypervolume:.6g} (front {s2.front_size})  vs random search "
          f"{rs['hv']:.6g} (front {len(rs['front'])}) at {s2.n_evals} evaluations: "
          f"ratio {s2.hypervolume / rs['hv'] if rs['hv'] > 0 else float('inf'):.3f}")
    print("(ray start-up and one warm-up generation per worker count are excluded from the rates)")
    return 0
