"""Identified linear valve models: the model file (schema, read, write) and its simulation.

Model (Makarow et al., CCTA 2017, eq. (7) without the virtual integrator)::

    x1''' = -a2 x1'' - a1 x1' - a0 x1 + b0 u        (x1 in % stroke, u in %, t in s)

in *deviation* form around the operating point at which the identification trace started at
rest (``x1 - x1_op`` driven by ``u - u_op``). Reading a model file needs nothing of the fitter
(:mod:`plant_models.identification.fitting`).

As a linear system (:meth:`LinearModelConfig.to_statespace`: ``scipy.signal.StateSpace``;
:meth:`LinearModelConfig.to_control`: python-control's ``StateSpace``, the ``control`` extra):
state [x1, x1', x1''] (:data:`STATE_NAMES`, companion form), input ``u - u_op`` [%], output
``x1 - x1_op`` [% stroke], ``C = [1, 0, 0]``, ``D = 0``; continuous (t in s) or discretised by
zero-order hold at ``sample_time_s``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import ConfigDict, Field, model_validator
from scipy import signal

from mptsc.config_io import StrictModel, load_toml, write_toml
from mptsc.discretize import zoh
from plant_models.errors import PlantModelError

if TYPE_CHECKING:
    import control

__all__ = ["INPUT_NAME", "OUTPUT_NAME", "STATE_NAMES", "LinearModelConfig", "load_linear_model", "save_linear_model",
           "simulate_linear_model"]

#: signal names of the model as a linear system (deviations from the operating point)
STATE_NAMES = ("x1", "x1_dot", "x1_ddot")
INPUT_NAME = "u"
OUTPUT_NAME = "x1"


class LinearModelConfig(StrictModel):
    """Identified linear model ``x1''' = -a2 x1'' - a1 x1' - a0 x1 + b0 u`` (deviation form).

    Units: a2 [1/s], a1 [1/s^2], a0 [1/s^3], b0 [1/s^3] (x1 and u both in %).
    Steady state: ``x1 - x1_op = b0/a0 (u - u_op)``.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, validate_default=True)

    a2: float = Field(gt=0.0)
    a1: float = Field(gt=0.0)
    a0: float = Field(gt=0.0)
    b0: float
    sample_time_s: float = Field(gt=0.0, description="sample time of the identification data [s]")
    area: str = Field(min_length=1, description="operating area the model is valid for")
    operating_point_percent: float = Field(description="x1 at which the trace started at rest [%]")
    u_operating_point_percent: float = Field(description="u holding the operating point [%]")
    x1_range_percent: tuple[float, float] = Field(description="x1 range covered by the data [%]")
    nrmse_percent: float = Field(ge=0.0, description="NRMSE of the simulated output on held-out data [%]")
    nrmse_estimation_percent: float = Field(ge=0.0, description="NRMSE on the estimation data [%]")
    provenance: str = Field(default="", description="where the data and the fit came from")

    @model_validator(mode="after")
    def _stable(self) -> LinearModelConfig:
        if self.b0 == 0.0:
            raise PlantModelError("b0 must be non-zero")
        if not self.a2 * self.a1 > self.a0:
            raise PlantModelError("model is not asymptotically stable (needs a2 * a1 > a0)")
        if self.x1_range_percent[0] > self.x1_range_percent[1]:
            raise PlantModelError("x1_range_percent must be (low, high)")
        return self

    def continuous_state_space(self) -> tuple[np.ndarray, np.ndarray]:
        """Companion form with state [x1, x1', x1'']: A float64 ``(3, 3)``, B float64 ``(3, 1)``."""
        return _companion(self.a2, self.a1, self.a0, self.b0)

    def discrete_state_space(self, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Exact ZOH discretisation at ``dt`` [s] (default ``sample_time_s``): Phi ``(3, 3)``, Gamma ``(3, 1)``."""
        h = self.sample_time_s if dt is None else dt
        if not (math.isfinite(h) and h > 0.0):
            raise PlantModelError(f"dt must be finite and > 0, got {dt!r}")
        a, b = self.continuous_state_space()
        return _zoh(a, b, h)

    def output_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """The output x1 of the state: C float64 ``(1, 3)`` = [1, 0, 0], D float64 ``(1, 1)`` = 0."""
        return np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 1))

    def to_statespace(self, discrete: bool = False) -> signal.StateSpace:
        """The model as a ``scipy.signal.StateSpace`` (module doc: state, input, output).

        ``discrete=False``: ``dx/dt = A x + B u`` (t in s); ``discrete=True``: the exact ZOH
        discretisation at ``sample_time_s`` (``x[k+1] = Phi x[k] + Gamma u[k]``, ``dt`` set), the
        same system :func:`simulate_linear_model` runs (its ``y[k]`` is this system's ``y[k+1]``
        from rest)."""
        a, b = self.discrete_state_space() if discrete else self.continuous_state_space()
        c, d = self.output_matrices()
        if discrete:
            return signal.StateSpace(a, b, c, d, dt=self.sample_time_s)
        return signal.StateSpace(a, b, c, d)

    def to_control(self, discrete: bool = False) -> control.StateSpace:
        """The model as a python-control ``StateSpace`` with named signals (input ``u``, output
        ``x1``, states :data:`STATE_NAMES`; system name ``valve_<area>``), continuous or, with
        ``discrete=True``, ZOH-discretised at ``sample_time_s`` (see :meth:`to_statespace`).

        Raises:
            ImportError: python-control is not installed (the ``control`` extra).
        """
        try:
            import control  # optional heavy dependency: only this conversion needs it
        except ImportError:
            raise ImportError("to_control needs python-control: pip install 'mptsc[control]'") from None
        a, b = self.discrete_state_space() if discrete else self.continuous_state_space()
        c, d = self.output_matrices()
        extra: dict[str, Any] = {"dt": self.sample_time_s} if discrete else {}
        return control.ss(a, b, c, d, inputs=[INPUT_NAME], outputs=[OUTPUT_NAME], states=list(STATE_NAMES),
                          name=f"valve_{self.area}", **extra)

    def poles(self) -> np.ndarray:
        """Continuous poles [1/s], complex ``(3,)``."""
        return np.roots([1.0, self.a2, self.a1, self.a0])

    @property
    def dc_gain(self) -> float:
        """b0 / a0 [% stroke per % u]."""
        return self.b0 / self.a0


def _companion(a2: float, a1: float, a0: float, b0: float) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-a0, -a1, -a2]])
    b = np.array([[0.0], [0.0], [b0]])
    return a, b


def _zoh(a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    phi, gamma = zoh(a, b[:, 0], h)
    return phi, gamma[:, None]


def load_linear_model(path: str | Path) -> LinearModelConfig:
    """Read and validate an identified model TOML (e.g. ``configs/valve_model_small.toml``).

    Raises:
        mptsc.errors.ConfigError: missing file, bad TOML or field (names the file and field).
    """
    return load_toml(path, LinearModelConfig, what="model file")


def save_linear_model(model: LinearModelConfig, path: str | Path, header: str = "") -> None:
    """Write ``model`` as TOML; ``header`` lines become comments at the top."""
    note = ("x1''' = -a2 x1'' - a1 x1' - a0 x1 + b0 u   (deviation form around the operating point;\n"
            "x1, u in %, t in s; a2 [1/s], a1 [1/s^2], a0 [1/s^3], b0 [1/s^3]).\n"
            "Schema: plant_models.identification.model_file.LinearModelConfig")
    write_toml(model.model_dump(mode="json"), path, header=f"{header}\n{note}" if header else note)


