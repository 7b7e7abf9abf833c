"""The emulated bench on the identified linear model: :class:`LinearModelEngine`.

The plant is what the C bench's sim port (``hil/firmware/ports/sim_plant.c``) runs: the
controller's identified linear model (``setup.model_A``, ``model_B``; deviation form around
``x_op``, ``u_op``), ZOH-discretised at the bench's 10 kHz, optional Gaussian sensor noise (the
config plant's sensor standard deviation, a numpy stream seeded per experiment; not the C
bench's generator), no coil (the current reads 0 A). The experiment starts
at the model's equilibrium at the scenario's start, held by ``u_op + g (start - x_op)`` (g: the
model's steady-state input per unit x1, :meth:`mptsc.input_rate.InputRateModel.equilibrium`);
the safe state holds the input at ``u_op``. The record's x1 is the measured position (as the
C bench records it). The controller is the same as :class:`hil.bench.emulator.ValveBenchEngine`'s:
tuning's one compiled MPTSC loop with the linear plant (:data:`tuning.sim.plant_steps.PLANT_LINEAR`
with the operating point as its offsets), so with the noise off the int16 record equals the C
bench's built in double (``STEP=double``).

Units: positions and u in % (stroke / command), coil current in A, dt in s.
"""

from __future__ import annotations

import numpy as np

from hil.bench.engine import BenchEngine
from hil.config.ident import BenchSettings
from mptsc.input_rate import input_rate_form
from plant_models.valve_params import P_NOISE_PCT
from tuning.sim.config import Scenario
from tuning.sim.plant_steps import LINEAR_NOISE_INDEX, PLANT_LINEAR, linear_params, plant_hold
from tuning.sim.sim_model import Prepared, SimModel


class LinearModelEngine(BenchEngine):
    """Experiment engine of the emulated bench on the identified linear model (module doc).

    Args:
        model: the tuning-side simulation pieces (with the bench's noise setting).
        settings: limits enforced on every sample (the current reads 0 A).
        safe_settle_s: simulated time after an abort, safe state held [s].
    """

    plant = "linear_model"

    def __init__(self, model: SimModel, settings: BenchSettings, *, safe_settle_s: float = 0.05) -> None:
        super().__init__(model, settings, safe_settle_s=safe_settle_s)
        s = model.setup
        self._lin = linear_params(s.model_A, s.model_B, float(s.dt), 0.0, x_off=float(s.x_op), u_off=float(s.u_op))
        self._pm = int(s.model_A.shape[0])
        self._hold_gain = float(input_rate_form(s.model_A, s.model_B).equilibrium(1.0)[-1])
        self._x = np.zeros(self._pm)

    def _noise_std(self, scenario: Scenario) -> float:
        """The sensor noise [%]: the config plant's (valve or linear) sensor noise, as the C
        bench's export takes it (0 with the noise off)."""
        index = LINEAR_NOISE_INDEX if self.model.plant.kind == "linear" else P_NOISE_PCT
        return float(self.model.plant_params(scenario)[index])

    def _start(self, prep: Prepared, scenario: Scenario, seed: int) -> None:
        s = self.model.setup
        d = prep.start - float(s.x_op)
        self._x = np.array([d * float(s.eq1[i]) for i in range(self._pm)], dtype=np.float64)
        u0 = float(s.u_op) + self._hold_gain * d  # the input that holds the model at start
        total = prep.n_pre + prep.n_steps
        std = self._noise_std(scenario)
        noise = std * np.random.default_rng(seed).standard_normal((1, total)) if std > 0.0 else np.zeros((1, 0))
        self._start_loop(prep, (PLANT_LINEAR, self._lin, noise), self._x, u0, measured=True)

    def _settle_safe(self, n: int) -> dict[str, np.ndarray]:
        x = np.zeros(n)
        if n:
            plant_hold(PLANT_LINEAR, self._lin, self._x, float(self.model.setup.u_op), x, np.zeros(n))
        return {"x1": x, "i_coil": np.zeros(n)}

    def _plant_state(self) -> np.ndarray:
        return self._x
