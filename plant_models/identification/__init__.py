"""Identification of linear valve models: model files, recording experiments, fitting, model sets.

Published (loaded lazily: reading a model file loads no fitter): model files
(:class:`LinearModelConfig`, :func:`load_linear_model`, :func:`save_linear_model`,
:func:`simulate_linear_model`), recording (:data:`AREAS`, :class:`AreaSpec`,
:func:`record_identification_trace`, :func:`load_trace`; :func:`read_recording` reads npz, CSV,
MF4 and MATLAB .mat recordings onto one raster as a :class:`Recording`, :func:`parse_signals`
the channel names of ``--signals``), fitting (:func:`identify_from_trace`,
:func:`nrmse_percent`), model sets scheduled by the remaining step (:class:`ModelSet`,
:class:`ScheduleConfig`, :func:`load_model_set`, :func:`save_model_set`,
:func:`identify_model_set`, :func:`identify_static_map`), :func:`save_model_mat` (a model or a
set as MATLAB .mat) and :func:`generate_default_models`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mptsc.lazy_names import lazy_names

#: published name -> "module" (the same name there) or "module:name"
_LAZY = {
    "generate_default_models": "plant_models.identification.defaults",
    "identify_from_trace": "plant_models.identification.fitting",
    "nrmse_percent": "plant_models.identification.fitting",
    "LinearModelConfig": "plant_models.identification.model_file",
    "load_linear_model": "plant_models.identification.model_file",
    "save_linear_model": "plant_models.identification.model_file",
    "simulate_linear_model": "plant_models.identification.model_file",
    "AREAS": "plant_models.identification.recording",
    "AreaSpec": "plant_models.identification.recording",
    "load_trace": "plant_models.identification.recording",
    "record_identification_trace": "plant_models.identification.recording",
    "read_recording": "plant_models.identification.recording",
    "Recording": "plant_models.identification.trace_channels",
    "parse_signals": "plant_models.identification.trace_channels",
    "ModelSet": "plant_models.identification.model_set",
    "save_model_mat": "plant_models.identification.model_mat",
    "ScheduleConfig": "plant_models.identification.model_set",
    "load_model_set": "plant_models.identification.model_set",
    "save_model_set": "plant_models.identification.model_set",
    "identify_model_set": "plant_models.identification.multi_area",
    "identify_static_map": "plant_models.identification.multi_area",
}

__all__ = [
    "AREAS",
    "AreaSpec",
    "LinearModelConfig",
    "ModelSet",
    "Recording",
    "ScheduleConfig",
    "generate_default_models",
    "identify_from_trace",
    "identify_model_set",
    "identify_static_map",
    "load_linear_model",
    "load_model_set",
    "load_trace",
    "nrmse_percent",
    "parse_signals",
    "read_recording",
    "record_identification_trace",
    "save_linear_model",
    "save_model_mat",
    "save_model_set",
    "simulate_linear_model",
]

if TYPE_CHECKING:  # pragma: no cover
    from plant_models.identification.defaults import generate_default_models
    from plant_models.identification.fitting import identify_from_trace, nrmse_percent
    from plant_models.identification.model_file import (
        LinearModelConfig,
        load_linear_model,
        save_linear_model,
        simulate_linear_model,
    )
    from plant_models.identification.model_mat import save_model_mat
    from plant_models.identification.model_set import ModelSet, ScheduleConfig, load_model_set, save_model_set
    from plant_models.identification.multi_area import identify_model_set, identify_static_map
    from plant_models.identification.recording import (
        AREAS,
        AreaSpec,
        load_trace,
        read_recording,
        record_identification_trace,
    )
    from plant_models.identification.trace_channels import Recording, parse_signals


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