def simulate_linear_model(a2: float, a1: float, a0: float, b0: float, dt: float, u: np.ndarray) -> np.ndarray:
    """Output of the ZOH-discretised model from rest, same convention as a trace.

    ``y[k] = x1((k+1) dt)`` after ``u[0..k]`` were applied (each held for ``dt``).

    Parameters
    ----------
    a2, a1, a0, b0: model coefficients [1/s, 1/s^2, 1/s^3, 1/s^3].
    dt: sample time [s].
    u: input deviations [%], shape ``(n,)``.

    Returns
    -------
    numpy.ndarray
        float64 ``(n,)`` position deviations [%].
    """
    # time-scaled companion form (tau = t/dt) keeps expm well conditioned
    num, den = _discrete_tf(a2 * dt, a1 * dt**2, a0 * dt**3, b0 * dt**3)
    return signal.lfilter(num, den, np.asarray(u, dtype=float))


def _discrete_tf(s2: float, s1: float, s0: float, sb: float) -> tuple[np.ndarray, np.ndarray]:
    a, b = _companion(s2, s1, s0, sb)
    phi, gam = _zoh(a, b, 1.0)
    num, den = signal.ss2tf(phi, gam, np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 1)))
    # strictly proper: num[0, 0] == 0; dropping it advances the output by one sample
    return num[0, 1:], den
