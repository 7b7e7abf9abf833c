"""The ask/tell NSGA-II driver of ``mptsc tune`` (the run directory: :mod:`tuning.search.run_dir`).

Every run, fresh or resumed, creates the algorithm from the resolved config and seed
(:func:`make_algorithm`) and answers each ask from the archive first (:mod:`tuning.search.replay`):
a resumed run replays its archived generations (decision vectors checked bit for bit, archived
objectives told) and evaluates only the candidates the archive lacks. Nothing is pickled.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.operators.crossover.sbx import SBX
from pymoo.operators.mutation.pm import PM
from pymoo.operators.sampling.rnd import FloatRandomSampling
from pymoo.problems.static import StaticProblem

from tuning.errors import RunDirError
from tuning.pareto import archive_front, hypervolume, knee_index
from tuning.search.callback import Callback
from tuning.search.config import TuneConfig, config_sha256
from tuning.search.evaluator import Candidate, EvaluationResult, Evaluator
from tuning.search.front_csv import Rows, front_rows, write_front_csv
from tuning.search.parallel import SerialEvaluator
from tuning.search.problem import TuningProblem, load_seed_params
from tuning.search.progress import Progress
from tuning.search.replay import Replay, current_versions
from tuning.search.run_dir import prepare_run_dir
from tuning.search.run_outputs import finalize_run
from tuning.search.store import Store
from tuning.search.summary import RunSummary
from tuning.sim.metrics import OBJECTIVE_NAMES

__all__ = ["make_algorithm", "run_tune"]


class _Stopped(Exception):
    """A callback stopped the run after a chunk (raised through the evaluator's ``run``)."""


def _wants_stop(callback: Callback | None, answer: bool | None) -> bool:
    return callback is not None and (answer is True or callback.stop_requested)


def make_algorithm(cfg: TuneConfig, problem: TuningProblem, seed_X: np.ndarray | None) -> NSGA2:
    """The configured NSGA-II, set up on *problem* (seeded rows of *seed_X* (k, n_var), search
    coordinates, first); the same config, seed and rows give the same algorithm (resume by replay)."""
    a = cfg.algorithm
    sampling = FloatRandomSampling()
    if seed_X is not None and len(seed_X):
        rng = np.random.default_rng(a.seed)
        n_rand = max(a.pop_size - len(seed_X), 0)
        rand = problem.xl + rng.random((n_rand, problem.n_var)) * (problem.xu - problem.xl)
        sampling = np.vstack([seed_X, rand])[: max(a.pop_size, len(seed_X))]
    mutation = PM(eta=a.mutation_eta) if a.mutation_prob is None else PM(prob=a.mutation_prob, eta=a.mutation_eta)
    algorithm = NSGA2(
        pop_size=a.pop_size, sampling=sampling, crossover=SBX(prob=a.crossover_prob, eta=a.crossover_eta),
        mutation=mutation, eliminate_duplicates=True,
    )
    termination = ("n_gen", a.n_gen) if a.n_evals is None else ("n_eval", a.n_evals)
    algorithm.setup(problem, termination=termination, seed=a.seed, verbose=False)
    return algorithm


def _merge_front(old: Rows, new: Rows) -> Rows:
    ids = list(old[0])
    seen = set(ids)
    add = [i for i, cid in enumerate(new[0]) if cid not in seen]
    ids += [new[0][i] for i in add]
    n_var, n_g = new[1].shape[1], new[3].shape[1]
    P = np.vstack([np.reshape(old[1], (len(old[0]), n_var)), new[1][add]])
    F = np.vstack([np.reshape(old[2], (len(old[0]), 3)), new[2][add]])
    G = np.vstack([np.reshape(old[3], (len(old[0]), n_g)), new[3][add]])
    idx = archive_front(F, G)
    return [ids[i] for i in idx], P[idx], F[idx], G[idx]


def _open_archive(out: Path, cfg: TuneConfig, problem: TuningProblem, seed_X: np.ndarray | None,
                  seed_params: str | None) -> tuple[Store, np.ndarray, np.ndarray | None]:
    """The run's archive, its reference point and the seed rows of the first population: a new
    archive records them (with the versions, :mod:`tuning.search.replay`) in one transaction, an
    existing one supplies them (``--seed-params`` on resume must repeat the recorded rows)."""
    store = Store(out / "evaluations.sqlite", problem.names, problem.constraint_names)
    ref = store.get_meta("reference_point")
    if ref is None:
        ref = cfg.reference_point()
        store.set_meta_items({
            "reference_point": ref, "config_sha256": config_sha256(cfg),
            "seed_rows": [] if seed_X is None else seed_X.tolist(),
            "versions": [{"from_gen": 0, **current_versions()}],
        })
    else:
        seed_X = _recorded_seed_rows(store, problem, seed_X, seed_params)
    try:
        ref = np.asarray(ref, float).reshape(3)
    except (TypeError, ValueError):
        raise RunDirError(f"{store.path}: meta 'reference_point' is not 3 numbers") from None
    return store, ref, seed_X


def _recorded_seed_rows(store: Store, problem: TuningProblem, seed_X: np.ndarray | None,
                        seed_params: str | None) -> np.ndarray | None:
    rec = store.get_meta("seed_rows")
    if rec is None:  # an archive of an older mptsc: what --seed-params gives (the replay checks it)
        return seed_X
    try:
        rec_X = np.asarray(rec, float).reshape(len(rec), problem.n_var)
    except (TypeError, ValueError):
        raise RunDirError(f"{store.path}: meta 'seed_rows' is not rows of {problem.n_var} numbers") from None
    if seed_X is not None and (rec_X.shape != seed_X.shape or rec_X.tobytes() != seed_X.tobytes()):
        started = "without --seed-params" if not len(rec_X) else "with other --seed-params"
        raise RunDirError(f"--seed-params {seed_params}: {store.path.parent} was started {started}")
    return rec_X if len(rec_X) else None


def run_tune(
    cfg: TuneConfig, out: Path, *, resume: bool = False, force: bool = False, quiet: bool = True,
    seed_params: str | None = None, evaluator: Evaluator | None = None, finalize: bool = True,
    callback: Callback | None = None,
) -> RunSummary:
    """Run (or resume) one tuning job into ``out`` with an evaluator from :mod:`tuning.search.parallel`
    (default: serial in-process) or any :class:`tuning.search.evaluator.Evaluator` (HIL).
    *seed_params*: a parameter file put into the first population (on resume: the recorded rows
    are used; a file given must repeat them). Returns the summary of the archive front; a resumed
    run's ``extra["replay"]`` holds the replayed generations, evaluations and seconds.
    *callback*: a :class:`tuning.search.callback.Callback`, called after each chunk and each
    generation; if it stops the run, ``extra["stopped"]`` says where (``{"generation": G,
    "after": "chunk" | "generation"}``), the run is left resumable and not finalised.

    Raises:
        RunDirError: the run directory cannot be used (names the file at fault);
            :class:`tuning.errors.ReplayMismatch` if its archive does not replay.
        InfrastructureError: evaluation failed beyond its retries (resume later).
    """
    out = Path(out)
    problem = TuningProblem(cfg)
    seed_X = load_seed_params(seed_params, problem) if seed_params else None
    prepare_run_dir(out, cfg, resume, force)
    store, ref, seed_X = _open_archive(out, cfg, problem, seed_X, seed_params)
    if evaluator is None:
        evaluator = SerialEvaluator(cfg, config_sha256(cfg), cfg.parallel.chunk_size)
    try:
        summary = _search(cfg, out, problem, store, ref, seed_X, evaluator, resume, quiet, callback)
    finally:
        store.close()
    if finalize and "stopped" not in summary.extra:
        finalize_run(cfg, out, problem, evaluator, summary)
    return summary


def _search(cfg: TuneConfig, out: Path, problem: TuningProblem, store: Store, ref: np.ndarray,
            seed_X: np.ndarray | None, evaluator: Evaluator, resume: bool, quiet: bool,
            callback: Callback | None) -> RunSummary:
    """The ask/tell loop of :func:`run_tune` on an open archive (replayed first)."""
    t_start = time.perf_counter()
    algorithm = make_algorithm(cfg, problem, seed_X)
    replay = Replay(store)
    finished = {int(g[0]): g for g in store.generations()}  # gen -> (gen, n_evals, hv, ...)
    replay_s = None
    a = cfg.algorithm
    if a.n_evals is not None:
        total = a.n_evals
    else:
        assert a.n_gen is not None  # the config's validator: n_gen or n_evals is set
        total = a.n_gen * a.pop_size
    progress = Progress(quiet, total, cfg.run.name, n_gen=a.n_gen if a.n_evals is None else None)
    f_ids, f_P, f_F, f_G, _ = front_rows(store, problem)
    if resume:  # front.csv is derived from the archive, never read back
        write_front_csv(out / "front.csv", problem, f_ids, f_P, f_F, f_G)
    eval_total = 0.0
    n_new = 0
    gen = 0
    stopped = None
    try:
        while algorithm.has_next():
            t_gen = time.perf_counter()
            pop = algorithm.ask()
            X = pop.get("X")
            params = problem.decode(X)
            cands = [Candidate(f"g{gen}-i{i}", params[i]) for i in range(len(params))]
            F, G, todo = replay.answer(gen, [c.id for c in cands], X)
            if replay_s is None and replay.done:
                replay_s = time.perf_counter() - t_start

            def on_chunk(part: list[int], res: EvaluationResult, todo: list[int] = todo, X: np.ndarray = X,
                         params: list[dict[str, float]] = params, gen: int = gen,
                         cands: list[Candidate] = cands) -> None:
                rows = [todo[k] for k in part]
                store.add(gen, rows, X[rows], [params[k] for k in rows], res)
                if callback is not None and _wants_stop(callback,
                                                        callback.on_chunk(gen, [cands[k].id for k in rows], res)):
                    raise _Stopped

            t_eval = time.perf_counter()
            if todo:
                try:
                    res = evaluator.run([cands[i] for i in todo], "train", None, on_chunk)
                except _Stopped:
                    stopped = {"generation": gen, "after": "chunk"}
                    break
                F[todo] = res.F
                G[todo] = res.G
                n_new += len(todo)
            eval_s = time.perf_counter() - t_eval
            eval_total += eval_s
            static = StaticProblem(problem, F=F, G=G) if problem.n_ieq_constr else StaticProblem(problem, F=F)
            algorithm.evaluator.eval(static, pop)
            algorithm.tell(infills=pop)
            if todo or gen not in finished:
                # archive front, incrementally: front(all) = front(previous front + this generation)
                f_ids, f_P, f_F, f_G = _merge_front(
                    (f_ids, f_P, f_F, f_G),
                    ([c.id for c in cands], np.array([[c.params[n] for n in problem.names] for c in cands]), F, G),
                )
                write_front_csv(out / "front.csv", problem, f_ids, f_P, f_F, f_G)
                n_done, hv = store.count(), hypervolume(f_F, ref)
                store.add_generation(gen, n_done, hv, len(f_ids), time.perf_counter() - t_gen, eval_s)
            else:  # replayed: as recorded
                n_done, hv = finished[gen][1], finished[gen][2]
            progress.update(gen + 1, n_done, n_new / max(eval_total, 1e-9) if n_new else 0.0, hv)
            gen += 1
            if callback is not None and _wants_stop(callback, callback.on_generation(gen - 1, n_done, hv, len(f_ids))):
                stopped = {"generation": gen - 1, "after": "generation"}
                break
        if stopped is None:
            replay.finish(gen, record=False)  # a finished run resumed: nothing evaluated
        if replay_s is None:
            replay_s = time.perf_counter() - t_start
    finally:
        progress.close()
    wall = time.perf_counter() - t_start
    f_ids, f_P, f_F, f_G, _ = front_rows(store, problem)
    knee = None
    if len(f_ids):
        k = knee_index(f_F)
        knee = {"id": f_ids[k], **{n: float(v) for n, v in zip(problem.names, f_P[k], strict=True)},
                **{n: float(v) for n, v in zip(OBJECTIVE_NAMES, f_F[k], strict=True)}}
    summary = RunSummary(
        name=cfg.run.name, out=out, n_evals=store.count(), front_size=len(f_ids),
        hypervolume=hypervolume(f_F, ref), knee=knee, wall_s=wall, eval_s=eval_total,
        generations=gen, evals_per_s=n_new / eval_total if eval_total > 0 else 0.0,
    )
    if stopped is not None:
        summary.extra["stopped"] = stopped
    if resume:
        summary.extra["replay"] = {"generations": replay.generations, "evaluations": replay.evaluations,
                                   "seconds": replay_s}
    return summary
