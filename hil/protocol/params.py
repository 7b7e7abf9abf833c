"""Controller parameter set sent to a bench, with float32 rounding and digest."""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mptsc.parameters import MPTSC_PARAMETERS

_PACK = struct.Struct("<5fI")


def _f32(value: float) -> float:
    return float(np.float32(value))


@dataclass(frozen=True)
class BenchParams:
    """One experiment's controller parameters (as carried by PARAM_* frames).

    Attributes:
        q11: state-error weight on x1 (>= 0, dimensionless).
        q22: state-error weight on x2 (>= 0, dimensionless).
        zeta: factor on points whose x1 crossed x_ref (>= 0).
        lam: decay lambda (> 0); DBC signal ``lambda``.
        t_p: prediction horizon in s (> 0, <= 10).
        scenario_id: which reference trajectory the bench runs (uint32).
    """

    q11: float
    q22: float
    zeta: float
    lam: float
    t_p: float
    scenario_id: int

    @classmethod
    def from_params(cls, params: Mapping[str, float], scenario_id: int) -> BenchParams:
        """From a parameter dict keyed by :data:`mptsc.parameters.MPTSC_PARAMETERS`.

        Raises:
            ValueError: a parameter is missing or not a finite number (named).
        """
        missing = [n for n in MPTSC_PARAMETERS if n not in params]
        if missing:
            raise ValueError(f"params.{missing[0]}: missing")
        q11, q22, zeta, lam, t_p = (float(params[n]) for n in MPTSC_PARAMETERS)
        return cls(q11, q22, zeta, lam, t_p, scenario_id=int(scenario_id))

    def as_params(self) -> dict[str, float]:
        """The parameters as a dict keyed by :data:`mptsc.parameters.MPTSC_PARAMETERS`."""
        return dict(zip(MPTSC_PARAMETERS, self.values()[:5], strict=True))

    def __post_init__(self) -> None:
        for name in ("q11", "q22", "zeta", "lam", "t_p"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"{name}: must be a finite number, got {v!r}")
        if not isinstance(self.scenario_id, int) or not 0 <= self.scenario_id <= 0xFFFFFFFF:
            raise ValueError(f"scenario_id: must be a uint32, got {self.scenario_id!r}")

    def as_float32(self) -> BenchParams:
        """Copy rounded to float32, i.e. exactly what the bench receives."""
        return BenchParams(
            _f32(self.q11), _f32(self.q22), _f32(self.zeta), _f32(self.lam), _f32(self.t_p),
            self.scenario_id,
        )

    def values(self) -> tuple[float, float, float, float, float, int]:
        """Values in PARAM_ACK.param_index order (q11, q22, zeta, lambda, t_p, scenario)."""
        return (self.q11, self.q22, self.zeta, self.lam, self.t_p, self.scenario_id)

    def digest(self) -> int:
        """16-bit digest carried by START: ``crc32(<5fI packed float32 set) & 0xFFFF``."""
        return zlib.crc32(_PACK.pack(*self.values())) & 0xFFFF
