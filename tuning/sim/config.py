"""The simulation part of a job's config: plant, controller model, controller, observer,
scenarios, metrics and constraints (:class:`SimConfig`).

The closed loop, the scenarios and the metrics (this sub-package) need only these sections; the
search (:mod:`tuning.search.config`) extends :class:`SimConfig` with the decision variables,
the algorithm and the run settings. Every model is a :class:`mptsc.config_io.StrictModel`
(unknown keys and NaN/inf are errors).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator

from mptsc.config_io import StrictModel, resolve_path
from mptsc.errors import ConfigError

__all__ = [
    "ConstraintsConfig", "ControllerConfig", "MetricsConfig", "ModelConfig", "MpcConfig", "ObserverConfig",
    "PlantConfig", "Scenario", "ScenarioConfig", "SimConfig", "resolve_files",
]


class PlantConfig(StrictModel):
    """The simulated plant: the paper's linear plant or the valve model."""

    kind: Literal["linear", "valve"] = "linear"
    #: linear plant: coefficients of x'''' = -a2 x''' - a1 x'' - a0 x' + b0 u (paper eq. (6))
    b0: float = 1.0
    a2: float = 1.75
    a1: float = 1.5
    a0: float = 1.0
    measurement_noise_std: float = Field(default=0.0, ge=0.0)
    sample_time_s: float = Field(default=1e-4, gt=0.0)
    #: valve: parameter file (relative to the config file's folder or the working directory; a bare
    #: name found in neither is a shipped config's, :mod:`mptsc.shipped_configs`): default the shipped valve
    valve_config: str = "valve_4wrpeh6.toml"


class ModelConfig(StrictModel):
    """The controller's (and observer's) linear model."""

    #: "plant": the linear plant itself; otherwise a path to an identified model file
    #: (``plant_models.identification.model_file.load_linear_model``).
    source: str = "plant"


class MpcConfig(StrictModel):
    """``[controller.mpc]``: the options of the linear MPC (``kind = "mpc"``; tuning/sim/mpc.py,
    mptsc/condensed_mpc.py). Its weights, horizon and blocking are decision variables."""

    #: soften the state box (one slack per bounded state, the largest violation over the
    #: horizon); false: the box is hard (a sample whose QP is infeasible holds its input)
    soft_state: bool = False
    #: soft box: linear penalty per unit of slack (state units, e.g. % input)
    slack_linear: float = Field(default=1e3, ge=0.0)
    #: soft box: quadratic penalty per unit of slack squared
    slack_quadratic: float = Field(default=1e3, gt=0.0)


