"""Validated configuration schema of the simulated proportional valve.

The schema mirrors ``configs/valve_4wrpeh6.toml`` section by section.  Every
field carries its unit in its name (``_mm``, ``_N``, ``_A`` ...); the
conversion to SI units happens once, in :func:`plant_models.valve_params.valve_param_vector`.

All models forbid unknown keys, are frozen and reject NaN/inf, so a typo or a
non-finite value in the TOML fails loudly: :func:`load_valve_config` raises a
:class:`mptsc.errors.ConfigError` naming the file and the field (e.g. ``mechanics.mass_kg``).
"""

from __future__ import annotations

from pathlib import Path

from pydantic import ConfigDict, Field, model_validator

from mptsc.config_io import StrictModel, load_toml
from plant_models.errors import PlantModelError

__all__ = [
    "GeometryConfig",
    "MechanicsConfig",
    "FrictionConfig",
    "EndStopConfig",
    "FlowForceConfig",
    "SolenoidConfig",
    "CoilConfig",
    "CurrentControllerConfig",
    "SensorConfig",
    "SimulationConfig",
    "ValveConfig",
    "load_valve_config",
]


class _Strict(StrictModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, validate_default=True)


class GeometryConfig(_Strict):
    """Spool stroke and mechanical end stops."""

    stroke_mm: float = Field(gt=0.0, description="spool displacement at x1 = 100 % [mm]")
    end_stop_negative_percent: float = Field(
        lt=-100.0, description="negative mechanical stop = fail-safe position [% stroke]"
    )
    end_stop_positive_percent: float = Field(gt=100.0, description="positive mechanical stop [% stroke]")


class MechanicsConfig(_Strict):
    """Spool/armature mass, viscous damping and return spring."""

    mass_kg: float = Field(gt=0.0, description="moving mass (spool + armature + push pin) [kg]")
    viscous_damping_Ns_per_m: float = Field(ge=0.0, description="viscous damping [N s/m]")
    spring_rate_N_per_mm: float = Field(gt=0.0, description="return spring rate [N/mm]")
    spring_preload_N: float = Field(gt=0.0, description="spring force at the negative end stop [N]")


class FrictionConfig(_Strict):
    """LuGre friction with Stribeck curve (bristle model, no stiff switching)."""

    coulomb_N: float = Field(ge=0.0, description="Coulomb (sliding) friction force [N]")
    static_N: float = Field(ge=0.0, description="static (breakaway) friction force [N]")
    stribeck_velocity_mm_per_s: float = Field(gt=0.0, description="Stribeck velocity [mm/s]")
    bristle_stiffness_N_per_mm: float = Field(gt=0.0, description="LuGre sigma0 [N/mm]")
    bristle_damping_Ns_per_m: float = Field(ge=0.0, description="LuGre sigma1 [N s/m]")
    abs_regularisation_mm_per_s: float = Field(
        gt=0.0, description="|v| is computed as sqrt(v^2 + eps^2) with this eps [mm/s]"
    )

    @model_validator(mode="after")
    def _static_ge_coulomb(self) -> FrictionConfig:
        if self.static_N < self.coulomb_N:
            raise PlantModelError("static_N must be >= coulomb_N")
        return self


class EndStopConfig(_Strict):
    """Stiff contact model of the mechanical end stops (penalty force, one-sided)."""

    contact_stiffness_N_per_um: float = Field(gt=0.0, description="contact stiffness [N/um]")
    contact_damping_Ns_per_m: float = Field(ge=0.0, description="contact damping [N s/m]")


class FlowForceConfig(_Strict):
    """Steady-state flow force, closing the valve, proportional to opening and pressure."""

    coefficient_N_per_mm_per_bar: float = Field(ge=0.0, description="flow force per mm opening per bar [N/(mm bar)]")
    supply_pressure_bar: float = Field(ge=0.0, description="default supply pressure p_P - p_T [bar]")


