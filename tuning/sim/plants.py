"""The plants of the compiled closed loop, one class each, and the controller's model.

* :class:`LinearPlant` - the paper's linear plant (exact ZOH, optional Gaussian sensor noise).
* :class:`ValvePlant` - the simulated valve (``plant_models.valve``): one loop sample = one
  ``valve_step`` (10 kHz, its RK4 substeps inside). The start position is reached reproducibly
  with ``valve_initial_state`` (at rest, holding current, seeded sensor noise); the loop starts
  from the input that holds it (bumpless). The sample time is the valve's own
  (``simulation.sample_time_us`` of its config); ``plant.sample_time_s`` must match.
* :func:`make_plant` - the plant of a config; :func:`controller_model` - the controller's
  linear model (the linear plant itself, or an identified model file); :func:`controller_models`
  all local models of a model-set file; :func:`loop_setup` the compiled loop's set-up of a config.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mptsc.errors import ConfigError
from plant_models.identification.model_set import load_model_set
from plant_models.linear_benchmark import benchmark_plant
from plant_models.valve import valve_initial_state
from plant_models.valve_config import ValveConfig, load_valve_config
from plant_models.valve_params import S_UDEL, valve_param_vector
from tuning.sim.closed_loop import LoopSetup, make_setup
from tuning.sim.config import Scenario, SimConfig
from tuning.sim.plant_steps import PLANT_LINEAR, PLANT_VALVE, linear_params
from tuning.sim.scenarios import Perturbation

__all__ = ["LinearPlant", "ValvePlant", "controller_model", "controller_models", "loop_setup", "make_plant"]


@dataclass
class LinearPlant:
    """The linear plant x' = A x + B u (state (p,), x1 measured with Gaussian noise)."""

    A: np.ndarray  # (p, p)
    B: np.ndarray  # (p,)
    dt: float  # sample time [s]
    noise_std: float = 0.0
    kind: str = "linear"
    plant_kind: int = PLANT_LINEAR

    def params(self, scenario: Scenario, pert: Perturbation) -> np.ndarray:
        """ZOH parameter vector; "friction" scales the damping a0, "spring" a1, "pressure" the
        gain b0."""
        A = self.A.copy()
        A[-1, 1] *= pert.friction
        A[-1, 2] *= pert.spring
        return linear_params(A, self.B * pert.pressure, self.dt, self.noise_std)

    def start_input(self, state: np.ndarray | None, x1: float, u_ss_gain: float) -> float:
        return u_ss_gain * x1

    def initial_state(self, params: np.ndarray, x1: float, seed: int) -> np.ndarray:
        x = np.zeros(self.A.shape[0])
        x[0] = x1
        return x


@dataclass
class ValvePlant:
    """The simulated valve with its parameter file's settings."""

    valve_cfg: ValveConfig
    dt: float  # sample time [s]
    kind: str = "valve"
    plant_kind: int = PLANT_VALVE

    def params(self, scenario: Scenario, pert: Perturbation) -> np.ndarray:
        """Valve parameter vector at the scenario's supply pressure (default the file's),
        friction, spring and pressure scaled by *pert*."""
        vcfg = self.valve_cfg
        pressure = vcfg.flow_force.supply_pressure_bar if scenario.pressure_bar is None else scenario.pressure_bar
        return valve_param_vector(
            vcfg, pressure_bar=pressure * pert.pressure,
            scale={"friction": pert.friction, "spring": pert.spring},
        )

    def start_input(self, state: np.ndarray | None, x1: float, u_ss_gain: float) -> float:
        if state is None:
            return u_ss_gain * x1
        return float(state[S_UDEL])

    def initial_state(self, params: np.ndarray, x1: float, seed: int) -> np.ndarray:
        return valve_initial_state(params, float(x1), int(seed))


def make_plant(cfg: SimConfig) -> LinearPlant | ValvePlant:
    """The simulated plant of *cfg* (built once per worker).

    Raises:
        ConfigError: the valve's own sample time differs from ``plant.sample_time_s``.
    """
    pl = cfg.plant
    if pl.kind == "linear":
        A, B = benchmark_plant(b0=pl.b0, a2=pl.a2, a1=pl.a1, a0=pl.a0)
        return LinearPlant(A, B, pl.sample_time_s, pl.measurement_noise_std)
    vcfg = load_valve_config(pl.valve_config)
    dt = vcfg.simulation.sample_time_us * 1e-6
    if abs(dt - pl.sample_time_s) > 1e-12:
        raise ConfigError(f"plant.sample_time_s: {pl.sample_time_s} differs from the valve's sample time {dt}")
    return ValvePlant(vcfg, dt)


def controller_model(cfg: SimConfig, plant: LinearPlant | ValvePlant) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The controller's linear model (A, B, x_op, u_op): the linear plant itself, or the
    identified file's (its first model for a model set: the observer's; companion form, state
    [x1, x1', x1''], deviation form around the operating point x_op, u_op)."""
    A, B, x_op, u_op, _, _, _ = controller_models(cfg, plant)
    return A, B, x_op, u_op


def controller_models(cfg: SimConfig, plant: LinearPlant | ValvePlant) -> tuple:
    """(A, B, x_op, u_op, extra_models, thresholds, static_map): :func:`controller_model` plus
    the further local models [(A, B), ...] of a model-set file, their schedule thresholds
    [% stroke] (:mod:`plant_models.identification.model_set`; empty for a single model) and the
    file's static map (x [%], u [%]) or None."""
    if cfg.model.source == "plant":
        if not isinstance(plant, LinearPlant):
            raise ConfigError("model.source: the valve needs an identified model file")
        return plant.A, plant.B, 0.0, 0.0, [], [], None
    model_set = load_model_set(cfg.model.source)
    pairs = []
    for model in model_set.models:
        A, B = model.continuous_state_space()
        pairs.append((np.asarray(A, float), np.asarray(B, float).reshape(-1)))
    first = model_set.models[0]
    return (pairs[0][0], pairs[0][1], float(first.operating_point_percent),
            float(first.u_operating_point_percent), pairs[1:], list(model_set.schedule.thresholds_percent),
            None if model_set.static_map is None else (model_set.static_map.x_percent, model_set.static_map.u_percent))


def loop_setup(cfg: SimConfig, plant: LinearPlant | ValvePlant) -> LoopSetup:
    """The compiled loop's fixed part for *cfg* on *plant* (every local model of the file)."""
    A, B, x_op, u_op, extra, thresholds, static_map = controller_models(cfg, plant)
    return make_setup(cfg, A, B, plant.plant_kind, x_op, u_op, extra_models=extra, thresholds=thresholds,
                      static_map=static_map)
