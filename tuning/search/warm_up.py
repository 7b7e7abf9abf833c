"""Compile the simulation once in the driver, before the workers start, and say so while it runs.

numba compiles the closed loop (observer, controller, plant, metrics) the first time a process
runs it and keeps the machine code in its on-disk cache. Without this step every ray worker of a
first run compiles the same functions at the same time (two workers on two cores: twice the
work, and the run sits silent for a minute). :func:`warm_up` evaluates one candidate (the middle
of the search box) on the config's scenarios cut to a few samples, through the same
:class:`tuning.search.evaluator.SimulationEvaluator` the workers build, so the workers find every
function in the cache (same argument types: the types depend on the config, not on the
candidate or the scenario length). With a warm cache it only loads the cached code (about a
second). A compile that takes longer than ``notice_s`` is announced on the ``mptsc`` log
(``compiling the simulation ...``) and its time reported when done.
"""

from __future__ import annotations

import logging
import threading
import time

from tuning.search.config import TuneConfig
from tuning.search.evaluator import Candidate, SimulationEvaluator
from tuning.search.problem import TuningProblem

__all__ = ["WARM_UP_SAMPLES", "warm_up"]

log = logging.getLogger("mptsc.tuning.search.warm_up")

#: samples of each scenario the warm-up runs (the compiled code does not depend on the length)
WARM_UP_SAMPLES = 4


def warm_up(cfg: TuneConfig, notice_s: float = 2.0) -> float:
    """Run the simulation of *cfg* once on a tiny problem so that numba compiles (or loads) every
    kernel a worker needs; returns the seconds it took. A warm-up longer than *notice_s* [s] is
    announced on the log while it runs and reported when it ends."""
    problem = TuningProblem(cfg)
    middle = problem.decode(((problem.xl + problem.xu) / 2.0)[None, :])[0]
    dt = cfg.plant.sample_time_s
    scenarios = [sc.model_copy(update={"duration_s": WARM_UP_SAMPLES * dt}) for sc in cfg.scenarios.train]
    done = threading.Event()
    t0 = time.perf_counter()

    def announce() -> None:
        if not done.wait(notice_s):
            log.info("compiling the simulation with numba (first run after an install or a kernel edit; "
                     "the workers then load it from the cache) ...")

    notice = threading.Thread(target=announce, name="mptsc-warm-up-notice", daemon=True)
    notice.start()
    try:
        evaluator = SimulationEvaluator(cfg)
        evaluator.evaluate([Candidate("warm-up", {k: float(v) for k, v in middle.items()})], scenarios)
    finally:
        done.set()
        notice.join()
    seconds = time.perf_counter() - t0
    if seconds > notice_s:
        log.info("compiled the simulation in %.0f s", seconds)
    return seconds

