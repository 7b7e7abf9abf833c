"""The bench side: the protocol state machine (:mod:`.endpoint`), the emulated valve bench
(:mod:`.emulator`, :mod:`.linear_engine`), ``mptsc bench serve``
(:mod:`.serve`), the C bench's compiled-in configuration (:mod:`.firmware_config`) and the
exported controller on Cortex-M targets under QEMU (:mod:`.target_replay`, :mod:`.target_run`,
:mod:`.cycle_model`).

Published (loaded lazily): :class:`BenchEndpoint`, :func:`make_engine` (the emulated bench of a
tuning config), :func:`open_endpoint`, :func:`serve_endpoint` (``serve``: answer on the bus until
stopped) and :func:`next_boot_counter`; :func:`load_bench_config` and
:func:`write_bench_c_config` (``mptsc export --format bench-c``); :func:`write_a2l` (``mptsc export
--format a2l``, the A2L of a C bench build's XCP slave); :func:`replay_case`,
:func:`step_states`, :data:`DEFAULT_PARAMS` and :func:`measure_target` (``mptsc benchmark
firmware``: the exported controller on a Cortex-M core).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mptsc.lazy_names import lazy_names

#: published name -> "module" (the same name there) or "module:name"
_LAZY = {
    "BenchEndpoint": "hil.bench.endpoint",
    "make_engine": "hil.bench.emulator",
    "open_endpoint": "hil.bench.serve",
    "serve_endpoint": "hil.bench.serve:serve",
    "next_boot_counter": "hil.bench.serve",
    "load_bench_config": "hil.bench.firmware_config",
    "write_bench_c_config": "hil.bench.firmware_config",
    "DEFAULT_PARAMS": "hil.bench.target_replay",
    "replay_case": "hil.bench.target_replay",
    "step_states": "hil.bench.target_replay",
    "measure_target": "hil.bench.target_bench",
    "write_a2l": "hil.bench.a2l_export",
}

__all__ = [
    "DEFAULT_PARAMS",
    "BenchEndpoint",
    "load_bench_config",
    "make_engine",
    "measure_target",
    "next_boot_counter",
    "open_endpoint",
    "replay_case",
    "serve_endpoint",
    "step_states",
    "write_a2l",
    "write_bench_c_config",
    # sub-modules
    "a2l_export", "cycle_model", "emulator", "endpoint", "engine", "firmware_config", "linear_engine", "serve",
    "target_bench", "target_replay", "target_run",
]

if TYPE_CHECKING:  # pragma: no cover
    from hil.bench.a2l_export import write_a2l
    from hil.bench.emulator import make_engine
    from hil.bench.endpoint import BenchEndpoint
    from hil.bench.firmware_config import load_bench_config, write_bench_c_config
    from hil.bench.serve import next_boot_counter, open_endpoint
    from hil.bench.serve import serve as serve_endpoint
    from hil.bench.target_bench import measure_target
    from hil.bench.target_replay import DEFAULT_PARAMS, replay_case, step_states


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
