"""The paper benchmark: LQR reference, r_L bisection, closed loops, batch kernel, replay, CLI."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pathlib

import numpy as np
import pytest

from mptsc.cli import CliError, build_parser
from mptsc.controller import TrajectorySetController
from mptsc.fit import fit_percent
from mptsc.inputs import equidistant_inputs
from mptsc.lqr import lqr_gain
from tuning import paper_benchmark as pb

SHIPPED = pathlib.Path(__file__).resolve().parents[2] / "configs" / "paper_params.toml"


def _args(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(["paper", *argv])


@pytest.fixture(scope="module")
def replay(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict], pathlib.Path]:
    """The CLI's --replay of the shipped parameters into a temporary directory (JSON lines)."""
    out = tmp_path_factory.mktemp("paper")
    import contextlib
    import io

    buffer = io.StringIO()
    args = _args("--replay", str(SHIPPED), "--json", "--no-figures", "--out", str(out))
    with contextlib.redirect_stdout(buffer):
        assert args.func(args) == 0
    records = [json.loads(line) for line in buffer.getvalue().splitlines() if line.strip()]
    return records, out


def test_lqr_gain_solves_the_riccati_equation() -> None:
    A, B, _, _ = pb.plant_matrices()
    r = 2.25e-6
    K, P = lqr_gain(A, B, np.array(pb.Q_LQR), r)
    b = B.reshape(-1, 1)
    residual = A.T @ P + P @ A - (P @ b @ b.T @ P) / r + np.diag(pb.Q_LQR)
    scale = np.max(np.abs(P @ b @ b.T @ P)) / r
    assert np.max(np.abs(residual)) <= 1e-9 * scale
    np.testing.assert_allclose(K, (b.T @ P).ravel() / r, rtol=1e-12)
    assert np.all(np.linalg.eigvals(A - b @ K.reshape(1, -1)).real < 0.0)
    assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0.0)


def test_r_bisection_hits_the_input_bound() -> None:
    r_L, peak = pb.bisect_r_lqr()
    assert abs(peak - 1000.0) <= 1e-3 * 1000.0
    _, u = pb.lqr_closed_loop(r_L)
    assert abs(np.max(np.abs(u)) - 1000.0) <= 1e-3 * 1000.0
    # a smaller weight gives more input: the bracket side matters
    _, u_more = pb.lqr_closed_loop(r_L * 0.5)
    assert np.max(np.abs(u_more)) > 1001.0


def test_reference_sequence_levels() -> None:
    refs = pb.reference_sequence()
    t = pb.time_grid()
    assert refs.shape == t.shape == (2001,)
    for time, level in ((0.0, 1.0), (4.99, 1.0), (5.0, -0.5), (10.0, 0.5), (15.0, 0.0), (20.0, 0.0)):
        assert refs[int(round(time / pb.DT))] == level


def test_tables_match_the_core_controller() -> None:
    """substeps = 1 Euler tables make the same choices as TrajectorySetController(euler)."""
    A, B, F, G = pb.plant_matrices()
    params = pb.MptscParams(q=(1.0, 3e-3, 1e-5, 2e-8), r=5e-11, t_p=0.1, n_points=10,
                            zeta=10.0, lam=0.8)
    tables = pb.build_tables(params, 21)
    ctrl = TrajectorySetController(A, B, equidistant_inputs(-1000.0, 1000.0, 21), t_p=0.1,
                                   n_points=10, Q=list(params.q), r=params.r, zeta=params.zeta,
                                   lam=params.lam, prediction="euler")
    x, u = pb.mptsc_closed_loop(tables)
    refs = pb.reference_sequence()
    for k in range(0, 700, 7):
        x_f = np.array([refs[k], 0.0, 0.0, 0.0])
        assert ctrl.step(x[k], x_f) == u[k]


def test_gain_match_reproduces_the_lqr_gain() -> None:
    _, K, _, _ = pb.lqr_reference()
    params = pb.gain_match(K, 3, 4, 1.0)
    assert params is not None
    np.testing.assert_allclose(pb.linear_gain(pb.build_tables(params, 71)), K, rtol=1e-9)


def _candidates() -> list:
    base = pb.MptscParams(q=(1.0, 5e-3, 2e-5, 7e-8), r=2e-10, t_p=0.08, n_points=2, substeps=4,
                          zeta=100.0, lam=1.0)
    variants = [
        base,
        dataclasses.replace(base, n_points=6, substeps=2, t_p=0.12, zeta=3.0, lam=0.7),
        dataclasses.replace(base, prediction="exact", n_points=4, t_p=0.3, zeta=1.0),
        dataclasses.replace(base, n_points=9, substeps=1, t_p=0.09, r=1e-9),
        dataclasses.replace(base, q=(1.0, 1e3, 1e3, 1e3), r=1e-3, n_points=3),  # sluggish
    ]
    return [pb.build_tables(p, 21) for p in variants]


def test_batch_kernel_matches_single_loops_in_any_position() -> None:
    tables = _candidates()
    singles = [pb.mptsc_closed_loop(t) for t in tables]
    rng = np.random.default_rng(3)
    for parallel in (False, True):
        order = rng.permutation(len(tables))
        batch = [tables[i] for i in order] + [tables[order[0]]]  # one candidate twice
        x, idx = pb.batch_closed_loops(batch, parallel=parallel)
        for pos, i in enumerate(list(order) + [order[0]]):
            np.testing.assert_array_equal(x[pos], singles[i][0])
            np.testing.assert_array_equal(batch[pos].inputs[idx[pos]], singles[i][1])


