"""Step time of the MPTSC kernel (in a compiled loop, per Python call, per step) against OSQP MPC
peers (condensed and sparse; input box only, hard state box, soft state box)."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from mptsc.peer_mpc import Formulation, StateConstraints


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object per line")
    parser.add_argument(
        "--seconds", type=float, default=0.3, help="minimum timing per figure (default 0.3 s)"
    )
    parser.add_argument("--no-startup", action="store_true", help="skip the compile/start-up runs")
    parser.add_argument(
        "--horizon", type=int, default=50, help="OSQP peers' horizon N in steps (default 50)"
    )


def _startup_seconds(cache_dir: str, code: str) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True)
    return time.perf_counter() - start


PEER_FORMULATIONS: tuple[Formulation, ...] = ("condensed", "sparse")
PEER_CONSTRAINTS: tuple[StateConstraints, ...] = ("input", "state_hard", "state_soft")


def peer_key(formulation: str, constraints: str, horizon: int) -> str:
    """JSON key stem of one OSQP peer, e.g. ``osqp_condensed_state_hard_n50``."""
    return f"osqp_{formulation}_{constraints}_n{horizon}"


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from mptsc import TrajectorySetController, equidistant_inputs
    from mptsc.peer_mpc import OsqpMpc
    from mptsc.timing import (
        call_seconds,
        in_loop_step_seconds,
        peer_closed_loop_seconds,
        per_step_seconds,
        record_closed_loop,
        step_statistics,
        timer_overhead_seconds,
    )
    from plant_models.linear_benchmark import benchmark_plant, euler_step_matrices
    from tuning.paper.plant import CONSTRAINED_X_MAX

    A, B = benchmark_plant()
    dt = 0.01
    F, G = euler_step_matrices(A, B, dt)
    t = np.arange(0.0, 20.0, dt)
    x_ref = np.select([t < 5, t < 10, t < 15], [1.0, -0.5, 0.5], 0.0)
    targets = np.zeros((t.size, 4))
    targets[:, 0] = x_ref
    x_box = np.array(CONSTRAINED_X_MAX)
    horizon = args.horizon

    # Each OSQP peer runs its own closed loop over the whole sequence (its warm start follows
    # its own solutions); its model is the Euler plant itself, so the hard box stays feasible
    # as far as OSQP's tolerances allow. Every step = one update() + one solve().
    peers: dict[str, float] = {}
    peer_info: list[dict[str, object]] = []
    for formulation in PEER_FORMULATIONS:
        for constraints in PEER_CONSTRAINTS:
            mpc = OsqpMpc(F, G, horizon, [1.0, 0.0, 0.0, 0.0], 1e-6, -1000.0, 1000.0,
                          x_min=-x_box, x_max=x_box, formulation=formulation,
                          constraints=constraints)
            seconds, states = peer_closed_loop_seconds(mpc.step, F, G, targets)
            stats = step_statistics(seconds)
            key = peer_key(formulation, constraints, horizon)
            peers[f"{key}_us"] = stats["median"]
            peers[f"{key}_p99_us"] = stats["p99"]
            peers[f"{key}_max_us"] = stats["max"]
            peers[f"{key}_failures"] = mpc.failures
            excess = np.max(np.abs(states[:, 1:3]) - x_box[1:3])
            peers[f"{key}_box_excess"] = float(excess)
            peer_info.append({"key": key, "n_var": mpc.n_variables, "n_con": mpc.n_constraints,
                              **stats, "failures": mpc.failures, "excess": float(excess)})
    reference = peers[f"{peer_key('condensed', 'state_hard', horizon)}_us"]

    rows = []
    overhead_us = timer_overhead_seconds() * 1e6
    for boxed in (False, True):
        for n_u in (21, 71):
            for n_p in (5, 50):
                ctrl = TrajectorySetController(
                    A, B, equidistant_inputs(-1000.0, 1000.0, n_u), t_p=0.5, n_points=n_p,
                    Q=[1.0, 0.0, 0.0, 0.0], r=0.0, zeta=5.0, lam=0.95,
                    x_min=-x_box if boxed else None, x_max=x_box if boxed else None,
                )
                states, _ = record_closed_loop(ctrl, F, G, targets)
                loop_s = in_loop_step_seconds(ctrl, states, targets, args.seconds)
                call_s = call_seconds(ctrl.step, states[:400], targets[:400], args.seconds)
                step = step_statistics(per_step_seconds(ctrl, states, targets))
                rows.append(
                    {
                        "n_inputs": n_u,
                        "n_points": n_p,
                        "state_box": boxed,
                        "in_loop_us": loop_s * 1e6,
                        "python_call_us": call_s * 1e6,
                        "step_median_us": step["median"],
                        "step_p99_us": step["p99"],
                        "step_max_us": step["max"],
                        "timer_overhead_us": overhead_us,
                        **peers,
                        "osqp_condensed_state_hard_vs_in_loop": reference / (loop_s * 1e6),
                    }
                )

    startup = {}
    if not args.no_startup:
        with tempfile.TemporaryDirectory() as cache:
            first = (
                "import numpy as np; from mptsc import TrajectorySetController as T; "
                "T([[0.0]], [1.0], [-1.0, 1.0], t_p=1.0, n_points=2, Q=[1.0])"
                ".step(np.zeros(1), np.ones(1))"
            )
            startup["first_controller_cold_cache_s"] = _startup_seconds(cache, first)
            startup["first_controller_warm_cache_s"] = _startup_seconds(cache, first)
            cli = "from mptsc.cli import main; main(['benchmark', '--help'])"
            try:
                startup["cli_start_s"] = _startup_seconds(cache, cli)
            except subprocess.CalledProcessError:  # argparse exits 0 on --help; be safe
                startup["cli_start_s"] = float("nan")

    if args.json:
        for row in rows:
            print(json.dumps(row))
        if startup:
            print(json.dumps(startup))
        return 0
    print("MPTSC step on the paper's benchmark plant (eq. 7), 20 s step sequence at 100 Hz")
    print("(per-step median/p99/max: one compiled step between two clock reads, "
          f"clock overhead {overhead_us:.3f} µs included)")
    print(f"{'n_u':>4} {'n_p':>4} {'box':>4} {'in-loop µs':>11} {'py-call µs':>11}"
          f" {'step med':>9} {'p99':>8} {'max':>8} {'x OSQP':>8}")
    for row in rows:
        print(
            f"{row['n_inputs']:>4} {row['n_points']:>4} {'yes' if row['state_box'] else 'no':>4}"
            f" {row['in_loop_us']:>11.3f} {row['python_call_us']:>11.3f}"
            f" {row['step_median_us']:>9.3f} {row['step_p99_us']:>8.3f} {row['step_max_us']:>8.2f}"
            f" {row['osqp_condensed_state_hard_vs_in_loop']:>8.0f}"
        )
    print(f"OSQP peers, N = {horizon}, own closed loop over the sequence, per step one update() +"
          " one solve() (warm start, default eps, no polishing); Python call timed:")
    print(f"{'peer':<34} {'vars':>5} {'rows':>5} {'median µs':>10} {'p99 µs':>9} {'max µs':>9}"
          f" {'failed':>6} {'box excess':>10}")
    for info in peer_info:
        print(f"{info['key']:<34} {info['n_var']:>5} {info['n_con']:>5} {info['median']:>10.1f}"
              f" {info['p99']:>9.1f} {info['max']:>9.1f} {info['failures']:>6}"
              f" {info['excess']:>10.2e}")
    for row in rows:
        if row["n_inputs"] == 71 and row["n_points"] == 5:
            label = "with" if row["state_box"] else "without"
            print(f"MPTSC in-loop (n_u=71, n_p=5, {label} state box) vs "
                  f"{peer_key('condensed', 'state_hard', horizon)} median: "
                  f"{row['osqp_condensed_state_hard_vs_in_loop']:.0f}x")
    print("targets: in-loop <= 0.35 µs (n_u=71, n_p=5); >= 500x the condensed hard-box OSQP median")
    for key, value in startup.items():
        print(f"{key}: {value:.2f} s")
    return 0
