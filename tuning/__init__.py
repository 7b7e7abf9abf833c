"""Tuning and evaluation of the controllers, one sub-package per job.

* :mod:`tuning.sim` - the closed-loop simulation (compiled loop, plants, scenarios, metrics, the
  PID baseline loop, :class:`tuning.sim.sim_model.SimModel`), shared with :mod:`hil`.
* :mod:`tuning.search` - the NSGA-II search: config schema, problem, driver, evaluators, archive
  (store), resume by replay, parallel (ray), run directory.
* :mod:`tuning.front` - inspecting results: run reader, selection, plots, verify, the HTML report,
  the float32 export check.
* :mod:`tuning.paper` - the paper's linear benchmark study.
* :mod:`tuning.benchmark` - the timing harness of ``mptsc benchmark`` (controller step times, the
  OSQP MPC peer, tuning speed).
* Root modules used by all of them: :mod:`tuning.errors`, :mod:`tuning.pareto` (front maths,
  knee), :mod:`tuning.params_file` (the parameter file), :mod:`tuning.figure` (figures without
  pyplot's global state: what every plotting function draws on).

The Python API (loaded lazily, so ``import tuning`` stays light): :func:`tune` (what
``mptsc tune`` runs; returns a :class:`TuneResult`), :class:`Callback` (called after each chunk
and generation, may stop the run), :func:`open_run` (the read-only run reader),
:func:`simulate` (what ``mptsc simulate`` runs; returns a :class:`SimulationResult`),
:func:`run_paper` (``mptsc paper``; :func:`paper_figures`, :func:`paper_params_toml` write its
figures and parameter file), :func:`read_params_file` (a parameter file of ``mptsc front pick``)
and the exceptions of :mod:`tuning.errors`. Each sub-package publishes its own names the same way
(``from tuning.search import load_config``).
"""

from __future__ import annotations

from mptsc.lazy_names import lazy_names

#: published name -> "module" (the same name there) or "module:name"
_LAZY = {
    "tune": "tuning.search.api",
    "TuneResult": "tuning.search.api",
    "Callback": "tuning.search.callback",
    "open_run": "tuning.front.run_reader",
    "RunReader": "tuning.front.run_reader",
    "simulate": "tuning.search.simulate",
    "SimulationResult": "tuning.search.simulate",
    "run_paper": "tuning.paper.study",
    "PaperStudy": "tuning.paper.study",
    "paper_params_toml": "tuning.paper.study:params_toml",
    "paper_figures": "tuning.paper.figures:make_figures",
    "read_params_file": "tuning.params_file",
    "TuningError": "tuning.errors",
    "InfrastructureError": "tuning.errors",
    "RunDirError": "tuning.errors",
    "ReplayMismatch": "tuning.errors",
}

# the names of _LAZY, then the sub-packages and root modules; a literal (tests/test_layers.py reads it)
__all__ = [
    "Callback",
    "InfrastructureError",
    "PaperStudy",
    "ReplayMismatch",
    "RunDirError",
    "RunReader",
    "SimulationResult",
    "TuneResult",
    "TuningError",
    "open_run",
    "paper_figures",
    "paper_params_toml",
    "read_params_file",
    "run_paper",
    "simulate",
    "tune",
    # sub-packages and root modules
    "benchmark", "errors", "figure", "front", "paper", "params_file", "pareto", "search", "sim",
]


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