class ControllerConfig(StrictModel):
    #: "mptsc" (the trajectory-set controller), "pid" (the baseline), "mpc" (a condensed linear
    #: MPC solved by DAQP every sample, ``[controller.mpc]``)
    kind: Literal["mptsc", "pid", "mpc"] = "mptsc"
    input_rate: bool = True
    n_u: int = Field(default=41, ge=2)
    n_points: int = Field(default=5, ge=1)
    u_min: float = -100.0
    u_max: float = 100.0
    v_min: float = -3e4
    v_max: float = 3e4
    r: float = Field(default=0.0, ge=0.0)
    #: diagonal of Q; entries 0 and 1 are replaced by the decision variables q11, q22
    q_diag: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    prediction: Literal["exact", "euler"] = "exact"
    #: candidate set per sample: "equidistant" (the paper's fixed grid of n_u values) or
    #: "adaptive" (mptsc/adaptive_inputs.py): n_u - n_fine equidistant values plus n_fine values
    #: spaced fine_step (or geometrically, fine_grid) around the previous input (rate), clipped
    #: to the bounds
    input_set: Literal["equidistant", "adaptive"] = "equidistant"
    #: adaptive: number of fine values (odd, <= n_u - 2)
    n_fine: int = Field(default=21, ge=1)
    #: adaptive: spacing of the fine values in input (rate) units; unset = one coarse spacing
    #: divided by (n_fine + 1) / 2
    fine_step: float | None = Field(default=None, gt=0.0)
    #: adaptive: "linear" fine grid (offsets (j - m) fine_step) or "geometric" (offsets 0 and
    #: ±fine_step * fine_ratio^(k-1), k = 1 .. (n_fine - 1) / 2; mptsc/adaptive_inputs.py)
    fine_grid: Literal["linear", "geometric"] = "linear"
    #: adaptive, geometric grid: growth ratio of the offsets (> 1)
    fine_ratio: float = Field(default=1.6, gt=1.0)
    #: input-rate form: the number of prediction points over which a candidate rate is held before
    #: the input it reached is held (mptsc.prediction.ramp_then_hold); 0: the rate held over the
    #: whole horizon (the paper's). With 1 the input bound binds at the first point, not at t_p,
    #: so the input may approach its bound n_points times faster. A list gives one value per
    #: local model in the model set's order (e.g. [0, 1]: the held rate near the target, the
    #: ramp on the large steps); its length must equal the number of models
    ramp_points: int | list[int] = 0
    #: input-rate form with the disturbance observer: the controller state is u + d (the
    #: effective input); true moves its bounds by the estimate d every sample so that
    #: [u_min, u_max] bounds the applied u (false: the paper-faithful bound on u + d)
    bound_applied_input: bool = False
    #: Hammerstein-style feed-forward (input-rate form): the plant gets u + ff(x_ref), ff = the
    #: model file's identified holding input at x_ref ([static_map], from a recording at rest)
    #: minus the linear model's, so the disturbance state carries only the residual
    #: (tuning.sim.closed_loop.feedforward); false: the paper's linear model alone
    static_map_feedforward: bool = False
    #: the linear MPC's options (kind = "mpc")
    mpc: MpcConfig = Field(default_factory=MpcConfig)

    def ramp_points_per_model(self, n_models: int) -> tuple[int, ...]:
        """``ramp_points`` as one value per local model (n_models >= 1); a list must have one
        value per model (ConfigError naming the field otherwise)."""
        if not isinstance(self.ramp_points, list):
            return (self.ramp_points,) * n_models
        if len(self.ramp_points) != n_models:
            raise ConfigError(f"controller.ramp_points: {len(self.ramp_points)} values for {n_models} local "
                              f"model(s); give one per model of the model set, or one integer for all")
        return tuple(self.ramp_points)

    @field_validator("q_diag")
    @classmethod
    def _q_nonneg(cls, v: list[float]) -> list[float]:
        if any(q < 0 for q in v):
            raise ValueError("entries must be >= 0")
        return v

    @model_validator(mode="after")
    def _ranges(self) -> ControllerConfig:
        if self.u_min >= self.u_max:
            raise ValueError("u_min must be < u_max")
        if self.v_min >= self.v_max:
            raise ValueError("v_min must be < v_max")
        if self.static_map_feedforward and not self.input_rate:
            raise ValueError("static_map_feedforward: needs input_rate = true")
        if self.kind == "mpc":
            for name in ("static_map_feedforward", "ramp_points"):
                if getattr(self, name) != type(self).model_fields[name].get_default():
                    raise ValueError(f"{name}: not used by kind = 'mpc' (an MPTSC option)")
            if self.input_set != "equidistant":
                raise ValueError("input_set: not used by kind = 'mpc' (an MPTSC option)")
        ramps = self.ramp_points if isinstance(self.ramp_points, list) else [self.ramp_points]
        if not ramps or any(n < 0 or n > self.n_points for n in ramps):
            raise ValueError(f"ramp_points: every value must be within 0 .. n_points = {self.n_points}"
                             f" (got {self.ramp_points})")
        if any(ramps) and not self.input_rate:
            raise ValueError("ramp_points: needs input_rate = true")
        if self.input_set == "adaptive" and (self.n_fine % 2 == 0 or self.n_fine > self.n_u - 2):
            raise ValueError(f"n_fine must be odd and <= n_u - 2 = {self.n_u - 2} (got {self.n_fine})")
        return self


class ObserverConfig(StrictModel):
    #: false: the controller sees the true plant state (linear plant only)
    enabled: bool = True
    #: discrete poles exp(speed * s_i * dt) from the model poles s_i
    speed: float = Field(default=3.0, gt=0.0)
    #: also estimate a constant input disturbance d (x' = A x + B (u + d)) and feed the
    #: controller the effective input u + d: offset-free against model mismatch (an addition
    #: to the paper's plain Luenberger observer; input-rate form only)
    disturbance: bool = False
    #: "luenberger": pole placement (``speed``, ``disturbance_speed``); "kalman": the
    #: steady-state Kalman predictor gain from the noise levels below (tuning/sim/estimator.py)
    kind: Literal["luenberger", "kalman"] = "luenberger"
    #: luenberger with the disturbance: the disturbance pole at this multiple of the slowest
    #: non-zero model pole (rad/s); unset = ``speed`` (the rule of the paper-faithful config)
    disturbance_speed: float | None = Field(default=None, gt=0.0)
    #: kalman: measurement-noise std in % stroke (sensor noise + ADC quantisation; estimate it
    #: from a recording at rest with ``mptsc.kalman.noise_std_from_recording``)
    measurement_std: float = Field(default=0.035, gt=0.0)
    #: kalman: std of the white process noise entering with the input, in % of input
    input_noise_std: float = Field(default=1.0, ge=0.0)
    #: kalman: std of the disturbance's random-walk increment per sample, in % of input
    disturbance_noise_std: float = Field(default=0.1, ge=0.0)


