"""``mptsc benchmark controller``: step times of the MPTSC kernel (in a compiled loop, per Python
call, per step) on the paper's benchmark plant against OSQP MPC peers (condensed and sparse; input
box only, hard state box, soft state box) and DAQP peers (condensed, hard state box, N = 5 and 50),
and start-up times of fresh interpreters.

The step sequence: 20 s at 100 Hz of position steps 1, −0.5, 0.5, 0 (every 5 s) on the Euler-
discretised plant of eq. 7. Each OSQP peer (:class:`tuning.benchmark.osqp_peer.OsqpMpc`) runs its
own closed loop over the whole sequence (its warm start follows its own solutions); its model is
the Euler plant itself, so the hard box stays feasible as far as OSQP's tolerances allow. Every
peer step = one ``update()`` + one ``solve()``, timed as a Python call. The DAQP peers
(:class:`tuning.benchmark.daqp_peer.DaqpMpc`, the valve MPC's solver and settings) run the same way;
beside the Python call their figures carry DAQP's own solve time (``..._solver_us``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mptsc.controller import TrajectorySetController
from mptsc.inputs import equidistant_inputs
from mptsc.peer_mpc import Formulation, MpcBounds, MpcProblem, StateConstraints
from plant_models.linear_benchmark import benchmark_plant, euler_step_matrices
from tuning.benchmark.daqp_peer import DaqpMpc
from tuning.benchmark.osqp_peer import OsqpMpc
from tuning.benchmark.timing import (
    call_seconds,
    in_loop_step_seconds,
    peer_closed_loop_seconds,
    per_step_seconds,
    record_closed_loop,
    step_statistics,
    timer_overhead_seconds,
)
from tuning.paper.plant import CONSTRAINED_X_MAX

__all__ = ["DAQP_HORIZONS", "FIRST_CONTROLLER_CODE", "PEER_CONSTRAINTS", "PEER_FORMULATIONS",
           "ControllerBenchmark", "controller_benchmark", "peer_key", "startup_seconds"]

PEER_FORMULATIONS: tuple[Formulation, ...] = ("condensed", "sparse")
PEER_CONSTRAINTS: tuple[StateConstraints, ...] = ("input", "state_hard", "state_soft")
#: horizons [steps] of the DAQP peers (condensed, hard state box)
DAQP_HORIZONS: tuple[int, ...] = (5, 50)

#: Python code that makes and steps a first controller (the start-up figure of a fresh interpreter).
FIRST_CONTROLLER_CODE = (
    "import numpy as np; from mptsc import TrajectorySetController as T; "
    "T([[0.0]], [1.0], [-1.0, 1.0], t_p=1.0, n_points=2, Q=[1.0])"
    ".step(np.zeros(1), np.ones(1))"
)


def peer_key(formulation: str, constraints: str, horizon: int, solver: str = "osqp") -> str:
    """JSON key stem of one peer, e.g. ``osqp_condensed_state_hard_n50``,
    ``daqp_condensed_state_hard_n5``."""
    return f"{solver}_{formulation}_{constraints}_n{horizon}"


@dataclass(frozen=True)
class ControllerBenchmark:
    """The figures: ``rows`` one per MPTSC configuration (n_inputs, n_points, state_box, in-loop,
    Python-call and per-step µs, every peer's median / p99 / max µs, failures and box excess, and
    the ratio of the condensed hard-box OSQP peer to the in-loop step); ``peers`` one per OSQP or
    DAQP peer (key, n_var, n_con, median, p99, max, failures, excess; DAQP's also ``solver_median``,
    ``solver_p99``, ``solver_max``: its own solve time); the clock overhead [µs] included in every
    per-step figure."""

    rows: list[dict[str, Any]]
    peers: list[dict[str, Any]]
    timer_overhead_us: float
    horizon: int


def controller_benchmark(seconds: float = 0.3, horizon: int = 50) -> ControllerBenchmark:
    """Measure (see the module doc); *seconds*: minimum timing per figure; *horizon*: the OSQP
    peers' N in steps."""
    A, B = benchmark_plant()
    dt = 0.01
    F, G = euler_step_matrices(A, B, dt)
    t = np.arange(0.0, 20.0, dt)
    x_ref = np.select([t < 5, t < 10, t < 15], [1.0, -0.5, 0.5], 0.0)
    targets = np.zeros((t.size, 4))
    targets[:, 0] = x_ref
    x_box = np.array(CONSTRAINED_X_MAX)

    peers: dict[str, float] = {}
    peer_info: list[dict[str, Any]] = []
    for formulation in PEER_FORMULATIONS:
        for constraints in PEER_CONSTRAINTS:
            problem = MpcProblem(F, G, horizon, [1.0, 0.0, 0.0, 0.0], 1e-6, MpcBounds(-1000.0, 1000.0, -x_box, x_box),
                                 formulation=formulation, constraints=constraints)
            mpc = OsqpMpc(problem)
            step_s, states = peer_closed_loop_seconds(mpc.step, F, G, targets)
            stats = step_statistics(step_s)
            key = peer_key(formulation, constraints, horizon)
            peers[f"{key}_us"] = stats["median"]
            peers[f"{key}_p99_us"] = stats["p99"]
            peers[f"{key}_max_us"] = stats["max"]
            peers[f"{key}_failures"] = mpc.failures
            excess = float(np.max(np.abs(states[:, 1:3]) - x_box[1:3]))
            peers[f"{key}_box_excess"] = excess
            peer_info.append({"key": key, "n_var": mpc.n_variables, "n_con": mpc.n_constraints,
                              **stats, "failures": mpc.failures, "excess": excess})
    for n in DAQP_HORIZONS:
        problem = MpcProblem(F, G, n, [1.0, 0.0, 0.0, 0.0], 1e-6, MpcBounds(-1000.0, 1000.0, -x_box, x_box),
                             formulation="condensed", constraints="state_hard")
        daqp_mpc = DaqpMpc(problem)
        step_s, states = peer_closed_loop_seconds(daqp_mpc.step, F, G, targets)
        stats = step_statistics(step_s)
        own = step_statistics(np.asarray(daqp_mpc.solve_seconds))
        key = peer_key("condensed", "state_hard", n, solver="daqp")
        excess = float(np.max(np.abs(states[:, 1:3]) - x_box[1:3]))
        peers.update({f"{key}_us": stats["median"], f"{key}_p99_us": stats["p99"], f"{key}_max_us": stats["max"],
                      f"{key}_solver_us": own["median"], f"{key}_solver_p99_us": own["p99"],
                      f"{key}_solver_max_us": own["max"], f"{key}_failures": daqp_mpc.failures,
                      f"{key}_box_excess": excess})
        peer_info.append({"key": key, "n_var": daqp_mpc.n_variables, "n_con": daqp_mpc.n_constraints, **stats,
                          "failures": daqp_mpc.failures, "excess": excess, "solver_median": own["median"],
                          "solver_p99": own["p99"], "solver_max": own["max"]})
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
                loop_s = in_loop_step_seconds(ctrl, states, targets, seconds)
                call_s = call_seconds(ctrl.step, states[:400], targets[:400], seconds)
                step = step_statistics(per_step_seconds(ctrl, states, targets))
                rows.append({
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
                })
    return ControllerBenchmark(rows, peer_info, overhead_us, horizon)


def startup_seconds(codes: Mapping[str, str]) -> dict[str, float]:
    """Wall seconds of ``python -c CODE`` for each (name, CODE), run in order in fresh
    interpreters that share one new, empty numba cache folder (the first run compiles, later ones
    may load); NaN for code that exits non-zero."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for name, code in codes.items():
            start = time.perf_counter()
            done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, check=False)
            out[name] = time.perf_counter() - start if done.returncode == 0 else float("nan")
    return out