def test_stack_rejects_mixed_input_sets() -> None:
    a = pb.build_tables(pb.MptscParams(q=(1.0, 0.0, 0.0, 0.0), r=0.0, t_p=0.1, n_points=2), 21)
    b = pb.build_tables(pb.MptscParams(q=(1.0, 0.0, 0.0, 0.0), r=0.0, t_p=0.1, n_points=2), 71)
    with pytest.raises(ValueError, match="share inputs"):
        pb.stack_tables([a, b])


def test_tune_is_reproducible() -> None:
    first = pb.tune(21, seed=5, pop_size=8, n_gen=3)
    second = pb.tune(21, seed=5, pop_size=8, n_gen=3)
    assert first.params == second.params and first.fit_pct == second.fit_pct
    assert first.evaluations == 24
    assert pb.evaluate(first.params, 21).fit_pct == pytest.approx(first.fit_pct, abs=1e-12)


def test_params_round_trip_and_checks() -> None:
    params = pb.MptscParams(q=(1.0, 2.0, 3.0, 4.0), r=1e-9, t_p=0.2, n_points=5, substeps=2,
                            zeta=7.0, lam=0.9, x_max=pb.CONSTRAINED_X_MAX)
    assert pb.MptscParams.from_dict(params.to_dict()) == params
    with pytest.raises(ValueError, match="lam"):
        pb.MptscParams.from_dict({**params.to_dict(), "lam": 0.0})
    with pytest.raises(ValueError, match="malformed"):
        pb.MptscParams.from_dict({"q": [1.0]})


def test_replay_reproduces_the_shipped_fits(replay: tuple[list[dict], pathlib.Path]) -> None:
    records, _ = replay
    scenarios = {(r["scenario"], r["n_inputs"]) for r in records}
    assert scenarios == {("unconstrained", 71), ("unconstrained", 21), ("constrained", 71)}
    for record in records:
        assert abs(record["fit_pct"] - record["shipped_fit_pct"]) <= 1e-9
        assert abs(record["lqr_max_abs_u"] - 1000.0) <= 1.0
    by_n = {r["n_inputs"]: r for r in records if r["scenario"] == "unconstrained"}
    assert by_n[71]["fit_pct"] >= 96.8 and by_n[21]["fit_pct"] >= 96.1


def test_csv_round_trip_recomputes_the_fit(replay: tuple[list[dict], pathlib.Path]) -> None:
    records, out = replay
    for record in records:
        path = pathlib.Path(record["trajectory_file"])
        assert path.parent == out
        columns = pb.read_csv(str(path))
        assert set(pb.CSV_COLUMNS) <= set(columns)
        fit = fit_percent(columns["x1_lqr"], columns["x1_mptsc"])
        assert abs(fit - record["fit_pct"]) <= 1e-9
        grid = equidistant_inputs(-1000.0, 1000.0, record["n_inputs"])
        distance = np.min(np.abs(columns["u_mptsc"][:, None] - grid[None, :]), axis=1)
        assert np.max(distance) == 0.0


def test_constrained_run_holds_its_bounds(replay: tuple[list[dict], pathlib.Path]) -> None:
    records, _ = replay
    (record,) = [r for r in records if r["scenario"] == "constrained"]
    columns = pb.read_csv(record["trajectory_file"])
    assert np.max(np.abs(columns["x2_mptsc"])) <= 0.6 == record["params"]["x_max"][1]
    assert np.max(np.abs(columns["x3_mptsc"])) <= 3.0 == record["params"]["x_max"][2]
    assert np.max(np.abs(columns["u_mptsc"])) <= 1000.0
    assert record["max_abs_x2"] == pytest.approx(np.max(np.abs(columns["x2_mptsc"])), abs=1e-15)
    assert math.isfinite(record["fit_pct"])


@pytest.mark.slow
def test_figures_are_written(tmp_path: pathlib.Path) -> None:
    from tuning.paper_figures import make_figures

    study = pb.run_paper([21], str(tmp_path), replay=str(SHIPPED))
    paths = make_figures(study, str(tmp_path))
    assert len(paths) == 3
    for path in paths:
        assert pathlib.Path(path).stat().st_size > 10_000


def test_cli_user_errors(tmp_path: pathlib.Path) -> None:
    with pytest.raises(ValueError, match="--replay"):
        args = _args("--replay", str(tmp_path / "missing.toml"), "--out", str(tmp_path))
        args.func(args)
    with pytest.raises(ValueError, match="--inputs"):
        args = _args("--inputs", "1", "--replay", str(SHIPPED), "--out", str(tmp_path))
        args.func(args)
    with pytest.raises(CliError, match="--write-params"):
        args = _args("--replay", str(SHIPPED), "--write-params", str(tmp_path / "p.toml"))
        args.func(args)
    with pytest.raises(ValueError, match="no unconstrained run with 31"):
        args = _args("--inputs", "31", "--replay", str(SHIPPED), "--out", str(tmp_path))
        args.func(args)
