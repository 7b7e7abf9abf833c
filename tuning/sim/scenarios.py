"""Scenarios: the arrays the compiled loop needs for a list of step scenarios on a plant
(:mod:`tuning.sim.plants`), perturbations of the plant for the robustness check, noise seeds.

Noise seeds derive only from (run seed, candidate id, scenario index, scenario seed)
(:func:`noise_seed`), so results do not depend on workers or chunking.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from tuning.sim.config import Scenario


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
class ScenarioArrays:
    plant_params: np.ndarray  # (S, P)
    states: np.ndarray  # (C, S, n)
    seeds: np.ndarray  # (C, S)
    starts: np.ndarray
    targets: np.ndarray
    durations: np.ndarray
    u0: np.ndarray


class Plant(Protocol):
    """What the loop needs of a simulated plant (:class:`tuning.sim.plants.LinearPlant`,
    :class:`tuning.sim.plants.ValvePlant`)."""

    kind: str  # "linear" | "valve"
    plant_kind: int  # tuning.sim.closed_loop.PLANT_*
    dt: float  # sample time [s]

    def params(self, scenario: Scenario, pert: Perturbation) -> np.ndarray:
        """Parameter vector of the compiled plant step for *scenario* (shape (P,))."""

    def start_input(self, state: np.ndarray | None, x1: float, u_ss_gain: float) -> float:
        """The input that holds the plant at rest at the start (bumpless start)."""

    def initial_state(self, params: np.ndarray, x1: float, seed: int) -> np.ndarray:
        """State at rest at position *x1* (reproducible from *seed*)."""


def scenario_arrays(
    plant: Plant, scenarios: list, candidate_ids: list[str], run_seed: int,
    u_ss_gain: float, pert: Perturbation | None = None,
) -> ScenarioArrays:
    """Per-scenario plant parameters, start states, seeds and start inputs of a batch
    (C candidates x S scenarios)."""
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
