"""The valve's static map: the input that holds each position at rest (spring preload, solenoid
force curve, flow forces at one pressure), identified from a recording, for Hammerstein-style
feed-forward (``[controller] static_map_feedforward``).

A recording is any trace (``t``, ``u``, ``x1``) that rests at several positions: windows of
``window`` samples whose x1 stays within ``tol_percent`` (peak to peak) count as rest; their
mean (x1, u) pairs are averaged in bins around the grid positions (bin edges at the midpoints):
:func:`plant_models.identification.fitting.static_map_from_trace`.
:func:`plant_models.identification.recording.record_static_map_trace` makes such a recording on
the simulated valve (a staircase of set points under the reference PI loop). This module is
the schema only (reading a model file loads no fitter).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field, model_validator

from mptsc.config_io import StrictModel
from plant_models.errors import PlantModelError

__all__ = ["StaticMapConfig"]


class StaticMapConfig(StrictModel):
    """Holding input u [%] at rest at each position x [% stroke] (piecewise linear between,
    held constant beyond the ends)."""

    x_percent: list[float] = Field(min_length=2)
    u_percent: list[float] = Field(min_length=2)
    #: supply pressure of the recording [bar] (the map holds there; unset: unknown)
    pressure_bar: float | None = None
    provenance: str = ""

    @model_validator(mode="after")
    def _grid(self) -> StaticMapConfig:
        if len(self.x_percent) != len(self.u_percent):
            raise PlantModelError("static_map: x_percent and u_percent need the same length")
        if any(b <= a for a, b in zip(self.x_percent, self.x_percent[1:], strict=False)):
            raise PlantModelError("static_map.x_percent: must be strictly ascending")
        return self

    def holding_input(self, x: float | np.ndarray) -> float | np.ndarray:
        """u [%] that holds position(s) *x* [% stroke] (np.interp of the table)."""
        return np.interp(x, self.x_percent, self.u_percent)
