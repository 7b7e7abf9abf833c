"""mptsc: model predictive trajectory set control (Makarow et al., IEEE CCTA 2017).

The controller predicts, with a linear model, one trajectory per value of a sparse input set
(input held constant over the horizon), scores each with a quadratic cost and applies the
cheapest. Public names are loaded lazily, so ``import mptsc`` (and the CLI's start-up) stays
cheap and pulls in none of ``tuning``, ``hil``, ``plant_models``, ``ray`` or ``can``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mptsc.lazy_names import lazy_names

__version__ = "0.1.0"

_LAZY = {
    "TrajectorySetController": "mptsc.controller",
    "ControllerTables": "mptsc.kernel",
    "equidistant_inputs": "mptsc.inputs",
    "prediction_matrices": "mptsc.prediction",
    "InputRateModel": "mptsc.input_rate",
    "input_rate_form": "mptsc.input_rate",
    "LuenbergerObserver": "mptsc.observer",
    "LqrController": "mptsc.lqr",
    "lqr_gain": "mptsc.lqr",
    "fit_percent": "mptsc.fit",
}

# the names of _LAZY, sorted; a literal so that static tools see the TYPE_CHECKING imports as exported
__all__ = [
    "ControllerTables",
    "InputRateModel",
    "LqrController",
    "LuenbergerObserver",
    "TrajectorySetController",
    "equidistant_inputs",
    "fit_percent",
    "input_rate_form",
    "lqr_gain",
    "prediction_matrices",
]

if TYPE_CHECKING:  # pragma: no cover
    from mptsc.controller import TrajectorySetController
    from mptsc.fit import fit_percent
    from mptsc.input_rate import InputRateModel, input_rate_form
    from mptsc.inputs import equidistant_inputs
    from mptsc.kernel import ControllerTables
    from mptsc.lqr import LqrController, lqr_gain
    from mptsc.observer import LuenbergerObserver
    from mptsc.prediction import prediction_matrices


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
