"""Plants with one step interface and their identification.

* :mod:`plant_models.linear_benchmark` - the paper's linear benchmark plant.
* :mod:`plant_models.valve` (+ ``valve_config``, ``valve_params``, ``valve_reference``) - the
  simulated proportional valve, its validated parameter file and a plain NumPy reference;
  :mod:`plant_models.valve_lanes` steps many valves at once (vectorised across them).
* :mod:`plant_models.reference_pid`, :mod:`plant_models.plausibility` - the valve's native
  closed loop and its plausibility figures.
* :mod:`plant_models.identification` - identified linear models: model files, recording, fitting.
* :mod:`plant_models.errors` - the package's exceptions.

Published (loaded lazily, so importing the package compiles no kernel):
:func:`benchmark_plant` and :func:`euler_step_matrices` (the paper's plant, continuous and Euler-
discretised), :func:`valve_param_vector` (a valve config as the kernels' parameter vector, indexed
by the ``P_*`` constants such as :data:`P_SUBSTEPS`), :func:`valve_rhs_numpy` (the valve's NumPy
right-hand side over its :data:`N_ODE` ODE states) and :class:`PlantModelError`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mptsc.lazy_names import lazy_names

#: published name -> "module" (the same name there) or "module:name"
_LAZY = {
    "benchmark_plant": "plant_models.linear_benchmark",
    "euler_step_matrices": "plant_models.linear_benchmark",
    "valve_param_vector": "plant_models.valve_params",
    "N_ODE": "plant_models.valve_params",
    "P_SUBSTEPS": "plant_models.valve_params",
    "valve_rhs_numpy": "plant_models.valve_reference",
    "PlantModelError": "plant_models.errors",
}

__all__ = [
    "N_ODE",
    "P_SUBSTEPS",
    "PlantModelError",
    "benchmark_plant",
    "euler_step_matrices",
    "valve_param_vector",
    "valve_rhs_numpy",
    # sub-packages and modules
    "errors", "identification", "linear_benchmark", "plausibility", "reference_pid", "valve", "valve_config",
    "valve_lanes", "valve_params", "valve_reference",
]

if TYPE_CHECKING:  # pragma: no cover
    from plant_models.errors import PlantModelError
    from plant_models.linear_benchmark import benchmark_plant, euler_step_matrices
    from plant_models.valve_params import N_ODE, P_SUBSTEPS, valve_param_vector
    from plant_models.valve_reference import valve_rhs_numpy


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
