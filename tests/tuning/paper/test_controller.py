"""The paper benchmark's MPTSC: tables against the core controller, batch kernel, params."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mptsc.controller import TrajectorySetController
from mptsc.inputs import equidistant_inputs
from tests.mptsc.reference import reference_choice, reference_costs
from tuning.paper import controller as pc
from tuning.paper import plant as pp


def test_tables_match_the_core_controller() -> None:
    """substeps = 1 Euler tables make the same choices as TrajectorySetController(euler)."""
    A, B, F, G = pp.plant_matrices()
    params = pc.MptscParams(q=(1.0, 3e-3, 1e-5, 2e-8), r=5e-11, t_p=0.1, n_points=10,
                            zeta=10.0, lam=0.8)
    tables = pc.build_tables(params, 21)
    ctrl = TrajectorySetController(A, B, equidistant_inputs(-1000.0, 1000.0, 21), t_p=0.1,
                                   n_points=10, Q=list(params.q), r=params.r, zeta=params.zeta,
                                   lam=params.lam, prediction="euler")
    x, u = pc.mptsc_closed_loop(tables)
    refs = pp.reference_sequence()
    for k in range(0, 700, 7):
        x_f = np.array([refs[k], 0.0, 0.0, 0.0])
        assert ctrl.step(x[k], x_f) == u[k]


def _candidates() -> list:
    base = pc.MptscParams(q=(1.0, 5e-3, 2e-5, 7e-8), r=2e-10, t_p=0.08, n_points=2, substeps=4,
                          zeta=100.0, lam=1.0)
    variants = [
        base,
        dataclasses.replace(base, n_points=6, substeps=2, t_p=0.12, zeta=3.0, lam=0.7),
        dataclasses.replace(base, prediction="exact", n_points=4, t_p=0.3, zeta=1.0),
        dataclasses.replace(base, n_points=9, substeps=1, t_p=0.09, r=1e-9),
        dataclasses.replace(base, q=(1.0, 1e3, 1e3, 1e3), r=1e-3, n_points=3),  # sluggish
    ]
    return [pc.build_tables(p, 21) for p in variants]


def test_batch_kernel_matches_single_loops_in_any_position() -> None:
    tables = _candidates()
    singles = [pc.mptsc_closed_loop(t) for t in tables]
    rng = np.random.default_rng(3)
    for parallel in (False, True):
        order = rng.permutation(len(tables))
        batch = [tables[i] for i in order] + [tables[order[0]]]  # one candidate twice
        x, u = pc.batch_closed_loops(batch, parallel=parallel)
        for pos, i in enumerate(list(order) + [order[0]]):
            np.testing.assert_array_equal(x[pos], singles[i][0])
            np.testing.assert_array_equal(u[pos], singles[i][1])


def test_stack_rejects_mixed_input_sets() -> None:
    a = pc.build_tables(pc.MptscParams(q=(1.0, 0.0, 0.0, 0.0), r=0.0, t_p=0.1, n_points=2), 21)
    b = pc.build_tables(pc.MptscParams(q=(1.0, 0.0, 0.0, 0.0), r=0.0, t_p=0.1, n_points=2), 71)
    with pytest.raises(ValueError, match="share inputs"):
        pc.stack_tables([a, b])


def test_params_round_trip_and_checks() -> None:
    params = pc.MptscParams(q=(1.0, 2.0, 3.0, 4.0), r=1e-9, t_p=0.2, n_points=5, substeps=2,
                            zeta=7.0, lam=0.9, x_max=pp.CONSTRAINED_X_MAX)
    assert pc.MptscParams.from_dict(params.to_dict()) == params
    with pytest.raises(ValueError, match="lam"):
        pc.MptscParams.from_dict({**params.to_dict(), "lam": 0.0})
    with pytest.raises(ValueError, match="malformed"):
        pc.MptscParams.from_dict({"q": [1.0]})


ADAPTIVE = pc.MptscParams(q=(1.0, 3e-3, 1e-5, 2e-8), r=5e-11, t_p=0.1, n_points=10,
                          zeta=10.0, lam=0.8, input_set="adaptive", n_fine=7, fine_step=20.0)


def test_adaptive_loop_matches_the_definition_and_the_core_controller() -> None:
    """Every step: the set is the definition placed at the previous input (0 first), and the
    choice is the plain NumPy reference's on that set (exact costs as for a fixed set)."""
    from mptsc.adaptive_inputs import adaptive_inputs

    n_u = 11
    tables = pc.build_tables(ADAPTIVE, n_u)
    pattern = pc.input_pattern(ADAPTIVE, n_u)
    x, u = pc.mptsc_closed_loop(tables, pattern)
    A, B, _, _ = pp.plant_matrices()
    refs = pp.reference_sequence()
    previous = np.concatenate([[0.0], u[:-1]])
    for k in range(0, 700, 7):
        candidates = adaptive_inputs(pattern, previous[k], n_u)
        assert np.all(np.abs(candidates) <= 1000.0)
        J, V = reference_costs(A, B, candidates, x[k], np.array([refs[k], 0.0, 0.0, 0.0]),
                               t_p=ADAPTIVE.t_p, n_points=ADAPTIVE.n_points, Q=list(ADAPTIVE.q),
                               r=ADAPTIVE.r, zeta=ADAPTIVE.zeta, lam=ADAPTIVE.lam,
                               x_min=-np.inf, x_max=np.inf, mode="euler")
        assert candidates[reference_choice(J, V)] == u[k]
    # the set moved with the input: a fixed set of 11 could not produce these values
    grid = equidistant_inputs(-1000.0, 1000.0, n_u)
    assert np.any(np.min(np.abs(u[:, None] - grid[None, :]), axis=1) > 0)
    # and the tables passed in are left as they were (the set at rest)
    np.testing.assert_array_equal(tables.inputs, adaptive_inputs(pattern, 0.0, n_u))


def test_adaptive_batch_matches_single_loops() -> None:
    variants = [ADAPTIVE, dataclasses.replace(ADAPTIVE, n_fine=3, fine_step=100.0),
                dataclasses.replace(ADAPTIVE, input_set="equidistant")]
    tables = [pc.build_tables(p, 11) for p in variants]
    patterns = [pc.input_pattern(p, 11) for p in variants]
    singles = [pc.mptsc_closed_loop(t, pt) for t, pt in zip(tables, patterns, strict=True)]
    for parallel in (False, True):
        x, u = pc.batch_closed_loops(tables, parallel=parallel, patterns=patterns)
        for i in range(len(variants)):
            np.testing.assert_array_equal(x[i], singles[i][0])
            np.testing.assert_array_equal(u[i], singles[i][1])
    assert not np.array_equal(singles[0][1], singles[1][1])


def test_adaptive_params_round_trip_and_checks() -> None:
    assert pc.MptscParams.from_dict(ADAPTIVE.to_dict()) == ADAPTIVE
    assert "n_fine" not in dataclasses.replace(ADAPTIVE, input_set="equidistant").to_dict()
    with pytest.raises(ValueError, match="n_fine"):
        pc.MptscParams.from_dict({**ADAPTIVE.to_dict(), "n_fine": 4})
    with pytest.raises(ValueError, match="n_fine"):
        pc.input_pattern(dataclasses.replace(ADAPTIVE, n_fine=11), 11)
