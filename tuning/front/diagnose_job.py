"""``mptsc diagnose CONFIG --params FILE``: one candidate of a config diagnosed on its scenarios
(:func:`tuning.front.diagnose.diagnose` does the work)."""

from __future__ import annotations

from pathlib import Path

from tuning.front.diagnose import Diagnosis, diagnose
from tuning.search.config import TuneConfig, load_config
from tuning.search.problem import TuningProblem, load_seed_params
from tuning.sim.config import Scenario

__all__ = ["diagnose_config"]


def diagnose_config(config: str | Path | TuneConfig, params_file: str | Path | None = None,
                    which: str = "all") -> tuple[dict[str, float], Diagnosis]:
    """The candidate of *params_file* (a parameter file with a ``[params]`` table; default: the
    centre of the decision bounds) of *config* (a file or a loaded config) diagnosed on its
    ``"train"``, ``"validation"`` or ``"all"`` scenarios; returns (decoded params, diagnosis)."""
    if which not in ("train", "validation", "all"):
        raise ValueError(f"which: expected 'train', 'validation' or 'all', got {which!r}")
    cfg = config if isinstance(config, TuneConfig) else load_config(config)
    problem = TuningProblem(cfg)
    x = load_seed_params(params_file, problem)[0] if params_file else 0.5 * (problem.xl + problem.xu)
    params = problem.decode(x)[0]
    scenarios: list[Scenario] = []
    if which in ("train", "all"):
        scenarios += list(cfg.scenarios.train)
    if which in ("validation", "all"):
        scenarios += list(cfg.scenarios.validation)
    return params, diagnose(cfg, params, scenarios)