class Scenario(StrictModel):
    """One step: start -> target at t = 0 for duration_s; the plant is brought to ``start``
    first (``plant_models.valve.valve_initial_state`` / the linear plant at rest)."""

    name: str = ""
    start: float
    target: float
    duration_s: float = Field(gt=0.0)
    pressure_bar: float | None = Field(default=None, ge=0.0)
    seed: int = Field(default=0, ge=0)

    @model_validator(mode="after")
    def _step(self) -> Scenario:
        if self.start == self.target:
            raise ValueError("start must differ from target (a step)")
        return self


class ScenarioConfig(StrictModel):
    train: list[Scenario] = Field(min_length=1)
    validation: list[Scenario] = Field(default_factory=list)
    #: time before the step the loop runs at the start reference (the candidate's controller)
    pre_roll_s: float = Field(default=0.0, ge=0.0)


class MetricsConfig(StrictModel):
    settling_band_step_pct: float = Field(default=2.0, gt=0.0)
    settling_band_stroke_pct: float = Field(default=0.2, ge=0.0)
    #: full stroke in position units (valve: 100 % -> 200 for -100..100)
    stroke: float = Field(default=200.0, gt=0.0)
    #: final fraction of each scenario used for steady-state error, limit cycle and chatter
    tail_fraction: float = Field(default=0.2, gt=0.0, le=0.5)
    aggregation: Literal["worst", "mean"] = "worst"


class ConstraintsConfig(StrictModel):
    overshoot_pct_max: float | None = Field(default=5.0, ge=0.0)
    sse_max: float | None = Field(default=None, ge=0.0)
    limit_cycle_max: float | None = Field(default=None, ge=0.0)


class SimConfig(StrictModel):
    """The sections a closed-loop simulation needs (a :class:`tuning.search.config.TuneConfig`
    is one)."""

    plant: PlantConfig = Field(default_factory=PlantConfig)
    model: ModelConfig = Field(default_factory=ModelConfig)
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    observer: ObserverConfig = Field(default_factory=ObserverConfig)
    scenarios: ScenarioConfig
    metrics: MetricsConfig = Field(default_factory=MetricsConfig)
    constraints: ConstraintsConfig = Field(default_factory=ConstraintsConfig)

    @model_validator(mode="after")
    def _sim_consistent(self) -> SimConfig:
        if self.observer.disturbance and not self.controller.input_rate:
            raise ValueError("observer.disturbance: needs controller.input_rate = true")
        if not self.observer.enabled and self.plant.kind == "valve":
            raise ValueError("observer.enabled: the valve needs the observer (only x1 is measured)")
        return self

    @property
    def constraint_names(self) -> tuple[str, ...]:
        """Names of the active constraints, in G-column order."""
        c = self.constraints
        names = []
        if c.overshoot_pct_max is not None:
            names.append("overshoot_pct")
        if c.sse_max is not None:
            names.append("sse")
        if c.limit_cycle_max is not None:
            names.append("limit_cycle")
        return tuple(names)


def resolve_files(cfg: SimConfig, base: Path | Sequence[Path] | None) -> None:
    """Check the files a config names and make their paths absolute (in place).

    Raises:
        ConfigError: a missing model or valve file (names the field).
    """
    if cfg.model.source != "plant":
        path = resolve_path(cfg.model.source, base)
        if not path.is_file():
            raise ConfigError(f"model.source: model file not found: {cfg.model.source}")
        cfg.model.source = str(path.resolve())
    elif cfg.plant.kind == "valve":
        raise ConfigError("model.source: the valve needs an identified model file")
    if cfg.plant.kind == "valve":
        path = resolve_path(cfg.plant.valve_config, base)
        if not path.is_file():
            raise ConfigError(f"plant.valve_config: file not found: {cfg.plant.valve_config}")
        cfg.plant.valve_config = str(path.resolve())
