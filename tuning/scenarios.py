"""Scenarios and plants: the arrays the compiled loop needs for a list of step scenarios.

A :class:`Plant` knows how to give per-scenario parameter vectors (supply pressure, perturbations),
initial states at the start position (reproducible from a seed) and the plant kind of the
compiled loop. Noise seeds derive only from (run seed, candidate id, scenario index, scenario seed)
(:func:`noise_seed`), so results do not depend on workers or chunking.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from tuning.closed_loop import PLANT_LINEAR, linear_params


def noise_seed(run_seed: int, candidate_id: str, scenario_index: int, scenario_seed: int) -> int:
    text = f"{run_seed}/{candidate_id}/{scenario_index}/{scenario_seed}".encode()
    return int.from_bytes(hashlib.sha256(text).digest()[:4], "little") & 0x7FFFFFFF


@dataclass
class Perturbation:
    """Relative changes of plant parameters (robustness check): 1.0 = nominal."""

    friction: float = 1.0
    spring: float = 1.0
    pressure: float = 1.0
    label: str = "nominal"


def perturbations(rel: float) -> list[Perturbation]:
    """Nominal plus ±rel on friction, spring and supply pressure, one at a time."""
    out = [Perturbation()]
    for name in ("friction", "spring", "pressure"):
        for sign, tag in ((1.0, "+"), (-1.0, "-")):
            out.append(Perturbation(**{name: 1.0 + sign * rel}, label=f"{name}{tag}{rel * 100:g}%"))
    return out


@dataclass
class Plant:
    """The simulated plant of a job (built once per worker)."""

    kind: str
    plant_kind: int
    dt: float
    A: np.ndarray | None = None  # linear plant
    B: np.ndarray | None = None
    noise_std: float = 0.0
    valve_cfg: object = None
    extra: dict = field(default_factory=dict)

    def params(self, scenario, pert: Perturbation) -> np.ndarray:
        if self.kind == "linear":
            # linear plant: "friction" scales the damping a0, "spring" a1, "pressure" the gain b0
            A = self.A.copy()
            B = self.B.copy()
            A[-1, 1] *= pert.friction
            A[-1, 2] *= pert.spring
            B = B * pert.pressure
            return linear_params(A, B, self.dt, self.noise_std)
        from tuning.valve_plant import valve_scenario_params

        return valve_scenario_params(self, scenario, pert)

    def start_input(self, state, x1: float, u_ss_gain: float) -> float:
        """The input that holds the plant at rest at the start (bumpless start)."""
        if self.kind == "linear" or state is None:
            return u_ss_gain * x1
        from plant_models.valve_params import S_UDEL

        return float(state[S_UDEL])

    def initial_state(self, params: np.ndarray, x1: float, seed: int) -> np.ndarray:
        if self.kind == "linear":
            p = self.A.shape[0]
            x = np.zeros(p)
            x[0] = x1
            return x
        from tuning.valve_plant import valve_start_state

        return valve_start_state(params, x1, seed)


def make_plant(cfg) -> Plant:
    if cfg.plant.kind == "linear":
        from plant_models.linear_benchmark import benchmark_plant

        pl = cfg.plant
        A, B = benchmark_plant(b0=pl.b0, a2=pl.a2, a1=pl.a1, a0=pl.a0)
        return Plant("linear", PLANT_LINEAR, pl.sample_time_s, A, B, pl.measurement_noise_std)
    from tuning.valve_plant import make_valve_plant

    return make_valve_plant(cfg)


def controller_model(cfg, plant: Plant) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The controller's linear model (A, B, x_op, u_op): the linear plant itself, or the
    identified file (companion form, state [x1, x1', x1''], deviation form around the operating
    point x_op, u_op)."""
    if cfg.model.source == "plant":
        return plant.A, plant.B, 0.0, 0.0
    from tuning.identification import load_linear_model

    model = load_linear_model(cfg.model.source)
    A, B = model.continuous_state_space()
    return (np.asarray(A, float), np.asarray(B, float).reshape(-1),
            float(model.operating_point_percent), float(model.u_operating_point_percent))


@dataclass
class ScenarioArrays:
    plant_params: np.ndarray  # (S, P)
    states: np.ndarray  # (C, S, n)
    seeds: np.ndarray  # (C, S)
    starts: np.ndarray
    targets: np.ndarray
    durations: np.ndarray
    u0: np.ndarray


def scenario_arrays(
    plant: Plant, scenarios: list, candidate_ids: list[str], run_seed: int,
    u_ss_gain: float, pert: Perturbation | None = None,
) -> ScenarioArrays:
    pert = pert or Perturbation()
    params = [plant.params(s, pert) for s in scenarios]
    width = max(p.size for p in params)
    plant_params = np.zeros((len(scenarios), width))
    for i, p in enumerate(params):
        plant_params[i, : p.size] = p
    seeds = np.array(
        [[noise_seed(run_seed, cid, i, s.seed) for i, s in enumerate(scenarios)] for cid in candidate_ids],
        dtype=np.int64,
    ).reshape(len(candidate_ids), len(scenarios))
    states = None
    for c in range(len(candidate_ids)):
        for i, s in enumerate(scenarios):
            st = plant.initial_state(params[i], s.start, int(seeds[c, i]))
            if states is None:
                states = np.zeros((len(candidate_ids), len(scenarios), st.size))
            states[c, i] = st
    if states is None:
        states = np.zeros((0, len(scenarios), 1))
    return ScenarioArrays(
        plant_params=plant_params, states=states, seeds=seeds,
        starts=np.array([s.start for s in scenarios], float),
        targets=np.array([s.target for s in scenarios], float),
        durations=np.array([s.duration_s for s in scenarios], float),
        u0=np.array([plant.start_input(states[0, i] if len(candidate_ids) else None, s.start, u_ss_gain)
                     for i, s in enumerate(scenarios)], float),
    )
