"""Validated configuration of a tuning job (one TOML file, ``extends`` allowed).

:class:`TuneConfig` is the simulation config (:class:`tuning.sim.config.SimConfig`: plant,
model, controller, observer, scenarios, metrics, constraints) plus the search: ``[run]``,
``[decision.NAME]`` (one table per decision variable), ``[objectives]``, ``[algorithm]``,
``[parallel]``, ``[robustness]``. Files are read by :func:`mptsc.config_io.read_toml` (one loader
for the project); every validation problem is a :class:`mptsc.errors.ConfigError` whose
message starts with the dotted path of the offending field (``decision.t_p.lower: ...``),
before anything is written to disk.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from mptsc.config_io import (
    StrictModel,
    config_folders,
    read_toml,
    set_dotted,
    validate,
    write_toml,
)
from mptsc.parameters import MPTSC_PARAMETERS
from tuning.sim.config import SimConfig, resolve_files
from tuning.sim.mpc import MPC_PARAMETERS
from tuning.sim.pid import PID_PARAMETERS

__all__ = [
    "AlgorithmConfig", "DECISION_NAMES", "DecisionVariable", "ObjectivesConfig", "ParallelConfig",
    "RobustnessConfig", "RunConfig", "TuneConfig", "config_sha256", "load_config", "resolved_toml",
    "validate_config",
]

#: Decision variables of each controller kind, in decision-vector order.
DECISION_NAMES: dict[str, tuple[str, ...]] = {"mptsc": MPTSC_PARAMETERS, "pid": PID_PARAMETERS,
                                              "mpc": MPC_PARAMETERS}


class RunConfig(StrictModel):
    name: str = Field(default="run", min_length=1)


class DecisionVariable(StrictModel):
    lower: float
    upper: float
    log: bool = False

    @model_validator(mode="after")
    def _order(self) -> DecisionVariable:
        if self.lower >= self.upper:
            raise ValueError(f"lower must be < upper (got {self.lower} >= {self.upper})")
        if self.log and self.lower <= 0:
            raise ValueError("lower must be > 0 with log = true")
        return self


class AlgorithmConfig(StrictModel):
    pop_size: int = Field(default=24, ge=2)
    n_gen: int | None = Field(default=8, ge=1)
    n_evals: int | None = Field(default=None, ge=1)
    seed: int = Field(default=1, ge=0)
    crossover_prob: float = Field(default=0.9, ge=0.0, le=1.0)
    crossover_eta: float = Field(default=15.0, gt=0.0)
    mutation_prob: float | None = Field(default=None, ge=0.0, le=1.0)
    mutation_eta: float = Field(default=20.0, gt=0.0)

    @model_validator(mode="after")
    def _termination(self) -> AlgorithmConfig:
        if self.n_gen is None and self.n_evals is None:
            raise ValueError("n_gen or n_evals must be set")
        return self


class ParallelConfig(StrictModel):
    workers: int = Field(default=2, ge=1)
    chunk_size: int = Field(default=8, ge=1)
    ray_address: str = ""
    max_retries: int = Field(default=2, ge=0)
    #: "ray" (default) or "serial" (in-process, no ray)
    backend: Literal["ray", "serial"] = "ray"


class RobustnessConfig(StrictModel):
    enabled: bool = True
    #: relative perturbation of friction, spring and supply pressure (valve) / a0, b0 (linear)
    perturbation: float = Field(default=0.1, ge=0.0, lt=1.0)


class ObjectivesConfig(StrictModel):
    #: hypervolume reference point [rise_time_s, settling_time_s, overshoot_pct]; default:
    #: [longest scenario, longest scenario, 2 x overshoot limit (or 50)]
    reference_point: list[float] | None = None

    @field_validator("reference_point")
    @classmethod
    def _three(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and (len(v) != 3 or any(x <= 0 for x in v)):
            raise ValueError("expected three positive values")
        return v


class TuneConfig(SimConfig):
    """A tuning job: the simulation sections plus the search sections."""

    run: RunConfig = Field(default_factory=RunConfig)
    decision: dict[str, DecisionVariable]
    objectives: ObjectivesConfig = Field(default_factory=ObjectivesConfig)
    algorithm: AlgorithmConfig = Field(default_factory=AlgorithmConfig)
    parallel: ParallelConfig = Field(default_factory=ParallelConfig)
    robustness: RobustnessConfig = Field(default_factory=RobustnessConfig)

    @model_validator(mode="after")
    def _consistent(self) -> TuneConfig:
        wanted = DECISION_NAMES[self.controller.kind]
        have = tuple(self.decision)
        unknown = [n for n in have if n not in wanted]
        if unknown:
            raise ValueError(
                f"decision.{unknown[0]}: unknown decision variable for controller.kind = "
                f"{self.controller.kind!r} (expected {', '.join(wanted)})"
            )
        missing = [n for n in wanted if n not in have]
        if missing:
            raise ValueError(f"decision.{missing[0]}: missing (bounds required)")
        if self.controller.kind == "mptsc":
            if self.decision["t_p"].lower <= 0:
                raise ValueError("decision.t_p.lower: t_p must be > 0")
            for n in ("q11", "q22", "zeta"):
                if self.decision[n].lower < 0:
                    raise ValueError(f"decision.{n}.lower: must be >= 0")
            if self.decision["lambda"].lower <= 0:
                raise ValueError("decision.lambda.lower: must be > 0")
            if len(self.controller.q_diag) < 2:
                raise ValueError("controller.q_diag: needs at least 2 entries")
        if self.controller.kind == "mpc":
            _check_mpc_decisions(self.decision)
            if len(self.controller.q_diag) < 2:
                raise ValueError("controller.q_diag: needs at least 2 entries")
        return self

    @property
    def decision_names(self) -> tuple[str, ...]:
        return DECISION_NAMES[self.controller.kind]

    def reference_point(self) -> list[float]:
        """The hypervolume reference point [rise_time_s, settling_time_s, overshoot_pct]."""
        if self.objectives.reference_point is not None:
            return list(self.objectives.reference_point)
        longest = max(s.duration_s for s in self.scenarios.train)
        limit = self.constraints.overshoot_pct_max
        return [longest, longest, 2.0 * limit if limit else 50.0]


def _check_mpc_decisions(decision: Mapping[str, DecisionVariable]) -> None:
    """The MPC's decision bounds (tuning/sim/mpc.py): weights >= 0 (the move weight > 0), every
    horizon >= 1 sample and every block count within the horizon (both decoded by rounding)."""
    for n in ("q11", "q22"):
        if decision[n].lower < 0:
            raise ValueError(f"decision.{n}.lower: must be >= 0")
    if decision["r_move"].lower <= 0:
        raise ValueError("decision.r_move.lower: the move weight must be > 0")
    if round(decision["horizon"].lower) < 1:
        raise ValueError("decision.horizon.lower: the horizon must round to >= 1 sample")
    if decision["n_blocks"].lower < 0.5:
        raise ValueError("decision.n_blocks.lower: must round to >= 1 block")
    if round(decision["n_blocks"].upper) > round(decision["horizon"].lower):
        raise ValueError("decision.n_blocks.upper: must not exceed decision.horizon.lower (blocks within the "
                         "shortest horizon)")


def validate_config(data: dict[str, Any], base: Path | Sequence[Path] | None = None) -> TuneConfig:
    """Validate a parsed (``extends``-resolved) TOML dict; raises :class:`ConfigError` naming
    the field. *base*: the folder(s) relative file names are resolved against
    (:func:`mptsc.config_io.config_folders`)."""
    cfg = validate(data, TuneConfig)
    resolve_files(cfg, base)
    return cfg


def load_config(path: str | Path, overrides: Mapping[str, object] | None = None) -> TuneConfig:
    """Read and validate a config file; ``overrides`` maps dotted keys to values (``--sweep``).

    A ``[hil]`` table (a campaign config, :mod:`hil.config.campaign`) is not part of a tuning
    config and is ignored here.
    """
    p = Path(path)
    data = read_toml(p)
    data.pop("hil", None)
    for key, value in (overrides or {}).items():
        set_dotted(data, key, value)
    return validate_config(data, config_folders(p))


def resolved_toml(cfg: TuneConfig) -> str:
    """The resolved config (every default filled in, files absolute) as TOML text."""
    return write_toml(cfg.model_dump(mode="json"))


def config_sha256(cfg: TuneConfig) -> str:
    """Hex SHA-256 of everything that decides the results: the resolved config without
    ``[parallel]`` (workers, chunk size, ray address and backend do not change a run's
    results), as canonical JSON (sorted keys). A flat config and its ``extends`` twin have the
    same hash."""
    data = cfg.model_dump(mode="json")
    data.pop("parallel")
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()
