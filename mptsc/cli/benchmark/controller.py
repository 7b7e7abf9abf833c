"""Step time of the MPTSC kernel (in a compiled loop, per Python call, per step) against OSQP MPC
peers (condensed and sparse; input box only, hard state box, soft state box) and DAQP peers
(condensed, hard state box, N = 5 and 50)."""

from __future__ import annotations

import argparse
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object per line")
    parser.add_argument(
        "--seconds", type=float, default=0.3, help="minimum timing per figure (default 0.3 s)"
    )
    parser.add_argument("--no-startup", action="store_true", help="skip the compile/start-up runs")
    parser.add_argument(
        "--horizon", type=int, default=50,
        help="OSQP peers' horizon N in steps (default 50; the DAQP peers run N = 5 and 50)"
    )


def run(args: argparse.Namespace) -> int:
    from tuning.benchmark import FIRST_CONTROLLER_CODE, controller_benchmark, peer_key, startup_seconds

    result = controller_benchmark(args.seconds, args.horizon)
    rows, peer_info, overhead_us, horizon = result.rows, result.peers, result.timer_overhead_us, result.horizon
    startup = {}
    if not args.no_startup:
        startup = startup_seconds({
            "first_controller_cold_cache_s": FIRST_CONTROLLER_CODE,
            "first_controller_warm_cache_s": FIRST_CONTROLLER_CODE,
            "cli_start_s": "from mptsc.cli import main; main(['benchmark', '--help'])",
        })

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
    print("DAQP's own solve time (info['solve_time']) of its peers, without the Python call:")
    for info in peer_info:
        if "solver_median" in info:
            print(f"{info['key']:<34} {'':>5} {'':>5} {info['solver_median']:>10.1f} {info['solver_p99']:>9.1f}"
                  f" {info['solver_max']:>9.1f}")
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
