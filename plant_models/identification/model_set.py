"""A set of local linear models in one file, scheduled by operating area (paper sec. V, future
work: "several linear models for different operating areas").

File format (TOML; ``mptsc identify --areas small,large --thresholds 10 --out FILE`` writes it)::

    [schedule]
    variable = "remaining_step"       # |x_ref - x̂1| in % stroke, per sample
    thresholds_percent = [10.0]       # ascending, one fewer than models

    [[models]]                        # model 0: |x_ref - x̂1| < 10 %  (also the observer's model)
    a2 = ...                          # every field of LinearModelConfig
    [[models]]                        # model 1: |x_ref - x̂1| >= 10 %
    ...

    [static_map]                      # optional: holding input at rest (static_map.py)
    x_percent = [...]
    u_percent = [...]

Scheduling rule (:func:`scheduled_model`, the compiled loops do the same): at every sample the
controller uses model ``i`` = the number of thresholds ``t`` with ``|x_ref - x̂1| >= t``
(x̂1 the observer's position estimate, x_ref the reference; both in % stroke). Model 0 is also
the observer's model and its operating point is the controller's (the others are deviation
models around their own point, taken as the same one: identify them from traces that start at
rest at the same position). A single-model file (:class:`LinearModelConfig`) is a set of one.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from pydantic import Field, model_validator

from mptsc.config_io import StrictModel, read_toml, validate, write_toml
from mptsc.errors import ConfigError
from plant_models.errors import PlantModelError
from plant_models.identification.model_file import LinearModelConfig
from plant_models.identification.static_map import StaticMapConfig

if TYPE_CHECKING:
    import control
    from scipy import signal

__all__ = ["ModelSet", "ScheduleConfig", "load_model_set", "save_model_set", "scheduled_model"]


class ScheduleConfig(StrictModel):
    """Which model serves which sample (see the module doc)."""

    #: "remaining_step": |x_ref - x̂1| [% stroke], the step still to go as the observer sees it
    variable: Literal["remaining_step"] = "remaining_step"
    #: ascending switch points [% stroke]; len = number of models - 1
    thresholds_percent: list[float] = Field(default_factory=list)


class ModelSet(StrictModel):
    """Local linear models with their schedule (``models[0]``: the observer's model)."""

    schedule: ScheduleConfig = Field(default_factory=ScheduleConfig)
    models: list[LinearModelConfig] = Field(min_length=1)
    #: the identified holding-input map (``[controller] static_map_feedforward`` uses it)
    static_map: StaticMapConfig | None = None

    @model_validator(mode="after")
    def _consistent(self) -> ModelSet:
        t = self.schedule.thresholds_percent
        if len(t) != len(self.models) - 1:
            raise PlantModelError(f"schedule.thresholds_percent: needs {len(self.models) - 1} values "
                                  f"(one fewer than models), got {len(t)}")
        if any(b <= a for a, b in zip(t, t[1:], strict=False)) or any(v <= 0.0 for v in t):
            raise PlantModelError("schedule.thresholds_percent: must be > 0 and strictly ascending")
        dt = {m.sample_time_s for m in self.models}
        if len(dt) != 1:
            raise PlantModelError(f"models: all need the same sample_time_s, got {sorted(dt)}")
        return self

    def to_statespace(self, discrete: bool = False) -> list[signal.StateSpace]:
        """One ``scipy.signal.StateSpace`` per model, in the order of ``models``
        (:meth:`LinearModelConfig.to_statespace`; each in deviations around its own operating point)."""
        return [m.to_statespace(discrete) for m in self.models]

    def to_control(self, discrete: bool = False) -> list[control.StateSpace]:
        """One python-control ``StateSpace`` per model, in the order of ``models``, named
        ``valve_<area>`` (:meth:`LinearModelConfig.to_control`; needs the ``control`` extra)."""
        return [m.to_control(discrete) for m in self.models]


def scheduled_model(thresholds_percent: Iterable[float], x_ref: float, x1_hat: float) -> int:
    """Index of the model that serves a sample: the number of thresholds [% stroke] that
    ``|x_ref - x1_hat|`` reaches (plain Python; the compiled loops inline the same rule)."""
    e = abs(x_ref - x1_hat)
    return sum(1 for t in thresholds_percent if e >= t)


def load_model_set(path: str | Path) -> ModelSet:
    """Read a model-set file, or a single-model file as a set of one.

    Raises:
        mptsc.errors.ConfigError: missing file, bad TOML or field (names file and field).
    """
    data = read_toml(path, what="model file")
    if "models" not in data:
        data = {"models": [data]}
    try:
        return validate(data, ModelSet)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def save_model_set(model_set: ModelSet, path: str | Path, header: str = "") -> None:
    """Write *model_set* as TOML; *header* lines become comments at the top."""
    note = ("Local linear models x1''' = -a2 x1'' - a1 x1' - a0 x1 + b0 u (deviation form), scheduled per\n"
            "sample by |x_ref - x1_hat| against schedule.thresholds_percent (model 0 below the first).\n"
            "Schema: plant_models.identification.model_set.ModelSet")
    write_toml(model_set.model_dump(mode="json"), path, header=f"{header}\n{note}" if header else note)
