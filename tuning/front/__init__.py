"""Inspecting a run's results (``mptsc front ...``): the read-only run reader (:mod:`.run_reader`),
table / pick / compare (:mod:`.inspect`), plots, verification re-runs, the offline HTML report,
the float32 export check and the diagnosis of prediction and estimation (:mod:`.diagnose`).

Published (loaded lazily): :func:`open_run` / :class:`RunReader`; :func:`front_view`,
:func:`pick_index`, :func:`params_toml`, :func:`compare_runs`; :func:`plot_run` (writes the
figures of ``mptsc front plot``), the figures one by one (:func:`plot_objectives`,
:func:`plot_parallel_coordinates`, :func:`plot_step_responses`, :func:`plot_hypervolume`,
:func:`plot_comparison`: each returns a :class:`matplotlib.figure.Figure`, takes ``fig=`` and
writes a file only given ``path=``); :func:`unseen_steps`, :func:`knee_on_steps`, :func:`unseen_table`;
:func:`verify_run` (:func:`verify_candidate` with an evaluator of one's own,
:class:`ScenarioEvaluator`); :func:`report_from_run`; :func:`export_optuna`; :func:`export_mat` (the
archive as MATLAB .mat); :func:`check_export`;
:func:`diagnose_config` (:func:`diagnosis_lines` prints, :func:`diagnosis_figures` draws it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mptsc.lazy_names import lazy_names

#: published name -> "module" (the same name there) or "module:name"
_LAZY = {
    "RunReader": "tuning.front.run_reader",
    "open_run": "tuning.front.run_reader",
    "front_view": "tuning.front.inspect",
    "pick_index": "tuning.front.inspect",
    "params_toml": "tuning.front.inspect",
    "compare_runs": "tuning.front.inspect",
    "plot_run": "tuning.front.plots",
    "plot_comparison": "tuning.front.plots",
    "plot_hypervolume": "tuning.front.plots",
    "plot_objectives": "tuning.front.plots",
    "plot_parallel_coordinates": "tuning.front.plots",
    "plot_step_responses": "tuning.front.plots",
    "unseen_steps": "tuning.front.unseen",
    "knee_on_steps": "tuning.front.unseen",
    "unseen_table": "tuning.front.unseen",
    "ScenarioEvaluator": "tuning.front.verify",
    "Verification": "tuning.front.verify",
    "verify_candidate": "tuning.front.verify",
    "verify_run": "tuning.front.verify",
    "report_from_run": "tuning.front.report",
    "export_optuna": "tuning.front.optuna_export",
    "export_mat": "tuning.front.mat_export",
    "check_export": "tuning.front.export_check",
    "ExportCheck": "tuning.front.export_check",
    "Diagnosis": "tuning.front.diagnose",
    "diagnose_config": "tuning.front.diagnose_job",
    "diagnosis_lines": "tuning.front.diagnose:summary_lines",
    "diagnosis_figures": "tuning.front.diagnose_plots:write_figures",
}

__all__ = [
    "Diagnosis",
    "ExportCheck",
    "RunReader",
    "ScenarioEvaluator",
    "Verification",
    "check_export",
    "compare_runs",
    "diagnose_config",
    "diagnosis_figures",
    "diagnosis_lines",
    "export_mat",
    "export_optuna",
    "front_view",
    "knee_on_steps",
    "open_run",
    "params_toml",
    "pick_index",
    "plot_comparison",
    "plot_hypervolume",
    "plot_objectives",
    "plot_parallel_coordinates",
    "plot_run",
    "plot_step_responses",
    "report_from_run",
    "unseen_steps",
    "unseen_table",
    "verify_candidate",
    "verify_run",
    # sub-modules
    "diagnose", "diagnose_job", "diagnose_plots", "export_check", "inspect", "mat_export", "optuna_export", "plots",
    "report",
    "run_reader", "unseen", "verify",
]

if TYPE_CHECKING:  # pragma: no cover
    from tuning.front.diagnose import Diagnosis
    from tuning.front.diagnose import summary_lines as diagnosis_lines
    from tuning.front.diagnose_job import diagnose_config
    from tuning.front.diagnose_plots import write_figures as diagnosis_figures
    from tuning.front.export_check import ExportCheck, check_export
    from tuning.front.inspect import compare_runs, front_view, params_toml, pick_index
    from tuning.front.mat_export import export_mat
    from tuning.front.optuna_export import export_optuna
    from tuning.front.plots import (
        plot_comparison,
        plot_hypervolume,
        plot_objectives,
        plot_parallel_coordinates,
        plot_run,
        plot_step_responses,
    )
    from tuning.front.report import report_from_run
    from tuning.front.run_reader import RunReader, open_run
    from tuning.front.unseen import knee_on_steps, unseen_steps, unseen_table
    from tuning.front.verify import ScenarioEvaluator, Verification, verify_candidate, verify_run


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
