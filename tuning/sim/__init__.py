"""The closed-loop simulation: the compiled loop (:mod:`.closed_loop`), its config sections
(:mod:`.config`), plants (:mod:`.plants`), scenarios (:mod:`.scenarios`), metrics and scoring
(:mod:`.metrics`), the PID baseline step (:mod:`.pid`), one candidate on one scenario
(:mod:`.sim_model`, used by the bench emulator) and trace files (:mod:`.npz`, and MF4 through
:mod:`.measurement_mf4`, the writer the bench journal uses too).

Published (loaded lazily): :class:`LoopSetup` (a config's constants of the compiled loop) and
:func:`candidate_tables` (one candidate's controller tables), :class:`SimModel`,
:class:`Perturbation` (a perturbed plant; the nominal one without arguments).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mptsc.lazy_names import lazy_names

#: published name -> "module" (the same name there) or "module:name"
_LAZY = {
    "LoopSetup": "tuning.sim.closed_loop",
    "candidate_tables": "tuning.sim.closed_loop",
    "SimModel": "tuning.sim.sim_model",
    "Perturbation": "tuning.sim.scenarios",
}

__all__ = [
    "LoopSetup",
    "Perturbation",
    "SimModel",
    "candidate_tables",
    # sub-modules
    "closed_loop", "config", "estimator", "measurement_mf4", "metrics", "npz", "pid", "plants", "scenarios",
    "sim_model",
]

if TYPE_CHECKING:  # pragma: no cover
    from tuning.sim.closed_loop import LoopSetup, candidate_tables
    from tuning.sim.scenarios import Perturbation
    from tuning.sim.sim_model import SimModel


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
