"""One bench, many experiments: :class:`BenchRunner` with the recorded retry policy.

A runner owns a bus (opened from a bus-config dict, or handed in), a
:class:`hil.host.client.BenchClient` and optionally the run's :class:`hil.host.journal.Journal`. For a
candidate it runs every requested scenario once; an attempt that fails for infrastructure
reasons is recorded (``TIMEOUT``: no/invalid answer, failed upload, inconsistent RESULT, bus
error; ``INTERRUPTED``: bench reboot, lost session, watchdog) and retried up to
``max_attempts`` in total (a success after that is recorded ``RETRIED``), then
:class:`InfrastructureError` is raised. A limit abort is the
candidate's fault (``CANDIDATE_FAULT``), never retried. A finished attempt in the journal with
the same candidate, scenario and float32 parameters is reused, never run again.

The bench is reached by a backend: :class:`hil.host.client.BenchClient` over the runner's bus
(PROTOCOL.md, the default) or, given as ``backend``, an :class:`hil.host.xcp_backend.XcpBench`
(``protocol = "xcp"``); the retry policy, the journal and the statuses are the same for both.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can
import numpy as np

from hil.errors import (
    BenchBusy,
    BenchFault,
    BenchReset,
    BenchTimeout,
    HashMismatch,
    HilError,
    InconsistentResult,
    UploadError,
    WatchdogAbort,
)
from hil.host.client import BenchClient
from hil.host.experiment import run_experiment
from hil.host.journal import Journal
from hil.protocol.bus import open_bus
from hil.protocol.codec import Outcome
from hil.protocol.params import BenchParams
from tuning.errors import InfrastructureError

if TYPE_CHECKING:
    from hil.host.experiment import Measurement
    from hil.host.xcp_backend import XcpBench

log = logging.getLogger(f"mptsc.{__name__}")


@dataclass(frozen=True)
class RetryPolicy:
    """Timeouts [s] and retry budget of a runner.

    Attributes:
        max_attempts: attempts per (candidate, scenario) incl. the first.
        lease_s: lease requested at TAKE.
        reply_timeout_s: resend a command after this long.
        max_resends: resends per command.
        result_margin_s: wall time allowed beyond the scenario duration for RESULT.
        upload_timeout_s: wall time allowed for one upload.
        preflight_timeout_s: bench reachable + hashes within this.
        upload_request_timeout_s: repeat an upload request after this long without progress.
    """

    max_attempts: int = 3
    lease_s: float = 1.0
    reply_timeout_s: float = 0.25
    max_resends: int = 8
    result_margin_s: float = 2.0
    upload_timeout_s: float = 60.0
    preflight_timeout_s: float = 5.0
    upload_request_timeout_s: float = 0.2


@dataclass(frozen=True)
class ScenarioJob:
    """One scenario of a candidate: tuning's scenario index, the bench's scenario id,
    samples of a complete run and its duration [s]."""

    index: int
    scenario_id: int
    expected_samples: int
    duration_s: float


@dataclass
class ScenarioRun:
    """Outcome of one scenario of a candidate.

    Attributes:
        status: COMPLETE, RETRIED (complete after recorded failed attempts) or CANDIDATE_FAULT.
        channels: the verified measurement (None only if nothing was recorded).
        attempts: (exp_id, status, detail) of every attempt, in order (reused ones included).
        reused: taken from the journal instead of being run.
    """

    status: str
    channels: dict[str, np.ndarray] | None
    attempts: list[tuple[str, str, str]] = field(default_factory=list)
    reused: bool = False


class BenchRunner:
    """Runs experiments on one bench (see module doc).

    Args:
        name: bench name (journal, results).
        base_id: the bench's id window.
        config_hash: expected controller-configuration hash.
        bus: an open bus, or None to open *bus_config* (then closed by :meth:`close`).
        bus_config: python-can keyword arguments (:func:`hil.protocol.bus.open_bus`: resolved
            with the environment and python-can's config file, filtered to the bench's window).
        run_dir: run directory for the journal (None: no journal, attempts kept in memory).
        policy: timeouts and retry budget.
        session_id: fixed session id (default random).
        measurement_formats: how the journal keeps measurements ("npz", "mf4"; see
            :class:`hil.host.journal.Journal`).
        backend: an XCP bench (:class:`hil.host.xcp_backend.XcpBench`) instead of PROTOCOL.md
            over *bus* (then neither *bus* nor *bus_config*).
    """

    def __init__(
        self, name: str, *, base_id: int, config_hash: int, bus: can.BusABC | None = None,
        bus_config: dict[str, Any] | None = None, run_dir: str | Path | None = None,
        policy: RetryPolicy | None = None, session_id: int | None = None,
        measurement_formats: tuple[str, ...] = ("npz",), backend: XcpBench | None = None,
    ) -> None:
        if backend is None and bus is None and bus_config is None:
            raise ValueError("BenchRunner needs bus or bus_config")
        self.name = name
        self.policy = policy or RetryPolicy()
        self.backend = backend
        self._own_bus = bus is None and backend is None
        self.bus: Any = None
        self.client: Any = None
        if backend is None:
            self.bus = bus if bus is not None else open_bus(bus_config, windows=[base_id])
            self.client = BenchClient(
                self.bus, base_id=base_id, config_hash=config_hash, session_id=session_id,
                lease_s=self.policy.lease_s, reply_timeout_s=self.policy.reply_timeout_s,
                max_resends=self.policy.max_resends,
            )
        self.run_dir = None if run_dir is None else Path(run_dir)
        self.measurement_formats = tuple(measurement_formats)
        self._journal: Journal | None = None
        self._mem_attempts: dict[tuple[str, int], int] = {}
        self.experiments_run = 0

    # ------------------------------------------------------------------ helpers
    @property
    def journal(self) -> Journal | None:
        """The run's journal, opened on first use (creating no file before an experiment)."""
        if self._journal is None and self.run_dir is not None:
            self._journal = Journal(self.run_dir, measurement_formats=self.measurement_formats)
        return self._journal

    def preflight(self) -> dict[str, Any]:
        """Bench reachable, IDLE, free and hashes equal (else HilError) -> info dict."""
        if self.backend is not None:
            return self.backend.preflight()
        info = self.client.preflight(self.policy.preflight_timeout_s)
        return {"bench": self.name, "state": info.state.name, "boot_counter": info.boot_counter,
                "session_owner": info.session_owner, "config_hash": info.config_hash, "dbc_hash": info.dbc_hash}

    def _begin(self, cand: str, idx: int, values: tuple) -> str:
        if self.journal is not None:
            return self.journal.begin(cand, idx, self.name, values)
        n = self._mem_attempts.get((cand, idx), 0) + 1
        self._mem_attempts[(cand, idx)] = n
        return f"{cand}/s{idx}/a{n}"

    def _finish(self, exp_id: str, status: str, detail: str, channels: dict | None) -> None:
        if self.journal is not None:
            self.journal.finish(exp_id, status, detail, channels)

    def _recover(self) -> None:
        """After a failed attempt: give the session back (a bench still running or uploading
        for us drops it); if that fails too, let the lease run out."""
        if self.backend is not None:
            try:
                self.backend.release()
            except HilError:
                time.sleep(self.policy.lease_s + 0.2)
            finally:
                self.backend.close()
            return
        try:
            self.client.release()
        except (HilError, can.CanError):
            self.client.held = False  # no more heartbeats: the lease runs out
            time.sleep(self.policy.lease_s + 0.2)
        finally:
            self.client.held = False

    def _ensure_taken(self) -> None:
        if self.backend is not None:
            self.backend.connect()
        elif not self.client.held:
            self.client.take()

    def _experiment(self, bp: BenchParams, job: ScenarioJob) -> Measurement:
        if self.backend is not None:
            return self.backend.run_experiment(bp, job.expected_samples,
                                               result_timeout_s=job.duration_s + self.policy.result_margin_s)
        return run_experiment(
            self.client, bp, job.expected_samples, result_timeout_s=job.duration_s + self.policy.result_margin_s,
            upload_timeout_s=self.policy.upload_timeout_s,
            upload_kwargs={"timeout_s": self.policy.upload_request_timeout_s},
        )

    def _held(self) -> bool:
        return self.backend.held if self.backend is not None else bool(self.client.held)

    def _release(self) -> None:
        if self.backend is not None:
            self.backend.release()
        else:
            self.client.release()

    def _rx_slices(self) -> int:
        return 0 if self.client is None else int(self.client.counters.rx_full_slices)

    # ------------------------------------------------------------------ API
    def run_scenario(self, candidate_id: str, params: dict[str, float], job: ScenarioJob) -> ScenarioRun:
        """Run one scenario of a candidate with the retry policy (see module doc)."""
        bp = BenchParams.from_params(params, job.scenario_id).as_float32()
        values = bp.values()
        attempts: list[tuple[str, str, str]] = []
        if self.journal is not None:
            old = self.journal.reusable(candidate_id, job.index, values)
            if old is not None:
                return ScenarioRun(old.status, self.journal.load(old),
                                   [(old.exp_id, old.status, "reused from the journal")], reused=True)
        last = ""
        for _ in range(self.policy.max_attempts):
            try:
                self._ensure_taken()
            except (BenchBusy, HashMismatch, BenchFault) as exc:
                raise InfrastructureError(f"bench {self.name}: {exc}") from exc
            except (HilError, can.CanError) as exc:
                attempts.append((f"{candidate_id}/s{job.index}/take", "TIMEOUT", str(exc)))
                last = f"TAKE: {exc}"
                self._recover()
                continue
            exp_id = self._begin(candidate_id, job.index, values)
            self.experiments_run += 1
            slices0 = self._rx_slices()
            try:
                m = self._experiment(bp, job)
            except (BenchReset, WatchdogAbort) as exc:
                status, detail = "INTERRUPTED", f"{type(exc).__name__}: {exc}"
            except BenchFault as exc:
                self._finish(exp_id, "INTERRUPTED", f"BenchFault: {exc}", None)
                raise InfrastructureError(f"bench {self.name} is in FAULT (needs a reset): {exc}") from exc
            except (BenchTimeout, UploadError, InconsistentResult, HilError, can.CanError) as exc:
                status, detail = "TIMEOUT", f"{type(exc).__name__}: {exc}"
            except BaseException as exc:  # KeyboardInterrupt etc.: abort, record, propagate
                try:
                    (self.backend or self.client).abort()
                    self._release()
                except (HilError, can.CanError, UploadError):
                    pass
                self._finish(exp_id, "INTERRUPTED", f"{type(exc).__name__}: {exc}", None)
                raise
            else:
                status = "COMPLETE" if m.outcome is Outcome.COMPLETE else "CANDIDATE_FAULT"
                if status == "COMPLETE" and not exp_id.endswith("/a1"):
                    status = "RETRIED"  # complete after recorded failed attempts (maybe before a resume)
                ka = self.backend.keepalive.stats if self.backend is not None else self.client.keepalive_stats
                link = {"hb_max_gap_s": round(ka.max_gap_s, 4), "hb_stalls": ka.stalls,
                        "rx_full_slices": self._rx_slices() - slices0}
                detail = json.dumps({"outcome": m.outcome.name, "limit": m.limit.name, "n": m.n_samples,
                                     **{k: round(v, 6) for k, v in m.timings.items()}, **link})
                log.info("bench %s: %s %s in %.2f s; heartbeat gap max %.0f ms, %d stall(s), receive backlog "
                         "in %d pump call(s)", self.name, exp_id, status, m.timings["total_s"],
                         1000 * ka.max_gap_s, ka.stalls, link["rx_full_slices"])
                self._finish(exp_id, status, detail, m.channels)
                attempts.append((exp_id, status, detail))
                return ScenarioRun(status, m.channels, attempts)
            self._finish(exp_id, status, detail, None)
            attempts.append((exp_id, status, detail))
            last = detail
            self._recover()
        raise InfrastructureError(
            f"bench {self.name}: {candidate_id} scenario {job.index} failed {len(attempts)} attempts "
            f"(last: {last}); attempts: {[a[:2] for a in attempts]}"
        )

    def run_candidate(self, candidate_id: str, params: dict[str, float], jobs: list[ScenarioJob]) -> list[ScenarioRun]:
        """All scenarios of a candidate in order; the session is released afterwards."""
        try:
            return [self.run_scenario(candidate_id, params, j) for j in jobs]
        finally:
            if self._held():
                try:
                    self._release()
                except (HilError, can.CanError):
                    if self.client is not None:
                        self.client.held = False

    def close(self) -> None:
        """Release the bench, close the journal and (if opened here) the bus."""
        try:
            if self._held():
                self._release()
        except (HilError, can.CanError):
            pass
        if self.backend is not None:
            self.backend.close()
        if self._journal is not None:
            self._journal.close()
            self._journal = None
        if self._own_bus:
            self.bus.shutdown()
