"""closed-loop evaluations/s: compiled loop vs a typical Python (solve_ivp) and a NumPy loop.

One evaluation = one candidate over the default scenarios of the shipped valve_sim (4 steps of
0.2 s at 10 kHz: observer + MPTSC in input-rate form + valve). Measured in the same run:

* compiled: ``tuning.sim.closed_loop`` (the compiled loop, all scenarios), on one core: the
  scalar loop (one candidate after the other, ``lanes=1``), and the lane loop (``LANES``
  candidates in lockstep, their MPTSC steps, observers and valve RK4 vectorised across them),
  timed interleaved, with
  their ratio (issue 16's targets: >= 300 evals/s/core and >= 2.5x);
* typical user code: ``TrajectorySetController.step`` and ``LuenbergerObserver.update`` in Python
  each sample, the valve integrated by ``scipy.integrate.solve_ivp`` (RK45) between samples with
  the valve's NumPy rhs; time-boxed to a fraction of one scenario and extrapolated;
* plain NumPy loop: the same controller cost as array operations per sample and the valve by
  RK4 substeps of the NumPy rhs; time-boxed and extrapolated.

The Python versions omit the sensor noise/ADC and the computation delay (not part of the ODE).

Beside it, in the same run: the compiled loop of ``--compare`` (default
the shipped valve_sim_paper, the paper-faithful controller), timed interleaved with the
default's, and the speed ratio default / compared (issue 12's target: >= 0.85).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from pathlib import Path

    import numpy as np

    from tuning.search import Candidate, SimulationEvaluator, TuneConfig
    from tuning.sim import LoopSetup


class _Variant(Protocol):
    """A Python version of the closed loop: its controller and its plant step."""

    def controller(self, zc: np.ndarray, x_f: np.ndarray, /) -> float: ...

    def plant(self, z: np.ndarray, u: float, /) -> np.ndarray: ...


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None,
                        help="tuning config file or shipped config name (default: valve_sim)")
    parser.add_argument("--repeat", type=int, default=5, help="compiled evaluations to time")
    parser.add_argument("--time-box", type=float, default=3.0,
                        help="at most this many seconds per Python variant (and at most one scenario)")
    parser.add_argument("--compare", default=None, metavar="CONFIG",
                        help="second MPTSC config (file or shipped name) timed in the same run "
                             "(default: valve_sim_paper)")


def _compiled_timers(cfg: TuneConfig) -> tuple[Callable[[int], float], Callable[[int], float], int, LoopSetup]:
    """(one-candidate timer, ten-candidate timer, samples per evaluation) of *cfg*'s compiled
    loop at the midpoint of its decision ranges; each timer returns seconds per evaluation."""
    from tuning.search import Candidate, SimulationEvaluator, TuningProblem

    problem = TuningProblem(cfg)
    params = problem.decode(0.5 * (problem.xl + problem.xu))[0]
    ev = SimulationEvaluator(cfg)
    steps = sum(int(round(s.duration_s / ev.setup.dt)) for s in cfg.scenarios.train)
    one = [Candidate("bench", params)]
    ten = [Candidate(f"b{i}", params) for i in range(10)]
    ev.evaluate(one)  # compile / load cache

    def timer(cands: list[Candidate]) -> Callable[[int], float]:
        return lambda repeat: _seconds_per_eval(ev, cands, repeat)

    return timer(one), timer(ten), steps, ev.setup


def _seconds_per_eval(evaluator: SimulationEvaluator, cands: list[Candidate], repeat: int = 1) -> float:
    """Wall seconds per candidate evaluation of ``evaluator.evaluate(cands)``, run *repeat* times."""
    t0 = time.perf_counter()
    for _ in range(repeat):
        evaluator.evaluate(cands)
    return (time.perf_counter() - t0) / (repeat * len(cands))


def run(args: argparse.Namespace) -> int:
    import os

    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    import numpy as np
    from scipy.integrate import solve_ivp

    from mptsc.cli.tune import DEFAULT_CONFIG
    from mptsc.controller import TrajectorySetController
    from mptsc.shipped_configs import resolve_config
    from plant_models import N_ODE, P_SUBSTEPS, valve_rhs_numpy
    from tuning.search import Candidate, SimulationEvaluator, TuningProblem, load_config
    from tuning.sim import Perturbation

    cfg = load_config(resolve_config(args.config or DEFAULT_CONFIG, what="--config"))
    if cfg.plant.kind != "valve" or cfg.controller.kind != "mptsc":
        raise ValueError("config: benchmark sim needs plant.kind = 'valve' and controller.kind = 'mptsc'")
    compare_path = resolve_config(args.compare or "valve_sim_paper", what="--compare")
    other = load_config(compare_path)
    if other.plant.kind != "valve" or other.controller.kind != "mptsc":
        raise ValueError("--compare: benchmark sim needs plant.kind = 'valve' and controller.kind = 'mptsc'")
    problem = TuningProblem(cfg)
    params = problem.decode(0.5 * (problem.xl + problem.xu))[0]
    ev = SimulationEvaluator(cfg, lanes=1)
    lane_ev = SimulationEvaluator(cfg)
    scen = list(cfg.scenarios.train)
    steps_per_eval = sum(int(round(s.duration_s / ev.setup.dt)) for s in scen)
    cand = [Candidate("bench", params)]
    ten = [Candidate(f"b{i}", params) for i in range(10)]
    lane_cands = [Candidate(f"l{i}", params) for i in range(lane_ev.lanes)]
    ev.evaluate(cand)  # compile / load cache
    lane_ev.evaluate(lane_cands)
    one_s, ten_s, lanes_s = [], [], []
    for _ in range(max(args.repeat, 1)):  # interleaved: the same machine load on each
        one_s.append(_seconds_per_eval(ev, cand))
        ten_s.append(_seconds_per_eval(ev, ten))
        lanes_s.append(_seconds_per_eval(lane_ev, lane_cands))
    compiled_s, compiled_batch_s, compiled_lanes_s = min(one_s), min(ten_s), min(lanes_s)

    # ---- shared pieces of the Python versions
    setup = ev.setup
    sc = scen[0]
    plant_params = ev.plant.params(sc, Perturbation())
    state0 = ev.plant.initial_state(plant_params, sc.start, 1)
    u0 = ev.plant.start_input(state0, sc.start, 0.0)
    q = setup.q_diag.copy()
    q[0], q[1] = params["q11"], params["q22"]
    # the Python variants are speed references only: an adaptive set enters as its (sorted) set
    # at rest, which costs the same per sample
    ctrl = TrajectorySetController(setup.ctrl_A, setup.ctrl_B, np.unique(setup.inputs), t_p=params["t_p"],
                                   n_points=setup.n_points, Q=q, r=setup.r, zeta=params["zeta"],
                                   lam=params["lambda"], x_min=setup.x_min, x_max=setup.x_max)
    pm = setup.model_A.shape[0]
    A_o = np.asarray(setup.obs_Phi)
    dt = setup.dt
    n_sub = int(plant_params[P_SUBSTEPS])
    x_op, u_op = setup.x_op, setup.u_op

    def python_loop(integrate: _Variant, deadline: float) -> int:
        obs_x = np.zeros(A_o.shape[0])
        obs_x[:pm] = (sc.start - x_op) * setup.eq1[:pm]
        if A_o.shape[0] > pm:
            obs_x[pm] = (sc.start - x_op) * setup.eq1[pm] - (u0 - u_op)
        z = state0[:N_ODE].copy()
        u = u0
        y = sc.start
        k = 0
        t_end = time.perf_counter() + deadline
        n_max = int(round(sc.duration_s / dt))
        while time.perf_counter() < t_end and k < n_max:
            zc = np.append(obs_x[:pm], u - u_op + (obs_x[pm] if A_o.shape[0] > pm else 0.0))
            x_f = (sc.target - x_op) * setup.eq1
            v = integrate.controller(zc, x_f)
            u = min(max(u + v * dt, setup.u_min), setup.u_max)
            obs_x = setup.obs_Phi @ obs_x + setup.obs_Gamma * (u - u_op) + setup.obs_L * ((y - x_op) - obs_x[0])
            z = integrate.plant(z, u)
            y = z[6]
            k += 1
        return k

    class TypicalUser:
        controller = staticmethod(lambda zc, x_f: ctrl.step(zc, x_f))

        @staticmethod
        def plant(z: np.ndarray, u: float) -> np.ndarray:
            sol = solve_ivp(valve_rhs_numpy, (0.0, dt), z, args=(u, plant_params), method="RK45",
                            rtol=1e-6, atol=1e-9)
            return sol.y[:, -1]

    tab = ctrl.tables
    F = tab.factor

    class PlainNumpy:
        @staticmethod
        def controller(zc: np.ndarray, x_f: np.ndarray) -> float:
            pred = tab.phi @ zc  # (n_p, p)
            traj = pred[:, None, :] + tab.inputs[None, :, None] * tab.gamma[:, None, :]  # (n_p, n_u, p)
            err = (traj - x_f) @ F.T
            sq = np.sum(err * err, axis=2)
            side = zc[0] - x_f[0]
            w = np.where((traj[:, :, 0] - x_f[0]) * side < 0, tab.zeta, 1.0)
            cost = np.sum(tab.weights[:, None] * (w * sq + tab.r * tab.inputs[None, :] ** 2), axis=0)
            viol = np.sum(np.maximum(0, traj - tab.x_max) + np.maximum(0, tab.x_min - traj), axis=(0, 2))
            cost = np.where(viol > 0, np.inf, cost)
            return float(tab.inputs[int(np.argmin(cost))])

        @staticmethod
        def plant(z: np.ndarray, u: float) -> np.ndarray:
            h = dt / n_sub
            for _ in range(n_sub):
                k1 = valve_rhs_numpy(0.0, z, u, plant_params)
                k2 = valve_rhs_numpy(0.0, z + 0.5 * h * k1, u, plant_params)
                k3 = valve_rhs_numpy(0.0, z + 0.5 * h * k2, u, plant_params)
                k4 = valve_rhs_numpy(0.0, z + h * k3, u, plant_params)
                z = z + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            return z

    box = args.time_box
    t0 = time.perf_counter()
    n_typ = python_loop(TypicalUser, box)
    typ_wall = time.perf_counter() - t0
    typical_s = typ_wall / max(n_typ, 1) * steps_per_eval
    t0 = time.perf_counter()
    n_np = python_loop(PlainNumpy, box)
    np_wall = time.perf_counter() - t0
    numpy_s = np_wall / max(n_np, 1) * steps_per_eval

    print(f"one evaluation = {len(scen)} scenarios, {steps_per_eval} samples at {1 / dt:.0f} Hz "
          f"(n_u = {setup.inputs.size}, n_p = {setup.n_points}, valve RK4 substeps = {n_sub})")
    print(f"compiled loop, 1 candidate per call : {1 / compiled_s:10.1f} evals/s/core  "
          f"({compiled_s / steps_per_eval * 1e6:.2f} us/sample)  target >= 100")
    print(f"compiled loop, 10 candidates per call: {1 / compiled_batch_s:10.1f} evals/s/core")
    print(f"compiled lanes, {lane_ev.lanes} candidates per call: {1 / compiled_lanes_s:10.1f} evals/s/core  "
          f"({compiled_lanes_s / steps_per_eval * 1e6:.2f} us/sample)  target >= 300")
    print(f"ratio lanes / 1 candidate per call: {compiled_s / compiled_lanes_s:.2f}x (target >= 2.5x), "
          f"best of {max(args.repeat, 1)} interleaved; lanes / 10 candidates per call: "
          f"{compiled_batch_s / compiled_lanes_s:.2f}x")
    print(f"typical Python + solve_ivp (RK45)    : {1 / typical_s:10.4f} evals/s  "
          f"[{n_typ} samples of scenario 1 in {typ_wall:.1f} s, extrapolated to {steps_per_eval}]")
    print(f"plain NumPy loop (RK4 substeps)      : {1 / numpy_s:10.4f} evals/s  "
          f"[{n_np} samples of scenario 1 in {np_wall:.1f} s, extrapolated]")
    print(f"ratio compiled / solve_ivp: {typical_s / compiled_s:,.0f}x (target >= 100x);  "
          f"compiled / NumPy: {numpy_s / compiled_s:,.0f}x")
    _print_comparison(cfg, other, compare_path, args.repeat)
    return 0


def _print_comparison(cfg: TuneConfig, other: TuneConfig, other_path: Path, repeat: int) -> None:
    """The default's and *other*'s compiled loops, timed interleaved (same load on both)."""
    mine_one, mine_ten, steps, mine_setup = _compiled_timers(cfg)
    other_one, other_ten, other_steps, other_setup = _compiled_timers(other)
    times: dict[str, list[float]] = {"mine_one": [], "mine_ten": [], "other_one": [], "other_ten": []}
    for _ in range(max(repeat, 1)):
        times["mine_one"].append(mine_one(1))
        times["other_one"].append(other_one(1))
        times["mine_ten"].append(mine_ten(1))
        times["other_ten"].append(other_ten(1))
    best = {k: min(v) for k, v in times.items()}
    for label, setup, n, one, ten in (
        (f"this config ({cfg.run.name})", mine_setup, steps, best["mine_one"], best["mine_ten"]),
        (f"compared ({other.run.name}, {other_path.name})", other_setup, other_steps,
         best["other_one"], best["other_ten"]),
    ):
        print(f"{label}: n_u = {setup.inputs.size}, input set = "
              f"{'adaptive' if setup.pattern[0] > 0 else 'fixed'}: {1 / one:8.1f} evals/s/core "
              f"({one / n * 1e6:.2f} us/sample), 10 per call {1 / ten:8.1f} evals/s/core")
    print(f"ratio {cfg.run.name} / {other.run.name} (evaluations/s, best of {max(repeat, 1)} interleaved): "
          f"{best['other_one'] / best['mine_one']:.2f}x one per call, "
          f"{best['other_ten'] / best['mine_ten']:.2f}x ten per call (target >= 0.85x)")
