"""evals/s of a fixed tuning job with 1 and 2 workers, per-generation overhead, HV vs random search.

Runs the same job (default: the shipped valve_sim, smaller budget with --pop-size, --n-gen) three times in
one process on one local ray instance: with 1 worker, with 2 workers (speed-up; target >= 1.7x),
and reports the time per generation spent outside evaluation (target < 10 %); then random search
with the same evaluation budget and the hypervolume of both fronts against the run's reference point.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from tuning.search.config import TuneConfig
    from tuning.search.evaluator import Evaluator
    from tuning.search.summary import RunSummary


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from mptsc.cli.tune import DEFAULT_CONFIG

    parser.add_argument("config", nargs="?", default=DEFAULT_CONFIG,
                        help=f"tuning config file or shipped config name (default {DEFAULT_CONFIG})")
    parser.add_argument("--pop-size", type=int, default=None, help="override algorithm.pop_size")
    parser.add_argument("--n-gen", type=int, default=None, help="override algorithm.n_gen")
    parser.add_argument("--chunk-size", type=int, default=None, help="override parallel.chunk_size")


def _job(cfg: TuneConfig, out: Path, evaluator: Evaluator) -> RunSummary:
    from tuning.search.driver import run_tune

    return run_tune(cfg, out, force=True, quiet=True, evaluator=evaluator, finalize=False)


def run(args: argparse.Namespace) -> int:
    import os

    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")

    from mptsc.shipped_configs import resolve_config
    from tuning.search.config import config_sha256, load_config
    from tuning.search.parallel import RayEvaluator, start_ray, stop_ray
    from tuning.search.random_search import random_search
    from tuning.search.store import Store

    overrides: dict[str, object] = {"robustness.enabled": False}
    if args.pop_size:
        overrides["algorithm.pop_size"] = args.pop_size
    if args.n_gen:
        overrides["algorithm.n_gen"] = args.n_gen
    if args.chunk_size:
        overrides["parallel.chunk_size"] = args.chunk_size
    args.config = str(resolve_config(args.config))
    cfg = load_config(args.config, overrides)
    key = config_sha256(cfg)
    results: dict[int, dict[str, Any]] = {}
    rs: dict[str, Any] = {}  # the random search (with 2 workers)
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            start_ray(workers, "", quiet=True)
            try:
                ev = RayEvaluator(cfg, key, cfg.parallel.chunk_size, cfg.parallel.max_retries)
                # warm-up: one generation's worth, so worker start-up and numba cache loading are
                # not measured (they are a one-off per ray instance)
                warm = load_config(args.config, {**overrides, "algorithm.n_gen": 1})
                _job(warm, Path(tmp) / f"warm{workers}", ev)
                s = _job(cfg, Path(tmp) / f"w{workers}", ev)
                st = Store(s.out / "evaluations.sqlite", (), ())
                gens = st.generations()
                st.close()
                gen_s = sum(g[4] for g in gens)
                eval_s = sum(g[5] for g in gens)
                results[workers] = dict(summary=s, rate=s.n_evals / eval_s, gen_s=gen_s, eval_s=eval_s)
                if workers == 2:
                    rs = random_search(cfg, s.n_evals, ev)
            finally:
                stop_ray()
    r1, r2 = results[1], results[2]
    speedup = r2["rate"] / r1["rate"]
    overhead = (r2["gen_s"] - r2["eval_s"]) / r2["gen_s"] * 100.0
    s2 = r2["summary"]
    print(f"job: {args.config}  pop {cfg.algorithm.pop_size} x {cfg.algorithm.n_gen} gen = {s2.n_evals} evaluations, "
          f"chunk {cfg.parallel.chunk_size}")
    print(f"1 worker : {r1['rate']:8.1f} evals/s  "
          f"(evaluation {r1['eval_s']:.2f} s of {r1['gen_s']:.2f} s in generations)")
    print(f"2 workers: {r2['rate']:8.1f} evals/s  "
          f"(evaluation {r2['eval_s']:.2f} s of {r2['gen_s']:.2f} s in generations)")
    print(f"speed-up 2 vs 1 workers: {speedup:.2f}x  (target >= 1.7x)")
    print(f"per-generation overhead outside evaluation (2 workers): {overhead:.1f} %  (target < 10 %)")
    print(f"hypervolume NSGA-II {s2.hypervolume:.6g} (front {s2.front_size})  vs random search "
          f"{rs['hv']:.6g} (front {len(rs['front'])}) at {s2.n_evals} evaluations: "
          f"ratio {s2.hypervolume / rs['hv'] if rs['hv'] > 0 else float('inf'):.3f}")
    print("(ray start-up and one warm-up generation per worker count are excluded from the rates)")
    return 0