class SolenoidConfig(_Strict):
    """Proportional solenoid force F = K i_e^2/(i_k + |i_e|) (1 + c x/x100), i_e after hysteresis."""

    force_constant_N_per_A: float = Field(gt=0.0, description="K: asymptotic force slope [N/A]")
    knee_current_A: float = Field(gt=0.0, description="i_k: transition quadratic -> linear force law [A]")
    position_slope_per_100_percent: float = Field(
        gt=-0.9, lt=0.9, description="c: relative force change over +100 % stroke [-]"
    )
    hysteresis_half_width_A: float = Field(
        ge=0.0, description="Bouc-Wen/play half width of the magnetic hysteresis (0 = off) [A]"
    )


class CoilConfig(_Strict):
    """Electrical R-L coil with back-EMF, driven by a voltage-limited amplifier."""

    resistance_ohm: float = Field(gt=0.0, description="coil resistance [ohm]")
    inductance_mH: float = Field(gt=0.0, description="coil inductance [mH]")
    back_emf_Vs_per_m: float = Field(ge=0.0, description="back-EMF constant [V s/m]")
    supply_voltage_V: float = Field(gt=0.0, description="amplifier voltage limit +/- [V]")


class CurrentControllerConfig(_Strict):
    """Inner analogue PI current controller; u in [-100, 100] % maps linearly to i_set."""

    current_at_u_minus100_A: float = Field(ge=0.0, description="current set point for u = -100 % [A]")
    current_at_u_plus100_A: float = Field(gt=0.0, description="current set point for u = +100 % [A]")
    kp_V_per_A: float = Field(gt=0.0, description="proportional gain [V/A]")
    ki_V_per_As: float = Field(ge=0.0, description="integral gain [V/(A s)]")

    @model_validator(mode="after")
    def _ordered(self) -> CurrentControllerConfig:
        if self.current_at_u_plus100_A <= self.current_at_u_minus100_A:
            raise PlantModelError("current_at_u_plus100_A must be > current_at_u_minus100_A")
        return self


class SensorConfig(_Strict):
    """Inductive position sensor: first-order lag, Gaussian noise, ADC."""

    time_constant_ms: float = Field(gt=0.0, description="sensor/demodulator lag [ms]")
    noise_std_percent: float = Field(ge=0.0, description="white Gaussian noise std before the ADC (0 = off) [% stroke]")
    adc_bits: int = Field(ge=4, le=24, description="ADC resolution [bit]")
    adc_range_percent: float = Field(gt=100.0, description="ADC full scale +/- [% stroke]")


class SimulationConfig(_Strict):
    """Integration settings of the kernel."""

    sample_time_us: float = Field(gt=0.0, description="controller sample time [us]")
    rk4_substeps: int = Field(ge=1, le=1000, description="fixed RK4 steps per sample [-]")
    computation_delay: bool = Field(description="apply u one sample late (real-time target)")


class ValveConfig(_Strict):
    """Complete parameter set of the simulated valve (one TOML file)."""

    name: str = Field(min_length=1)
    geometry: GeometryConfig
    mechanics: MechanicsConfig
    friction: FrictionConfig
    end_stop: EndStopConfig
    flow_force: FlowForceConfig
    solenoid: SolenoidConfig
    coil: CoilConfig
    current_controller: CurrentControllerConfig
    sensor: SensorConfig
    simulation: SimulationConfig

    @model_validator(mode="after")
    def _sensor_covers_stops(self) -> ValveConfig:
        g = self.geometry
        if self.sensor.adc_range_percent < max(-g.end_stop_negative_percent, g.end_stop_positive_percent):
            raise PlantModelError("sensor.adc_range_percent must cover both end stops")
        return self


def load_valve_config(path: str | Path) -> ValveConfig:
    """Read and validate a valve TOML file (e.g. ``configs/valve_4wrpeh6.toml``).

    Raises:
        mptsc.errors.ConfigError: missing file, bad TOML, a field missing, unknown, out of range
            or not finite (the message names the file and the field).
    """
    return load_toml(path, ValveConfig, what="valve config")
