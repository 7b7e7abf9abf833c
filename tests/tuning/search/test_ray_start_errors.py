"""A local ray node that does not start in time gives an error that says what to do."""

from __future__ import annotations

import os

import pytest
import ray

from tuning.errors import InfrastructureError
from tuning.search import parallel


@pytest.fixture(autouse=True)
def _environment_restored(monkeypatch: pytest.MonkeyPatch) -> None:
    """start_ray sets environment variables for ray's workers: put them back afterwards."""
    for var in (*parallel._BLAS_THREADS, "PYTHONPATH", "RAY_USAGE_STATS_ENABLED", "RAY_DEDUP_LOGS"):
        if var in os.environ:
            monkeypatch.setenv(var, os.environ[var])
        else:
            monkeypatch.delenv(var, raising=False)


def _timed_out(**kwargs: object) -> None:
    raise Exception("The current node timed out during startup. This could happen because some of the "
                    "raylet failed to startup or the GCS has become overloaded.")


def test_ray_start_timeout_names_the_ways_out(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", _timed_out)
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path))
    with pytest.raises(InfrastructureError) as exc:
        parallel.start_ray(2, "", quiet=False)
    msg = str(exc.value)
    assert "timed out during startup" in msg
    assert '[hil] backend = "threads"' in msg and "RAY_raylet_start_wait_time_s" in msg
    assert str(tmp_path / "ray") in msg


def test_other_ray_start_errors_pass_through(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(**kwargs: object) -> None:
        raise ValueError("bad num_cpus")

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", broken)
    with pytest.raises(ValueError, match="bad num_cpus"):
        parallel.start_ray(2, "", quiet=False)
