"""The simulated valve (``plant_models.valve``) as a plant of the compiled closed loop.

One loop sample = one ``valve_step`` (10 kHz, its RK4 substeps inside). The start position is
reached reproducibly with ``valve_initial_state`` (at rest, holding current, seeded sensor
noise); the loop starts from the input that holds it (bumpless). The sample time is the
valve's own (``simulation.sample_time_us`` of its config); ``plant.sample_time_s`` must match.
"""

from __future__ import annotations

import numpy as np

from plant_models.valve import valve_initial_state


def make_valve_plant(cfg):
    from plant_models.valve_config import load_valve_config
    from tuning.config import ConfigError
    from tuning.scenarios import Plant

    vcfg = load_valve_config(cfg.plant.valve_config)
    dt = vcfg.simulation.sample_time_us * 1e-6
    if abs(dt - cfg.plant.sample_time_s) > 1e-12:
        raise ConfigError(
            f"plant.sample_time_s: {cfg.plant.sample_time_s} differs from the valve's sample time {dt}"
        )
    from tuning.closed_loop import PLANT_VALVE

    return Plant("valve", PLANT_VALVE, dt, valve_cfg=vcfg)


def valve_scenario_params(plant, scenario, pert) -> np.ndarray:
    from plant_models.valve_params import valve_param_vector

    vcfg = plant.valve_cfg
    pressure = vcfg.flow_force.supply_pressure_bar if scenario.pressure_bar is None else scenario.pressure_bar
    return valve_param_vector(
        vcfg, pressure_bar=pressure * pert.pressure,
        scale={"friction": pert.friction, "spring": pert.spring},
    )


def valve_start_state(params: np.ndarray, x1: float, seed: int) -> np.ndarray:
    return valve_initial_state(params, float(x1), int(seed))
