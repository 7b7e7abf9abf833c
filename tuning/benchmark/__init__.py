"""The timing harness of ``mptsc benchmark``: step times of the controller against OSQP MPC peers
(:mod:`.controller`, with the clocks of :mod:`.timing` and the peer of :mod:`.osqp_peer`), the
speed of a tuning job (:mod:`.tune_speed`) and what numba compiles on a first run
(:mod:`.compile_time`). Speed claims are measured here, against a baseline in the same process,
never by timed assertions in tests.

Published (loaded lazily, so importing the package compiles nothing and loads no osqp or ray):
:func:`controller_benchmark` (:class:`ControllerBenchmark`; :func:`peer_key` names a peer's
figures), :func:`startup_seconds`, :class:`OsqpMpc`, :class:`DaqpMpc` (``DAQP_HORIZONS``),
:func:`knee_compute` (:class:`KneeCompute`, ``benchmark knee``), :func:`record_closed_loop` and
:func:`tune_benchmark` (:class:`TuneBenchmark`); :func:`measure_compile` (:class:`CompileMeasurement`
of two :class:`RunMeasurement`, the commands of :func:`default_commands`, the ``TARGET_*`` figures).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mptsc.lazy_names import lazy_names

#: published name -> "module" (the same name there) or "module:name"
_LAZY = {
    "ControllerBenchmark": "tuning.benchmark.controller",
    "FIRST_CONTROLLER_CODE": "tuning.benchmark.controller",
    "PEER_CONSTRAINTS": "tuning.benchmark.controller",
    "PEER_FORMULATIONS": "tuning.benchmark.controller",
    "controller_benchmark": "tuning.benchmark.controller",
    "peer_key": "tuning.benchmark.controller",
    "startup_seconds": "tuning.benchmark.controller",
    "OsqpMpc": "tuning.benchmark.osqp_peer",
    "DaqpMpc": "tuning.benchmark.daqp_peer",
    "KneeCompute": "tuning.benchmark.knee_timing",
    "knee_compute": "tuning.benchmark.knee_timing",
    "DAQP_HORIZONS": "tuning.benchmark.controller",
    "record_closed_loop": "tuning.benchmark.timing",
    "TuneBenchmark": "tuning.benchmark.tune_speed",
    "tune_benchmark": "tuning.benchmark.tune_speed",
    # what numba compiles on a first run
    "CompileMeasurement": "tuning.benchmark.compile_time",
    "RunMeasurement": "tuning.benchmark.compile_time",
    "TARGET_COMPILE_SECONDS": "tuning.benchmark.compile_time",
    "TARGET_FIRST_RUN_SECONDS": "tuning.benchmark.compile_time",
    "TARGET_FIRST_SECOND_RATIO": "tuning.benchmark.compile_time",
    "default_commands": "tuning.benchmark.compile_time",
    "measure_compile": "tuning.benchmark.compile_time",
}

__all__ = [
    "DAQP_HORIZONS",
    "FIRST_CONTROLLER_CODE",
    "PEER_CONSTRAINTS",
    "PEER_FORMULATIONS",
    "TARGET_COMPILE_SECONDS",
    "TARGET_FIRST_RUN_SECONDS",
    "TARGET_FIRST_SECOND_RATIO",
    "CompileMeasurement",
    "ControllerBenchmark",
    "DaqpMpc",
    "KneeCompute",
    "OsqpMpc",
    "RunMeasurement",
    "TuneBenchmark",
    "controller_benchmark",
    "default_commands",
    "knee_compute",
    "measure_compile",
    "peer_key",
    "record_closed_loop",
    "startup_seconds",
    "tune_benchmark",
    # sub-modules
    "compile_time", "controller", "daqp_peer", "knee_timing", "osqp_peer", "timing", "tune_speed",
]

if TYPE_CHECKING:  # pragma: no cover
    from tuning.benchmark.compile_time import (
        TARGET_COMPILE_SECONDS,
        TARGET_FIRST_RUN_SECONDS,
        TARGET_FIRST_SECOND_RATIO,
        CompileMeasurement,
        RunMeasurement,
        default_commands,
        measure_compile,
    )
    from tuning.benchmark.controller import (
        DAQP_HORIZONS,
        FIRST_CONTROLLER_CODE,
        PEER_CONSTRAINTS,
        PEER_FORMULATIONS,
        ControllerBenchmark,
        controller_benchmark,
        peer_key,
        startup_seconds,
    )
    from tuning.benchmark.daqp_peer import DaqpMpc
    from tuning.benchmark.knee_timing import KneeCompute, knee_compute
    from tuning.benchmark.osqp_peer import OsqpMpc
    from tuning.benchmark.timing import record_closed_loop
    from tuning.benchmark.tune_speed import TuneBenchmark, tune_benchmark


__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)
