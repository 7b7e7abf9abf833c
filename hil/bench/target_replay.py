"""What a Cortex-M replay image runs and is checked against: a closed loop's recorded samples
through the exported float32 controller.

The shipped controller as ``mptsc export --format c-header`` hands it to a target (the shared C
unit, float32 loop and step, every table and loop constant built on the host in float64 and
rounded once to float32, so no ``pow``/``log2``/``expm`` of the target's libm is involved) is
driven on the target with what the float64 Python loop measured on the simulated valve (y,
reference) and with the loop state of the host's float32 reference at every sample
(:class:`mptsc.c_mirror.LoopMirror` in :data:`mptsc.c_mirror.EXPORT` precision, chained over
each scenario from its start). The image restores that state before each sample, so any sample
can be timed or profiled on its own, and reports the chosen candidate, model, input and next
estimate; the host holds them to the mirror's bit for bit (:func:`compare`).

Units: positions, u, y, ref in %, v in %/s.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mptsc import c_mirror
from mptsc.export import ScheduledTables, c_header
from mptsc.loop import LoopConstants
from tuning.front.export_check import export_support
from tuning.search.config import TuneConfig, load_config
from tuning.search.evaluator import Candidate, SimulationEvaluator
from tuning.sim.closed_loop import BatchResult, LoopSetup, candidate_tables, loop_constants
from tuning.sim.config import Scenario
from tuning.sim.loop_state import LoopRecord
from tuning.sim.scenarios import ScenarioArrays

__all__ = ["DEFAULT_PARAMS", "ReplayCase", "compare", "replay_case", "step_states", "write_sources"]

#: the shipped default candidate the export and firmware tests use (q11, q22, ζ, λ, t_p [s])
DEFAULT_PARAMS = {"q11": 3.0, "q22": 1e-5, "zeta": 20.0, "lambda": 0.8, "t_p": 0.002}
#: the prefix of the exported header's entry points in the image (hil/firmware/cortex_m/controller.c)
PREFIX = "ctl"
F32 = np.float32


@dataclass(frozen=True)
class ReplayCase:
    """One controller and the samples the image replays.

    Attributes:
        name: what the case is (the config's name).
        tables: every local model's tables with the schedule; const: the loop constants.
        rows: (n, po + 4) float32: the state before sample k (xhat (po,), u, v_prev), then y, ref.
        index, model: (n,) int: the mirror's candidate and local model at sample k.
        after: (n, po + 1) float32: the mirror's state after sample k (u, then xhat (po,)).
        z, x_f: (n, pc) float64: the controller state and target the float64 loop's step saw at
            sample k (the host step benchmark's states).
        n_inputs: candidates per step.
    """

    name: str
    tables: ScheduledTables
    const: LoopConstants
    rows: np.ndarray
    index: np.ndarray
    model: np.ndarray
    after: np.ndarray
    z: np.ndarray
    x_f: np.ndarray

    @property
    def n_inputs(self) -> int:
        return int(self.tables.models[0].inputs.shape[0])

    @property
    def po(self) -> int:
        return int(self.const.obs_phi.shape[0])


def _mirror_rows(mirror: c_mirror.LoopMirror, starts: list[tuple[float, float, float, np.ndarray]]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The mirror chained over each (start, u0, ref, y (n,)) run: rows, index, model, after."""
    rows, index, model, after = [], [], [], []
    for start, u0, ref, y in starts:
        mirror.begin(float(F32(start)), float(F32(u0)))
        r = float(F32(ref))
        for value in y.astype(F32):
            rows.append([*mirror.xhat, mirror.u, mirror.v_prev, value, F32(r)])
            mirror.step(float(value), r)
            index.append(mirror.index)
            model.append(mirror.model)
            after.append([mirror.u, *mirror.xhat])
    return (np.array(rows, dtype=F32), np.array(index, dtype=np.int64), np.array(model, dtype=np.int64),
            np.array(after, dtype=F32))


def _simulate(config: str | Path | TuneConfig, params: dict[str, float] | None, n_scenarios: int
              ) -> tuple[TuneConfig, LoopSetup, list[Scenario], BatchResult, ScenarioArrays, LoopRecord]:
    """The float64 Python loop with *params* on the first *n_scenarios* validation scenarios
    (training ones if none) of *config*, recording what the controller saw: (config, set-up,
    scenarios, batch, start inputs, record)."""
    cfg = config if isinstance(config, TuneConfig) else load_config(config)
    ev = SimulationEvaluator(cfg)
    scenarios = list(cfg.scenarios.validation or cfg.scenarios.train)[:n_scenarios]
    batch, arrays = ev.simulate([Candidate("replay", dict(params or DEFAULT_PARAMS))], scenarios,
                                controller_record=True)
    seen = batch.record
    if seen is None:  # pragma: no cover - asked for above
        raise RuntimeError("the simulation did not record what the controller saw")
    return cfg, ev.setup, scenarios, batch, arrays, seen


def step_states(config: str | Path | TuneConfig, params: dict[str, float] | None = None, n_scenarios: int = 2
                ) -> tuple[np.ndarray, np.ndarray]:
    """The controller states z and targets x_f, (n, pc) float64 each, that the float64 loop's step
    saw along the closed loop of :func:`replay_case` (finite samples only)."""
    _, _, scenarios, batch, _, seen = _simulate(config, params, n_scenarios)
    z = np.concatenate([seen.z[0, s, : int(batch.n_steps[s])] for s in range(len(scenarios))])
    x_f = np.concatenate([seen.x_f[0, s, : int(batch.n_steps[s])] for s in range(len(scenarios))])
    keep = np.all(np.isfinite(z), axis=1) & np.all(np.isfinite(x_f), axis=1)
    return np.ascontiguousarray(z[keep]), np.ascontiguousarray(x_f[keep])


def replay_case(config: str | Path | TuneConfig, params: dict[str, float] | None = None,
                n_scenarios: int = 2) -> ReplayCase:
    """The float64 Python loop with *params* (default :data:`DEFAULT_PARAMS`) on the first
    *n_scenarios* validation scenarios (training ones if none) of the tuning config *config* (a
    file or a loaded config), and the float32 mirror replayed on what it measured.

    Raises:
        ValueError: the config's controller is not one the export carries
            (:func:`tuning.front.export_check.export_support` names the option), or a run diverged.
    """
    cfg = config if isinstance(config, TuneConfig) else load_config(config)
    export_support(cfg)
    params = dict(params or DEFAULT_PARAMS)
    cfg, setup, scenarios, batch, arrays, seen = _simulate(cfg, params, n_scenarios)
    tables = ScheduledTables(tuple(candidate_tables(setup, params, m) for m in range(setup.n_models)),
                             setup.thresholds)
    const = loop_constants(setup)
    mirror = c_mirror.LoopMirror(const, tables.models, c_mirror.EXPORT)
    runs, z, x_f = [], [], []
    for s, sc in enumerate(scenarios):
        n = int(batch.n_steps[s])
        y = batch.y[0, s, :n]
        z.append(seen.z[0, s, :n])
        x_f.append(seen.x_f[0, s, :n])
        if not np.all(np.isfinite(y)):
            raise ValueError(f"scenario {sc.name}: the closed loop diverged; nothing to replay")
        runs.append((sc.start, float(arrays.u0[s]), sc.target, y))
    rows, index, model, after = _mirror_rows(mirror, runs)
    name = Path(str(config)).stem if not isinstance(config, TuneConfig) else "config"
    return ReplayCase(name, tables, const, rows, index, model, after, np.concatenate(z), np.concatenate(x_f))


def _c_floats(values: np.ndarray) -> str:
    return ", ".join(float(v).hex() + "f" if np.isfinite(v) else ("HUGE_VALF" if v > 0 else "-HUGE_VALF")
                     for v in values.astype(F32))


def write_sources(case: ReplayCase, gen: Path) -> tuple[Path, Path]:
    """Write the image's generated sources into *gen*: ``ctrl.h`` (the exported header, prefix
    ``ctl``) and ``replay_data.h`` (the rows as exact float32 literals). Returns both paths; a
    file whose text is unchanged is not rewritten (make does not rebuild)."""
    gen.mkdir(parents=True, exist_ok=True)
    header = c_header(case.tables, PREFIX, {"replay": case.name}, case.const)
    n, width = case.rows.shape
    lines = [f"/* generated by hil.bench.target_replay: {n} samples of {case.name} */",
             "#ifndef REPLAY_DATA_H", "#define REPLAY_DATA_H", "#include <math.h>",
             f"#define REPLAY_N {n}", f"#define REPLAY_PO {case.po}",
             f"/* per sample: xhat[{case.po}], u, v_prev, y, ref */",
             f"static const float replay_data[REPLAY_N][{width}] = {{"]
    lines += [f"  {{{_c_floats(row)}}}," for row in case.rows]
    lines += ["};", "#endif", ""]
    out = []
    for name, text in (("ctrl.h", header), ("replay_data.h", "\n".join(lines))):
        path = gen / name
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
        out.append(path)
    return out[0], out[1]


def _bits(values: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(values.astype(F32)).view(np.uint32)


def compare(case: ReplayCase, reported: dict[int, tuple[int, int, np.ndarray]]) -> list[str]:
    """The samples where the image's report (sample -> (index, model, after bits (po + 1,) as
    uint32)) differs from the mirror's, one line each (empty: all equal); a sample the image did
    not report is not compared."""
    want = _bits(case.after)
    bad = []
    for k, (index, model, bits) in sorted(reported.items()):
        if index != case.index[k] or model != case.model[k] or not np.array_equal(bits, want[k]):
            bad.append(f"sample {k}: target index {index} model {model} state {bits.tolist()}, "
                       f"float32 reference index {case.index[k]} model {case.model[k]} state {want[k].tolist()}")
    return bad
