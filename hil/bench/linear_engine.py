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
``tuning.sim.closed_loop.mptsc_decision`` and ``observer_update`` per sample, so with the noise
off the int16 record equals the C bench's built in double (``STEP=double``).

Units: positions and u in % (stroke / command), coil current in A, dt in s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hil.bench.engine import BenchEngine
from hil.bench.sliced_loop import (
    DIVERGED,
    SLICE_DIVERGED,
    SLICE_RUNNING,
    end_slice,
    record_and_check,
)
from hil.config.ident import BenchSettings
from mptsc.input_rate import input_rate_form
from plant_models.valve_params import P_NOISE_PCT
from tuning.sim.closed_loop import (
    LINEAR_NOISE_INDEX,
    initial_xhat,
    linear_params,
    linear_step,
    mptsc_decision,
    observer_update,
)
from tuning.sim.config import Scenario
from tuning.sim.sim_model import Prepared, SimModel


@njit(cache=True)
def run_linear_slice(
    lin_params, x, tables, work,
    obs_Phi, obs_Gamma, obs_L, observer_on, input_rate, eq1_set, thresholds,
    u_min, u_max, dt, start, target, n_pre, k0, k1, x_op, u_op, pattern, shift_bounds,
    ff_start, ff_target, xhat, carry, noise, xref_out, x_out, u_out, aux_out, pos_limit, cur_limit, info,
):  # pragma: no cover - compiled
    """Samples k0..k1-1 of one MPTSC experiment on the linear model (see module doc).

    ``lin_params``: :func:`tuning.sim.closed_loop.linear_params` of the model (noise slot 0);
    ``x`` (pm,): the model's deviation state; ``noise`` (n_pre + n_steps,): the sensor noise
    added to the position measured after sample k [%]; ``carry = [u, y, v_prev]`` as in
    :func:`hil.bench.sliced_loop.run_slice` (y: the position measured for the next sample).
    Other arguments, the record and ``info`` as there. Returns a ``SLICE_*`` code.
    """
    po = obs_Phi.shape[0]
    pc = eq1_set.shape[1]
    z = np.zeros(pc)
    x_f = np.zeros(pc)
    new = np.zeros(po)
    v_prev = carry[2:3]  # a view: mptsc_decision updates carry[2] in place
    u = carry[0]
    y = carry[1]
    for k in range(k0, k1):
        ref = start if k < n_pre else target
        ff = ff_start if k < n_pre else ff_target
        u = mptsc_decision(tables, work, z, x_f, xhat, x, u, ref, eq1_set, thresholds, x_op, u_op,
                           observer_on, input_rate, u_min, u_max, dt, pattern, v_prev,
                           shift_bounds, ff)
        u_plant = u + ff
        j = k - n_pre
        # the measured position is recorded (as the C bench records it); no coil: 0 A
        code = record_and_check(j, ref, y, u_plant, 0.0, xref_out, x_out, u_out, aux_out, pos_limit, cur_limit)
        if code != SLICE_RUNNING:
            return end_slice(carry, info, u, y, k + 1, n_pre, code)
        observer_update(xhat, new, obs_Phi, obs_Gamma, obs_L, y, u, x_op, u_op)
        y = (x_op + linear_step(lin_params, x, u_plant - u_op)) + noise[k]
        if not (abs(y) < DIVERGED) or not math.isfinite(xhat[0]) or not (abs(xhat[0]) < 1e12):
            return end_slice(carry, info, u, y, k + 1, n_pre, SLICE_DIVERGED)
    return end_slice(carry, info, u, y, k1, n_pre, SLICE_RUNNING)


@njit(cache=True)
def run_linear_safe(lin_params, x, n, x_op, x_out):  # pragma: no cover - compiled
    """n samples of the model with the input held at u_op (the safe state); x_out (n,): x1 [%]."""
    for k in range(n):
        x_out[k] = x_op + linear_step(lin_params, x, 0.0)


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
        self._lin = linear_params(s.model_A, s.model_B, float(s.dt), 0.0)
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
        u_ctrl = u0 - prep.ff_start
        self._xhat = initial_xhat(s.obs_Phi.shape[0], s.eq1, bool(s.input_rate), prep.start,
                                  float(s.x_op), u_ctrl, float(s.u_op))
        self._carry = np.array([u_ctrl, float(s.x_op) + self._x[0], 0.0], dtype=np.float64)  # u, y, v_prev
        total = prep.n_pre + prep.n_steps
        std = self._noise_std(scenario)
        self._noise = std * np.random.default_rng(seed).standard_normal(total) if std > 0.0 else np.zeros(total)

    def _slice(self, k0: int, k1: int) -> int:
        prep = self._experiment()
        s = self.model.setup
        o = self._out
        return run_linear_slice(
            self._lin, self._x, prep.tables, prep.work,
            s.obs_Phi, s.obs_Gamma, s.obs_L, bool(s.observer_on), bool(s.input_rate), s.eq1_set, s.thresholds,
            float(s.u_min), float(s.u_max), float(s.dt), prep.start, prep.target, prep.n_pre,
            k0, k1, float(s.x_op), float(s.u_op), s.pattern, bool(s.shift_bounds),
            prep.ff_start, prep.ff_target, self._xhat, self._carry, self._noise,
            o["x_ref"], o["x1"], o["u"], o["i_coil"],
            float(self.settings.position_limit_percent), float(self.settings.current_limit_A), self._info,
        )

    def _settle_safe(self, n: int) -> dict[str, np.ndarray]:
        x = np.zeros(n)
        if n:
            run_linear_safe(self._lin, self._x, n, float(self.model.setup.x_op), x)
        return {"x1": x, "i_coil": np.zeros(n)}

    def _plant_state(self) -> np.ndarray:
        return self._x
