"""Plants with one step interface and their identification.

* :mod:`plant_models.linear_benchmark` - the paper's linear benchmark plant.
* :mod:`plant_models.valve` (+ ``valve_config``, ``valve_params``, ``valve_reference``) - the
  simulated proportional valve, its validated parameter file and a plain NumPy reference;
  :mod:`plant_models.valve_lanes` steps many valves at once (vectorised across them).
* :mod:`plant_models.reference_pid`, :mod:`plant_models.plausibility` - the valve's native
  closed loop and its plausibility figures.
* :mod:`plant_models.identification` - identified linear models: model files, recording, fitting.
* :mod:`plant_models.errors` - the package's exceptions.
"""

__all__ = [
    "errors", "identification", "linear_benchmark", "plausibility", "reference_pid", "valve", "valve_config",
    "valve_lanes", "valve_params", "valve_reference",
]
