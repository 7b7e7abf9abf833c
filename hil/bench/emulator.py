"""The emulated bench's experiment engine on the simulated valve, and :func:`make_engine`.

:class:`ValveBenchEngine` (a :class:`hil.bench.engine.BenchEngine`) is what
:class:`hil.bench.endpoint.BenchEndpoint` drives by default: ``begin`` prepares an experiment
(controller tables of the received float32 parameters, valve at the scenario's start),
``advance`` runs the next slice of samples through tuning's one compiled MPTSC loop
(:func:`tuning.sim.mptsc_loop.run_mptsc`, one lane), ``abort`` commands the safe state (coil current
set point 0; the spring drives the spool to the fail-safe end stop) and simulates
``safe_settle_ms`` more. The record holds x_ref, true x1, u [%] and coil current [A] per
10 kHz sample up to the end (or the sample that hit a limit). :func:`make_engine` builds it, or
with ``plant="linear_model"`` the :class:`hil.bench.linear_engine.LinearModelEngine`.
"""

from __future__ import annotations

import numpy as np

from hil.bench.engine import BenchEngine
from hil.bench.linear_engine import LinearModelEngine
from hil.config.ident import BenchSettings
from plant_models.valve import valve_set_safe
from tuning.search.config import TuneConfig
from tuning.sim.config import Scenario
from tuning.sim.plant_steps import PLANT_VALVE, plant_hold
from tuning.sim.sim_model import Prepared, SimModel

#: the emulated plants of :func:`make_engine` (``[bench] plant`` of the emulator config)
PLANTS = ("valve", "linear_model")


class ValveBenchEngine(BenchEngine):
    """Experiment engine of the emulated bench on the simulated valve.

    Args:
        model: the tuning-side simulation pieces (with the bench's noise setting).
        settings: limits enforced on every sample.
        safe_settle_s: simulated time after an abort, safe state held [s].
    """

    plant = "valve"

    def __init__(self, model: SimModel, settings: BenchSettings, *, safe_settle_s: float = 0.05) -> None:
        if model.plant.kind != "valve":
            raise ValueError(f"plant.kind: the bench emulator runs the valve, got {model.plant.kind!r}")
        super().__init__(model, settings, safe_settle_s=safe_settle_s)

    def _start(self, prep: Prepared, scenario: Scenario, seed: int) -> None:
        self._start_loop(prep, (PLANT_VALVE, prep.plant_params, np.zeros((1, 0))), prep.state, prep.u0,
                         measured=False)

    def _settle_safe(self, n: int) -> dict[str, np.ndarray]:
        prep = self._experiment()
        valve_set_safe(prep.state, True)
        x = np.zeros(n)
        a = np.zeros(n)
        if n:
            plant_hold(PLANT_VALVE, prep.plant_params, prep.state, 0.0, x, a)
        return {"x1": x, "i_coil": a}

    def _plant_state(self) -> np.ndarray:
        return self._experiment().state


def make_engine(tuning_cfg: TuneConfig, settings: BenchSettings, *, safe_settle_s: float = 0.05,
                plant: str = "valve") -> BenchEngine:
    """Engine for a validated tuning config with the bench *settings*: *plant* ``"valve"`` (the
    config's simulated valve, :class:`ValveBenchEngine`) or ``"linear_model"`` (the controller's
    identified linear model, :class:`hil.bench.linear_engine.LinearModelEngine`, as the C bench's
    sim port). Warmed up (compiled) before it is returned.

    Raises:
        ValueError: unknown *plant*, or a config the engine cannot run.
    """
    if plant not in PLANTS:
        raise ValueError(f"plant: expected one of {', '.join(PLANTS)}, got {plant!r}")
    model = SimModel(tuning_cfg, sensor_noise=settings.sensor_noise, run_seed=tuning_cfg.algorithm.seed)
    cls = ValveBenchEngine if plant == "valve" else LinearModelEngine
    engine = cls(model, settings, safe_settle_s=safe_settle_s)
    engine.warm_up()
    return engine
